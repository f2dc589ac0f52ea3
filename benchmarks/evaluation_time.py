"""Closed-loop evaluation time: 10,000 episodes of one learned agent, vectorised (no ROS in the loop).

    python benchmarks/evaluation_time.py [--episodes 10000] [--max-steps 100] [--repeats 3] [--model MODEL]

The agent is a P-PSR model (d = 5, 2000 basis functions, 500 centres) trained on the paper-layout
sample bag (or ``--model``), on the state its policy was planned on. Floor, in the same run: the
simulator alone (10,000 rooms stepped and rendered for the same number of steps by random actions),
which any closed-loop evaluation has to pay.

With a ``window``-state model a second row says what the fixed summation order costs: the same
episodes once more with the history kernel's product by BLAS (numpy's matrix product, float64:
the same state to rounding, but not summed in the order one live row is, so the live path would no
longer equal a batch row bit for bit), and how many episodes then take any other action. A third
and fourth row run the same episodes with the other revisit rules (``same``, ``next`` bit for bit and
``next`` within a radius: the model's own, or 0.1; :class:`ppsr_ros.planning.Visits`): what the memory of
the visited states costs (or saves) in time, and in steps.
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

from ppsr_ros import _kernels  # noqa: E402
from ppsr_ros.evaluation import evaluate_agent  # noqa: E402
from ppsr_ros.model import load_model  # noqa: E402
from ppsr_ros.planning import QCache  # noqa: E402

FLOOR_WHAT = 'the same episodes with the random agent (simulation and rendering only)'


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--episodes', type=int, default=10000)
    parser.add_argument('--max-steps', type=int, default=100)
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--quick', action='store_true')
    parser.add_argument('--model', default='')
    args = parser.parse_args()
    episodes = 300 if args.quick else args.episodes
    with tempfile.TemporaryDirectory() as d:
        path = args.model or str(bench_model(Path(d) / 'm.npz', quick=args.quick))
        model = load_model(path)
    common = dict(world='room', layout='paper', episodes=episodes, seed=0, max_steps=args.max_steps)
    repeats = 1 if args.quick else args.repeats
    runs, floors, all_stages = [], [], []
    for _ in range(repeats):
        stages: dict[str, float] = {}
        cache = QCache()
        t = time.perf_counter()
        stats, taken = evaluate_agent('belief', policy=model.policy(), tracker=model.make_tracker(), timings=stages,
                                      record_actions=True, cache=cache, **common)
        runs.append(time.perf_counter() - t)
        all_stages.append(stages)
        t = time.perf_counter()
        evaluate_agent('random', **common)
        floors.append(time.perf_counter() - t)
    agent_s, floor_s = statistics.median(runs), statistics.median(floors)
    stages = all_stages[runs.index(sorted(runs)[len(runs) // 2])]  # those of the median run
    steps = int(stats.steps.sum())
    rows = [{
        'figure': f'closed-loop evaluation, {episodes} episodes of one P-PSR agent (state {model.state_kind}, '
                  f'{len(model.policy().actions)} belief points, cap {args.max_steps} steps)',
        'unit': 's', 'median': agent_s, 'spread': [min(runs), max(runs)], 'runs': runs, 'agent_steps': steps,
        'look_ups_recalled': cache.hits,  # states met in an earlier step: their values taken, not searched
        'floor': floor_s, 'floor_what': FLOOR_WHAT,
        'ratio_to_floor': agent_s / floor_s, 'target': '<= 30 s for 10,000 episodes',
        'command': 'python benchmarks/evaluation_time.py',
        'stages_s': _stages(stages)}]
    if model.state_kind == 'window':
        rows.append(blas_row(model, common, taken, agent_s, floor_s))
    policy = model.policy()
    own = (policy.revisit, policy.revisit_radius)
    for rule in (('same', 0.0), ('next', 0.0), ('next', policy.revisit_radius or 0.1)):
        if rule != own:
            rows.append(revisit_row(model, common, rule, stats.steps, agent_s, floor_s))
    write('evaluation_time', rows)


class _BlasKernels:
    """:mod:`ppsr_ros._kernels` with the window state's products by BLAS (numpy's float64 matrix product).

    Put in for :mod:`ppsr_ros.states`' kernels, so that the state is ``window_states`` itself with its
    products summed in BLAS's order and the rest as ``_kernels.window_rows`` forms it (numpy's ``exp``).
    """

    def __getattr__(self, name: str):  # noqa: ANN204
        return getattr(_kernels, name)

    @staticmethod
    def window_rows(obs: np.ndarray, ct: np.ndarray, c2: np.ndarray, hh: np.ndarray, h_scale: float,
                    mt: np.ndarray, acc: np.ndarray | None = None) -> np.ndarray:
        out = obs @ ct - c2 if acc is None else acc + obs @ ct - c2
        top = out.max(axis=1)
        out -= top[:, None]
        out += (top - hh * h_scale)[:, None]
        np.exp(out, out=out)
        return mt[0] + out @ mt[1:]


def _stages(stages: dict[str, float]) -> dict[str, float]:
    return {k: round(v, 2) for k, v in sorted(stages.items(), key=lambda kv: -kv[1])}


def blas_row(model, common: dict, taken: np.ndarray, exact_s: float, floor_s: float) -> dict:  # noqa: ANN001
    """The window state by BLAS on the same episodes: its time and the episodes whose actions differ."""
    from ppsr_ros import states

    kept, states._kernels = states._kernels, _BlasKernels()
    try:
        stages: dict[str, float] = {}
        t = time.perf_counter()
        _, other = evaluate_agent('belief', policy=model.policy(), tracker=model.make_tracker(), timings=stages,
                                  record_actions=True, **common)
        took = time.perf_counter() - t
    finally:
        states._kernels = kept
    differ = int((other != taken).any(axis=1).sum())
    return {'figure': f'the same evaluation with the window state by BLAS (float64, not the live order): '
                      f'{differ} of {len(taken)} episodes take any other action; fixed order {exact_s:.1f} s',
            'unit': 's', 'median': took, 'floor': floor_s,
            'floor_what': FLOOR_WHAT,
            'ratio_to_floor': took / floor_s, 'target': '<= 30 s for 10,000 episodes (what the fixed order costs)',
            'command': 'python benchmarks/evaluation_time.py', 'episodes_differing': differ,
            'stages_s': _stages(stages)}


def revisit_row(model, common: dict, rule: tuple[str, float], steps: np.ndarray, own_s: float,  # noqa: ANN001
                floor_s: float) -> dict:
    """The same episodes with another revisit rule and radius: its time, its stages and its mean steps."""
    from ppsr_ros.planning import revisit_label

    policy = model.policy()
    other = policy.with_explore(policy.explore, *rule)
    stages: dict[str, float] = {}
    t = time.perf_counter()
    stats, _ = evaluate_agent('belief', policy=other, tracker=model.make_tracker(), timings=stages, **common)
    took = time.perf_counter() - t
    return {'figure': f'the same evaluation with revisit {revisit_label(other.meta())} (the model\'s: '
                      f'{revisit_label(policy.meta())}, {own_s:.1f} s): '
                      f'{stats.steps.mean():.2f} mean steps against {steps.mean():.2f}',
            'unit': 's', 'median': took, 'floor': floor_s, 'floor_what': FLOOR_WHAT,
            'ratio_to_floor': took / floor_s, 'target': '<= 30 s for 10,000 episodes',
            'command': 'python benchmarks/evaluation_time.py', 'mean_steps': float(stats.steps.mean()),
            'mean_steps_own': float(steps.mean()), 'stages_s': _stages(stages)}


if __name__ == '__main__':
    main()
