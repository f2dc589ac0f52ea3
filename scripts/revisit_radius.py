"""The near-revisit rule (``revisit_radius``) against the exact one, with and without sensor noise (no rclpy).

    python scripts/revisit_radius.py --world room --methods ppsr spectral --seeds 0 1 2 --noise 0 4 \
        --out results/evaluation/revisit_radius
    python scripts/revisit_radius.py --world room --layout swapped --methods ppsr ...  # the other room layout
    python scripts/revisit_radius.py --summarise results/evaluation/revisit_radius

For each world, method and training seed: a model at d = ``--dim`` learned from ``--traces`` simulated
traces of 7 steps (uniform random starts and actions, paper V-B; the same sizes as
``reproduce_paper.py``'s models, which learn from recorded bags of that walk), planned by the ``best``
protocol as ``ppsr train`` plans by default (``--state-search`` aside), so that its last stage chooses
the revisit rule, the radius and the exploration on the selection starts (seed 1000 + seed). Then, on
``--episodes`` reported starts of seed ``100 + seed`` (never a selection start), at each sensor noise
of ``--noise``: the chosen policy, and the choice the same selection makes among the exact rules alone
(radius 0: the protocol before the radius), paired start for start (95 % bootstrap interval over the
starts, and over the seeds with the starts resampled within each), with the exact optimum on the first
``--optimum-starts`` starts for the ratio. The selection always runs at the world's default noise (the
room's 0); a noise other than that is what a camera the selection did not see does to the choice.

Writes ``<out>/<world>_<method>_seed<s>.json`` (a finished one is kept: rerunning resumes) and
``<out>/README.md``. Models are not kept.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from paired_cells import interval  # noqa: E402  (this folder: the bootstrap both scripts report)

from ppsr_ros.evaluation import evaluate_agent, optimal_row, simulate_traces  # noqa: E402
from ppsr_ros.protocols import SELECT_SEED, STATE_SEARCHES, BestSettings, plan_best  # noqa: E402
from ppsr_ros.states import StateTracker  # noqa: E402
from ppsr_ros.training import train_model  # noqa: E402
from ppsr_ros.worlds import get_world  # noqa: E402


def _exact_choice(tried: list[dict]) -> dict:
    """The last stage's best row among the exact rules (radius 0), the first of equals as the protocol keeps."""
    last = [t for t in tried if 'revisit' in t and t.get('revisit_radius', 0.0) == 0.0]
    return min(last, key=lambda t: t['mean_steps'])


def study_model(world: str, method: str, seed: int, args: argparse.Namespace,  # noqa: ANN201
                noise: float | None = None):
    """The study's model of a world, method and training seed (deterministic: the same bit for bit every run),
    learned from traces seen at sensor noise ``noise`` (the world's default when None)."""
    traces = simulate_traces(world, args.traces, 7, layout=args.layout, seed=seed, noise=noise)
    return train_model(traces, world=world, method=method, dim=args.dim, seed=seed, layout=args.layout,
                       protocol=None)


def add_study_arguments(parser: argparse.ArgumentParser, state_search: str, out: str) -> None:
    """The options this study shares with ``plan_noise.py``: sizes, starts, the selection, the output folder
    (``results/evaluation/<out>``), ``--summarise``."""
    parser.add_argument('--episodes', type=int, default=10000)
    parser.add_argument('--optimum-starts', type=int, default=1000)
    parser.add_argument('--dim', type=int, default=5)
    parser.add_argument('--traces', type=int, default=5000)
    parser.add_argument('--select-episodes', type=int, default=BestSettings.select_episodes)
    parser.add_argument('--state-search', choices=STATE_SEARCHES, default=state_search)
    parser.add_argument('--out', type=Path, default=ROOT / 'results' / 'evaluation' / out)
    parser.add_argument('--summarise', type=Path, default=None, metavar='FOLDER',
                        help='only rebuild FOLDER/README.md from its cells')


def kept_or_run(path: Path, run: Callable[[], dict]) -> None:
    """Write the cell ``run`` makes to ``path``, unless a finished one is there (rerunning resumes)."""
    if path.exists():
        print(f'{path}: kept', flush=True)
        return
    cell = run()
    path.write_text(json.dumps(cell))
    print(f'{path}: {cell["seconds"]:.0f} s, {cell["state"]} {cell["chosen"]}', flush=True)


def run_cell(world: str, method: str, seed: int, args: argparse.Namespace) -> dict:
    started = time.monotonic()
    model = study_model(world, method, seed, args)
    cfg = BestSettings(state_search=args.state_search, select_episodes=args.select_episodes)
    _, policy, info = plan_best(model, seed=seed, settings=cfg)
    tried = info['selection']['tried']
    exact = _exact_choice(tried)
    exact_policy = policy.with_explore(exact['explore'], exact['revisit'], 0.0)
    w = get_world(world)
    opt, opt_steps = optimal_row(world, layout=args.layout, episodes=args.episodes, seed=100 + seed,
                                 max_steps=w.max_steps, count=args.optimum_starts)
    cell = {'world': world, 'layout': args.layout, 'method': method, 'seed': seed, 'dim': args.dim,
            'traces': args.traces,
            'episodes': args.episodes, 'eval_seed': 100 + seed, 'select_seed': SELECT_SEED + seed,
            'state': info['state'], 'rewards': info['rewards'], 'neighbours': policy.neighbours, 'gamma': policy.gamma,
            'chosen': {'revisit': policy.revisit, 'revisit_radius': policy.revisit_radius, 'explore': policy.explore},
            'exact_choice': {k: exact[k] for k in ('revisit', 'explore', 'mean_steps')},
            'selection_last_stage': [t for t in tried if 'revisit' in t],
            'optimum': {'mean_steps': opt['mean_steps'], 'starts': opt['starts']}, 'runs': []}
    noises = [None] if world == 'pen' else args.noise  # the pen: its taxels' own noise
    for noise in noises:
        for name, pol in (('chosen', policy), ('exact', exact_policy)):
            stats, _ = evaluate_agent('belief', world=world, layout=args.layout, episodes=args.episodes,
                                      seed=100 + seed, max_steps=w.max_steps, policy=pol, noise=noise,
                                      tracker=StateTracker.from_model(model, info['state']))
            n = len(opt_steps)
            cell['runs'].append({'agent': name, 'noise': noise, 'mean_steps': float(stats.steps.mean()),
                                 'success_rate': float(stats.success.mean()),
                                 'ratio_to_optimal': float(stats.steps[:n].mean() / opt_steps.mean()),
                                 'steps': stats.steps.tolist()})
    cell['seconds'] = time.monotonic() - started
    return cell


def summarise(out: Path) -> str:
    cells = [json.loads(p.read_text()) for p in sorted(out.glob('*_seed*.json'))]
    for c in cells:  # the room's other layout is a world of its own in the tables
        c['world'] += f" ({c['layout']})" if c.get('layout', 'paper') != 'paper' else ''
    lines = ['# The near-revisit rule against the exact one', '',
             'Made by `python scripts/revisit_radius.py` (its docstring says how). Each row: one model; '
             '"chosen" is what the `best` protocol chose with the radius on its grid, "exact" what the same '
             'selection chose among the exact rules (radius 0); both on the same reported starts.', '',
             '| world | method | seed | noise | chosen (rule, radius, ε) | exact choice (rule, ε) | chosen: steps / '
             'success / x opt | exact: steps / success / x opt | chosen − exact (95 %) |',
             '| --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    pooled: dict[tuple[str, str, str], list[np.ndarray]] = {}
    for c in cells:
        ch, ex = c['chosen'], c['exact_choice']
        for noise in dict.fromkeys(r['noise'] for r in c['runs']):
            runs = {r['agent']: r for r in c['runs'] if r['noise'] == noise}
            a, b = runs['chosen'], runs['exact']
            diff = np.asarray(a['steps'], float) - np.asarray(b['steps'], float)
            mean, lo, hi = interval([diff])
            label = 'the taxels\' own' if noise is None else f'{noise:g}'
            pooled.setdefault((c['world'], c['method'], label), []).append(diff)
            lines.append(f"| {c['world']} | {c['method']} | {c['seed']} | {label} | {ch['revisit']}, "
                         f"{ch['revisit_radius']:g}, {ch['explore']:g} | {ex['revisit']}, {ex['explore']:g} | "
                         f"{a['mean_steps']:.2f} / {100 * a['success_rate']:.1f} % / {a['ratio_to_optimal']:.2f} | "
                         f"{b['mean_steps']:.2f} / {100 * b['success_rate']:.1f} % / {b['ratio_to_optimal']:.2f} | "
                         f"{mean:+.2f} ({lo:+.2f} .. {hi:+.2f}) |")
    lines += ['', 'Over the seeds (starts resampled within each seed):', '',
              '| world | method | noise | seeds | chosen − exact (95 %) |', '| --- | --- | --- | --- | --- |']
    for (world, method, label), diffs in pooled.items():
        mean, lo, hi = interval(diffs)
        lines.append(f'| {world} | {method} | {label} | {len(diffs)} | {mean:+.2f} ({lo:+.2f} .. {hi:+.2f}) |')
    means: dict[tuple[str, str, str, str], list[dict]] = {}
    for c in cells:
        for r in c['runs']:
            label = 'the taxels\' own' if r['noise'] is None else f"{r['noise']:g}"
            means.setdefault((c['world'], c['method'], label, r['agent']), []).append(r)
    lines += ['', 'Means over the seeds (min..max of the seeds):', '',
              '| world | method | noise | agent | steps | success | x optimum |',
              '| --- | --- | --- | --- | --- | --- | --- |']
    for (world, method, label, agent), runs in means.items():
        def cell(key: str, scale: float = 1.0, unit: str = '', runs: list = runs) -> str:
            v = [scale * r[key] for r in runs]
            return f'{np.mean(v):.2f}{unit} ({min(v):.2f}..{max(v):.2f})'
        lines.append(f"| {world} | {method} | {label} | {agent} | {cell('mean_steps')} | "
                     f"{cell('success_rate', 100.0, ' %')} | {cell('ratio_to_optimal')} |")
    # P-PSR against spectral on the same starts (both evaluated on seed 100 + seed), each as chosen
    steps = {(c['world'], c['method'], c['seed'], r['noise']): np.asarray(r['steps'], float)
             for c in cells for r in c['runs'] if r['agent'] == 'chosen'}
    pairs: dict[tuple[str, object], list[np.ndarray]] = {}
    for (world, method, seed, noise), ppsr in steps.items():
        if method == 'ppsr' and (world, 'spectral', seed, noise) in steps:
            pairs.setdefault((world, noise), []).append(ppsr - steps[(world, 'spectral', seed, noise)])
    if pairs:
        lines += ['', 'P-PSR − spectral, each as chosen, paired over the same starts and seeds:', '',
                  '| world | noise | seeds | P-PSR − spectral (95 %) |', '| --- | --- | --- | --- |']
        for (world, noise), diffs in pairs.items():
            mean, lo, hi = interval(diffs)
            label = 'the taxels\' own' if noise is None else f'{noise:g}'
            lines.append(f'| {world} | {label} | {len(diffs)} | {mean:+.2f} ({lo:+.2f} .. {hi:+.2f}) |')
    return '\n'.join(lines) + '\n'


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--world', choices=['room', 'pen'], default='room')
    parser.add_argument('--layout', choices=['paper', 'swapped'], default='paper', help='room layout (paper)')
    parser.add_argument('--methods', nargs='+', choices=['ppsr', 'spectral'], default=['ppsr', 'spectral'])
    parser.add_argument('--seeds', type=int, nargs='+', default=[0, 1, 2])
    parser.add_argument('--noise', type=float, nargs='+', default=[0.0, 4.0],
                        help='room: pixel noise (uint8 units) of the reported runs (default 0 4)')
    add_study_arguments(parser, BestSettings.state_search, 'revisit_radius')
    args = parser.parse_args()
    if args.summarise is not None:
        (args.summarise / 'README.md').write_text(summarise(args.summarise))
        return 0
    args.out.mkdir(parents=True, exist_ok=True)
    for method in args.methods:
        for seed in args.seeds:
            task = args.world if args.layout == 'paper' else f'{args.world}-{args.layout}'
            path = args.out / f'{task}_{method}_seed{seed}.json'
            kept_or_run(path, lambda method=method, seed=seed: run_cell(args.world, method, seed, args))
    (args.out / 'README.md').write_text(summarise(args.out))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
