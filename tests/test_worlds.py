"""The world record is the only seam: a third world, registered here and nowhere else, trains, plans and
evaluates end to end through the same functions as the room and the pen."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from ppsr_ros.evaluation import run_evaluation, simulate_traces
from ppsr_ros.worlds import WORLDS, World, register
from sim_nodes.streams import ObservationNoise

CELLS = 8          # a corridor of cells 0..7; the goal is the last one
LEFT, STAY, RIGHT = 0, 1, 2


class CorridorEnv:
    """``n`` robots in a corridor; each sees a noisy one-hot of its cell, moves one cell left or right or stays."""

    def __init__(self, n: int, *, layout: str = 'paper', seed: int = 0, noise: float | None = None,
                 first_id: int = 0) -> None:
        self._rng = np.random.default_rng(seed)
        self.cells = self._rng.integers(0, CELLS - 1, size=n)
        self.collided = np.zeros(n, bool)
        # the record's contract: robot i's noise is a function of (seed, its id, its draw), so that the
        # evaluation may run any share of the starts elsewhere
        self._noise = ObservationNoise(n, seed=seed, noise=0.1 if noise is None else noise, first_id=first_id)
        self.ids = self._noise.ids

    @property
    def poses(self) -> np.ndarray:
        return self.cells[:, None].astype(np.float64)

    def reset(self, cells: Any) -> None:
        self.cells = np.asarray(cells, np.float64).reshape(-1).astype(np.int64)
        self.collided = np.zeros(len(self.cells), bool)

    def observe(self, rows: np.ndarray | None = None) -> np.ndarray:
        rows = np.arange(len(self.cells)) if rows is None else rows
        return self._noise.add(np.eye(CELLS)[self.cells[rows]], rows)

    def step(self, actions: np.ndarray, *, rows: np.ndarray | None = None) -> np.ndarray:
        rows = np.arange(len(self.cells)) if rows is None else rows
        wanted = self.cells[rows] + np.asarray(actions) - 1
        self.collided[rows] = (wanted < 0) | (wanted >= CELLS)
        self.cells[rows] = np.clip(wanted, 0, CELLS - 1)
        return self.observe(rows)


def _rewards(layout: str, scheme: str):  # noqa: ANN202
    def rewards(obs: Any, states: Any, collided: Any, raw: Any = None) -> tuple[np.ndarray, np.ndarray]:
        goal = np.asarray(states)[:, 0] == CELLS - 1
        return np.where(goal, 100.0, np.where(collided, -10.0, 0.0)), goal
    return rewards


def _optimal(starts: Any, *, layout: str = 'paper', max_steps: int = 200) -> tuple[np.ndarray, np.ndarray]:
    steps = (CELLS - 1 - np.asarray(starts).reshape(-1)).astype(np.int64)
    steps = np.where(steps <= max_steps, steps, -1)
    return steps, steps


@pytest.fixture
def corridor() -> Any:
    world = register(World('corridor', CorridorEnv, 1.0, 'corridor', 3, 1, STAY, _rewards, _optimal,
                           defaults={'n_basis': 200, 'n_obs_centres': 16}, obs_dim=CELLS,
                           labels=lambda s: np.asarray(s)[:, :1] / 2.0, max_steps=30))
    try:
        yield world
    finally:
        WORLDS.pop('corridor')


def test_a_registered_world_trains_plans_and_evaluates_end_to_end(corridor: World) -> None:
    from ppsr_ros.training import train_model

    traces = simulate_traces('corridor', 3000, 7, seed=1)
    model = train_model(traces, world='corridor', method='ppsr', dim=3, seed=0, iters=40, protocol='paper',
                        plan_traces=3000, neighbours=5, gamma=0.9)
    assert model.meta['world'] == 'corridor' and model.has_policy
    assert set(model.policy().allowed.tolist()) == {LEFT, RIGHT}  # the record's no-op is never chosen
    result = run_evaluation([('corridor', model)], episodes=300, seed=5, max_steps=corridor.max_steps,
                            optimum_starts=300)
    rows = {r['method']: r for r in result['agents']}
    starts = CorridorEnv(300, seed=5).cells
    assert rows['optimal']['mean_steps'] == pytest.approx(np.mean(CELLS - 1 - starts))  # the record's optimum
    assert rows['optimal']['exact_share'] == 1.0
    assert rows['oracle']['success_rate'] == 1.0 and rows['oracle']['ratio_to_optimal'] < 1.2
    # the learned agent sees only noisy cells and its own actions; it must do far better than chance
    assert rows['ppsr']['mean_steps'] < 0.5 * rows['random']['mean_steps'], rows
