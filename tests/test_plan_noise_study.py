"""``scripts/plan_noise.py``: its options parse, a baseline cell is the revisit-radius cell's chosen runs, and
the summary pairs each plan noise with the plan at 0 start for start (no rclpy, no planning)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from conftest import REPO

sys.path.insert(0, str(REPO / 'scripts'))
import plan_noise  # noqa: E402


def _cell(seed: int, plan: float, runs: dict[float, list[int]]) -> dict:
    return {'method': 'ppsr', 'seed': seed, 'plan_noise': plan, 'state': 'window', 'rewards': 'scaled',
            'neighbours': 20, 'gamma': 0.975, 'chosen': {'revisit': 'next', 'revisit_radius': 0.2, 'explore': 0.0},
            'runs': [{'noise': n, 'mean_steps': float(np.mean(s)), 'success_rate': 1.0, 'ratio_to_optimal': 2.0,
                      'steps': s} for n, s in runs.items()]}


def test_the_summary_pairs_each_plan_with_the_plan_at_zero(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    base = {s: {n: rng.integers(10, 60, 200).tolist() for n in (0.0, 4.0)} for s in (0, 1)}
    shift = {0.0: 3, 4.0: -2}  # the noisy plan: 3 steps more without noise, 2 fewer with it, on every start
    radius_cell = {**_cell(0, 0.0, base[0]), 'world': 'room', 'layout': 'paper'}
    radius_cell['runs'] = [{**r, 'agent': a} for r in radius_cell['runs'] for a in ('chosen', 'exact')]
    (tmp_path / 'radius.json').write_text(json.dumps(radius_cell))
    cell0 = plan_noise.baseline_cell(radius_cell, tmp_path / 'radius.json')
    assert cell0['plan_noise'] == 0.0 and [r['noise'] for r in cell0['runs']] == [0.0, 4.0]  # the chosen runs
    cells = [cell0, _cell(1, 0.0, base[1])]
    cells += [_cell(s, 4.0, {n: [v + shift[n] for v in base[s][n]] for n in (0.0, 4.0)}) for s in (0, 1)]
    # models learned from noisy traces: paired with their own plan at 0 (+1 on every start), never with the others
    learned = {n: [v + 7 for v in base[0][n]] for n in (0.0, 4.0)}
    cells += [{**_cell(0, 0.0, learned), 'learn_noise': 4.0},
              {**_cell(0, 4.0, {n: [v + 1 for v in learned[n]] for n in (0.0, 4.0)}), 'learn_noise': 4.0}]
    for i, c in enumerate(cells):
        (tmp_path / f'room_ppsr_seed{c["seed"]}_plan{c["plan_noise"]:g}_{i}.json').write_text(json.dumps(c))
    done = subprocess.run([sys.executable, str(REPO / 'scripts' / 'plan_noise.py'), '--out', str(tmp_path / 'x'),
                           '--summarise', str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    pooled = [line for line in (tmp_path / 'README.md').read_text().splitlines() if line.startswith('| ppsr | 4 |')]
    assert pooled == ['| ppsr | 4 | 0 | 2 | +3.00 (+3.00 .. +3.00) |', '| ppsr | 4 | 4 | 2 | -2.00 (-2.00 .. -2.00) |']
    learned_rows = [line for line in (tmp_path / 'README.md').read_text().splitlines()
                    if line.startswith('| ppsr (learned at 4) | 4 |')]
    assert learned_rows == ['| ppsr (learned at 4) | 4 | 0 | 1 | +1.00 (+1.00 .. +1.00) |',
                            '| ppsr (learned at 4) | 4 | 4 | 1 | +1.00 (+1.00 .. +1.00) |']


def test_models_learned_at_a_noise_have_no_baseline_folder_and_a_noise_is_not_negative(tmp_path: Path) -> None:
    script = [sys.executable, str(REPO / 'scripts' / 'plan_noise.py'), '--out', str(tmp_path)]
    for extra, said in ((['--learn-noise', '4', '--baseline', str(tmp_path)], '--baseline'),
                        (['--learn-noise', '-1'], '--learn-noise -1')):
        done = subprocess.run(script + extra, capture_output=True, text=True, timeout=60)
        assert done.returncode == 2 and said in done.stderr.splitlines()[-1], done.stderr
        assert not list(tmp_path.iterdir())  # refused before anything is planned or written
