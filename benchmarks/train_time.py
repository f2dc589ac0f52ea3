"""Training time at the paper's size, stage by stage, against the unavoidable linear algebra.

    python benchmarks/train_time.py [--traces 5000] [--basis 2000] [--centres 500] [--iters 300]

Data: 5000 independent traces of 7 uniform random actions from random room poses (paper V-B),
generated with the vectorised world (no ROS). Both the spectral model and P-PSR (d = 5, m = 20,
300 L-BFGS iterations at most) are trained. Floor, in the same run: the test-feature kernel matrix
(traces x basis distances over 900-dimensional stacks) plus the SVD of P_TH at the same sizes.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import write  # noqa: E402

from ppsr_ros.evaluation import simulate_traces  # noqa: E402
from ppsr_ros.features import sq_dists  # noqa: E402
from ppsr_ros.learning import PriorPSR, SpectralPSR  # noqa: E402
from ppsr_ros.traces import Traces  # noqa: E402


def floor(traces: Traces, basis: int) -> float:
    x = traces.observations[:, 4:7].reshape(len(traces), -1)
    c = x[:basis]
    t = time.perf_counter()
    k = np.exp(-sq_dists(x, c))
    p = k.T @ np.exp(-sq_dists(traces.observations[:, 1:4].reshape(len(traces), -1), c))
    np.linalg.svd(p / len(traces), full_matrices=False)
    return time.perf_counter() - t


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--traces', type=int, default=5000)
    parser.add_argument('--basis', type=int, default=2000)
    parser.add_argument('--centres', type=int, default=500)
    parser.add_argument('--iters', type=int, default=300)
    parser.add_argument('--repeats', type=int, default=3)
    args = parser.parse_args()
    t = time.perf_counter()
    traces = simulate_traces('room', args.traces, 7, seed=0)
    data_s = time.perf_counter() - t
    rows = []
    floors = [floor(traces, args.basis) for _ in range(args.repeats)]
    for cls, extra in ((SpectralPSR, {}), (PriorPSR, {'m': 20, 'max_iter': args.iters})):
        totals, stages = [], []
        for r in range(args.repeats):
            t = time.perf_counter()
            est = cls(dim=5, n_basis=args.basis, n_obs_centres=args.centres, random_state=r, **extra).fit(traces)
            totals.append(time.perf_counter() - t)
            stages.append(est.timings_)
        median = statistics.median(totals)
        row = {
            'figure': f'training time, {cls.method}, {args.traces} traces x 7, {args.basis} basis, '
                      f'{args.centres} centres, d=5' + (f', m=20, <= {args.iters} L-BFGS iterations' if extra else ''),
            'unit': 's', 'median': median, 'spread': [min(totals), max(totals)],
            'stages_s': {k: statistics.median(s[k] for s in stages) for k in stages[0]},
            'floor': statistics.median(floors), 'floor_what': 'test kernel matrix + P_TH product + SVD, same sizes',
            'ratio_to_floor': median / statistics.median(floors), 'target': '<= 15 s on 2 cores',
            'data_generation_s': data_s, 'command': 'python benchmarks/train_time.py'}
        if extra:
            row['optimizer'] = est.optimizer_
        rows.append(row)
    write('train_time', rows)


if __name__ == '__main__':
    main()
