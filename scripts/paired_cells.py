"""One agent's steps in two result folders of ``reproduce_paper.py``, paired over the same starts (no rclpy).

    python scripts/paired_cells.py BASE_FOLDER NEW_FOLDER [--task paper] [--seeds 0 2] [--model ppsr_best]

For each seed, the agent ``<model>_seed<s>`` of ``<task>_seed<s>.json`` in both folders (the cells must
have the same starts: the same episodes and evaluation seed): mean steps, success and the ratio to the
optimum of each, and ``steps(new) - steps(base)`` with a 95 % bootstrap interval over the starts; then
the same over all the seeds together (starts resampled within each seed). Prints a Markdown table.
``--new-model``: another agent in the new folder (e.g. spectral against P-PSR on the same starts).
``--base-optimum``: the new cell's ratio over the base cell's optimum (the same starts: for a new cell
whose optimum was searched on fewer of them).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def read_cell(path: Path, prog: str = 'paired_cells') -> dict:
    """A cell of ``reproduce_paper.py`` (one JSON file), or a one-line exit naming ``prog`` and the file."""
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise SystemExit(f'{prog}: {path}: cannot read: {exc}') from None


def agent(folder: Path, task: str, seed: int, model: str) -> tuple[dict, dict]:
    """The cell's record and its agent ``<model>_seed<seed>``."""
    path = folder / f'{task}_seed{seed}.json'
    cell = read_cell(path)
    rows = {a.get('model'): a for a in cell['agents']}
    name = f'{model}_seed{seed}'
    if name not in rows or 'steps' not in rows[name]:
        raise SystemExit(f'paired_cells: {path}: no agent {name} with its steps (have {", ".join(map(str, rows))})')
    return cell, rows[name]


def interval(diffs: list[np.ndarray], n_boot: int = 2000) -> tuple[float, float, float]:
    """Mean of the seeds' mean differences and its 95 % bootstrap interval (starts resampled within each seed)."""
    rng = np.random.default_rng(0)
    boots = [np.mean([d[rng.integers(0, len(d), len(d))].mean() for d in diffs]) for _ in range(n_boot)]
    return float(np.mean([d.mean() for d in diffs])), float(np.quantile(boots, 0.025)), float(np.quantile(boots, 0.975))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('base', type=Path)
    parser.add_argument('new', type=Path)
    parser.add_argument('--task', default='paper')
    parser.add_argument('--seeds', type=int, nargs='+', default=[0, 1, 2])
    parser.add_argument('--model', default='ppsr_best', help='METHOD_PROTOCOL of the agent (default ppsr_best)')
    parser.add_argument('--new-model', default=None, help="the new folder's agent (default: --model)")
    parser.add_argument('--base-optimum', action='store_true',
                        help="the new agent's ratio over the base cell's optimum (on the base's optimum starts)")
    args = parser.parse_args()
    print('| seed | base steps | base success | base x opt | new steps | new success | new x opt | '
          'new - base (95 % interval) |\n| --- | --- | --- | --- | --- | --- | --- | --- |')
    diffs = []
    for s in args.seeds:
        (cb, b) = agent(args.base, args.task, s, args.model)
        (cn, n) = agent(args.new, args.task, s, args.new_model or args.model)
        starts = [(c['seed'], c['episodes'], c['max_steps']) for c in (cb, cn)]
        if starts[0] != starts[1]:
            print(f'paired_cells: seed {s}: the cells have other starts (seed, episodes, cap {starts[0]} against '
                  f'{starts[1]})', file=sys.stderr)
            return 1
        if args.base_optimum:
            optimum = np.asarray(next(a for a in cb['agents'] if a['method'] == 'optimal')['steps'], float)
            n = {**n, 'ratio_to_optimal': float(np.mean(n['steps'][:len(optimum)])) / float(optimum.mean())}
        d = np.asarray(n['steps'], float) - np.asarray(b['steps'], float)
        diffs.append(d)
        mean, lo, hi = interval([d])
        print(f'| {s} | {b["mean_steps"]:.2f} | {b["success_rate"]:.1%} | {b["ratio_to_optimal"]:.2f} | '
              f'{n["mean_steps"]:.2f} | {n["success_rate"]:.1%} | {n["ratio_to_optimal"]:.2f} | '
              f'{mean:+.2f} ({lo:+.2f} .. {hi:+.2f}) |')
    mean, lo, hi = interval(diffs)
    print(f'| all | | | | | | | {mean:+.2f} ({lo:+.2f} .. {hi:+.2f}) |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
