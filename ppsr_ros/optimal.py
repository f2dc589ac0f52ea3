"""The exact optimum: the fewest actions from each start to the goal (no rclpy).

The floor every agent is compared with. It uses the simulator's own deterministic dynamics
(:meth:`sim_nodes.room.RoomWorld.step`, :meth:`sim_nodes.pen.PenWorld.step`) and the evaluation's
own goal test (the noise-free image's mean colour for the room, the true angle for the pen), and
never the no-op (it cannot shorten a path).

Room: a breadth-first search from every start at once, vectorised over all of them. States are
``(x, y, heading index)``; the heading is ``theta_0 + 15 deg * j`` exactly, so its index ``j mod 24``
is exact. Pruning keeps only states with ``depth + bound <= limit``: ``bound`` is admissible -- a
step moves at most 1 unit and turns at most 15 deg, and every goal pose lies in the layout's
:data:`sim_nodes.room.GOAL_BOUNDS` box and heading arc (a test checks this on sampled goal poses) --
so a search with limit ``L`` finds the shortest path whenever one of at most ``L`` steps exists.

Why it is exact: two poses are merged only when they agree to 1e-6 units (the same moves in another
order give positions that differ by float rounding, ~1e-14, and nothing in the dynamics or the
goal test resolves a millionth of a unit). Cheaper searches only shrink the work: a search with cells
of 1 unit (which may lose paths, never invent them) gives every start a real path of ``U`` steps;
where ``U`` equals the lower bound it is optimal; elsewhere exact searches with limits from the
lower bound up to ``U - 1`` follow, each keeping every path within its limit: the first that reaches
the goal gives the optimum, and each that fails proves the optimum one step longer. A search that
passes its budget of states (a start behind the obstacle, facing away, can need millions) is given
up, and that start keeps the interval it has, ``proven <= optimum <= U``; every row reports the
share of exact starts and the mean of ``proven``.
Tests check it against brute force (every action sequence) near the goal.

Pen: a breadth-first search over angles, merged only at 1e-9 rad (angles are ``phi_0`` plus
multiples of 5 deg, or a stop at +-90 deg plus multiples of 5 deg), so it is exact.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from sim_nodes import pen as pen_world
from sim_nodes import room as room_world

__all__ = ['VERSION', 'cached_optimum', 'optimum', 'pen_optimal_steps', 'room_lower_bound', 'room_optimal_steps',
           'room_optimum']

#: changes whenever a result could change (the cache keys on it)
VERSION = 'exact-1e-6-v3'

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
    turns it needs, and the path around the obstacle (:func:`_geodesic`) the steps it needs; the
    largest of the three counts.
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
    around = np.ceil(_geodesic(world.layout, poses[:, :2]) - 1e-9)  # the obstacle's detour, heading aside
    return np.maximum(np.maximum(steps, around), np.maximum(turns, 0.0)).astype(np.int64)


def _blocked(p: FloatArray, q: FloatArray, lo: tuple[float, float], hi: tuple[float, float]) -> NDArray[np.bool_]:
    """Whether each segment ``p -> q`` passes through the inside of the open box ``lo..hi`` (touching is clear).

    Liang-Barsky clipping; a segment counts as blocked only when it runs more than 1e-9 of its length
    inside, so the test errs towards "clear", which only lowers the bound it feeds.
    """
    d = q - p
    t0 = np.zeros(len(p))
    t1 = np.ones(len(p))
    outside = np.zeros(len(p), bool)
    for c in range(2):
        flat = np.abs(d[:, c]) < 1e-12
        outside |= flat & ((p[:, c] <= lo[c]) | (p[:, c] >= hi[c]))
        with np.errstate(divide='ignore', invalid='ignore'):
            a = (lo[c] - p[:, c]) / d[:, c]
            b = (hi[c] - p[:, c]) / d[:, c]
        t0 = np.where(flat, t0, np.maximum(t0, np.minimum(a, b)))
        t1 = np.where(flat, t1, np.minimum(t1, np.maximum(a, b)))
    return ~outside & (t1 - t0 > 1e-9)


def _geodesic(layout: str, xy: FloatArray) -> FloatArray:
    """Length of the shortest path from each position to the goal box around the obstacle (a lower bound of the steps).

    The robot's centre keeps out of the open square ``OBSTACLE`` grown by ``MARGIN``, and the room is
    convex, so a shortest path is a taut string: straight to the nearest point of the (convex) goal box
    when that segment is clear, else through corners of the square, each corner's own distance found
    the same way.
    """
    b = room_world.GOAL_BOUNDS[layout]
    (x0, x1), (y0, y1) = b['x'], b['y']
    ox0, ox1, oy0, oy1 = room_world.OBSTACLE
    m = room_world.MARGIN
    lo, hi = (ox0 - m, oy0 - m), (ox1 + m, oy1 + m)
    corners = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])

    def direct(p: FloatArray) -> FloatArray:
        q = np.stack([np.clip(p[:, 0], x0, x1), np.clip(p[:, 1], y0, y1)], 1)
        return np.where(_blocked(p, q, lo, hi), np.inf, np.hypot(*(q - p).T))

    via = direct(corners)
    for _ in range(3):  # around the square: a corner reaches the box directly or through its neighbours
        for i in range(4):
            for j in ((i + 1) % 4, (i + 3) % 4):
                via[i] = min(via[i], float(np.hypot(*(corners[i] - corners[j]))) + via[j])
    out = direct(xy)
    for i in range(4):
        c = np.broadcast_to(corners[i], xy.shape)
        seen = ~_blocked(xy, c, lo, hi)
        out = np.minimum(out, np.where(seen, np.hypot(*(c - xy).T) + via[i], np.inf))
    return out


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


def room_optimum(starts: FloatArray, *, layout: str = 'paper', max_steps: int = 200, budget: int = 1_500_000
                 ) -> tuple[IntArray, IntArray]:
    """Fewest actions from each ``(x, y, theta)`` start to the room's goal, and what is proven of it.

    Returns ``(steps, proven)``: ``steps`` the length of a real path (``-1``: none within
    ``max_steps``), ``proven`` a lower bound of the optimum that the searches established; where the
    two are equal (nearly everywhere, see the module docstring) ``steps`` is the exact optimum. An exact
    search that passes ``budget`` states for one start is given up, leaving that start's interval.

    Args:
        starts: ``(N, 3)`` start poses in the free space.
        layout: the room layout.
        max_steps: search depth.
        budget: states one exact search may visit for one start.
    """
    world = room_world.RoomWorld(layout)
    starts = np.asarray(starts, np.float64).reshape(-1, 3)
    lower = np.minimum(room_lower_bound(starts, layout=layout), max_steps + 1)
    upper = np.full(len(starts), -1, np.int64)
    for slack in range(max_steps + 1):  # a real path for every start: cells of 1 unit, limit raised step by step
        todo = np.flatnonzero((upper < 0) & (lower + slack <= max_steps))
        if len(todo) == 0:
            break
        upper[todo] = _room_search(world, starts[todo], lower[todo] + slack, 1.0)
    steps, proven = upper.copy(), lower.copy()
    proven[upper == 0] = 0
    # exact searches with limits lower, lower + 1, ... up to upper - 1: each that fails proves one more step
    ceiling = np.where(upper >= 0, upper - 1, max_steps)
    open_ = (proven <= ceiling) & (upper != 0)
    while open_.any():
        rows = np.flatnonzero(open_)
        found = _room_search(world, starts[rows], proven[rows], None, budget=budget)
        hit, failed = found >= 0, found == -1
        steps[rows[hit]] = proven[rows[hit]] = found[hit]
        proven[rows[failed]] += 1
        open_[rows[~failed]] = False
        open_ &= proven <= ceiling
    proven = np.where(upper >= 0, np.minimum(proven, upper), proven)
    return steps, proven


def room_optimal_steps(starts: FloatArray, *, layout: str = 'paper', max_steps: int = 200) -> IntArray:
    """The steps of :func:`room_optimum` (an exact optimum wherever its search was not given up)."""
    return room_optimum(starts, layout=layout, max_steps=max_steps)[0]


def _room_search(world: room_world.RoomWorld, starts: FloatArray, limit: IntArray, resolution: float | None,
                 group: int = 8, budget: int | None = None) -> IntArray:
    """Breadth-first search from every start, ``group`` starts at a time, pruned at ``depth + bound > limit``.

    Returns the fewest steps found, -1 where no path within the limit exists, -2 where a start's
    search passed ``budget`` states and was given up.

    ``resolution``: positions of one start within the same cell of this size are merged (a search
    that may lose paths); None merges only poses equal to 1e-6 units (exact).

    Small groups keep the visited set (a sorted array merged once per depth) small: one large
    frontier would make every merge slow for all.
    """
    if len(starts) > group:
        return np.concatenate([_room_search(world, starts[i:i + group], limit[i:i + group], resolution, group, budget)
                               for i in range(0, len(starts), group)])
    n = len(starts)
    best = np.full(n, -1, np.int64)
    best[_goal(world, starts)] = 0
    if resolution is None:  # 8 owners x 2**26 x 2**26 micro-units x 24 headings: below 2**63
        cells, cell_of = np.int64(1 << 26), (lambda v: np.rint(v * 1e6))
    else:
        size = resolution
        cells, cell_of = np.int64(int(np.ceil(room_world.ROOM_SIZE / size)) + 2), (lambda v: np.floor(v / size))

    def keys(owner: IntArray, poses: FloatArray, heading: IntArray) -> IntArray:
        ix = cell_of(poses[:, 0]).astype(np.int64)
        iy = cell_of(poses[:, 1]).astype(np.int64)
        return ((owner * cells + ix) * cells + iy) * _HEADINGS + heading

    live = best < 0
    owner = np.flatnonzero(live).astype(np.int64)
    poses = starts[live].copy()
    heading = np.zeros(len(owner), np.int64)
    seen = np.sort(keys(owner, poses, heading))
    visited = np.zeros(n, np.int64)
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
        if budget is not None:
            visited += np.bincount(o, minlength=n)
            best[(best == -1) & (visited > budget)] = -2
        rest = best[o] == -1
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


def optimum(world: str, starts: FloatArray, *, layout: str = 'paper', max_steps: int = 200
            ) -> tuple[IntArray, IntArray]:
    """A world's optimum from each start, as its record computes it: ``(steps, proven lower bound)``."""
    from ppsr_ros.worlds import get_world

    steps, proven = get_world(world).optimal(starts, layout=layout, max_steps=max_steps)
    return np.asarray(steps, np.int64), np.asarray(proven, np.int64)


def _solve(args: tuple[str, FloatArray, str, int]) -> tuple[IntArray, IntArray]:
    world, starts, layout, max_steps = args
    return optimum(world, starts, layout=layout, max_steps=max_steps)


def cache_dir(kind: str = 'optimum') -> Path:
    """Where computed results are kept: ``$PPSR_CACHE_DIR`` or ``~/.cache/ppsr_ros``, subfolder ``kind``
    (``optimum``: solved start sets; ``oracle``: planned oracles, :func:`ppsr_ros.protocols.cached_oracle`)."""
    root = os.environ.get('PPSR_CACHE_DIR') or os.path.join(os.path.expanduser('~'), '.cache', 'ppsr_ros')
    return Path(root) / kind


def cached_optimum(world: str, starts: FloatArray, *, layout: str = 'paper', max_steps: int = 200,
                   workers: int | None = None, cache: bool = True) -> tuple[IntArray, IntArray]:
    """:func:`optimum`, spread over ``workers`` processes (default: the CPUs) and kept per start set.

    Each start's result does not depend on the others, so how the starts are split cannot change it.
    The cache file is named by a hash of the world, layout, depth, :data:`VERSION` and the starts'
    bytes, and holds plain JSON; a damaged file is solved again and rewritten.
    """
    starts = np.ascontiguousarray(starts, np.float64)
    digest = hashlib.sha256(repr((world, layout, max_steps, VERSION, starts.shape)).encode() + starts.tobytes())
    path = cache_dir() / f'{world}-{layout}-{digest.hexdigest()[:24]}.json'
    if cache:
        try:
            held = json.loads(path.read_text())
            steps, proven = (np.asarray(held[k], np.int64) for k in ('steps', 'proven'))
            if steps.shape == proven.shape == (len(starts),):
                return steps, proven
        except (OSError, ValueError, KeyError, TypeError):
            pass
    n_workers = max(1, min(workers or os.cpu_count() or 1, len(starts) // 16))
    if multiprocessing.current_process().daemon:  # a Dask worker or a pool's worker may not start processes
        n_workers = 1
    if n_workers == 1:
        steps, proven = optimum(world, starts, layout=layout, max_steps=max_steps)
    else:
        chunks = np.array_split(starts, 8 * n_workers)  # small chunks even out the slow starts
        with ProcessPoolExecutor(n_workers) as pool:
            parts = list(pool.map(_solve, [(world, c, layout, max_steps) for c in chunks]))
        steps, proven = (np.concatenate([part[i] for part in parts]) for i in (0, 1))
    if cache:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f'.{os.getpid()}.tmp')
            tmp.write_text(json.dumps({'world': world, 'layout': layout, 'max_steps': max_steps, 'version': VERSION,
                                       'steps': steps.tolist(), 'proven': proven.tolist()}))
            tmp.replace(path)
        except OSError:
            pass  # a cache that cannot be written only costs time
    return steps, proven
