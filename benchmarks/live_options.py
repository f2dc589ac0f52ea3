"""What the design options would buy the live window step (speed only; no ROS).

    python benchmarks/live_options.py [--model MODEL] [--steps 1200] [--episodes 10000] [--quick]

The live step of a ``window``-state model (tracker step, state, look-up; then, after the action, the
next window's older share, apart) over a simulated walk, as ``benchmarks/filter_step.py`` times it,
for variants of its policy that would need new plans to be used: the same points and values searched
at a smaller k, or among a random third of the points (the issue's budget of about 10^5). None is a
plan: these rows say what each lever would buy in time, not in steps. Then the step's arithmetic as a
prototype in compiled loops (the projection, the newest image's share in tiles, the kernel values
with glibc's ``exp`` and the embedding; the package's five searches; the older share summed after the
action), compiled once for float64 and once for float32, its sums reassociated and called without the
package's Python around the kernels: what half the bytes and twice the vector width would buy, and
about the least a float32 step of this structure would take (the package's own step adds some 10 us
of calls). And the step as planned with 1 ms before each image spent asleep (as ``belief_runtime``'s
worker waits for its image) or in a busy loop: what a core that has been idle costs the step. Floor,
in the same run: the live step as planned. A last row says what the float32 prototype would change: along
the float64 evaluation's own trajectories (10,000 episodes; ``--episodes``), the share of visited states
at which its greedy action differs, and its states' largest relative difference (against float32's
epsilon).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numba as nb
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import bench_model, walk_images, write  # noqa: E402

from ppsr_ros import _kernels  # noqa: E402
from ppsr_ros.model import load_model  # noqa: E402
from ppsr_ros.planning import Policy  # noqa: E402
from ppsr_ros.states import StateTracker  # noqa: E402

_JIT = {'cache': True, 'nogil': True}
_GAP_S = 1e-3  # between two images (the gap rows): about the echo node's turn in runtime_latency.py


# -- the prototype: the live step's arithmetic in compiled loops, for float64 and float32 alike ----------
# Its sums are reassociated (fastmath): a prototype's order, not the package's fixed one, so its states differ
# from the package's in the last bits; what it measures is what the dtype's bytes and vector width would buy.
_PROTO_JIT = {**_JIT, 'fastmath': {'reassoc', 'contract'}}


@nb.njit(**_PROTO_JIT)
def _proto_dots(x, ct, out):  # noqa: ANN001, ANN202
    """``out += x @ ct``, four rows of ``ct`` a pass (the package's tiles hold its sums in registers likewise)."""
    n, m = ct.shape[1], x.shape[0]
    i = 0
    while i + 4 <= m:
        x0, x1, x2, x3 = x[i], x[i + 1], x[i + 2], x[i + 3]
        r0, r1, r2, r3 = ct[i], ct[i + 1], ct[i + 2], ct[i + 3]
        for p in range(n):
            out[p] += (x0 * r0[p] + x1 * r1[p]) + (x2 * r2[p] + x3 * r3[p])
        i += 4
    for j in range(i, m):
        xj, row = x[j], ct[j]
        for p in range(n):
            out[p] += xj * row[p]


@nb.njit(**_PROTO_JIT)
def _proto_project(ring, slot, image, proj):  # noqa: ANN001, ANN202
    """``ring[slot] = image @ proj``: the observation into its window's ring."""
    ring[slot, :] = 0
    _proto_dots(image, proj, ring[slot])


@nb.njit(**_PROTO_JIT)
def _proto_state(ring, newest, new, hc2, h_scale, emb_t, acc):  # noqa: ANN001, ANN202
    """The window state from the ring and the older share's sums ``acc``: the newest observation's share, the
    logits less their largest, ``exp`` (glibc's, :func:`ppsr_ros._kernels._exp`, rounded to the dtype) and the
    embedding (``emb_t``: ``(d, 1 + centres)``). Every scalar takes the arrays' dtype (no dtype argument: the
    dispatcher types a class object on its slow path, 10 us a call)."""
    k, w = ring.shape
    hh = ring[0, 0] - ring[0, 0]
    for s in range(k):
        for v in range(w):
            hh += ring[s, v] * ring[s, v]
    out = acc.copy()
    _proto_dots(ring[newest], new, out)
    out[0] -= hc2[0]
    top = out[0]
    for p in range(1, out.shape[0]):
        out[p] -= hc2[p]
        top = max(top, out[p])
    term = top - hh * h_scale
    for p in range(out.shape[0]):
        out[p] = _kernels._exp(np.float64(out[p] - top + term))  # rounded to the dtype as it is stored
    res = np.empty(emb_t.shape[0], acc.dtype)
    for c in range(emb_t.shape[0]):
        row = emb_t[c]
        s0 = row[0]
        for p in range(out.shape[0]):
            s0 += out[p] * row[p + 1]
        res[c] = s0
    return res


@nb.njit(**_PROTO_JIT)
def _proto_share(ring, first, old, acc):  # noqa: ANN001, ANN202
    """``acc`` = the sums of the ``k - 1`` observations from slot ``first`` on (the ring's order) over ``old``."""
    k, w = ring.shape
    acc[:] = 0
    for s in range(k - 1):
        _proto_dots(ring[(first + s) % k], old[s * w:(s + 1) * w], acc)


@nb.njit(**_PROTO_JIT)
def _proto_prepare(ring, oldest, old, acc):  # noqa: ANN001, ANN202
    """The next window's older share (this window's newer ``k - 1`` observations), after the action."""
    _proto_share(ring, oldest + 1, old, acc)


@nb.njit(parallel=True, **_PROTO_JIT)
def _proto_batch(rings, oldest, old, new, hc2, h_scale, emb_t, out):  # noqa: ANN001, ANN202
    """The prototype's state of each row of a batch from its ring (``rings[r]``, oldest in slot ``oldest[r]``)."""
    k = rings.shape[1]
    for r in nb.prange(rings.shape[0]):
        acc = np.empty(hc2.shape[0], hc2.dtype)
        _proto_share(rings[r], oldest[r], old, acc)
        out[r] = _proto_state(rings[r], (oldest[r] + k - 1) % k, new, hc2, h_scale, emb_t, acc)


@nb.njit(parallel=True, **_JIT)
def _proto_greedy(index, counts, kk, queried, k, values, x, scale, out):  # noqa: ANN001, ANN202
    """Each row's first best queried action by the package's search and means (:func:`ppsr_ros._kernels._action_row`)
    over ``index``'s arrays in their dtype."""
    pts = index[0]
    for r in nb.prange(x.shape[0]):
        q = np.empty(x.shape[1], pts.dtype)
        for c in range(x.shape[1]):
            q[c] = x[r, c] / scale[c]
        nn, take, dist = np.empty(k, np.intp), np.empty(k), np.empty(k, pts.dtype)
        stack, gaps, buf = np.empty(_kernels._STACK, np.intp), np.empty(_kernels._STACK, pts.dtype), np.empty(
            _kernels.LEAF, pts.dtype)
        best, j_best = -np.inf, 0
        for j in range(queried.shape[0]):
            _kernels._action_row(index, counts, kk, queried[j], k, q, nn, take, dist, stack, gaps, buf)
            v = _kernels._action_q(counts, kk, queried[j], k, values, nn, take)
            if j == 0 or v > best:
                best, j_best = v, j
        out[r] = j_best


@nb.njit(parallel=True, **_JIT)
def _searches(pts, order, nodes, child_boxes, root_boxes, roots, queried, x, scale, k, out):  # noqa: ANN001, ANN202
    """The package's exact search (:func:`ppsr_ros._kernels._nearest`) of each queried action for the state ``x``
    over ``scale``, compiled for the arrays' dtype, the actions over the threads; ``out``: each one's k-th distance."""
    q = np.empty(x.shape[0], pts.dtype)
    for c in range(x.shape[0]):
        q[c] = x[c] / scale[c]
    for j in nb.prange(queried.shape[0]):
        a = queried[j]
        dist = np.empty(k, pts.dtype)
        gap = _kernels._gap(root_boxes, a, 0, q) if roots[a] >= 0 else 0.0
        _kernels._nearest(pts, order, nodes, child_boxes, roots[a], gap, q, k, np.empty(k, np.intp), dist,
                          np.empty(_kernels._STACK, np.intp), np.empty(_kernels._STACK, pts.dtype),
                          np.empty(_kernels.LEAF, pts.dtype))
        out[j] = dist[k - 1]


def _median_us(values: list[float], skip: int) -> float:
    return statistics.median(values[skip:]) * 1e6


def _wait(gap: str) -> None:
    """Before an image: nothing, 1 ms asleep (as the node's worker waits for its image) or 1 ms busy."""
    if gap == 'asleep':
        time.sleep(_GAP_S)
    elif gap == 'busy':
        until = time.perf_counter() + _GAP_S
        while time.perf_counter() < until:
            pass


def live(model: Any, policy: Policy, walk: np.ndarray, images: np.ndarray, steps: int,
         gap: str = '') -> dict[str, list[float]]:
    """The production live step (StateTracker + Policy.act), as filter_step.py times it; ``gap``: :func:`_wait`."""
    tracker = StateTracker.from_model(model, 'window')
    tracker.start(images[:1])
    policy.act(tracker.states(), seed=0, episodes=np.array([0]), step=0)  # build the look-up once
    parts: dict[str, list[float]] = {'tracker step': [], 'state': [], 'policy look-up': []}
    for i in range(1, steps + 1):
        t = i % len(walk)
        _wait(gap)
        t0 = time.perf_counter()
        tracker.step(walk[t:t + 1], images[t:t + 1])
        t1 = time.perf_counter()
        x = tracker.states()
        t2 = time.perf_counter()
        policy.act(x, seed=0, episodes=np.array([0]), step=i)
        t3 = time.perf_counter()
        tracker.prepare()
        for name, dt in zip(parts, (t1 - t0, t2 - t1, t3 - t2), strict=True):
            parts[name].append(dt)
    return parts


def prototype(model: Any, policy: Policy, walk: np.ndarray, images: np.ndarray, steps: int,
              dtype: type) -> dict[str, list[float]]:
    """The live step's arithmetic in compiled loops (:func:`_proto_state`, the package's search), in ``dtype``."""
    look, _ = policy._lookup('allowed')
    pts, order, nodes, child_boxes, root_boxes, roots = look.index.arrays
    tracker = StateTracker.from_model(model, 'window')
    width, k_hist = tracker._width, tracker.k
    proj = tracker._proj if tracker._proj is not None else np.eye(tracker.obs_dim)
    cast = {'pts': pts, 'child_boxes': child_boxes, 'root_boxes': root_boxes,
            'old': tracker._hct[:(k_hist - 1) * width], 'new': tracker._hct[(k_hist - 1) * width:],
            'hc2': tracker._hc2, 'emb_t': tracker._emb_t.T, 'proj': proj, 'images': images, 'scale': look.scale}
    a = {name: np.ascontiguousarray(v, dtype) for name, v in cast.items()}
    h_scale = dtype(tracker._h_scale)
    ring = np.zeros((k_hist, width), dtype)
    acc = np.zeros(a['hc2'].shape[0], dtype)
    found = np.empty(len(look.queried), dtype)
    oldest = 0
    parts: dict[str, list[float]] = {'projection': [], 'state': [], 'policy look-up': []}
    for i in range(1, steps + 1):
        t = i % len(walk)
        t0 = time.perf_counter()
        _proto_project(ring, oldest, a['images'][t], a['proj'])
        newest, oldest = oldest, (oldest + 1) % k_hist
        t1 = time.perf_counter()
        x = _proto_state(ring, newest, a['new'], a['hc2'], h_scale, a['emb_t'], acc)
        t2 = time.perf_counter()
        _searches(a['pts'], order, nodes, a['child_boxes'], a['root_boxes'], roots, look.queried, x, a['scale'],
                  look.k, found)
        t3 = time.perf_counter()
        _proto_prepare(ring, oldest, a['old'], acc)  # after the action
        for name, dt in zip(parts, (t1 - t0, t2 - t1, t3 - t2), strict=True):
            parts[name].append(dt)
    return parts


def agreement(model: Any, policy: Policy, episodes: int) -> dict[str, Any]:
    """What the float32 prototype would change: along the float64 evaluation's own trajectories (``episodes``
    starts of seed 0), each visited state's float32 state (:func:`_proto_batch`, from the tracker's ring) and
    its greedy action (:func:`_proto_greedy`, float32 points and boxes) against the float64 greedy action
    at the same state (before exploration and the memory of visited states). Open loop: a differing action
    would change the rest of that episode."""
    from ppsr_ros.evaluation import evaluate_agent

    f4 = np.float32
    tracker = StateTracker.from_model(model, 'window')
    width, k_hist = tracker._width, tracker.k
    look, values = policy._lookup('allowed')
    index = tuple(a.astype(f4) if a.dtype == np.float64 else a for a in look.index.arrays)
    old = np.ascontiguousarray(tracker._hct[:(k_hist - 1) * width], f4)
    new = np.ascontiguousarray(tracker._hct[(k_hist - 1) * width:], f4)
    hc2, emb_t, h_scale = tracker._hc2.astype(f4), np.ascontiguousarray(tracker._emb_t.T, f4), f4(tracker._h_scale)
    seen: dict[str, Any] = {'states': 0, 'differ': 0, 'largest': 0.0}

    class Watched(StateTracker):
        def states(self, rows: np.ndarray | None = None) -> np.ndarray:
            idx = np.arange(self.n) if rows is None else np.asarray(rows, np.intp)
            seen['rings'] = (np.ascontiguousarray(self._obs[idx], f4), self._oldest[idx].copy())
            return super().states(rows)

    class Compared(Policy):
        def act(self, beliefs: np.ndarray, **kw: Any) -> tuple[np.ndarray, np.ndarray]:
            rings, oldest = seen.pop('rings')
            x = np.empty((len(rings), emb_t.shape[0]), f4)
            _proto_batch(rings, oldest, old, new, hc2, h_scale, emb_t, x)
            greedy = np.empty(len(x), np.intp)
            _proto_greedy(index, look.counts, look.kk, look.queried, look.k, values, x, look.scale, greedy)
            seen['states'] += len(x)
            seen['differ'] += int((greedy != self._q(beliefs, 'allowed')[1]).sum())
            seen['largest'] = max(seen['largest'], float((np.abs(x - beliefs).max(1) / np.abs(beliefs).max(1)).max()))
            return super().act(beliefs, **kw)

    watched = Watched.from_model(model, 'window')
    compared = Compared(**{f.name: getattr(policy, f.name) for f in dataclasses.fields(policy) if f.name != '_cache'})
    world = model.meta['world']
    from ppsr_ros.worlds import get_world

    stats, _ = evaluate_agent('belief', policy=compared, tracker=watched, world=world,
                              layout=model.meta.get('layout', 'paper'), episodes=episodes, seed=0,
                              max_steps=get_world(world).max_steps)
    return {**seen, 'episodes': episodes, 'mean_steps': float(stats.steps.mean())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--model', default='')
    parser.add_argument('--steps', type=int, default=1200)
    parser.add_argument('--repeats', type=int, default=2)
    parser.add_argument('--episodes', type=int, default=10_000, help="the float32 study's evaluation")
    parser.add_argument('--quick', action='store_true', help='a small model and few steps (CI)')
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as d:
        path = args.model or str(bench_model(Path(d) / 'm.npz', quick=args.quick))
        model = load_model(path)
    if model.state_kind != 'window':
        raise SystemExit(f'live_options: {path}: a {model.state_kind}-state model; the options are the window step\'s')
    steps, repeats = (60, 1) if args.quick else (args.steps, args.repeats)
    skip = steps // 6  # the first steps warm up
    base = model.policy()
    third = np.sort(np.random.default_rng(1).choice(len(base.points), max(1, len(base.points) // 3), replace=False))
    fewer = dataclasses.replace(base, points=base.points[third], actions=base.actions[third],
                                backed_up=base.backed_up[third], _cache={})
    variants = {f'as planned (k {base.neighbours}, {len(base.points)} points)': base,
                f'k {min(20, base.neighbours)}': dataclasses.replace(base, neighbours=min(20, base.neighbours),
                                                                     _cache={}),
                f'k {min(10, base.neighbours)}': dataclasses.replace(base, neighbours=min(10, base.neighbours),
                                                                     _cache={}),
                f'a third of the points ({len(third)})': fewer,
                f'k {min(10, base.neighbours)} and a third of the points': dataclasses.replace(
                    fewer, neighbours=min(10, base.neighbours), _cache={})}
    walk, images = walk_images()
    runs: dict[str, list[dict[str, float]]] = {}
    for _ in range(repeats):  # alternations: the machine drifts within a run
        for name, policy in variants.items():
            parts = live(model, policy, walk, images, steps)
            runs.setdefault(name, []).append({p: _median_us(v, skip) for p, v in parts.items()})
        for gap in ('asleep', 'busy'):  # the idle rows: the planned step after 1 ms of sleep, or of a busy loop
            parts = live(model, base, walk, images, steps, gap)
            runs.setdefault(f'as planned, each image after 1 ms {gap}', []).append(
                {p: _median_us(v, skip) for p, v in parts.items()})
        for dtype in (np.float64, np.float32):
            parts = prototype(model, base, walk, images, steps, dtype)
            runs.setdefault(f'prototype loops, {np.dtype(dtype).name}', []).append(
                {p: _median_us(v, skip) for p, v in parts.items()})
    totals = {name: [sum(r.values()) for r in rs] for name, rs in runs.items()}
    planned = next(iter(variants))
    floor = statistics.median(totals[planned])
    rows = []
    for name, rs in runs.items():
        med = statistics.median(totals[name])
        rows.append({'figure': f'live window step, {name} (speed only: not a plan)', 'unit': 'us', 'median': med,
                     'spread': [min(totals[name]), max(totals[name])], 'runs': totals[name],
                     'floor': floor, 'floor_what': f'the live step {planned}, the same run',
                     'ratio_to_floor': med / floor, 'target': '<= 50 us median (the live target)',
                     'command': 'python benchmarks/live_options.py',
                     'stages_us': {p: statistics.median(r[p] for r in rs) for p in rs[0]}})
    agree = agreement(model, base, 30 if args.quick else args.episodes)
    share = agree['differ'] / max(agree['states'], 1)
    rows.append({'figure': f"float32 prototype along the float64 evaluation's trajectories ({agree['episodes']} "
                           f"episodes, {agree['states']} states): the greedy action differs at {agree['differ']} "
                           f"({100 * share:.3f} %); largest relative difference of a state",
                 'unit': 'relative', 'median': max(agree['largest'], 2.0**-24), 'floor': 2.0**-23,
                 'floor_what': "float32's epsilon", 'ratio_to_floor': max(agree['largest'], 2.0**-24) / 2.0**-23,
                 'target': '- (what float32 would change, for the live target)', 'differ': agree['differ'],
                 'states': agree['states'], 'differ_share': share, 'mean_steps_float64': agree['mean_steps'],
                 'command': 'python benchmarks/live_options.py'})
    write('live_options', rows)


if __name__ == '__main__':
    main()
