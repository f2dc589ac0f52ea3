"""Recorder sustained rate for 10x10 rgb8 images, against a bare MCAP writer fed the same bytes.

    python benchmarks/recorder_throughput.py [--rates 5000 10000 20000] [--seconds 3]

A publisher process sends pre-serialised images (reliable, keep last 1000) paced at each target
rate; the ``recorder`` executable records them; the bag is then counted. Loss = published - in bag.
The sustained rate is the highest offered rate recorded with zero loss.

Two floors, in the same run:

- the bare writer over DDS (the one the ratio is taken against): a process with nothing but a raw
  subscription (the recorder's QoS) whose callback drains what is waiting into
  ``mcap.writer.Writer`` (zstd chunks, the recorder's settings) -- the least a Python recorder can
  do -- offered the same loads by the same publisher;
- the bare writer alone: ``mcap.writer.Writer`` fed the same bytes in a loop, no DDS. No recorder
  that receives over DDS reaches it on this machine; it is printed for what DDS costs.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import write  # noqa: E402

NS = '/bench_rec'


def image_bytes() -> bytes:
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Image

    msg = Image(height=10, width=10, encoding='rgb8', step=30, data=bytes(range(256)) + bytes(44))
    return serialize_message(msg)


def publisher_qos():  # noqa: ANN201 -- rclpy QoSProfile
    """The publisher's QoS: reliable, keep last 1000."""
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def publisher(rate: float, seconds: float) -> None:
    """Child process: publish ``rate * seconds`` images, paced, after the recorder matched."""
    import rclpy
    from sensor_msgs.msg import Image

    rclpy.init()
    node = rclpy.create_node('bench_publisher')
    pub = node.create_publisher(Image, f'{NS}/camera/image_raw', publisher_qos())
    deadline = time.monotonic() + 30
    while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(0.5)
    data = image_bytes()
    n = int(rate * seconds)
    t0 = time.perf_counter()
    for i in range(n):
        target = t0 + i / rate
        while time.perf_counter() < target:
            pass
        pub.publish(data)
    elapsed = time.perf_counter() - t0
    time.sleep(1.0)  # let reliable delivery finish
    print(f'published {n} {elapsed:.6f}', flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


def bare_writer(stream):  # noqa: ANN001, ANN201 -- (mcap.writer.Writer, channel id)
    """``mcap.writer.Writer`` with the recorder's settings (1 MiB zstd chunks) and the image channel."""
    from mcap.writer import CompressionType, Writer

    w = Writer(stream, chunk_size=1 << 20, compression=CompressionType.ZSTD)
    w.start(profile='ros2', library='bench')
    schema = w.register_schema('sensor_msgs/msg/Image', 'ros2msg', b'')
    return w, w.register_channel(f'{NS}/camera/image_raw', 'cdr', schema)


def bare_recorder(out: str) -> None:
    """Child process: the bare writer over DDS; prints how many messages it wrote on SIGINT.

    It runs under the package's ``run_node`` like the recorder, so that a SIGINT at any moment (even
    while the node is still being built, which under load can take seconds) is a clean stop: with a
    bare ``rclpy.spin`` it once did not exit within 30 s of the SIGINT with both cores busy.
    """
    from rclpy.node import Node
    from sensor_msgs.msg import Image

    from ppsr_ros.node_util import run_node
    from ppsr_ros.qos import compatible_subscription_qos

    f = open(out, 'wb')  # noqa: SIM115 (closed below)
    w, cid = bare_writer(f)
    written = 0

    def build() -> Node:
        node = Node('bench_bare_recorder')
        qos = compatible_subscription_qos([publisher_qos()])  # what the recorder subscribes with

        def on_message(data: bytes, info: dict) -> None:
            nonlocal written
            w.add_message(cid, info['received_timestamp'], data, info['source_timestamp'], written)
            written += 1
            with sub.handle:
                while (taken := sub.handle.take_message(sub.msg_type, True)) is not None:
                    w.add_message(cid, taken[1]['received_timestamp'], taken[0], taken[1]['source_timestamp'],
                                  written)
                    written += 1

        sub = node.create_subscription(Image, f'{NS}/camera/image_raw', on_message, qos, raw=True)
        return node

    code = run_node(build)
    w.finish()
    f.close()
    print(f'bare stopped: {written}', flush=True)
    sys.exit(code)


def bare_writer_rate(n: int) -> float:
    data = image_bytes()
    with tempfile.TemporaryDirectory() as d:
        with open(Path(d) / 'bare.mcap', 'wb') as f:
            w, cid = bare_writer(f)
            t0 = time.perf_counter()
            for i in range(n):
                now = time.time_ns()
                w.add_message(cid, now, data, now, sequence=i)
            w.finish()
            return n / (time.perf_counter() - t0)


def run_once(rate: float, seconds: float, workdir: Path, *, bare: bool = False, writer: str = 'fast'
             ) -> dict[str, float]:
    """Offer ``rate`` msg/s for ``seconds`` to the recorder writing with ``writer`` (or to the bare writer
    over DDS)."""
    from ppsr_ros.bagio import bag_info

    name = f'{"bare" if bare else "recorder_" + writer}_{int(rate)}'
    bag = workdir / name
    log_path = workdir / f'{name}.log'
    cmd = ([sys.executable, __file__, '--bare-recorder', str(bag) + '.mcap'] if bare else
           [sys.executable, '-m', 'ppsr_ros.recorder_node', '--ros-args', '-r', f'__ns:={NS}',
            '-p', f'output:={bag}', '-p', "topics:=['camera/image_raw']"])
    with log_path.open('w') as log:
        rec = subprocess.Popen(cmd, stdout=log, stderr=subprocess.DEVNULL,
                               env={**os.environ, 'PPSR_MCAP_WRITER': writer})
        try:
            out = subprocess.run([sys.executable, __file__, '--publisher', str(rate), str(seconds)],
                                 capture_output=True, text=True, timeout=120)
            published = int(out.stdout.split()[1])
            elapsed = float(out.stdout.split()[2])
        finally:
            rec.send_signal(signal.SIGINT)
            try:
                rec.wait(timeout=60)
            except subprocess.TimeoutExpired:
                rec.kill()
                rec.wait()
                raise RuntimeError(f'{name}: did not stop within 60 s of SIGINT (log: {log_path})') from None
    lines = log_path.read_text().splitlines()
    report: dict = {}
    if bare:
        recorded = int([line for line in lines if line.startswith('bare stopped: ')][-1].split()[-1])
        duration = elapsed
    else:
        info = bag_info(bag)
        stopped = [line for line in lines if line.startswith('recorder stopped: ')]
        report = json.loads(stopped[-1].split(': ', 1)[1]) if stopped else {}
        recorded = info.topics[f'{NS}/camera/image_raw'].count if info.topics else 0
        duration = info.duration_s
    return {'target': rate, 'published': published, 'recorded': recorded, 'lost': published - recorded,
            'offered': published / max(elapsed, 1e-9),
            'rate': recorded / max(elapsed, 1e-9) if recorded == published else recorded / max(duration, 1e-9),
            'per_message_us_in_callbacks': report.get('per_message_us_in_callbacks'),
            'messages_per_wakeup': report.get('messages_per_wakeup')}


def sustained(runs: list[dict[str, float]]) -> float:
    """The highest rate recorded with zero loss (0 when every load lost messages)."""
    return max((r['rate'] for r in runs if r['lost'] == 0), default=0.0)


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == '--publisher':
        publisher(float(sys.argv[2]), float(sys.argv[3]))
        return
    if len(sys.argv) > 1 and sys.argv[1] == '--bare-recorder':
        bare_recorder(sys.argv[2])
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rates', type=float, nargs='+', default=[10000, 20000, 30000, 40000, 50000, 60000])
    parser.add_argument('--seconds', type=float, default=3.0)
    parser.add_argument('--writers', nargs='+', default=['fast', 'library'], choices=['fast', 'library'],
                        help="the recorder's MCAP writer: this package's (fast, the default) and/or "
                             'mcap.writer.Writer (library); the first is the reported recorder, the others rows '
                             'of their own')
    args = parser.parse_args()
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_DOMAIN_ID', str(os.getpid() % 100 + 1))
    with tempfile.TemporaryDirectory() as d:
        # the two subjects alternate at each load, so that drifts of the machine hit both alike
        by_writer: dict[str, list] = {w: [] for w in args.writers}
        bare = []
        for r in args.rates:
            for w in args.writers:
                by_writer[w].append(run_once(r, args.seconds, Path(d), writer=w))
            bare.append(run_once(r, args.seconds, Path(d), bare=True))
    runs = by_writer[args.writers[0]]
    writer_alone = statistics.median(bare_writer_rate(int(max(args.rates) * args.seconds)) for _ in range(3))
    for who, rs in (*((f'recorder ({w})', rs) for w, rs in by_writer.items()), ('bare writer over DDS', bare)):
        for r in rs:
            print(f"{who:>22}: target {r['target']:6.0f} msg/s (offered {r['offered']:6.0f}): published "
                  f"{r['published']}, recorded {r['recorded']}, lost {r['lost']}, rate {r['rate']:.0f} msg/s")
    best, floor = sustained(runs), sustained(bare)
    common = {
        'unit': 'msg/s', 'median': best, 'spread': [r['rate'] for r in runs],
        'command': 'python benchmarks/recorder_throughput.py',
        # at the highest offered load: the recorder's own account (its stop report)
        'stages_us': {'recorder callback per message (take + write + count)': runs[-1]['per_message_us_in_callbacks'],
                      'bare writer alone per message (no DDS)': round(1e6 / writer_alone, 2)},
        'messages_per_wakeup': runs[-1]['messages_per_wakeup']}
    rows = [
        {'figure': 'recorder sustained rate, 10x10 rgb8 images, zero loss, against the bare writer over DDS',
         **common, 'runs': runs, 'floor_runs': bare, 'floor': floor,
         'floor_what': 'bare mcap Writer fed the same bytes over DDS (raw subscription draining into '
                       'mcap.writer.Writer, zstd chunks), the same offered loads',
         'ratio_to_floor': best / floor if floor else 0.0,
         'target': '>= 5000 msg/s, zero loss, >= 0.8 x bare writer'},
        {'figure': 'recorder sustained rate, against the bare writer alone (no DDS)', **common,
         'floor': writer_alone, 'floor_what': 'bare mcap Writer (zstd chunks) fed the same bytes in a loop',
         'ratio_to_floor': best / writer_alone,
         'target': '>= 0.8 x bare writer, read literally: out of reach over DDS on this machine'},
    ]
    for w in args.writers[1:]:  # the same recorder with another MCAP writer, offered the same loads in turn
        other = sustained(by_writer[w])
        rows.append({'figure': f'recorder sustained rate with the {w} MCAP writer, against the bare writer over DDS',
                     'unit': 'msg/s', 'median': other, 'spread': [r['rate'] for r in by_writer[w]],
                     'command': f'python benchmarks/recorder_throughput.py --writers {" ".join(args.writers)}',
                     'stages_us': {'recorder callback per message (take + write + count)':
                                   by_writer[w][-1]['per_message_us_in_callbacks']},
                     'runs': by_writer[w], 'floor': floor, 'floor_what': rows[0]['floor_what'],
                     'ratio_to_floor': other / floor if floor else 0.0,
                     'target': '>= 0.8 x bare writer over DDS (issue: library writer before/after)'})
        print(f'sustained with the {w} writer: {other:.0f} msg/s ({other / floor if floor else 0:.2f} x bare)')
    print(f'sustained: recorder {best:.0f} msg/s, bare writer over DDS {floor:.0f} msg/s, '
          f'bare writer alone {writer_alone:.0f} msg/s')
    write('recorder_throughput', rows)


if __name__ == '__main__':
    main()
