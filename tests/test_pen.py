"""Pen world: aliasing, the table of effective pushes, seeding (no rclpy)."""

from __future__ import annotations

import numpy as np
import pytest

from sim_nodes.pen import PenEnv, PenWorld

DEG = np.pi / 180.0
# The push table (sim_nodes/pen.py docstring, README): push i rotates by ROT[i] degrees and
# acts while |angle| <= REACH[i] degrees.
ROT = [-5, 5, -15, 15, -30, 30]
REACH = [90, 90, 60, 60, 20, 20]


def test_extreme_regions_are_indistinguishable() -> None:
    world = PenWorld()
    for a, b in ((90, -90), (80, -88), (76, -77), (89, -76)):
        assert np.array_equal(world.pressures(np.array([a * DEG])), world.pressures(np.array([b * DEG])))
    # with noise: the same distribution at the two extremes
    env_a, env_b = PenEnv(4000, seed=1), PenEnv(4000, seed=2)
    ra, rb = env_a.reset(np.full(4000, 90 * DEG)), env_b.reset(np.full(4000, -90 * DEG))
    assert np.abs(ra.mean(axis=0) - rb.mean(axis=0)).max() < 0.005
    # elsewhere the sign of the angle is visible
    for a in (10, 30, 45, 60):
        diff = world.pressures(np.array([a * DEG])) - world.pressures(np.array([-a * DEG]))
        assert np.abs(diff).max() > 0.1, a


def test_which_pushes_change_the_angle_where() -> None:
    world = PenWorld()
    angles = np.arange(-90, 91, 1.0)
    for i in range(6):
        new, bump = world.step(angles * DEG, np.full(angles.size, i))
        changed = np.abs(new - angles * DEG) > 1e-12
        at_limit_pushing_out = ((angles == 90) & (ROT[i] > 0)) | ((angles == -90) & (ROT[i] < 0))
        expected = (np.abs(angles) <= REACH[i]) & ~at_limit_pushing_out
        assert np.array_equal(changed, expected), i
        moved = changed & ~bump
        assert np.allclose((new - angles * DEG)[moved], ROT[i] * DEG)
    # straight forward every push acts; at every angle at least one does
    new0, _ = world.step(np.zeros(6), np.arange(6))
    assert (new0 != 0).all()
    acts = world.acts(angles * DEG)
    assert acts.any(axis=1).all()
    assert acts.sum(axis=1)[angles == 0][0] == 6 and acts.sum(axis=1)[angles == 90][0] == 2


def test_random_pushes_bias_the_sample_away_from_the_centre() -> None:
    env = PenEnv(2000, seed=4)
    rng = np.random.default_rng(5)
    visits = []
    for _ in range(60):
        env.step(rng.integers(0, 6, 2000))
        visits.append(np.abs(env.angles))
    visits = np.concatenate(visits)
    centre = np.mean(visits < 20 * DEG) / (40 / 180)
    edges = np.mean(visits > 60 * DEG) / (60 / 180)
    assert centre < 0.8 * edges, (centre, edges)


def test_seeded_runs_repeat() -> None:
    acts = np.random.default_rng(0).integers(0, 6, (20, 8))
    runs = []
    for seed in (7, 7, 8):
        env = PenEnv(8, seed=seed)
        obs = [env.observe()]
        obs += [env.step(a) for a in acts]
        runs.append(np.stack(obs))
    assert np.array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], runs[2])


def test_bad_input_is_refused() -> None:
    env = PenEnv(2)
    with pytest.raises(ValueError, match='out of range'):
        env.step(np.array([0, 6]))
    with pytest.raises(ValueError, match='outside'):
        env.reset(np.array([0.0, 2.0]))
