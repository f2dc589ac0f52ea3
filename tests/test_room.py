"""Room world: geometry against ground truth the simulator knows (no rclpy)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_nodes.room import (
    COLOURS,
    MARGIN,
    ROOM_SIZE,
    RoomEnv,
    RoomWorld,
    goal_mask,
    is_goal,
    is_goal_scaled,
    mean_colour,
)

RGB = {
    'red': (255, 0, 0), 'green': (0, 255, 0), 'blue': (0, 0, 255),
    'yellow': (255, 255, 0), 'magenta': (255, 0, 255), 'cyan': (0, 255, 255),
}
# (pose in the middle of the free band in front of a wall, facing it) -> colour, both layouts
FACING = [
    ((22.5, 36.0, np.pi / 2), 'blue', 'magenta'),       # north wall
    ((36.0, 22.5, 0.0), 'red', 'red'),                  # east wall
    ((11.25, 9.0, -np.pi / 2), 'yellow', 'green'),      # south wall, west half
    ((33.75, 9.0, -np.pi / 2), 'magenta', 'blue'),      # south wall, east half
    ((9.0, 22.5, np.pi), 'green', 'yellow'),            # west wall
    ((9.0, 22.5, 0.0), 'cyan', 'cyan'),                 # the obstacle, from the west
]


def _pose(*p: float) -> np.ndarray:
    return np.array([p], dtype=np.float64)


@pytest.mark.parametrize(('pose', 'paper', 'swapped'), FACING)
def test_facing_a_wall_shows_its_colour(pose, paper, swapped) -> None:
    for layout, colour in (('paper', paper), ('swapped', swapped)):
        image = RoomWorld(layout).render(_pose(*pose))[0]
        centre = image[4:6, 4:6].reshape(-1, 3)
        assert (centre == RGB[colour]).all(), (layout, colour, centre)


def test_swapped_layout_swaps_exactly_blue_magenta_and_green_yellow() -> None:
    # blue <-> magenta and green <-> yellow differ only in red: G and B must agree everywhere,
    # and red must differ somewhere
    poses = RoomWorld().sample_poses(np.random.default_rng(3), 2000)
    a, b = RoomWorld('paper').render(poses), RoomWorld('swapped').render(poses)
    assert (a[..., 1:] == b[..., 1:]).all()
    assert (a[..., 0] != b[..., 0]).any()
    # facing the red wall or the obstacle nothing changes at all
    for pose, paper, _ in FACING:
        if paper in ('red', 'cyan'):
            assert (RoomWorld('paper').render(_pose(*pose)) == RoomWorld('swapped').render(_pose(*pose))).all()


def _wall_fraction(image: np.ndarray, colour: str) -> float:
    """Mean closeness of the central column to the wall colour, 1 = all wall."""
    col = image[:, 4].astype(float) / 255.0
    floor_like = np.abs(col - np.array(RGB[colour]) / 255.0).sum(axis=1)
    return float(np.mean(1.0 - np.clip(floor_like, 0, 1)))


def test_apparent_height_grows_when_approaching() -> None:
    world = RoomWorld()
    heights = [_wall_fraction(world.render(_pose(40.0, y, np.pi / 2))[0], 'blue') for y in (5, 20, 30, 38, 41)]
    assert all(b > a for a, b in zip(heights, heights[1:], strict=False)), heights
    rows = [int((world.render(_pose(40.0, y, np.pi / 2))[0][:, 4] == RGB['blue']).all(axis=1).sum())
            for y in (5, 30, 44)]
    assert rows[0] < rows[1] < rows[2] == 10, rows


def test_24_turns_return_the_same_image() -> None:
    env = RoomEnv(1, seed=5)
    start = env.observe().copy()
    pose = env.poses.copy()
    for _ in range(24):
        env.step(np.array([2]))  # +15 deg, no translation
    assert (env.observe() == start).all()
    assert np.allclose(env.poses[:, :2], pose[:, :2])
    assert abs(np.angle(np.exp(1j * (env.poses[0, 2] - pose[0, 2])))) < 1e-9
    for _ in range(12):
        env.step(np.array([0]))  # -15 deg x 12 = half a turn: a different view
    assert not (env.observe() == start).all()


def test_moving_into_a_wall_stops_at_the_wall() -> None:
    world = RoomWorld()
    pose = _pose(22.5, 42.2, np.pi / 2)
    ys, bumps = [], []
    for _ in range(5):
        pose, bump = world.step(pose, np.array([4]))  # forward, no turn
        ys.append(pose[0, 1])
        bumps.append(bool(bump[0]))
    assert np.allclose(ys, [43.2, 44.2, 44.5, 44.5, 44.5])
    assert bumps == [False, False, True, True, True]
    # the obstacle (x from 17.5) stops a robot coming from the west at 17.5 - margin
    pose = _pose(15.3, 22.5, 0.0)
    for _ in range(4):
        pose, bump = world.step(pose, np.array([4]))
    assert pose[0, 0] == pytest.approx(17.5 - MARGIN) and bump[0]


def _clear_of_walls(xy: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    """Ground truth of the layout: the robot square (half-width MARGIN) overlaps no wall."""
    x, y = xy[:, 0], xy[:, 1]
    lo, hi = MARGIN - eps, ROOM_SIZE - MARGIN + eps
    inside = (x >= lo) & (x <= hi) & (y >= lo) & (y <= hi)
    in_obstacle = (x > 17.0 + eps) & (x < 28.0 - eps) & (y > 17.0 + eps) & (y < 28.0 - eps)
    return inside & ~in_obstacle


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), steps=st.integers(1, 60))
def test_robots_never_leave_the_free_space(seed: int, steps: int) -> None:
    rng = np.random.default_rng(seed)
    world = RoomWorld()
    poses = world.sample_poses(rng, 64)
    for _ in range(steps):
        actions = rng.integers(0, 6, 64)
        before = poses
        poses, bump = world.step(poses, actions)
        assert _clear_of_walls(poses[:, :2]).all()
        moved = np.linalg.norm(poses[:, :2] - before[:, :2], axis=1)
        forward = actions >= 3
        assert np.allclose(moved[forward & ~bump], 1.0)   # a free move covers one unit
        assert (moved[forward & bump] < 1.0).all()        # a bump stops it short
        assert (moved[~forward] == 0.0).all() and not bump[~forward].any()


def test_scalar_and_vectorised_apis_agree_exactly() -> None:
    rng = np.random.default_rng(11)
    n = 50
    batch = RoomEnv(n, seed=1)
    singles = [RoomEnv(1, seed=100 + i) for i in range(n)]
    for i, s in enumerate(singles):
        s.reset(batch.poses[i:i + 1])
    for _ in range(30):
        actions = rng.integers(0, 6, n)
        images = batch.step(actions)
        for i, s in enumerate(singles):
            assert (s.step(actions[i:i + 1]) == images[i:i + 1]).all()
            assert (s.poses == batch.poses[i:i + 1]).all()
            assert s.collided[0] == batch.collided[i]
    world = RoomWorld()
    poses = batch.poses
    assert (np.concatenate([world.render(p[None]) for p in poses]) == world.render(poses)).all()


def test_goal_is_facing_blue_wall_up_close() -> None:
    world = RoomWorld()
    assert goal_mask(world.render(_pose(22.5, 41.0, np.pi / 2)))[0]
    assert not goal_mask(world.render(_pose(22.5, 30.0, np.pi / 2)))[0]   # too far
    assert not goal_mask(world.render(_pose(22.5, 41.0, 0.0)))[0]         # not facing it
    poses = world.sample_poses(np.random.default_rng(0), 20000)
    images = world.render(poses)
    share = goal_mask(images).mean()
    assert 0.005 < share < 0.06, share
    # the one-image check of the runtime agrees image by image, goals and near misses alike
    assert [is_goal(im) for im in images] == goal_mask(images).tolist()
    rng = np.random.default_rng(1)
    near_blue = np.clip(np.array(COLOURS['blue']) * 255 + rng.integers(-60, 61, (3000, 1, 1, 3)), 0, 255)
    noisy = np.clip(near_blue + rng.integers(-40, 41, (3000, 10, 10, 3)), 0, 255).astype(np.uint8)
    hits = goal_mask(noisy)
    assert 0.1 < hits.mean() < 0.9
    assert [is_goal(im.reshape(-1)) for im in noisy] == hits.tolist()
    # the runtime's test on an image as its bytes over 255 (the decoder's values): the same answers, and at the
    # boundary too (blue sums whose mean lies within a rounding of the goal distance: 204 and 205 a pixel, and
    # one byte more or less in one pixel)
    assert [is_goal_scaled(im.reshape(-1) / 255.0) for im in noisy] == hits.tolist()
    assert [is_goal_scaled(im.reshape(-1) / 255.0) for im in images] == goal_mask(images).tolist()
    edge = np.zeros((6, 10, 10, 3), np.uint8)
    edge[:, :, :, 2] = [[[204]], [[205]], [[203]], [[204]], [[204]], [[255]]]
    edge[3, 0, 0, 2], edge[4, 0, 0, 2] = 203, 205
    edge[5, :, :, 0] = 51  # red 0.2 away along another axis
    assert [is_goal_scaled(im.reshape(-1) / 255.0) for im in edge] == goal_mask(edge).tolist()
    assert goal_mask(edge).any() and not goal_mask(edge).all()
    with pytest.raises(ValueError, match='whole RGB pixels'):
        is_goal_scaled(np.zeros(301))


def test_seeded_envs_repeat_and_bad_input_is_refused() -> None:
    a, b = RoomEnv(4, seed=9, noise=3.0), RoomEnv(4, seed=9, noise=3.0)
    acts = np.array([0, 3, 4, 5])
    assert (a.observe() == b.observe()).all() and (a.step(acts) == b.step(acts)).all()
    with pytest.raises(ValueError, match='out of range'):
        a.step(np.array([0, 1, 6, 2]))
    with pytest.raises(ValueError, match='free space'):
        a.reset(np.array([[22.5, 22.5, 0.0]] * 4))  # inside the obstacle


def test_mean_colour_is_the_exact_integer_mean() -> None:
    images = np.random.default_rng(0).integers(0, 256, size=(500, 10, 10, 3), dtype=np.uint8)
    images[0] = 255  # the largest sums
    exact = images.reshape(500, 100, 3).astype(np.int64).sum(1) / (100 * 255.0)
    assert np.array_equal(mean_colour(images), exact)
    assert np.array_equal(mean_colour(images[3]), exact[3])
    with pytest.raises(ValueError, match='uint8 images'):
        mean_colour(images.astype(np.int64) + 256)  # summed as given, these would be means above 1


def test_stepping_some_robots_leaves_the_others_and_matches_a_full_step() -> None:
    full, part = RoomEnv(50, seed=4), RoomEnv(50, seed=4)
    actions = np.random.default_rng(5).integers(0, 6, size=50)
    before = part.poses.copy()
    rows = np.array([1, 7, 8, 30])
    images = part.step(actions[rows], rows=rows)
    assert np.array_equal(images, full.step(actions)[rows])
    assert np.array_equal(part.poses[rows], full.poses[rows])
    others = np.setdiff1d(np.arange(50), rows)
    assert np.array_equal(part.poses[others], before[others])
