"""What the design options would buy the live window step (speed only; no ROS).

    python benchmarks/live_options.py [--model MODEL] [--steps 1200] [--quick]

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
in the same run: the live step as planned.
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
def _proto_prepare(ring, oldest, old, acc):  # noqa: ANN001, ANN202
    """The next window's older share (this window's newer ``k - 1`` observations), after the action."""
    k, w = ring.shape
    acc[:] = 0
    for s in range(1, k):
        _proto_dots(ring[(oldest + s) % k], old[(s - 1) * w:s * w], acc)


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--model', default='')
    parser.add_argument('--steps', type=int, default=1200)
    parser.add_argument('--repeats', type=int, default=2)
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
    write('live_options', rows)


if __name__ == '__main__':
    main()
