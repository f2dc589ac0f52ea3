"""``recorder``: write the configured topics, as raw CDR bytes, into a rosbag2/MCAP bag.

The hot path takes the serialised message and appends it to the MCAP chunk: nothing is
deserialised. A message's log time is when this node's DDS reader received it, its publish time the
sender's DDS stamp (the clock is read only where the middleware gives neither). Topics are
subscribed once a publisher appears, with the QoS that matches what the publishers offer (best
effort for sensor-data publishers, reliable when every publisher is). A
timer flushes the chunk in progress every ``flush_period`` seconds, so a SIGKILL loses at most that
much (``ppsr recover`` rebuilds the index and ``metadata.yaml``). On SIGINT/SIGTERM the bag is
closed and per-topic counts, with any publication-sequence gaps seen, are logged.
"""

from __future__ import annotations

import json
import time
from typing import Any

from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

from ppsr_ros.bagio import BagWriter, qos_dict
from ppsr_ros.diagnostics import Diagnostics
from ppsr_ros.errors import BagError, PpsrError
from ppsr_ros.node_util import declare, import_type, run_node
from ppsr_ros.qos import compatible_subscription_qos

__all__ = ['RecorderNode', 'main']

_DRAIN = 256  # messages taken per executor wake-up, at most

DEFAULT_TOPICS = ['action', 'ground_truth', 'camera/image_raw', 'tactile/pressures', 'belief']


class RecorderNode(Node):
    """The recorder.

    Parameters: ``output`` (bag directory, required, must not exist), ``topics`` (relative names are
    resolved in the node's namespace; default: every ppsr_ros topic), ``max_file_bytes`` (0 = no
    split), ``max_file_seconds`` (0 = no split), ``flush_period`` (s, <= 1), ``compression``
    (``zstd`` | ``lz4`` | ``none``), ``chunk_bytes``, ``file_stem`` (``.mcap`` names, default: the
    bag directory's name), ``custom_data`` (``key=value`` strings: the bag's ``custom_data``, kept in
    every file so that ``ppsr recover`` can rebuild it).
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('recorder', **kwargs)
        declare(self, 'output', '', 'the bag directory to create (required; must not exist)')
        declare(self, 'topics', DEFAULT_TOPICS, 'topics to record; relative names resolve in the node namespace')
        declare(self, 'max_file_bytes', 0, 'start a new .mcap file past this many bytes (0: never)', low=0)
        declare(self, 'max_file_seconds', 0.0,
                'start a new .mcap file past this many seconds of data (0: never)', low=0.0)
        declare(self, 'flush_period', 0.5,
                'seconds between flushes of the chunk in progress (a SIGKILL loses at most this much)',
                low=0.001, high=1.0)
        declare(self, 'compression', 'zstd', 'MCAP chunk compression', choices=('zstd', 'lz4', 'none'))
        declare(self, 'chunk_bytes', 1 << 20, 'MCAP chunk size before compression, bytes', low=1)
        declare(self, 'file_stem', '', '.mcap files are named <file_stem>_<i>.mcap (default: the bag directory name)')
        declare(self, 'custom_data', Parameter.Type.STRING_ARRAY,
                'key=value strings: the bag custom_data, kept in every file')
        output = str(self.get_parameter('output').value)
        if not output:
            raise PpsrError('parameter output (the bag directory to create) is required')
        flush = float(self.get_parameter('flush_period').value)
        if not 0 < flush <= 1.0:
            raise PpsrError(f'parameter flush_period must be in (0, 1] s, got {flush}')
        self._wanted = [self.resolve_topic_name(t) for t in self.get_parameter('topics').value]
        try:
            pairs = list(self.get_parameter('custom_data').value)
        except ParameterUninitializedException:
            pairs = []
        if any('=' not in p or not p.split('=', 1)[0] for p in pairs):
            raise PpsrError(f'parameter custom_data must hold key=value strings, got {pairs}')
        custom = dict(p.split('=', 1) for p in pairs)
        try:
            self.writer = BagWriter(
                output,
                max_file_bytes=int(self.get_parameter('max_file_bytes').value),
                max_file_seconds=float(self.get_parameter('max_file_seconds').value),
                chunk_bytes=int(self.get_parameter('chunk_bytes').value),
                compression=str(self.get_parameter('compression').value),
                file_stem=str(self.get_parameter('file_stem').value), custom=custom)
        except BagError as exc:
            raise PpsrError(str(exc)) from exc
        self.gaps: dict[str, int] = {}
        self._busy_s = 0.0       # seconds inside the subscription callbacks
        self._wakeups = 0        # callbacks run by the executor
        self._in_callbacks = 0   # messages they recorded
        self._single_pub: dict[str, bool] = {}
        self._subs: dict[str, Any] = {}
        self.create_timer(0.1, self._discover)
        self.create_timer(flush, self.writer.flush)
        self.diagnostics = Diagnostics(self, lambda: {'counts': self.counts, 'gaps': dict(self.gaps)},
                                       warn=('gaps.',))
        self._discover()
        self.get_logger().info(f'recording {", ".join(self._wanted)} into {output}')

    def _discover(self) -> None:
        for topic in self._wanted:
            infos = self.get_publishers_info_by_topic(topic)
            if topic in self._subs:
                self._single_pub[topic] = len(infos) == 1
                continue
            if not infos:
                continue
            types = {i.topic_type for i in infos}
            if len(types) != 1:
                self.get_logger().error(f'{topic}: publishers disagree on the type {sorted(types)}; not recorded',
                                        throttle_duration_sec=5.0)
                continue
            msgtype = types.pop()
            offered = [i.qos_profile for i in infos]
            qos = compatible_subscription_qos(offered)
            try:
                self.writer.add_topic(topic, msgtype, qos=[
                    qos_dict(q.reliability == ReliabilityPolicy.RELIABLE, q.depth,
                             q.durability == DurabilityPolicy.TRANSIENT_LOCAL) for q in offered])
            except BagError as exc:
                self.get_logger().error(str(exc), throttle_duration_sec=5.0)
                continue
            msg_cls = import_type(msgtype)
            self.gaps[topic] = 0
            self._single_pub[topic] = len(infos) == 1
            self._subs[topic] = self.create_subscription(
                msg_cls, topic, self._callback(topic), qos, raw=True)

    def _callback(self, topic: str) -> Any:
        write = self.writer.write
        counted = self.writer.topics[topic]
        single, gaps = self._single_pub, self.gaps
        subs = self._subs
        time_ns = time.time_ns
        prev = -1  # the last publication sequence number seen

        def record(data: bytes, info: dict[str, Any]) -> None:
            nonlocal prev
            # Log time: when this node's DDS reader received the message, not when Python got to
            # it -- a drained batch would otherwise share one time. Publish time: the sender's stamp.
            write(topic, info.get('received_timestamp') or time_ns(), data, info.get('source_timestamp') or 0)
            seq = info.get('publication_sequence_number') or 0
            if seq > prev + 1 and prev >= 0 and single[topic]:
                gaps[topic] += seq - prev - 1
            prev = seq

        def on_message(data: bytes, info: dict[str, Any]) -> None:
            started = time.perf_counter()
            before = counted.count
            record(data, info)
            # Drain what else is waiting (bounded) before returning to the executor: one executor
            # wake-up per message is what limits a Python recorder, not the MCAP writer.
            sub = subs[topic]
            with sub.handle:
                for _ in range(_DRAIN):
                    taken = sub.handle.take_message(sub.msg_type, True)
                    if taken is None:
                        break
                    record(*taken)
            # where the time goes, for the stop report: two clock reads per wake-up, not per message
            self._busy_s += time.perf_counter() - started
            self._wakeups += 1
            self._in_callbacks += counted.count - before

        return on_message

    @property
    def counts(self) -> dict[str, int]:
        """Messages recorded per subscribed topic."""
        return {topic: self.writer.topics[topic].count for topic in self._subs}

    def stop(self) -> dict[str, Any]:
        """Close the bag; returns the per-topic report."""
        self.writer.close()
        report: dict[str, Any] = {'bag': str(self.writer.path), 'counts': self.counts,
                                  'gaps': dict(self.gaps)}
        if self._in_callbacks:
            report['per_message_us_in_callbacks'] = round(1e6 * self._busy_s / self._in_callbacks, 2)
            report['messages_per_wakeup'] = round(self._in_callbacks / self._wakeups, 1)
        # printed, not logged: after SIGINT the context (and with it /rosout) is already gone
        print('recorder stopped: ' + json.dumps(report), flush=True)
        return report


def main(args: list[str] | None = None) -> int:
    """Run ``recorder`` until SIGINT/SIGTERM; closes the bag on the way out."""

    def on_exit(node: RecorderNode) -> int:
        node.stop()
        return 0

    return run_node(lambda: RecorderNode(), args, on_exit=on_exit)


if __name__ == '__main__':
    raise SystemExit(main())
