"""Recorder sustained rate for 10x10 rgb8 images, against a bare MCAP writer fed the same bytes.

    python benchmarks/recorder_throughput.py [--rates 5000 10000 20000] [--seconds 3]

A publisher process sends pre-serialised images (reliable, keep last 1000) paced at each target
rate; the ``recorder`` executable records them; the bag is then counted. Loss = published - in bag.
The floor, in the same run: ``mcap.writer.Writer`` (zstd chunks, the recorder's settings) fed the
same bytes in a loop, no DDS.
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


def publisher(rate: float, seconds: float) -> None:
    """Child process: publish ``rate * seconds`` images, paced, after the recorder matched."""
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image

    rclpy.init()
    node = rclpy.create_node('bench_publisher')
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(Image, f'{NS}/camera/image_raw', qos)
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


def bare_writer_rate(n: int) -> float:
    from mcap.writer import CompressionType, Writer

    data = image_bytes()
    with tempfile.TemporaryDirectory() as d:
        with open(Path(d) / 'bare.mcap', 'wb') as f:
            w = Writer(f, chunk_size=1 << 20, compression=CompressionType.ZSTD)
            w.start(profile='ros2', library='bench')
            sid = w.register_schema('sensor_msgs/msg/Image', 'ros2msg', b'')
            cid = w.register_channel(f'{NS}/camera/image_raw', 'cdr', sid)
            t0 = time.perf_counter()
            for i in range(n):
                now = time.time_ns()
                w.add_message(cid, now, data, now, sequence=i)
            w.finish()
            return n / (time.perf_counter() - t0)


def run_once(rate: float, seconds: float, workdir: Path) -> dict[str, float]:
    from ppsr_ros.bagio import bag_info

    bag = workdir / f'bag_{int(rate)}'
    log = (workdir / f'recorder_{int(rate)}.log').open('w')
    rec = subprocess.Popen([sys.executable, '-m', 'ppsr_ros.recorder_node', '--ros-args', '-r', f'__ns:={NS}',
                            '-p', f'output:={bag}', '-p', "topics:=['camera/image_raw']"],
                           stdout=log, stderr=subprocess.DEVNULL)
    try:
        out = subprocess.run([sys.executable, __file__, '--publisher', str(rate), str(seconds)],
                             capture_output=True, text=True, timeout=120)
        published = int(out.stdout.split()[1])
        elapsed = float(out.stdout.split()[2])
    finally:
        rec.send_signal(signal.SIGINT)
        rec.wait(timeout=30)
        log.close()
    info = bag_info(bag)
    stopped = [line for line in (workdir / f'recorder_{int(rate)}.log').read_text().splitlines()
               if line.startswith('recorder stopped: ')]
    report = json.loads(stopped[-1].split(': ', 1)[1]) if stopped else {}
    recorded = info.topics[f'{NS}/camera/image_raw'].count if info.topics else 0
    return {'target': rate, 'published': published, 'recorded': recorded, 'lost': published - recorded,
            'rate': recorded / max(elapsed, 1e-9) if recorded == published else recorded / max(info.duration_s, 1e-9),
            'per_message_us_in_callbacks': report.get('per_message_us_in_callbacks'),
            'messages_per_wakeup': report.get('messages_per_wakeup')}


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == '--publisher':
        publisher(float(sys.argv[2]), float(sys.argv[3]))
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rates', type=float, nargs='+', default=[5000, 10000, 20000, 40000, 60000])
    parser.add_argument('--seconds', type=float, default=3.0)
    args = parser.parse_args()
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_DOMAIN_ID', str(os.getpid() % 100 + 1))
    rows = []
    with tempfile.TemporaryDirectory() as d:
        runs = [run_once(r, args.seconds, Path(d)) for r in args.rates]
    floor = statistics.median(bare_writer_rate(int(max(args.rates) * args.seconds)) for _ in range(3))
    lossless = [r for r in runs if r['lost'] == 0]
    best = max(lossless, key=lambda r: r['rate']) if lossless else None
    for r in runs:
        print(f"target {r['target']:8.0f} msg/s: published {r['published']}, recorded {r['recorded']}, "
              f"lost {r['lost']}, rate {r['rate']:.0f} msg/s")
    rows.append({
        'figure': 'recorder sustained rate, 10x10 rgb8 images, zero loss', 'unit': 'msg/s',
        'median': best['rate'] if best else 0.0, 'spread': [r['rate'] for r in runs],
        'runs': runs, 'floor': floor, 'floor_what': 'bare mcap Writer (zstd chunks) fed the same bytes',
        'ratio_to_floor': (best['rate'] / floor) if best else 0.0,
        'target': '>= 5000 msg/s, zero loss, >= 0.8 x bare writer (at the same offered load)',
        'command': 'python benchmarks/recorder_throughput.py',
        # at the highest offered load: the recorder's own account (its stop report) against the writer
        'stages_us': {'recorder callback per message (take + write + count)': runs[-1]['per_message_us_in_callbacks'],
                      'bare writer per message': round(1e6 / floor, 2)},
        'messages_per_wakeup': runs[-1]['messages_per_wakeup']})
    write('recorder_throughput', rows)


if __name__ == '__main__':
    main()
