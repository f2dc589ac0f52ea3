"""The optimum against brute force, its bound against goal poses, and the reward bookkeeping."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from ppsr_ros.optimal import cached_optimum, pen_optimal_steps, room_lower_bound, room_optimal_steps, room_optimum
from ppsr_ros.worlds import get_world
from sim_nodes import pen, room


def _brute_room(world: room.RoomWorld, start: np.ndarray, depth: int) -> int:
    """Fewest steps by trying every sequence of the 5 moving actions up to ``depth`` (-1: none)."""
    if room.goal_mask(world.render(start[None]))[0]:
        return 0
    poses = start[None].copy()
    for d in range(1, depth + 1):
        poses = np.repeat(poses, 5, axis=0)
        poses, _ = world.step(poses, np.tile([0, 2, 3, 4, 5], len(poses) // 5))
        if room.goal_mask(world.render(poses)).any():
            return d
    return -1


@pytest.mark.parametrize('layout', ['paper', 'swapped'])
def test_room_optimum_equals_brute_force_near_the_goal(layout: str) -> None:
    world = room.RoomWorld(layout)
    rng = np.random.default_rng(3)
    poses = world.sample_poses(rng, 4000)
    lower = room_lower_bound(poses, layout=layout)
    starts = poses[(lower >= 1) & (lower <= 3)][:25]  # near the goal: brute force to depth 5 is 3905 paths
    assert len(starts) >= 10
    brute = np.array([_brute_room(world, s, 5) for s in starts])
    found = room_optimal_steps(starts, layout=layout, max_steps=5)
    assert (brute >= 1).sum() >= 10
    np.testing.assert_array_equal(found, brute)
    assert (room_lower_bound(starts, layout=layout) <= np.where(brute < 0, 99, brute)).all()


@pytest.mark.parametrize('layout', ['paper', 'swapped'])
def test_goal_poses_lie_inside_the_bound(layout: str) -> None:
    world = room.RoomWorld(layout)
    rng = np.random.default_rng(11)
    poses = world.sample_poses(rng, 200_000)
    # most of them within 9 units of the goal wall, where goal poses are
    near = rng.random(len(poses)) < 0.8
    poses[near, 1] = rng.uniform(36.0, 44.5, near.sum()) if layout == 'paper' else rng.uniform(0.5, 9.0, near.sum())
    poses = poses[world.is_free(poses[:, :2])]
    goal = room.goal_mask(world.render(poses))
    assert goal.sum() > 10_000
    assert (room_lower_bound(poses[goal], layout=layout) == 0).all()
    # and the bound never exceeds what the search finds from ordinary starts
    starts = poses[~goal][:12]
    found = room_optimal_steps(starts, layout=layout)
    assert (found > 0).all() and (room_lower_bound(starts, layout=layout) <= found).all()


def test_pen_optimum_equals_brute_force() -> None:
    w = pen.PenWorld()
    starts = np.random.default_rng(0).uniform(-np.pi / 2, np.pi / 2, 40)
    found = pen_optimal_steps(starts, max_steps=6)
    for s, f in zip(starts, found, strict=True):
        best = 0 if abs(s) <= pen.GOAL else -1
        for d in range(1, 5):
            if best >= 0:
                break
            for seq in itertools.product(range(6), repeat=d):
                x = np.array([s])
                for a in seq:
                    x, _ = w.step(x, np.array([a]))
                if abs(x[0]) <= pen.GOAL:
                    best = d
                    break
        if best >= 0:
            assert f == best, (s, f, best)
        else:
            assert f == -1 or f > 4


@pytest.mark.parametrize('scheme', ['paper', 'scaled'])
def test_reaching_the_goal_while_bumping_is_plus_100_and_terminal(scheme: str) -> None:
    world = room.RoomWorld('paper')
    pose = np.array([[22.0, 44.2, np.pi / 2]])  # facing the blue wall, 0.3 from the contact point
    moved, bumped = world.step(pose, np.array([4]))  # forward, no turn
    assert bumped[0]
    images = world.render(moved)
    assert room.goal_mask(images)[0]
    r, goal = get_world('room').rewards('paper', scheme)(images.reshape(1, -1) / 255.0, moved, bumped, raw=images)
    assert r[0] == 100.0 and goal[0]
    # a bump elsewhere is still penalised, more under the paper's values
    side = np.array([[44.3, 10.0, 0.0]])
    moved, bumped = world.step(side, np.array([4]))
    images = world.render(moved)
    r, goal = get_world('room').rewards('paper', scheme)(images.reshape(1, -1) / 255.0, moved, bumped, raw=images)
    assert bumped[0] and not goal[0] and r[0] == (-1000.0 if scheme == 'paper' else -10.0)


def test_the_optimum_is_cached_per_start_set_and_does_not_depend_on_the_split(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv('PPSR_CACHE_DIR', str(tmp_path))
    starts = get_world('room').make_env(40, layout='paper', seed=9).poses
    alone = room_optimum(starts)
    pooled = cached_optimum('room', starts, workers=2)
    np.testing.assert_array_equal(pooled, alone)
    assert (alone[1] <= alone[0]).all() and (alone[1] == alone[0]).mean() >= 0.9
    files = list((tmp_path / 'optimum').glob('room-paper-*.json'))
    assert len(files) == 1
    # the file is what is read back: change it and the change shows; damage it and it is solved again
    held = json.loads(files[0].read_text())
    held['steps'][0] += 7
    files[0].write_text(json.dumps(held))
    assert cached_optimum('room', starts)[0][0] == alone[0][0] + 7
    files[0].write_text('{"steps": [1, 2')
    np.testing.assert_array_equal(cached_optimum('room', starts, workers=1), alone)
    # another start set is another file
    cached_optimum('room', starts[:5], workers=1)
    assert len(list((tmp_path / 'optimum').glob('*.json'))) == 2


def _optimum_in_child(starts: np.ndarray, out) -> None:  # noqa: ANN001
    try:
        out.put(('ok', cached_optimum('room', starts, workers=2, cache=False)))
    except BaseException as exc:  # noqa: BLE001 -- reported to the test
        out.put(('error', repr(exc)))


def test_the_optimum_is_solved_inside_a_daemonic_worker() -> None:
    """A Dask worker (``reproduce_paper.py --scheduler``) is a daemonic process, which may not start a
    pool of its own: the search then runs in the worker itself, with the same result."""
    import multiprocessing

    starts = get_world('room').make_env(32, layout='paper', seed=9).poses
    ctx = multiprocessing.get_context('fork')
    out = ctx.Queue()
    child = ctx.Process(target=_optimum_in_child, args=(starts, out), daemon=True)
    child.start()
    try:
        kind, got = out.get(timeout=300)
    finally:
        child.join(timeout=30)
        if child.is_alive():
            child.kill()
    assert kind == 'ok', got
    np.testing.assert_array_equal(got, room_optimum(starts))


def test_a_search_given_up_leaves_a_true_interval() -> None:
    """With a tiny budget the exact searches stop early; what is left still brackets the optimum."""
    starts = get_world('room').make_env(12, layout='swapped', seed=4).poses
    exact, proven = room_optimum(starts, layout='swapped')
    steps, low = room_optimum(starts, layout='swapped', budget=50)
    ok = proven == exact
    assert ok.sum() >= 8
    assert (low[ok] <= exact[ok]).all() and (steps[ok] >= exact[ok]).all()
    assert (low < steps).any()  # some were given up
