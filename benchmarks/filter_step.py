"""One belief-filter step plus the policy look-up, in process (d = 5, 500 observation centres, 10x10 image).

    python benchmarks/filter_step.py [--model MODEL] [--repeats 2000]

Without ``--model`` a model is trained on the paper-layout sample bag at 2000 basis functions / 500
centres (d = 5). Floor, in the same run: the bare numpy of the step -- the kernel responses to the 500
centres and the weighted operator sum (one ``exp`` and two small matrix products) -- with no
validation, guard or look-up.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import bench_model, write  # noqa: E402

from ppsr_ros.model import load_model  # noqa: E402


def timed(fn, n: int) -> list[float]:  # noqa: ANN001
    out = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--model', default='')
    parser.add_argument('--repeats', type=int, default=2000)
    parser.add_argument('--quick', action='store_true', help='a small model and few repeats (CI)')
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as d:
        path = args.model
        if not path:
            path = str(Path(d) / 'm.npz')
            bench_model(Path(path), quick=args.quick)
        model = load_model(path)
    repeats = 50 if args.quick else args.repeats
    filt, policy = model.make_filter(), model.policy()
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, size=(64, 300)).astype(np.float64) / 255.0
    policy.act(filt.belief[None, :])  # build the look-up trees once

    i = [0]

    def step() -> None:
        i[0] += 1
        filt.update(int(i[0] % 6), images[i[0] % 64])
        policy.act(filt.belief[None, :])

    def filter_only() -> None:
        i[0] += 1
        filt.update(int(i[0] % 6), images[i[0] % 64])

    c, ops, sigma = filt.obs_centres, filt.operators, filt.sigma_obs
    c2 = (c * c).sum(1)
    b = filt.belief.copy()

    def floor() -> None:
        i[0] += 1
        o = images[i[0] % 64]
        w = np.exp(-(c2 - 2.0 * c @ o + o @ o) / (2 * sigma ** 2))
        (np.tensordot(w, ops[i[0] % 6], axes=1) @ b)

    rows = []
    floor_t = timed(floor, repeats)
    for name, fn in (('filter step + policy look-up', step), ('filter step alone', filter_only)):
        t = timed(fn, repeats)
        med = statistics.median(t) * 1e6
        rows.append({'figure': f'{name} (d={model.meta["dim"]}, {len(c)} centres, 10x10 image)', 'unit': 'us',
                     'median': med, 'spread': [float(np.percentile(t, 5) * 1e6), float(np.percentile(t, 95) * 1e6)],
                     'floor': statistics.median(floor_t) * 1e6,
                     'floor_what': 'bare kernel responses + weighted operator sum',
                     'ratio_to_floor': med / (statistics.median(floor_t) * 1e6), 'target': '<= 50 us median',
                     'command': 'python benchmarks/filter_step.py'})
    write('filter_step', rows)


if __name__ == '__main__':
    main()
