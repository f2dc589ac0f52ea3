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
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

from ppsr_ros.bagio import BagWriter, qos_dict
from ppsr_ros.diagnostics import Diagnostics
from ppsr_ros.errors import BagError, PpsrError
from ppsr_ros.node_util import AUTOSTART, autostart, declare, import_type, lifecycle_label, run_node
from ppsr_ros.qos import compatible_subscription_qos

__all__ = ['RecorderNode', 'main']

_DRAIN = 256  # messages taken per executor wake-up, at most

DEFAULT_TOPICS = ['action', 'ground_truth', 'camera/image_raw', 'tactile/pressures', 'belief', 'pose', 'pose_estimate',
                  'markers']


class RecorderNode(LifecycleNode):
    """The recorder, a managed (lifecycle) node.

    Parameters: ``output`` (bag directory, required, must not exist), ``topics`` (relative names are
    resolved in the node's namespace; default: every ppsr_ros topic), ``max_file_bytes`` (0 = no
    split), ``max_file_seconds`` (0 = no split), ``flush_period`` (s, <= 1), ``compression``
    (``zstd`` | ``lz4`` | ``none``), ``chunk_bytes``, ``file_stem`` (``.mcap`` names, default: the
    bag directory's name), ``custom_data`` (``key=value`` strings: the bag's ``custom_data``, kept in
    every file so that ``ppsr recover`` can rebuild it), ``autostart`` (true: configure and activate at
    once).

    Lifecycle: *configure* creates the bag and subscribes to the topics as their publishers appear;
    *activate* starts (or resumes) recording; *deactivate* pauses: what arrives is counted as ``paused``
    and not written, the bag stays open and its chunk in progress is flushed; *cleanup* closes the bag
    (a later configure needs an ``output`` that does not exist yet); *shutdown* closes it and ends the
    process.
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
        declare(self, 'autostart', True, AUTOSTART)
        self.output = str(self.get_parameter('output').value)
        if not self.output:
            raise PpsrError('parameter output (the bag directory to create) is required')
        self.flush_period = float(self.get_parameter('flush_period').value)
        if not 0 < self.flush_period <= 1.0:
            raise PpsrError(f'parameter flush_period must be in (0, 1] s, got {self.flush_period}')
        self._wanted = [self.resolve_topic_name(t) for t in self.get_parameter('topics').value]
        try:
            pairs = list(self.get_parameter('custom_data').value)
        except ParameterUninitializedException:
            pairs = []
        if any('=' not in p or not p.split('=', 1)[0] for p in pairs):
            raise PpsrError(f'parameter custom_data must hold key=value strings, got {pairs}')
        self._custom = dict(p.split('=', 1) for p in pairs)
        self.writer: BagWriter | None = None  # open from configure to cleanup
        self.failure = ''
        self.recording = False  # lifecycle state active
        self.paused = 0         # messages that came while inactive (not written)
        self.gaps: dict[str, int] = {}
        self._busy_s = 0.0       # seconds inside the subscription callbacks
        self._wakeups = 0        # callbacks run by the executor
        self._in_callbacks = 0   # messages they recorded
        self._single_pub: dict[str, bool] = {}
        self._subs: dict[str, Any] = {}
        self._flush_timers: list[Any] = []
        self.done = False
        self.diagnostics = Diagnostics(self, lambda: {'lifecycle': lifecycle_label(self), 'counts': self.counts,
                                                      'gaps': dict(self.gaps), 'paused': self.paused},
                                       warn=('gaps.',))
        self._autostart = bool(self.get_parameter('autostart').value)
        if self._autostart:
            autostart(self, self.stop)

    # -- lifecycle ---------------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Create the bag and start subscribing (nothing is written before activate)."""
        try:
            self.writer = BagWriter(
                self.output,
                max_file_bytes=int(self.get_parameter('max_file_bytes').value),
                max_file_seconds=float(self.get_parameter('max_file_seconds').value),
                chunk_bytes=int(self.get_parameter('chunk_bytes').value),
                compression=str(self.get_parameter('compression').value),
                file_stem=str(self.get_parameter('file_stem').value), custom=self._custom)
        except BagError as exc:
            self.failure = str(exc)
            if not self._autostart:  # else the process exits with this reason as its one line
                self.get_logger().error(f'configure failed: {exc}')
            return TransitionCallbackReturn.FAILURE
        self.gaps, self._single_pub, self._subs = {}, {}, {}
        self._flush_timers = [self.create_timer(0.1, self._discover),
                              self.create_timer(self.flush_period, self.writer.flush)]
        self._discover()
        self.get_logger().info(f'recording {", ".join(self._wanted)} into {self.output} once active')
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Start or resume writing."""
        self.recording = True
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Pause: keep the bag open, flush what is written, count (not write) what comes."""
        self.recording = False
        if self.writer is not None:
            self.writer.flush()
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Close the bag and unsubscribe."""
        self.stop()
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Close the bag (if open) and end the process."""
        self.stop()
        self.done = True
        return super().on_shutdown(state)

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
            self.get_logger().info(f'subscribed to {topic} ({msgtype})')  # what a supervisor may wait for

    def _callback(self, topic: str) -> Any:
        write = self.writer.write
        counted = self.writer.topics[topic]
        single, gaps = self._single_pub, self.gaps
        subs = self._subs
        time_ns = time.time_ns
        prev = -1  # the last publication sequence number seen

        def record(data: bytes, info: dict[str, Any]) -> None:
            nonlocal prev
            seq = info.get('publication_sequence_number') or 0
            if seq > prev + 1 and prev >= 0 and single[topic]:
                gaps[topic] += seq - prev - 1
            prev = seq
            if not self.recording:  # inactive: counted, not written
                self.paused += 1
                return
            # Log time: when this node's DDS reader received the message, not when Python got to
            # it -- a drained batch would otherwise share one time. Publish time: the sender's stamp.
            write(topic, info.get('received_timestamp') or time_ns(), data, info.get('source_timestamp') or 0)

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
        writer = self.writer
        return {} if writer is None else {topic: writer.topics[topic].count for topic in list(self._subs)}

    def stop(self) -> dict[str, Any] | None:
        """Close the bag (if one is open) and unsubscribe; returns the per-topic report."""
        self.recording = False
        writer = self.writer
        if writer is None:
            return None
        for timer in self._flush_timers:
            timer.cancel()
            self.destroy_timer(timer)
        self._flush_timers = []
        counts = self.counts
        for sub in self._subs.values():
            self.destroy_subscription(sub)
        self._subs = {}
        self.writer = None
        writer.close()
        report: dict[str, Any] = {'bag': str(writer.path), 'counts': counts, 'gaps': dict(self.gaps),
                                  'paused': self.paused}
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

    return run_node(lambda: RecorderNode(), args, finished=lambda n: n.done, on_exit=on_exit)


if __name__ == '__main__':
    raise SystemExit(main())
