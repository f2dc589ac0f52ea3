"""What the design options would buy the live window step (speed only; no ROS).

    python benchmarks/live_options.py [--model MODEL] [--steps 1200] [--quick]

The live step of a ``window``-state model (tracker step, state, look-up; then, after the action, the
next window's older share, apart) over a simulated walk, as ``benchmarks/filter_step.py`` times it,
for variants of its policy that would need new plans to be used: the same points and values searched
at a smaller k, or among a random third of the points (the issue's budget of about 10^5). None is a
plan: these rows say what each lever would buy in time, not in steps. Then the step's arithmetic as a
prototype of plain numba loops, compiled once for float64 and once for float32 (the projection, the
newest image's share, the kernel values and embedding, the five searches; the older share summed
after the action): what half the bytes would buy. And the step as planned with 1 ms before each
image spent asleep (as ``belief_runtime``'s worker waits for its image) or in a busy loop: what a
core that has been idle costs the step. Floor, in the same run: the live step as planned.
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


@nb.njit(parallel=True, **_JIT)
def _row_dots(x, ct, out, resume):  # noqa: ANN001, ANN202
    """``out (+)= x @ ct`` for one row, the columns in two halves over the threads (as the live kernels split it)."""
    n, w = ct.shape
    half = (w + 1) // 2
    for t in nb.prange(2):
        lo, hi = t * half, min(w, (t + 1) * half)
        if not resume:
            for j in range(lo, hi):
                out[j] = 0
        for p in range(n):
            xp = x[p]
            for j in range(lo, hi):
                out[j] += xp * ct[p, j]


@nb.njit(parallel=True, **_JIT)
def _searches(pts, order, nodes, child_boxes, root_boxes, roots, queried, q, k, out):  # noqa: ANN001, ANN202
    """The package's exact search (:func:`ppsr_ros._kernels._nearest`) of each queried action, compiled for the
    arrays' dtype; ``out``: each action's k-th distance."""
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
    """The live step's arithmetic in plain loops, in ``dtype``."""
    look, _ = policy._lookup('allowed')
    pts, order, nodes, child_boxes, root_boxes, roots = look.index.arrays
    tracker = StateTracker.from_model(model, 'window')
    width, k_hist = tracker._width, tracker.k
    proj = tracker._proj if tracker._proj is not None else np.eye(tracker.obs_dim)
    cast = {'pts': pts, 'child_boxes': child_boxes, 'root_boxes': root_boxes,
            'old': tracker._hct[:(k_hist - 1) * width], 'new': tracker._hct[(k_hist - 1) * width:],
            'hc2': tracker._hc2, 'emb': tracker._emb_t, 'proj': proj, 'images': images, 'scale': look.scale}
    a = {name: np.ascontiguousarray(v, dtype) for name, v in cast.items()}
    h = np.zeros((k_hist, width), dtype)
    acc = np.zeros(a['hc2'].shape[0], dtype)
    newest = np.empty(width, dtype)
    found = np.empty(len(look.queried), dtype)
    parts: dict[str, list[float]] = {'projection': [], 'state': [], 'policy look-up': []}
    for i in range(1, steps + 1):
        t = i % len(walk)
        t0 = time.perf_counter()
        _row_dots(a['images'][t], a['proj'], newest, False)
        t1 = time.perf_counter()
        sums = acc.copy()
        _row_dots(newest, a['new'], sums, True)
        norm = (h[1:] * h[1:]).sum() + (newest * newest).sum()
        e = np.exp(sums - a['hc2'] - norm * dtype(tracker._h_scale))
        x = a['emb'][0] + e @ a['emb'][1:]
        t2 = time.perf_counter()
        _searches(a['pts'], order, nodes, a['child_boxes'], a['root_boxes'], roots, look.queried,
                  (x / a['scale']).astype(dtype), look.k, found)
        t3 = time.perf_counter()
        h[:-1], h[-1] = h[1:].copy(), newest  # the next window's older share, after the action
        _row_dots(h[1:].reshape(-1), a['old'], acc, False)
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
