"""A live closed loop under a flood of bad images, with some good images lost on the way.

    python scripts/flood_and_drop.py [--flood 100000] [--drop 0.1] [--episodes 20] [--model M.npz]

``room_sim`` and ``belief_runtime`` run as separate processes; the simulator's camera is remapped to
``sim_camera/image_raw`` and a relay in this process forwards its images to the runtime's
``camera/image_raw``, losing a share ``--drop`` of them (seeded). Into the same topic a flooder
publishes ``--flood`` images that no action asked for, spread over the run: wrong encodings, wrong
sizes, stale stamps, stamps from the future, and copies of good images under fresh stamps.

Checked and printed:

* every action the runtime published was caused by a solicited observation that reached it: the
  action for step ``s`` of an episode exists only if the observation of step ``s - 1`` (the stamp its
  ground-truth label carries) was forwarded by the relay;
* the runtime went on: it is stopped (SIGINT, exit 0 expected) only once the flood is sent and it has
  finished ``--episodes`` episodes (lost observations are asked for again, then the episode ends as
  failed: ``resent``, ``timed_out`` from its report);
* the longest wait between two steps of an episode on the runtime's own clock (the actions' stamps),
  against ``observation_timeout`` x (``observation_retries`` + 1);
* its resident memory before and after the flood.

``tests/test_flood.py`` runs it small inside ``make test``.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


@dataclass
class FloodResult:
    flood_sent: int = 0
    good_images: int = 0
    dropped: int = 0
    actions: list[tuple[int, int, int, float]] = field(default_factory=list)  # episode, step, stamp, seen at
    labels: dict[tuple[int, int], int] = field(default_factory=dict)           # (episode, step) -> stamp
    forwarded: set[int] = field(default_factory=set)                           # stamps the relay passed on
    rss_kb: list[tuple[int, int]] = field(default_factory=list)                # (flood sent so far, VmRSS kB)
    report: dict[str, Any] = field(default_factory=dict)                       # the runtime's stop report
    returncode: int | None = None

    def uncaused(self) -> list[tuple[int, int]]:
        """Actions (episode, step) whose preceding observation never reached the runtime."""
        bad = []
        for episode, step, _, _ in self.actions:
            stamp = self.labels.get((episode, step - 1))
            if stamp is None or stamp not in self.forwarded:
                bad.append((episode, step))
        return bad

    def longest_wait_s(self) -> float:
        """The longest time, on the runtime's clock (the actions' stamps), between one action of an episode and
        the next step's: a lost observation makes it wait ``observation_timeout`` per request, at most
        ``observation_retries + 1`` times."""
        stamps: dict[tuple[int, int], int] = {}
        for episode, step, stamp, _ in self.actions:
            stamps.setdefault((episode, step), stamp)  # a request sent again keeps its stamp
        gaps = [(stamps[(e, s + 1)] - t) / 1e9 for (e, s), t in stamps.items() if (e, s + 1) in stamps]
        return max(gaps, default=0.0)


def _rss_kb(pid: int) -> int:
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def run_flood(processes: Any, model: Path, *, flood: int, drop: float, episodes: int, seed: int = 0,
              ns: str = '/flood', observation_timeout: float = 0.5, max_steps: int = 30,
              deadline_s: float = 600.0) -> FloodResult:
    """Run the flood against ``room_sim`` + ``belief_runtime`` started through ``processes`` (an object with
    ``start(exe, *args)`` and ``log(proc)``, as the tests' fixture); returns what was seen."""
    import numpy as np
    import rclpy
    from ppsr_msgs.msg import Action, GroundTruth
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image

    from ppsr_ros.node_util import stamp_ns, time_from_ns
    from ppsr_ros.qos import RELIABLE, SENSOR

    rng = random.Random(seed)
    result = FloodResult()
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    node = rclpy.create_node('flood_relay', namespace=ns, context=context)
    executor.add_node(node)
    try:
        out = node.create_publisher(Image, 'camera/image_raw', SENSOR)
        keep_all = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT)
        good_copies: list[bytes] = []

        def relay(msg: Image) -> None:
            result.good_images += 1
            if len(good_copies) < 50:
                good_copies.append(bytes(msg.data))
            if rng.random() < drop:
                result.dropped += 1
                return
            result.forwarded.add(stamp_ns(msg.header.stamp))
            out.publish(msg)

        def label(msg: GroundTruth) -> None:
            result.labels[(msg.episode, msg.step)] = stamp_ns(msg.header.stamp)

        def action(msg: Action) -> None:
            result.actions.append((msg.episode, msg.step, stamp_ns(msg.header.stamp), time.monotonic()))

        node.create_subscription(Image, 'sim_camera/image_raw', relay, keep_all)
        node.create_subscription(GroundTruth, 'ground_truth', label, RELIABLE)
        node.create_subscription(Action, 'action', action, RELIABLE)
        sim = processes.start('room_sim', '--ros-args', '-r', f'__ns:={ns}', '-r',
                              'camera/image_raw:=sim_camera/image_raw')
        # it runs until stopped: once the flood is sent and ``episodes`` episodes are done
        runtime = processes.start('belief_runtime', '--ros-args', '-r', f'__ns:={ns}', '-p', f'model:={model}',
                                  '-p', 'episodes:=0', '-p', f'max_steps:={max_steps}',
                                  '-p', 'wait_for_subscribers:=2',
                                  '-p', f'observation_timeout:={observation_timeout}')
        bad_kinds = ('encoding', 'size', 'stale', 'future', 'copy')
        started = time.monotonic()
        while runtime.poll() is None and time.monotonic() - started < deadline_s:
            executor.spin_once(timeout_sec=0.002)
            if result.flood_sent >= flood and len({a[0] for a in result.actions}) > episodes:
                break
            if result.flood_sent < flood and result.actions:  # the flood starts once the loop runs
                now = node.get_clock().now().nanoseconds
                for _ in range(min(50, flood - result.flood_sent)):
                    kind = bad_kinds[result.flood_sent % len(bad_kinds)]
                    msg = Image(height=10, width=10, encoding='rgb8', step=30)
                    msg.data = good_copies[result.flood_sent % len(good_copies)] if good_copies else bytes(300)
                    stamp = now + rng.randrange(1, 10**6)
                    if kind == 'encoding':
                        msg.encoding = 'bgr8'
                    elif kind == 'size':
                        msg.height, msg.width, msg.step, msg.data = 8, 8, 24, bytes(192)
                    elif kind == 'stale':
                        stamp = rng.randrange(1, 10**9)
                    elif kind == 'future':
                        stamp = now + 10**12 + rng.randrange(10**9)
                    msg.header.stamp = time_from_ns(stamp)
                    out.publish(msg)
                    result.flood_sent += 1
                if result.flood_sent % 5000 < 50:
                    result.rss_kb.append((result.flood_sent, _rss_kb(runtime.pid)))
        result.rss_kb.append((result.flood_sent, _rss_kb(runtime.pid)))
        result.returncode = processes.stop(runtime)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:  # the last labels and actions in flight
            executor.spin_once(timeout_sec=0.01)
        processes.stop(sim)
        log = processes.log(runtime)
        if 'belief_runtime stopped: ' in log:
            result.report = json.loads(log[log.index('belief_runtime stopped: '):].split(': ', 1)[1].splitlines()[0])
        del np
    finally:
        executor.remove_node(node)
        node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=context)
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--flood', type=int, default=100000, help='bad images to send (100000)')
    parser.add_argument('--drop', type=float, default=0.1, help='share of good images lost (0.1)')
    parser.add_argument('--episodes', type=int, default=20)
    parser.add_argument('--timeout', type=float, default=0.5, help="the runtime's observation_timeout, s (0.5)")
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--model', default='', help='model file (default: the benchmarks\' quick model)')
    args = parser.parse_args()
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_DOMAIN_ID', str(os.getpid() % 100 + 101))
    sys.path.insert(0, str(ROOT / 'tests'))
    sys.path.insert(0, str(ROOT / 'benchmarks'))
    from _common import bench_model
    from conftest import Processes

    with tempfile.TemporaryDirectory(prefix='ppsr-flood-') as tmp:
        model = Path(args.model) if args.model else bench_model(Path(tmp) / 'model.npz', quick=True)
        processes = Processes(Path(tmp))
        try:
            started = time.monotonic()
            r = run_flood(processes, model, flood=args.flood, drop=args.drop, episodes=args.episodes, seed=args.seed,
                          observation_timeout=args.timeout, deadline_s=3600.0)
            wall = time.monotonic() - started
        finally:
            processes.stop_all()
    uncaused = r.uncaused()
    rss = [kb for _, kb in r.rss_kb if kb]
    print(f'flood: {r.flood_sent} bad images in {wall:.1f} s; good images {r.good_images}, '
          f'{r.dropped} of them lost ({r.dropped / max(r.good_images, 1):.1%})')
    print(f'runtime: exit {r.returncode}, episodes {r.report.get("episodes")}, actions {len(r.actions)}, '
          f'resent {r.report.get("resent")}, timed out {r.report.get("timed_out")}, '
          f'rejected {r.report.get("rejected")}')
    print(f'actions without a solicited observation that reached the runtime: {len(uncaused)} {uncaused[:5]}')
    print(f'longest wait between two steps of an episode (runtime clock): {r.longest_wait_s():.3f} s; '
          f'observation_timeout {args.timeout} s x (3 retries + 1) = {4 * args.timeout:.1f} s')
    if rss:
        print(f'runtime resident memory: {rss[0] / 1024:.1f} MiB at the flood\'s start, max {max(rss) / 1024:.1f}, '
              f'last {rss[-1] / 1024:.1f} MiB; by images sent: '
              + ', '.join(f'{n // 1000}k {kb / 1024:.1f}' for n, kb in r.rss_kb[::max(1, len(r.rss_kb) // 8)]))
    return 0 if r.returncode == 0 and not uncaused else 1


if __name__ == '__main__':
    raise SystemExit(main())
