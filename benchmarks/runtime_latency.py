"""belief_runtime latency: image published -> action received, separate processes on loopback.

    python benchmarks/runtime_latency.py [--steps 500] [--model MODEL]

This process plays the simulator: it answers each ``action`` with the image the room world
renders after that action (``RoomEnv``, stepped here, so the beliefs stay where the model puts them),
stamped with the action's stamp as room_sim does, and measures the time from publishing that image
to receiving the next action. The floor, in the same run: a bare echo node (a separate process) that answers an image
with an ``Action`` at once, same topics and QoS. Beside the runtime at its defaults, a second one with
``lookup_threads:=0`` (the look-up's actions over all cores): what the parameter buys. All run at once and
take turns, one step each (who goes first rotates), so that the machine's drifts -- large on a shared
2-core VM -- hit them alike.
"""

from __future__ import annotations

import argparse
import json
import os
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
from ppsr_ros.node_util import try_shutdown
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
try_shutdown()  # the package's: a Ctrl-C racing rclpy's own shutdown is not an error (ros2/rclpy#1352)
'''


class Subject:
    """One process under test, driven in its own namespace: its image publisher, its action replies."""

    def __init__(self, node, ns: str, child: list[str], with_reset: bool, log: Path) -> None:  # noqa: ANN001
        from ppsr_msgs.msg import Action
        from ppsr_msgs.srv import Reset
        from sensor_msgs.msg import Image

        from ppsr_ros.qos import RELIABLE, SENSOR
        from sim_nodes.room import RoomEnv

        self.node = node
        self.pub = node.create_publisher(Image, f'{ns}/camera/image_raw', SENSOR)
        self.got: list[tuple[float, object]] = []
        node.create_subscription(Action, f'{ns}/action', lambda m: self.got.append((time.perf_counter(), m)),
                                 RELIABLE)
        self.resets = 0
        self.with_reset = with_reset
        if with_reset:
            node.create_service(Reset, f'{ns}/reset', self._on_reset)
        self.log = log.open('w')
        self.proc = subprocess.Popen(child, stdout=self.log, stderr=subprocess.DEVNULL)
        self.env = RoomEnv(1, seed=0)
        self.data = self.env.observe().tobytes()
        self.stamp = 0
        self.latencies: list[float] = []

    def _on_reset(self, req, resp):  # noqa: ANN001, ANN202
        self.resets += 1
        resp.success, resp.episode = True, self.resets
        now = self.node.get_clock().now()
        resp.header.stamp = now.to_msg()  # the stamp the episode's first image will carry
        self.stamp = now.nanoseconds
        return resp

    def ready(self) -> bool:
        return self.pub.get_subscription_count() >= 1 and (self.resets >= 1 or not self.with_reset)

    def step(self, executor) -> bool:  # noqa: ANN001
        """Publish the pending image, wait for the action; False when none came within 2 s."""
        from sensor_msgs.msg import Image

        from ppsr_ros.node_util import time_from_ns

        n = len(self.got)
        msg = Image(height=10, width=10, encoding='rgb8', step=30, data=self.data)
        msg.header.stamp = time_from_ns(self.stamp)
        t0 = time.perf_counter()
        self.pub.publish(msg)
        limit = time.monotonic() + 2.0
        while len(self.got) == n and time.monotonic() < limit:
            executor.spin_once(timeout_sec=0.001)
        if len(self.got) == n:
            return False
        self.latencies.append(self.got[-1][0] - t0)
        a = self.got[-1][1]
        self.stamp = a.header.stamp.sec * 10**9 + a.header.stamp.nanosec
        self.data = self.env.step(np.array([a.index])).tobytes()  # the next image, made before the clock starts
        return True

    def stop(self) -> None:
        from ppsr_ros.supervise import Supervisor

        # SIGINT, then SIGTERM, then SIGKILL, each with a deadline: with the cores busy a node still
        # compiling its kernels once took longer than 20 s to stop, and a bare wait failed the run
        Supervisor.stop(self.proc, timeout=60.0)
        self.log.close()


def _runtime(ns: str, model: str, steps: int, threads: int) -> list[str]:
    return [sys.executable, '-m', 'ppsr_ros.runtime_node', '--ros-args', '-r', f'__ns:={ns}', '-p', f'model:={model}',
            '-p', 'episodes:=1', '-p', f'max_steps:={2 * steps + 100}', '-p', 'stop_at_goal:=false', '-p',
            f'lookup_threads:={threads}']


def measure(steps: int, model: str, workdir: Path) -> dict[str, list[float]]:
    """Latencies (s) of the echo node and of the runtime (its default ``lookup_threads``, and all cores), warm-up
    dropped, measured in turns (who goes first rotates)."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('bench_sim', context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    subjects: dict[str, Subject] = {}
    try:
        subjects['echo'] = Subject(node, '/bench_echo', [sys.executable, '-c', ECHO.format(ns='/bench_echo')],
                                   False, workdir / 'echo.log')
        for name, ns, threads in (('runtime', '/bench_rt', 1), ('runtime_all', '/bench_rt_all', 0)):
            subjects[name] = Subject(node, ns, _runtime(ns, model, steps, threads), True, workdir / f'{name}.log')
        deadline = time.monotonic() + 30
        while not all(s.ready() for s in subjects.values()) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        time.sleep(0.5)
        turn = list(subjects.values())
        # each runtime's first image carries the stamp its reset's answer announced (set in _on_reset)
        for i in range(steps + 20):
            first = i % len(turn)
            if not all(s.step(executor) for s in turn[first:] + turn[:first]):
                break
    finally:
        for s in subjects.values():
            s.stop()
        rclpy.try_shutdown(context=context)
    return {name: s.latencies[20:] for name, s in subjects.items()}


def _inside(log: Path) -> dict[str, float]:
    """The node's own account of where its time goes (printed when it stops)."""
    report = [line for line in log.read_text().splitlines() if line.startswith('belief_runtime stopped: ')]
    return json.loads(report[-1].split(': ', 1)[1]).get('median_us', {}) if report else {}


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
        got = measure(steps, model, Path(d))
        inside = {name: _inside(Path(d) / f'{name}.log') for name in ('runtime', 'runtime_all')}
    e = [x * 1e3 for x in got['echo']]
    rows = []
    for name, figure in (('runtime', 'belief_runtime: image published -> action received, separate processes, '
                                     'loopback'),
                         ('runtime_all', 'belief_runtime, lookup_threads 0 (the look-up on all cores)')):
        r = [x * 1e3 for x in got[name]]
        rows.append({
            'figure': figure, 'unit': 'ms', 'median': statistics.median(r), 'p99': float(np.percentile(r, 99)),
            'spread': [float(np.percentile(r, 5)), float(np.percentile(r, 95))], 'samples': len(r),
            'floor': statistics.median(e), 'floor_p99': float(np.percentile(e, 99)),
            'floor_what': 'bare echo node (image in, Action out) in a separate process',
            'ratio_to_floor': statistics.median(r) / statistics.median(e),
            'target': '<= 1.5 x the echo node, p99 <= 5 ms' if name == 'runtime' else '(what the parameter buys)',
            'command': 'python benchmarks/runtime_latency.py', 'stages_us': inside[name]})
    write('runtime_latency', rows)


if __name__ == '__main__':
    main()
