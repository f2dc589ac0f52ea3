"""The exact optimum: the fewest actions from each start to the goal (no rclpy).

The floor every agent is compared with. It uses the simulator's own deterministic dynamics
(:meth:`sim_nodes.room.RoomWorld.step`, :meth:`sim_nodes.pen.PenWorld.step`) and the evaluation's
own goal test (the noise-free image's mean colour for the room, the true angle for the pen), and
never the no-op (it cannot shorten a path).

Room: a breadth-first search from every start at once, vectorised over all of them. States are
``(x, y, heading index)``; the heading is ``theta_0 + 15 deg * j`` exactly, so its index ``j mod 24``
is exact, and positions reached at the same depth or later are merged when they fall into the same
cell of ``resolution`` units (the first pose reached is kept, so every path found is a real
sequence of actions and the result is an upper bound that merging can only make too large).
Pruning keeps only states with ``depth + bound <= best known``: ``bound`` is admissible -- a step
moves at most 1 unit and turns at most 15 deg, and every goal pose lies in the layout's
:data:`sim_nodes.room.GOAL_BOUNDS` box and heading arc (a test checks this on sampled goal poses).
Merging can lose a path: on 200 sampled starts the mean fell from 21.33 (resolution 1.0) to 20.99
(0.2), 20.975 (0.1) and 20.94 (0.05), so the search's result is an *upper* bound of the true optimum
that is not exact yet; :func:`room_lower_bound` is the matching lower bound (19.46 on the same
starts). Both are reported.

Pen: a breadth-first search over angles, merged only at 1e-9 rad (angles are ``phi_0`` plus
multiples of 5 deg, or a stop at +-90 deg plus multiples of 5 deg), so it is exact.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sim_nodes import pen as pen_world
from sim_nodes import room as room_world

__all__ = ['optimal_steps', 'pen_optimal_steps', 'room_lower_bound', 'room_optimal_steps']

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
_ROOM_MOVES = np.array([0, 2, 3, 4, 5], np.int64)  # every action but the no-op (1)
_TURN_OF = np.array([-1, 0, 1, -1, 0, 1], np.int64)  # heading index change of each action
_HEADINGS = 24


def _room_bound(world: room_world.RoomWorld, poses: FloatArray) -> IntArray:
    """Admissible lower bound on the steps from each pose to a goal pose (module docstring).

    Let ``D`` be the distance to the goal box and ``u`` the direction to its nearest point: every box
    point is at least ``D`` further along ``u`` (the box is convex), and a step advances along ``u`` by
    at most ``cos`` of the heading's deviation from ``u`` after its turn. The deviation falls by at
    most 15 deg a step, to no less than the smallest it can reach (headings are ``theta_0 + 15 deg j``),
    so summing the best case step by step bounds the steps to cover ``D``. The heading arc adds the
    turns it needs; the larger of the two counts.
    """
    b = room_world.GOAL_BOUNDS[world.layout]
    (x0, x1), (y0, y1) = b['x'], b['y']
    gx = np.clip(poses[:, 0], x0, x1) - poses[:, 0]
    gy = np.clip(poses[:, 1], y0, y1) - poses[:, 1]
    dist = np.hypot(gx, gy)
    dev = np.abs(room_world.wrap_angle(poses[:, 2] - np.arctan2(gy, gx)))
    turn = room_world.TURN
    rest = np.mod(dev, turn)
    floor_dev = np.minimum(rest, turn - rest)
    need = dist - 1e-9
    steps = np.zeros(len(poses), np.int64)
    covered = np.zeros(len(poses))
    n_turns = int(np.ceil(np.pi / turn)) + 1
    for t in range(1, n_turns + 1):
        open_ = covered < need
        steps += open_
        covered += np.maximum(0.0, np.cos(np.maximum(dev - t * turn, floor_dev)))
    left = np.maximum(need - covered, 0.0)
    steps = np.where(dist <= 1e-9, 0, steps + np.ceil(left / np.cos(floor_dev)).astype(np.int64))
    arc = np.abs(room_world.wrap_angle(poses[:, 2] - b['heading']))
    turns = np.ceil((arc - b['half_width']) / turn - 1e-9)
    return np.maximum(steps, np.maximum(turns, 0.0)).astype(np.int64)


def room_lower_bound(starts: FloatArray, *, layout: str = 'paper') -> IntArray:
    """The admissible lower bound of the optimum from each start (0 where the start is a goal pose)."""
    world = room_world.RoomWorld(layout)
    starts = np.asarray(starts, np.float64).reshape(-1, 3)
    return np.where(_goal(world, starts), 0, np.maximum(_room_bound(world, starts), 1))


def _goal(world: room_world.RoomWorld, poses: FloatArray) -> NDArray[np.bool_]:
    """The evaluation's goal test on the noise-free images, rendered only where the bound allows."""
    out = np.zeros(len(poses), bool)
    maybe = np.flatnonzero(_room_bound(world, poses) == 0)
    for lo in range(0, len(maybe), 100_000):
        rows = maybe[lo:lo + 100_000]
        out[rows] = room_world.goal_mask(world.render(poses[rows]))
    return out


def room_optimal_steps(starts: FloatArray, *, layout: str = 'paper', resolution: float = 0.2,
                       max_steps: int = 200) -> IntArray:
    """Fewest actions from each ``(x, y, theta)`` start to the room's goal (``-1``: none within ``max_steps``).

    A search at resolution 1.0 with a depth limit raised one step at a time (``bound(start) + s``
    for ``s = 0, 1, ...``: a start solved at limit L has no path shorter than L at that resolution,
    since the pruning keeps every path of length <= L) gives each start a path; the search at
    ``resolution`` then looks for a strictly shorter one (limit one less).

    Args:
        starts: ``(N, 3)`` start poses in the free space.
        layout: the room layout.
        resolution: cell size (units) within which positions of one start are merged.
        max_steps: search depth.
    """
    world = room_world.RoomWorld(layout)
    starts = np.asarray(starts, np.float64).reshape(-1, 3)
    coarse = np.full(len(starts), -1, np.int64)
    h0 = _room_bound(world, starts)
    for slack in range(max_steps + 1):
        todo = np.flatnonzero((coarse < 0) & (h0 + slack <= max_steps))
        if len(todo) == 0:
            break
        coarse[todo] = _room_search(world, starts[todo], np.minimum(h0[todo] + slack, max_steps), 1.0)
    if resolution >= 1.0:
        return coarse
    fine = coarse.copy()
    rows = np.flatnonzero(coarse != 0)
    # only a strictly shorter path; where the coarse search found none, any within max_steps
    limit = np.where(coarse[rows] > 0, coarse[rows] - 1, max_steps)
    shorter = _room_search(world, starts[rows], limit, resolution)
    fine[rows] = np.where(shorter >= 0, shorter, coarse[rows])
    return fine


def _room_search(world: room_world.RoomWorld, starts: FloatArray, limit: IntArray, resolution: float,
                 group: int = 8) -> IntArray:
    """Breadth-first search from every start, ``group`` starts at a time, pruned at ``depth + bound > limit``.

    Small groups keep the visited set (a sorted array merged once per depth) small: one large
    frontier would make every merge slow for all.
    """
    if len(starts) > group:
        return np.concatenate([_room_search(world, starts[i:i + group], limit[i:i + group], resolution, group)
                               for i in range(0, len(starts), group)])
    n = len(starts)
    best = np.full(n, -1, np.int64)
    best[_goal(world, starts)] = 0
    cells = np.int64(int(np.ceil(room_world.ROOM_SIZE / resolution)) + 2)

    def keys(owner: IntArray, poses: FloatArray, heading: IntArray) -> IntArray:
        ix = np.floor(poses[:, 0] / resolution).astype(np.int64)
        iy = np.floor(poses[:, 1] / resolution).astype(np.int64)
        return ((owner * cells + ix) * cells + iy) * _HEADINGS + heading

    live = best < 0
    owner = np.flatnonzero(live).astype(np.int64)
    poses = starts[live].copy()
    heading = np.zeros(len(owner), np.int64)
    seen = np.sort(keys(owner, poses, heading))
    depth = 0
    while len(owner):
        depth += 1
        m = len(_ROOM_MOVES)
        o = np.repeat(owner, m)
        a = np.tile(_ROOM_MOVES, len(owner))
        p, _ = world.step(np.repeat(poses, m, axis=0), a)
        h = (np.repeat(heading, m) + _TURN_OF[a]) % _HEADINGS
        keep = depth + _room_bound(world, p) <= limit[o]  # what can still reach the goal within the limit
        o, p, h = o[keep], p[keep], h[keep]
        k = keys(o, p, h)
        k, first = np.unique(k, return_index=True)
        o, p, h = o[first], p[first], h[first]
        pos = np.searchsorted(seen, k)
        new = (pos >= len(seen)) | (seen[np.minimum(pos, len(seen) - 1)] != k)
        o, p, h, k = o[new], p[new], h[new], k[new]
        seen = np.insert(seen, pos[new], k)  # k is sorted and disjoint from seen: one merge
        reached = _goal(world, p)
        best[np.unique(o[reached])] = depth
        rest = best[o] < 0
        owner, poses, heading = o[rest], p[rest], h[rest]
    return best


def pen_optimal_steps(starts: FloatArray, *, max_steps: int = 200) -> IntArray:
    """Fewest pushes from each start angle to ``|phi| <= GOAL`` (``-1``: none within ``max_steps``)."""
    world = pen_world.PenWorld()
    starts = np.asarray(starts, np.float64).reshape(-1)
    best = np.where(np.abs(starts) <= pen_world.GOAL, 0, -1).astype(np.int64)
    owner = np.flatnonzero(best < 0).astype(np.int64)
    angles = starts[owner]
    seen: set[tuple[int, int]] = {(int(i), int(np.rint(x * 1e9))) for i, x in zip(owner, angles, strict=True)}
    acts = np.arange(pen_world.N_ACTIONS)
    for depth in range(1, max_steps + 1):
        if len(owner) == 0:
            break
        o = np.repeat(owner, len(acts))
        x, _ = world.step(np.repeat(angles, len(acts)), np.tile(acts, len(owner)))
        keep = []
        for j, (i, v) in enumerate(zip(o.tolist(), np.rint(x * 1e9).astype(np.int64).tolist(), strict=True)):
            if best[i] < 0 and (i, v) not in seen:
                seen.add((i, v))
                keep.append(j)
        o, x = o[keep], x[keep]
        goal = np.abs(x) <= pen_world.GOAL
        best[np.unique(o[goal])] = depth
        rest = best[o] < 0
        owner, angles = o[rest], x[rest]
    return best


def optimal_steps(world: str, starts: FloatArray, *, layout: str = 'paper', max_steps: int = 200) -> IntArray:
    """The optimum of a world's task from each start (``-1`` where unreachable within ``max_steps``)."""
    if world == 'room':
        return room_optimal_steps(starts, layout=layout, max_steps=max_steps)
    return pen_optimal_steps(starts, max_steps=max_steps)
