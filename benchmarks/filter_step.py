"""One belief-filter step plus the policy look-up, in process (d = 5, 500 observation centres, 10x10 image).

    python benchmarks/filter_step.py [--model MODEL] [--repeats 2000]

Without ``--model`` a model is trained on the paper-layout sample bag at 2000 basis functions / 500
centres (d = 5). The input is a simulated walk (random actions, the images the robot sees), so the
beliefs stay where the model puts them. Floor, in the same run: the bare numpy of the step -- the
kernel responses to the 500 centres (one matrix-vector product and one ``exp``) and the weighted
operator sum -- with no normalisation, guard or look-up; timed in blocks between the other rows, its
median over all of them. A last row says what the policy's look-up
holds in memory at the model's point budget, against the belief points alone.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import bench_model, walk_images, write  # noqa: E402

from ppsr_ros.model import load_model  # noqa: E402
from ppsr_ros.planning import Policy  # noqa: E402

FLOOR_WHAT = 'bare kernel responses (matrix-vector product + exp) + weighted operator sum'


def timed(fn, n: int) -> list[float]:  # noqa: ANN001
    out = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--model', default='')
    parser.add_argument('--repeats', type=int, default=2000)
    parser.add_argument('--quick', action='store_true', help='a small model and few repeats (CI)')
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as d:
        path = args.model
        if not path:
            path = str(Path(d) / 'm.npz')
            bench_model(Path(path), quick=args.quick)
        model = load_model(path)
    repeats = 50 if args.quick else args.repeats
    filt, policy = model.make_filter(), model.policy()
    walk, images = walk_images()
    policy.act(filt.belief[None, :])  # build the look-up's index and load the kernels once

    i = [0]

    def step() -> None:
        i[0] += 1
        t = i[0] % len(walk)
        filt.update(int(walk[t]), images[t])
        policy.act(filt.belief[None, :])

    def filter_only() -> None:
        i[0] += 1
        t = i[0] % len(walk)
        filt.update(int(walk[t]), images[t])

    c, ops, sigma = filt.obs_centres, filt.operators, filt.sigma_obs
    ct = np.ascontiguousarray(c.T) / sigma ** 2
    c2 = (c * c).sum(1) / (2 * sigma ** 2)
    flat = ops.reshape(ops.shape[0], ops.shape[1], -1)
    d = ops.shape[-1]
    b = filt.belief.copy()

    def floor() -> None:
        i[0] += 1
        t = i[0] % len(walk)
        w = np.exp(images[t] @ ct - c2)
        (w @ flat[walk[t]]).reshape(d, d) @ b

    walk_beliefs = model.make_filter().filter(walk, images)

    def lookup_only() -> None:
        i[0] += 1
        policy.act(walk_beliefs[i[0] % len(walk)][None, :])

    rows = []
    # the floor in blocks between the other measurements, its median over all of them: one block at the start
    # could fall on a slow moment (a run on 2026-12-24 put it at 51 us, above the filter step alone, 44 us)
    floor_t: list[float] = []

    def floor_block() -> None:
        floor_t.extend(timed(floor, max(10, repeats // 4)))

    floor_block()
    stages = {'filter': statistics.median(timed(filter_only, repeats)) * 1e6}
    floor_block()
    stages['policy look-up'] = statistics.median(timed(lookup_only, repeats)) * 1e6
    for name, fn in (('filter step + policy look-up', step), ('filter step alone', filter_only)):
        floor_block()
        t = timed(fn, repeats)
        med = statistics.median(t) * 1e6
        rows.append({'figure': f'{name} (d={model.meta["dim"]}, {len(c)} centres, 10x10 image)', 'unit': 'us',
                     'median': med, 'spread': [float(np.percentile(t, 5) * 1e6), float(np.percentile(t, 95) * 1e6)],
                     'floor': None, 'floor_what': FLOOR_WHAT, 'ratio_to_floor': None, 'target': '<= 50 us median',
                     'command': 'python benchmarks/filter_step.py', 'stages_us': stages})
    # one live step of each state kind (ppsr_ros.states), as belief_runtime takes it: the tracker's step, its
    # state and the look-up (the image's wait), then, once the action is out, the next state's prepared share
    from ppsr_ros.states import STATE_KINDS, StateTracker

    for kind in STATE_KINDS:
        tracker = StateTracker.from_model(model, kind)
        tracker.start(images[:1])
        parts = {'tracker step': [], 'state': [], 'policy look-up': [], 'prepare next (after the action)': []}

        def live(tracker: StateTracker = tracker, parts: dict = parts) -> None:
            i[0] += 1
            t = i[0] % len(walk)
            t0 = time.perf_counter()
            tracker.step(walk[t:t + 1], images[t:t + 1])
            t1 = time.perf_counter()
            x = tracker.states()
            t2 = time.perf_counter()
            # as belief_runtime calls it: with its episode and step, so an exploring policy draws
            policy.act(x, seed=0, episodes=np.array([0]), step=i[0])
            t3 = time.perf_counter()
            tracker.prepare()
            t4 = time.perf_counter()
            for name, dt in zip(parts, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=True):
                parts[name].append(dt)

        live()
        floor_block()
        timed(live, repeats)
        t = [a + b + c for a, b, c in zip(*(parts[n][1:] for n in ('tracker step', 'state', 'policy look-up')),
                                          strict=True)]
        med = statistics.median(t) * 1e6
        rows.append({'figure': f'live step, state {kind}: tracker step + state + policy look-up '
                               f'(d={model.meta["dim"]}, {len(c)} centres, '
                               f'{len(model.arrays["hist_centres"])} history centres, explore {policy.explore}; '
                               'the next state prepared after the action, apart)',
                     'unit': 'us',
                     'median': med, 'spread': [float(np.percentile(t, 5) * 1e6), float(np.percentile(t, 95) * 1e6)],
                     'floor': None, 'floor_what': FLOOR_WHAT, 'ratio_to_floor': None, 'target': '<= 50 us median',
                     'command': 'python benchmarks/filter_step.py',
                     'stages_us': {k: statistics.median(v[1:]) * 1e6 for k, v in parts.items()}})
    floor_block()
    floor_us = statistics.median(floor_t) * 1e6
    for row in rows:  # every row against the floor over the whole run (None until then)
        row['floor'] = floor_us
        row['ratio_to_floor'] = row['median'] / floor_us
    rows.append(window_sizes(repeats, floor_us))
    rows.append(lookup_memory(policy))
    write('filter_step', rows)


def lookup_memory(policy: Policy) -> dict:
    """What the policy's look-up holds in memory at the model's point budget, against the belief points alone.

    The look-up over the allowed actions (the one a step searches): each action's merged points in
    their k-d tree (:class:`ppsr_ros._kernels.Index`), their multiplicities and mean values, and the
    map from a transition to its merged point. Floor: the belief-point transitions as the model file
    stores them (points, actions, backed-up values), which any look-up over them has to hold.
    """
    look, values = policy._lookup('allowed')
    parts = dict(zip(('points, leaf by leaf', 'point order', 'nodes', "children's boxes", 'root boxes', 'roots'),
                     look.index.arrays, strict=True))
    parts.update({'multiplicities': look.counts, 'mean values': values, 'transition to merged point': look.inverse})
    mib = {name: a.nbytes / 2**20 for name, a in parts.items()}
    floor = (policy.points.nbytes + policy.actions.nbytes + policy.backed_up.nbytes) / 2**20
    total = sum(mib.values())
    return {'figure': f'policy look-up in memory ({len(policy.points)} belief-point transitions, {look.index.n} '
                      f'merged points of the {len(look.queried)} allowed actions, their trees and values)',
            'unit': 'MiB', 'median': total, 'floor': floor,
            'floor_what': "the belief-point transitions as the model stores them (points, actions, values)",
            'ratio_to_floor': total / floor, 'target': '- (measured at the budget, issue 14)',
            'command': 'python benchmarks/filter_step.py', 'stages_MiB': mib}


def window_sizes(repeats: int, floor_us: float) -> dict:
    """The window state's own arithmetic for one live row at several history-map sizes (random values).

    :func:`ppsr_ros.states.window_states`, a batch's function (``belief_runtime``'s one row takes
    :func:`ppsr_ros._kernels.window_one`, the same arithmetic after the window's assembly): the
    logits of ``h`` against every history centre (the fixed-order row kernel), their ``exp`` and the
    embedding. This says which map (centres x stacked observation values) fits the 50 us target,
    without planning anything; the sizes other than the models' own (2000 x 900) are not trained models.
    """
    from ppsr_ros.states import window_states

    rng = np.random.default_rng(0)
    out = {}
    for centres, values in ((2000, 900), (1000, 900), (500, 900), (2000, 300), (500, 300), (500, 150),
                            (250, 90)):
        ct = rng.random((values, centres)) / values
        c2 = rng.random(centres)
        emb = rng.random((centres + 1, 5))
        h = rng.random((1, values))

        def state(h: np.ndarray = h, ct: np.ndarray = ct, c2: np.ndarray = c2, emb: np.ndarray = emb) -> None:
            window_states(h, ct, c2, 0.5, emb)

        state()
        out[f'{centres} x {values}'] = statistics.median(timed(state, max(50, repeats // 4))) * 1e6
    own = out['2000 x 900']
    return {'figure': 'window state alone, one row, by history map (centres x stacked values; random values)',
            'unit': 'us', 'median': own, 'floor': floor_us,
            'floor_what': FLOOR_WHAT, 'ratio_to_floor': own / floor_us, 'target': '<= 50 us median (with the look-up)',
            'command': 'python benchmarks/filter_step.py', 'stages_us': out}


if __name__ == '__main__':
    main()
