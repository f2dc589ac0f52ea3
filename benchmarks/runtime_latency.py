"""belief_runtime latency: image published -> action received, separate processes on loopback.

    python benchmarks/runtime_latency.py [--steps 500] [--model MODEL]

This process plays the simulator: it answers each ``action`` with the image the room world
renders after that action (``RoomEnv``, stepped here, so the beliefs stay where the model puts them),
stamped with the action's stamp as room_sim does, and measures the time from publishing that image
to receiving the next action. The floor, in the same run: a bare echo node (a separate process) that answers an image
with an ``Action`` at once, same topics and QoS.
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

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import bench_model, write  # noqa: E402

ECHO = '''
import rclpy
from rclpy.executors import ExternalShutdownException
from ppsr_msgs.msg import Action
from sensor_msgs.msg import Image
from ppsr_ros.qos import RELIABLE, SENSOR
rclpy.init()
node = rclpy.create_node('echo', namespace='{ns}')
pub = node.create_publisher(Action, 'action', RELIABLE)
def on_image(msg):
    a = Action(episode=1, step=1, index=0)
    a.header.stamp = node.get_clock().now().to_msg()
    pub.publish(a)
node.create_subscription(Image, 'camera/image_raw', on_image, SENSOR)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
rclpy.try_shutdown()
'''


def measure(ns: str, steps: int, child: list[str], with_reset: bool, log: Path) -> list[float]:
    import rclpy
    from ppsr_msgs.msg import Action
    from ppsr_msgs.srv import Reset
    from sensor_msgs.msg import Image

    from ppsr_ros.node_util import time_from_ns
    from ppsr_ros.qos import RELIABLE, SENSOR

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('bench_sim', namespace=ns, context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    pub = node.create_publisher(Image, 'camera/image_raw', SENSOR)
    got: list[tuple[float, object]] = []
    node.create_subscription(Action, 'action', lambda m: got.append((time.perf_counter(), m)), RELIABLE)
    resets = [0]

    def on_reset(req, resp):  # noqa: ANN001, ANN202
        resets[0] += 1
        resp.success, resp.episode = True, resets[0]
        return resp

    if with_reset:
        node.create_service(Reset, 'reset', on_reset)
    out = log.open('w')
    proc = subprocess.Popen(child, stdout=out, stderr=subprocess.DEVNULL)
    from sim_nodes.room import RoomEnv

    env = RoomEnv(1, seed=0)

    def image(stamp: int, data: bytes) -> Image:
        msg = Image(height=10, width=10, encoding='rgb8', step=30, data=data)
        msg.header.stamp = time_from_ns(stamp)
        return msg

    latencies: list[float] = []
    try:
        deadline = time.monotonic() + 30
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        if with_reset:
            while resets[0] < 1 and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
        time.sleep(0.5)
        stamp = node.get_clock().now().nanoseconds
        data = env.observe().tobytes()
        for _ in range(steps + 20):
            n = len(got)
            msg = image(stamp, data)
            t0 = time.perf_counter()
            pub.publish(msg)
            limit = time.monotonic() + 2.0
            while len(got) == n and time.monotonic() < limit:
                executor.spin_once(timeout_sec=0.001)
            if len(got) == n:
                break
            latencies.append(got[-1][0] - t0)
            a = got[-1][1]
            stamp = a.header.stamp.sec * 10**9 + a.header.stamp.nanosec
            data = env.step(np.array([a.index])).tobytes()  # the next image, made before the clock starts
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=20)
        out.close()
        rclpy.try_shutdown(context=context)
    return latencies[20:]  # warm-up dropped


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--steps', type=int, default=500)
    parser.add_argument('--model', default='')
    parser.add_argument('--quick', action='store_true')
    args = parser.parse_args()
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_DOMAIN_ID', str(os.getpid() % 100 + 1))
    steps = 40 if args.quick else args.steps
    with tempfile.TemporaryDirectory() as d:
        model = args.model
        if not model:
            model = str(Path(d) / 'm.npz')
            bench_model(Path(model), quick=args.quick)
        echo = measure('/bench_echo', steps, [sys.executable, '-c', ECHO.format(ns='/bench_echo')], False,
                       Path(d) / 'echo.log')
        runtime = measure('/bench_rt', steps, [sys.executable, '-m', 'ppsr_ros.runtime_node', '--ros-args', '-r',
                                               '__ns:=/bench_rt', '-p', f'model:={model}', '-p', 'episodes:=1',
                                               '-p', f'max_steps:={steps + 100}', '-p', 'stop_at_goal:=false'], True,
                          Path(d) / 'runtime.log')
        # the node's own account of where its time goes (printed when it stops)
        report = [line for line in (Path(d) / 'runtime.log').read_text().splitlines()
                  if line.startswith('belief_runtime stopped: ')]
        inside = json.loads(report[-1].split(': ', 1)[1]).get('median_us', {}) if report else {}
    ms = lambda v: [x * 1e3 for x in v]  # noqa: E731
    e, r = ms(echo), ms(runtime)
    write('runtime_latency', [{
        'figure': 'belief_runtime: image published -> action received, separate processes, loopback',
        'unit': 'ms', 'median': statistics.median(r), 'p99': float(np.percentile(r, 99)),
        'spread': [float(np.percentile(r, 5)), float(np.percentile(r, 95))], 'samples': len(r),
        'floor': statistics.median(e), 'floor_p99': float(np.percentile(e, 99)),
        'floor_what': 'bare echo node (image in, Action out) in a separate process',
        'ratio_to_floor': statistics.median(r) / statistics.median(e),
        'target': '<= 1.5 x the echo node, p99 <= 5 ms', 'command': 'python benchmarks/runtime_latency.py',
        'stages_us': inside}])


if __name__ == '__main__':
    main()
