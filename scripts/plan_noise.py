"""A plan made for the camera's noise against one made for a clean camera (``BestSettings.noise``; no rclpy).

    python scripts/plan_noise.py --methods ppsr spectral --seeds 0 1 2 --plan-noise 4 \
        --baseline results/evaluation/revisit_radius --out results/evaluation/plan_noise
    python scripts/plan_noise.py --summarise results/evaluation/plan_noise

For each method and training seed: the room model of ``scripts/revisit_radius.py`` (d = ``--dim``,
learned from ``--traces`` simulated traces of 7 steps; learning is deterministic, so it is the same
model bit for bit), planned by the ``best`` protocol with its belief-point walks and its selection
episodes (seed 1000 + seed) seen at pixel noise ``--plan-noise`` (uint8 units), then run on
``--episodes`` reported starts of seed ``100 + seed`` at each noise of ``--noise``. The plan made at
the world's default noise (0) is the baseline: planned here when ``--plan-noise`` names 0, or taken
from the cells of ``--baseline`` (the revisit-radius study's "chosen" runs: the same model, protocol,
starts and noises). The summary pairs each plan noise with the baseline start for start (95 %
bootstrap interval over the starts, and over the seeds with the starts resampled within each).
``--learn-noise SIGMA`` learns the models from traces seen at that noise instead (the case of bags
recorded by a noisy camera); give such a study its own ``--out`` and ``--plan-noise 0`` among its
plans (no baseline folder has models learned so).

Writes ``<out>/room_<method>_seed<s>_plan<noise>.json`` (a finished one is kept: rerunning resumes)
and ``<out>/README.md``. Models are not kept.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from paired_cells import interval  # noqa: E402  (this folder: the bootstrap the studies report)
from revisit_radius import add_study_arguments, kept_or_run, study_model  # noqa: E402  (the same models and options)

from ppsr_ros.evaluation import evaluate_agent, optimal_row  # noqa: E402
from ppsr_ros.protocols import SELECT_SEED, BestSettings, plan_best  # noqa: E402
from ppsr_ros.states import StateTracker  # noqa: E402
from ppsr_ros.worlds import get_world  # noqa: E402

WORLD = 'room'


def run_cell(method: str, seed: int, plan_noise: float, args: argparse.Namespace) -> dict:
    started = time.monotonic()
    model = study_model(WORLD, method, seed, args, noise=args.learn_noise or None)
    cfg = BestSettings(state_search=args.state_search, select_episodes=args.select_episodes, noise=plan_noise)
    _, policy, info = plan_best(model, seed=seed, settings=cfg)
    w = get_world(WORLD)
    opt, opt_steps = optimal_row(WORLD, layout=args.layout, episodes=args.episodes, seed=100 + seed,
                                 max_steps=w.max_steps, count=args.optimum_starts)
    cell = {'world': WORLD, 'layout': args.layout, 'method': method, 'seed': seed, 'dim': args.dim,
            'traces': args.traces, 'learn_noise': args.learn_noise, 'plan_noise': plan_noise,
            'episodes': args.episodes, 'eval_seed': 100 + seed,
            'select_seed': SELECT_SEED + seed, 'state': info['state'], 'rewards': info['rewards'],
            'neighbours': policy.neighbours, 'gamma': policy.gamma,
            'chosen': {'revisit': policy.revisit, 'revisit_radius': policy.revisit_radius, 'explore': policy.explore},
            'selection': info['selection']['tried'],
            'optimum': {'mean_steps': opt['mean_steps'], 'starts': opt['starts']}, 'runs': []}
    for noise in args.noise:
        stats, _ = evaluate_agent('belief', world=WORLD, layout=args.layout, episodes=args.episodes,
                                  seed=100 + seed, max_steps=w.max_steps, policy=policy, noise=noise,
                                  tracker=StateTracker.from_model(model, info['state']))
        cell['runs'].append({'noise': noise, 'mean_steps': float(stats.steps.mean()),
                             'success_rate': float(stats.success.mean()),
                             'ratio_to_optimal': float(stats.steps[:len(opt_steps)].mean() / opt_steps.mean()),
                             'steps': stats.steps.tolist()})
    cell['seconds'] = time.monotonic() - started
    return cell


def baseline_cell(radius_cell: dict, source: Path) -> dict:
    """A plan-noise-0 cell from a revisit-radius cell (its ``chosen`` runs: the protocol at the default noise)."""
    keep = ('world', 'layout', 'method', 'seed', 'dim', 'traces', 'episodes', 'eval_seed', 'select_seed', 'state',
            'rewards', 'neighbours', 'gamma', 'chosen', 'optimum')
    cell = {k: radius_cell[k] for k in keep if k in radius_cell}
    here = source.resolve()
    cell.update(plan_noise=0.0, source=str(here.relative_to(ROOT) if here.is_relative_to(ROOT) else source),
                runs=[{k: v for k, v in r.items() if k != 'agent'}
                      for r in radius_cell['runs'] if r['agent'] == 'chosen'])
    return cell


def _method(cell: dict) -> str:
    """A cell's method as the summary names it: with the noise its model was learned at, where not 0."""
    learned = cell.get('learn_noise') or 0.0
    return cell['method'] if learned == 0.0 else f"{cell['method']} (learned at {learned:g})"


def summarise(out: Path) -> str:
    cells = [json.loads(p.read_text()) for p in sorted(out.glob('*_plan*.json'))]
    lines = ['# A plan made for the camera\'s noise', '',
             'Made by `python scripts/plan_noise.py` (its docstring says how). Each row: one model planned by '
             '`best` with its belief-point walks and selection episodes at the plan noise, run on the same '
             'reported starts at the run noise; the plan at noise 0 is the baseline each other plan is paired with.',
             '', '| method | seed | plan noise | chosen (state, rewards, k, γ, rule, radius, ε) | run noise | steps | '
             'success | x optimum | − plan at 0 (95 %) |', '| --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    base = {(_method(c), c['seed'], r['noise']): np.asarray(r['steps'], float)
            for c in cells if c['plan_noise'] == 0.0 for r in c['runs']}
    pooled: dict[tuple[str, float, float], list[np.ndarray]] = {}
    for c in sorted(cells, key=lambda c: (_method(c), c['seed'], c['plan_noise'])):
        ch = c['chosen']
        chosen = (f"{c['state']}, {c['rewards']}, {c['neighbours']}, {c['gamma']:g}, {ch['revisit']}, "
                  f"{ch['revisit_radius']:g}, {ch['explore']:g}")
        for r in c['runs']:
            ref = base.get((_method(c), c['seed'], r['noise']))
            diff = ''
            if c['plan_noise'] != 0.0 and ref is not None:
                d = np.asarray(r['steps'], float) - ref
                pooled.setdefault((_method(c), c['plan_noise'], r['noise']), []).append(d)
                mean, lo, hi = interval([d])
                diff = f'{mean:+.2f} ({lo:+.2f} .. {hi:+.2f})'
            lines.append(f"| {_method(c)} | {c['seed']} | {c['plan_noise']:g} | {chosen} | {r['noise']:g} | "
                         f"{r['mean_steps']:.2f} | {100 * r['success_rate']:.1f} % | {r['ratio_to_optimal']:.2f} | "
                         f'{diff} |')
    if pooled:
        lines += ['', 'Over the seeds (starts resampled within each seed):', '',
                  '| method | plan noise | run noise | seeds | − plan at 0 (95 %) |', '| --- | --- | --- | --- | --- |']
        for (method, plan_noise, noise), diffs in sorted(pooled.items()):
            mean, lo, hi = interval(diffs)
            lines.append(f'| {method} | {plan_noise:g} | {noise:g} | {len(diffs)} | '
                         f'{mean:+.2f} ({lo:+.2f} .. {hi:+.2f}) |')
    return '\n'.join(lines) + '\n'


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--layout', choices=['paper', 'swapped'], default='paper', help='room layout (paper)')
    parser.add_argument('--methods', nargs='+', choices=['ppsr', 'spectral'], default=['ppsr', 'spectral'])
    parser.add_argument('--seeds', type=int, nargs='+', default=[0, 1, 2])
    parser.add_argument('--plan-noise', type=float, nargs='+', default=[4.0],
                        help='pixel noise (uint8 units) the plans are made for (default 4)')
    parser.add_argument('--noise', type=float, nargs='+', default=[0.0, 4.0],
                        help='pixel noise of the reported runs (default 0 4)')
    parser.add_argument('--learn-noise', type=float, default=0.0,
                        help='pixel noise (uint8 units) of the traces the models are learned from (default 0)')
    parser.add_argument('--baseline', type=Path, default=None, metavar='FOLDER',
                        help="the plans at noise 0: this folder's revisit-radius cells (same sizes and seeds)")
    add_study_arguments(parser, 'screen', 'plan_noise')  # the state search of the revisit-radius study's cells
    args = parser.parse_args()
    if not args.learn_noise >= 0.0:
        parser.error(f'--learn-noise {args.learn_noise:g}: a noise is a number >= 0')
    if args.learn_noise and args.baseline is not None:
        parser.error("--baseline: its cells' models were learned at noise 0; with --learn-noise make the plan at 0 "
                     'here (--plan-noise 0 ...)')
    if args.summarise is not None:
        (args.summarise / 'README.md').write_text(summarise(args.summarise))
        return 0
    args.out.mkdir(parents=True, exist_ok=True)
    task = WORLD if args.layout == 'paper' else f'{WORLD}-{args.layout}'
    for method in args.methods:
        for seed in args.seeds:
            if args.baseline is not None:
                source = args.baseline / f'{task}_{method}_seed{seed}.json'
                path = args.out / f'{task}_{method}_seed{seed}_plan0.json'
                if source.exists() and not path.exists():
                    path.write_text(json.dumps(baseline_cell(json.loads(source.read_text()), source)))
            for plan_noise in args.plan_noise:
                kept_or_run(args.out / f'{task}_{method}_seed{seed}_plan{plan_noise:g}.json',
                            lambda method=method, seed=seed, noise=plan_noise: run_cell(method, seed, noise, args))
    (args.out / 'README.md').write_text(summarise(args.out))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
