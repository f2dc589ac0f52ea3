"""Vectorised room steps per second, rendering included, on one core.

    python benchmarks/room_steps.py [--robots 10000] [--steps 50] [--repeats 5]

Floor: the same number of 10x10x3 image buffers merely written (``np.empty`` + fill), the memory
traffic no renderer can avoid.
"""

from __future__ import annotations

import os

os.environ.setdefault('OMP_NUM_THREADS', '1')
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import argparse  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import write  # noqa: E402

from sim_nodes.room import RoomEnv  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--robots', type=int, default=10000)
    parser.add_argument('--steps', type=int, default=50)
    parser.add_argument('--repeats', type=int, default=5)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 6, (args.steps, args.robots))
    rates, floors = [], []
    for r in range(args.repeats):
        env = RoomEnv(args.robots, seed=r)
        t = time.perf_counter()
        for a in actions:
            env.step(a)
        rates.append(args.robots * args.steps / (time.perf_counter() - t))
        t = time.perf_counter()
        for _ in actions:
            buf = np.empty((args.robots, 10, 10, 3), dtype=np.uint8)
            buf.fill(7)
        floors.append(args.robots * args.steps / (time.perf_counter() - t))
    median = statistics.median(rates)
    write('room_steps', [{
        'figure': 'vectorised room steps per second (dynamics + 10x10 rendering), one core',
        'unit': 'steps/s', 'median': median, 'spread': [min(rates), max(rates)],
        'floor': statistics.median(floors), 'floor_what': 'writing the image buffers only',
        'ratio_to_floor': median / statistics.median(floors), 'target': '>= 50000',
        'robots': args.robots, 'steps': args.steps,
        'command': 'python benchmarks/room_steps.py'}])


if __name__ == '__main__':
    main()
