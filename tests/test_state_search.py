"""``scripts/state_search.py finish``: another state kind replaces a cell's agent only when its k x gamma grid
did better on the selection starts; then its row is that model on the cell's reported starts, and a cell whose
own model does not give its steps is refused (no rclpy)."""

from __future__ import annotations

import argparse
import copy
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, SMALL_BEST

from ppsr_ros.evaluation import evaluate_agent
from ppsr_ros.model import load_model
from ppsr_ros.protocols import BestSettings, plan_best
from ppsr_ros.worlds import get_world

sys.path.insert(0, str(REPO / 'scripts'))
import state_search  # noqa: E402

PLACE = dict(world='room', layout='paper', max_steps=100)
EPISODES = 30


def _steps(model_path: Path) -> np.ndarray:
    model = load_model(model_path)
    starts = get_world('room').make_env(EPISODES, layout='paper', seed=100).poses.copy()
    stats, _ = evaluate_agent('belief', policy=model.policy(), tracker=model.make_tracker(), episodes=EPISODES,
                              seed=100, starts=starts, **PLACE)
    return stats.steps


def _cell(steps: np.ndarray, grid_best: float) -> dict:
    """A cell as reproduce_paper writes it, reduced to what the script reads (seed 0: starts of seed 100)."""
    return {'task': 'paper', 'episodes': EPISODES, 'seed': 100, **PLACE,
            'agents': [{'method': 'optimal', 'steps': [20] * 10},
                       {'method': 'ppsr', 'model': 'ppsr_best_seed0', 'name': 'ppsr d=3 best (ppsr_best_seed0)',
                        'steps': steps.tolist(), 'mean_steps': float(steps.mean()), 'success_rate': 0.5}],
            'policies': {'ppsr_best_seed0': {'state': 'window', 'plan_traces': 3000, 'plan_steps': 4}},
            'selection': {'ppsr_best_seed0': {'episodes': 20, 'tried': [
                {'state': 'window', 'neighbours': 4, 'gamma': 0.9, 'mean_steps': grid_best + 5, 'points': 'screen'},
                {'state': 'window', 'neighbours': 4, 'gamma': 0.9, 'mean_steps': grid_best},
                {'state': 'window', 'neighbours': 4, 'gamma': 0.9, 'explore': 0.0, 'mean_steps': grid_best}]}}}


def test_another_state_replaces_the_row_only_when_its_grid_did_better(small_room_model: Path,
                                                                       tmp_path: Path) -> None:
    learned = load_model(small_room_model)
    cfg = BestSettings(**{**SMALL_BEST, 'states': ('window-filter',)})
    experience, policy, info = plan_best(learned, seed=0, settings=cfg)
    other = copy.deepcopy(learned)
    other.attach_policy(experience, policy, **info)
    out = tmp_path / 'out'
    other_path = other.save(out / 'models' / 'paper_ppsr_best_seed0_window-filter.npz')
    other_grid = min(t['mean_steps'] for t in info['selection']['tried'] if t.get('points') != 'screen'
                     and 'explore' not in t)
    own = _steps(small_room_model)
    cell_path = tmp_path / 'paper_seed0.json'

    def finish(grid_best: float, steps: np.ndarray = own) -> dict:
        cell_path.write_text(json.dumps(_cell(steps, grid_best)))
        (out / 'paper_seed0.json').unlink(missing_ok=True)
        state_search.finish(argparse.Namespace(cell=cell_path, model='ppsr_best', planned=small_room_model, out=out))
        return json.loads((out / 'paper_seed0.json').read_text())

    kept = finish(other_grid - 1.0)             # the cell's state did better on the selection starts: it stays
    row = next(a for a in kept['agents'] if a.get('model') == 'ppsr_best_seed0')
    assert row['steps'] == own.tolist() and kept['state_search']['ppsr_best']['per_state_choice'] == 'window'
    replaced = finish(other_grid + 1.0)         # the other state did better: its model on the reported starts
    row = next(a for a in replaced['agents'] if a.get('model') == 'ppsr_best_seed0')
    assert replaced['state_search']['ppsr_best']['per_state_choice'] == 'window-filter'
    assert row['steps'] == _steps(other_path).tolist() and row['state'] == 'window-filter'
    assert replaced['policies']['ppsr_best_seed0']['state'] == 'window-filter'
    assert row['ratio_to_optimal'] == pytest.approx(np.mean(row['steps'][:10]) / 20)
    with pytest.raises(SystemExit, match='does not give the steps'):  # the cell's own model is not this one
        finish(other_grid + 1.0, steps=own + 1)
