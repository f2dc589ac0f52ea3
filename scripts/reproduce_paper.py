"""Closed-loop results for both planning protocols, several training seeds, beside the optimum.

    python scripts/reproduce_paper.py --bag paper=BAG [--bag swapped=BAG] [--bag pen=BAG]
                                      [--seeds 0 1 2] [--episodes 10000] [--protocols paper best]
    python scripts/reproduce_paper.py --summarise [FOLDER]  # only rebuild FOLDER/README.md (results/evaluation)
    python scripts/reproduce_paper.py ... --scheduler local:2   # the cells as tasks on a Dask cluster
    python scripts/reproduce_paper.py ... --methods ppsr --history-components 56 --out DIR  # a variant's cells

For each task (room layout, or ``pen``) and training seed: one spectral and one P-PSR model at
d = ``--dim`` (m = 20, 5000 training traces of 7 steps, the paper's feature sizes), each planned
under every protocol of ``--protocols`` (``paper``: the paper's planner; ``best``: this project's,
every setting chosen on selection starts; ``ppsr_ros.protocols``); then the closed loop on
``--episodes`` random starts of seed ``100 + seed`` with the optimum (on the first
``--optimum-starts`` of them), the random agent and the true-pose oracle of each protocol beside;
and the belief quality of every state kind: position and heading R^2 of a 10-NN regression from the
state, against the same from the raw last 3 observations. Writes
``results/evaluation/<task>_seed<s>.json`` (a finished one is kept: rerunning resumes it, if it was made
with the same settings; otherwise the script stops first, naming the setting) and
``results/evaluation/README.md``. Models go to ``<out>/models/`` (not committed).
"""

from __future__ import annotations

import argparse
import copy
import json
import re
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from paired_cells import interval  # noqa: E402  (this folder: the bootstrap both scripts report)

from ppsr_ros.evaluation import run_evaluation, simulate_traces  # noqa: E402
from ppsr_ros.model import PsrModel, load_model  # noqa: E402
from ppsr_ros.planning import REVISITS, revisit_label  # noqa: E402
from ppsr_ros.protocols import RECORD_BEFORE, STATE_SEARCHES, BestSettings  # noqa: E402
from ppsr_ros.states import STATE_KINDS, StateTracker  # noqa: E402
from ppsr_ros.traces import load_episodes, make_traces  # noqa: E402
from ppsr_ros.training import history_components_for, plan_model, subsample, train_model  # noqa: E402
from ppsr_ros.worlds import get_world  # noqa: E402

OUT = ROOT / 'results' / 'evaluation'
#: the tasks of the reproduction: name -> (world, layout)
TASKS = {'paper': ('room', 'paper'), 'swapped': ('room', 'swapped'), 'pen': ('pen', 'paper')}


def r2(pred: np.ndarray, true: np.ndarray) -> float:
    return float(1.0 - ((pred - true) ** 2).sum() / ((true - true.mean(0)) ** 2).sum())


def belief_quality(model: PsrModel, layout: str, seed: int) -> dict[str, dict[str, float | None]]:
    """R^2 of 10-NN pose regression from each state kind, and from the raw last 3 observations, after 10 steps."""
    world = model.meta['world']
    train, test = (simulate_traces(world, 3000, 10, layout=layout, seed=seed + s) for s in (500, 600))

    def states(kind: str):  # noqa: ANN202
        def run(traces):  # noqa: ANN001, ANN202
            tracker = StateTracker.from_model(model, kind)
            tracker.start(traces.observations[:, 0])
            for t in range(traces.actions.shape[1]):
                tracker.step(traces.actions[:, t], traces.observations[:, t + 1])
            return tracker.states()
        return run

    feats = {kind: states(kind) for kind in STATE_KINDS}
    feats['last_3_observations'] = lambda traces: traces.observations[:, -3:].reshape(len(traces), -1)
    out: dict[str, dict[str, float | None]] = {}
    for name, feat in feats.items():
        x_tr, x_te = feat(train), feat(test)
        sd = x_tr.std(0) + 1e-12
        _, nn = cKDTree(x_tr / sd).query(x_te / sd, k=10)
        s_tr, s_te = train.states[:, -1], test.states[:, -1]
        heading = get_world(world).heading_index  # the state's angle on the circle, if it has one
        position = [i for i in range(s_tr.shape[1]) if i != heading]
        out[name] = {'position_r2': r2(s_tr[nn][:, :, position].mean(1), s_te[:, position]), 'heading_r2': None}
        if heading is not None:
            head_tr = np.stack([np.cos(s_tr[:, heading]), np.sin(s_tr[:, heading])], 1)
            head_te = np.stack([np.cos(s_te[:, heading]), np.sin(s_te[:, heading])], 1)
            out[name]['heading_r2'] = r2(head_tr[nn].mean(1), head_te)
    return out


def _same_plan(model: PsrModel, proto: str, best: BestSettings, learned: PsrModel) -> bool:
    """Whether a kept planned model was planned from ``learned`` with this run's protocol and budget."""
    p = model.meta.get('policy') or {}
    if p.get('protocol') != proto or model.meta['settings'] != learned.meta['settings'] \
            or not np.array_equal(model.arrays['operators'], learned.arrays['operators']):
        return False
    if proto == 'paper':
        return True
    return _plan_record(p, p.get('selection')) == _plan_wanted(best)


def _plan_record(policy: dict, selection: dict | None) -> dict | None:
    """What decides a ``best`` plan's selection, as its record names it (None: an older record without settings)."""
    sel = selection or {}
    settings = sel.get('settings')
    if settings is None:
        return None
    return {'plan_traces': policy.get('plan_traces'), 'select_episodes': sel.get('episodes'),
            'screen': sel.get('screen'), 'settings': _searched({**RECORD_BEFORE, **settings})}


def _plan_wanted(best: BestSettings) -> dict:
    """:func:`_plan_record` of a plan this run would make."""
    return {'plan_traces': best.traces, 'select_episodes': best.select_episodes, 'screen': best.screen,
            'settings': _searched(best.record())}


def _searched(record: dict) -> dict:
    """A selection's settings as far as they decide what it measures: without the memory (``revisits`` of
    ``same`` alone) its radii are never run."""
    if record.get('revisits') == ['same']:
        return {k: v for k, v in record.items() if k not in ('revisit_radii', 'max_revisit_radius')}
    return record


def _best_settings(args: argparse.Namespace) -> BestSettings:
    """The ``best`` protocol's settings of this run."""
    return BestSettings(traces=args.plan_traces, select_episodes=args.select_episodes, state_search=args.state_search,
                        revisits=tuple(args.revisits), revisit_radii=tuple(args.revisit_radii))


def cell_record(result: dict) -> dict:
    """What decides a cell's figures, as its JSON records it (a cell made before the projection, on all values:
    ``history_components`` 0; one made before ``dim`` was kept: the d of its agents' names, ``ppsr d=5 best``)."""
    out = {k: result[k] for k in ('bag', 'episodes', 'optimum_starts', 'max_steps', 'seed', 'dim') if k in result}
    named = {int(m.group(1)) for a in result.get('agents', []) if (m := re.search(r' d=(\d+) ', a.get('name', '')))}
    if 'dim' not in out and len(named) == 1:
        out['dim'] = named.pop()
    out['history_components'] = result.get('history_components', 0)
    policies, selections = result.get('policies', {}), result.get('selection', {})
    out['models'] = {name: _plan_record(p, selections.get(name)) if p.get('protocol') == 'best' else 'paper'
                     for name, p in policies.items()}
    return out


def cell_wanted(task: str, bag: str, seed: int, args: argparse.Namespace) -> dict:
    """:func:`cell_record` of the cell this run would make for ``task`` from ``bag`` (as given) and ``seed``."""
    world = TASKS[task][0]
    plan = _plan_wanted(_best_settings(args))
    return {'bag': bag, 'episodes': args.episodes, 'optimum_starts': min(args.optimum_starts, args.episodes),
            'max_steps': args.max_steps or get_world(world).max_steps, 'seed': 100 + seed, 'dim': args.dim,
            'history_components': history_components_for(world, args.history_components),
            'models': {f'{m}_{p}_seed{seed}': plan if p == 'best' else 'paper'
                       for m in args.methods for p in args.protocols}}


def kept_cell_differs(result: dict, wanted: dict) -> str | None:
    """Which setting a kept cell was made with that this run asks otherwise, said in one line; None: the same."""
    kept = cell_record(result)
    for key, want in wanted.items():
        if key not in kept:  # not recorded when the cell was made
            continue
        have = kept[key]
        if key != 'models':
            if have != want:
                return f'{key} {have} (this run: {want})'
            continue
        if sorted(have) != sorted(want):
            return f'models {", ".join(sorted(have))} (this run: {", ".join(sorted(want))})'
        for name, plan in want.items():
            if have[name] != plan:
                old = have[name] or {}
                if not old:
                    return f'{name} planned before its selection settings were recorded'
                have_s, want_s = old['settings'], plan['settings']
                diff = [f'{k} {old[k]} (this run: {plan[k]})' for k in ('plan_traces', 'select_episodes', 'screen')
                        if old[k] != plan[k]]
                diff += [f'{k} {have_s.get(k, "not searched")} (this run: {want_s.get(k, "not searched")})'
                         for k in sorted(set(have_s) | set(want_s)) if have_s.get(k) != want_s.get(k)]
                return f'{name} planned with {"; ".join(diff)}'
    return None


def run_cell(task: str, bag: str, seed: int, args: argparse.Namespace, out_dir: Path) -> dict:
    world, layout = TASKS[task]
    episodes, loaded = load_episodes([Path(bag)], world, min_steps=7)
    traces = subsample(make_traces(episodes, 7), 5000, seed)
    components = history_components_for(world, args.history_components)
    models = []
    for method in args.methods:
        t = time.monotonic()
        kept = out_dir / 'models' / f'{task}_{method}_learned_seed{seed}.npz'
        # a kept model is reused only when it was learned with the projection asked for
        learned = load_model(kept) if args.reuse_models and kept.exists() else None
        if learned is not None and learned.meta['settings'].get('history_components', 0) == components:
            print(f'[{task} seed {seed}] reused the learned {method} model {kept}', flush=True)
        else:
            learned = train_model(traces, world=world, method=method, dim=args.dim, seed=seed, layout=layout,
                                  history_components=components, protocol=None, sources=[{'bag': bag}],
                                  training={'episodes': loaded.episodes, 'steps': loaded.steps})
            learned.save(kept, overwrite=True)
            print(f'[{task} seed {seed}] learned {method} d={args.dim} in {time.monotonic() - t:.1f} s', flush=True)
        for proto in args.protocols:
            t = time.monotonic()
            best = _best_settings(args)
            name = f'{method}_{proto}_seed{seed}'
            planned = out_dir / 'models' / f'{task}_{name}.npz'
            if args.reuse_models and planned.exists() and _same_plan(load_model(planned), proto, best, learned):
                model = load_model(planned)
                how = 'reused'
            else:
                model = plan_model(copy.deepcopy(learned), traces, protocol=proto, seed=seed, best=best)
                model.save(planned, overwrite=True)
                how = 'planned'
            p = model.meta['policy']
            print(f'[{task} seed {seed}] {how} {method} {proto} in {time.monotonic() - t:.1f} s: state {p["state"]}, '
                  f'rewards {p["rewards"]}, k {p["neighbours"]}, gamma {p["gamma"]}', flush=True)
            models.append((name, model))
    cap = args.max_steps or get_world(world).max_steps
    result = run_evaluation(models, episodes=args.episodes, seed=100 + seed, max_steps=cap, layout=layout,
                            optimum_starts=args.optimum_starts, keep_steps=True,
                            report=lambda r: print(f'  {r["name"]:44s} mean {r["mean_steps"]:6.1f} success '
                                                   f'{r["success_rate"]:.1%} x opt {r["ratio_to_optimal"]:.2f}',
                                                   flush=True))
    result.update(task=task, bag=bag, commit=_commit(), history_components=components, dim=args.dim)
    result['belief_quality'] = {name: belief_quality(m, layout, seed) for name, m in models if '_best_' in name}
    result['policies'] = {name: {k: v for k, v in m.meta['policy'].items() if k != 'selection'}
                          for name, m in models}
    result['selection'] = {name: m.meta['policy'].get('selection') for name, m in models}
    return result


def make_parser() -> argparse.ArgumentParser:
    """The command line (its defaults are the run the README reports)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--bag', action='append', required=True, help='TASK=BAG (TASK: paper, swapped or pen)')
    parser.add_argument('--seeds', type=int, nargs='+', default=[0, 1, 2])
    parser.add_argument('--episodes', type=int, default=10000)
    parser.add_argument('--optimum-starts', type=int, default=1000, help='starts the optimum is searched on (1000)')
    parser.add_argument('--max-steps', type=int, default=0, help="step cap (default: the world's: room 100, pen 30)")
    parser.add_argument('--dim', type=int, default=5)
    parser.add_argument('--plan-traces', type=int, default=BestSettings.traces,
                        help=f'best: simulated walks for the points ({BestSettings.traces})')
    parser.add_argument('--select-episodes', type=int, default=BestSettings.select_episodes,
                        help=f'best: selection starts ({BestSettings.select_episodes})')
    parser.add_argument('--state-search', choices=STATE_SEARCHES, default=BestSettings.state_search,
                        help="best: the state kind chosen on the screen, or after each state's k x gamma grid "
                             f'({BestSettings.state_search})')
    parser.add_argument('--revisits', nargs='+', choices=REVISITS, default=list(BestSettings.revisits),
                        help='best: what a step may do at a state its episode has been in, chosen with the explore '
                             f'({" ".join(BestSettings.revisits)}; "same" alone: no memory, as before 2026-12-20)')
    parser.add_argument('--revisit-radii', type=float, nargs='+', default=list(BestSettings.revisit_radii),
                        help='best: with revisit next, how near a visited state counts as this one, chosen with the '
                             f'rule ({" ".join(f"{r:g}" for r in BestSettings.revisit_radii)}; 0 alone: bit for bit, '
                             'as before 2026-12-22)')
    parser.add_argument('--reuse-models', action='store_true',
                        help='load the models kept in <out>/models/ (learned; planned with the same protocol and '
                             'budget) instead of making them again')
    parser.add_argument('--protocols', nargs='+', default=['paper', 'best'], choices=['paper', 'best'])
    parser.add_argument('--methods', nargs='+', default=['spectral', 'ppsr'], choices=['spectral', 'ppsr'])
    parser.add_argument('--history-components', type=int, default=None, metavar='R',
                        help='project each history observation on R principal axes (ppsr train '
                             '--history-components; default: the world\'s, room 56 / pen 0; 0: none)')
    parser.add_argument('--out', default=str(OUT), help='results folder (default results/evaluation)')
    parser.add_argument('--scheduler', default=None, help='run the cells as Dask tasks: a scheduler address or '
                        'local:N (the cells are independent; each writes its own file)')
    return parser


def main() -> None:
    args = make_parser().parse_args()
    out_dir = Path(args.out)
    (out_dir / 'models').mkdir(parents=True, exist_ok=True)
    todo = []
    for spec in args.bag:
        task, bag = spec.split('=', 1)
        for seed in args.seeds:
            out = out_dir / f'{task}_seed{seed}.json'
            if out.exists():
                # a kept cell is this run's only when it was made with the same settings (else it would be
                # reported as this run's): checked for every cell before any runs
                try:
                    differs = kept_cell_differs(json.loads(out.read_text()), cell_wanted(task, bag, seed, args))
                except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
                    raise SystemExit(f'reproduce_paper: {out}: not a cell this script wrote ({e})') from None
                if differs:
                    raise SystemExit(f'reproduce_paper: {out} was made with {differs}: give another --out, or '
                                     'delete the file to make the cell again')
                print(f'[{task} seed {seed}] done already: {out}', flush=True)
            else:
                todo.append((task, bag, seed))
    started = time.monotonic()
    if not args.scheduler:
        for task, bag, seed in todo:
            print(run_and_write(task, bag, seed, args, out_dir), flush=True)
            summarise(out_dir)
    else:
        # each cell (task, seed: train, plan, evaluate) is a task; a finished cell is on disk, so a rerun resumes
        from distributed import as_completed

        from ppsr_ros.cluster import DaskRunner

        with DaskRunner(args.scheduler, dashboard=True) as runner:
            print(f'scheduler {args.scheduler}: {runner.workers} worker(s), {len(todo)} cell(s); dashboard '
                  f'{runner.dashboard or "not served (pip install bokeh to have one)"}', flush=True)
            futures = [runner.client.submit(run_and_write, task, bag, seed, args, out_dir, pure=False)
                       for task, bag, seed in todo]
            for future in as_completed(futures):
                print(future.result(), flush=True)
                summarise(out_dir)
    print(f'{len(todo)} cell(s) in {time.monotonic() - started:.1f} s'
          + (f' on {args.scheduler}' if args.scheduler else ''), flush=True)


def _commit() -> str:
    """The commit the code ran at (``-dirty`` when the tracked files differed from it), or ``unknown``."""
    import subprocess

    try:
        head = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=ROOT, capture_output=True, text=True,
                              timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(['git', 'diff', '--quiet', 'HEAD', '--', 'ppsr_ros', 'sim_nodes', 'scripts'],
                               cwd=ROOT, timeout=10).returncode != 0
    except (OSError, subprocess.SubprocessError):
        return 'unknown'
    return head + ('-dirty' if dirty else '')


def run_and_write(task: str, bag: str, seed: int, args: argparse.Namespace, out_dir: Path) -> str:
    """One cell, written whole to ``<out>/<task>_seed<seed>.json`` (a task on a cluster)."""
    out = out_dir / f'{task}_seed{seed}.json'
    result = run_cell(task, bag, seed, args, out_dir)
    part = out.with_suffix('.json.partial')
    part.write_text(json.dumps(result) + '\n')
    part.replace(out)
    return f'[{task} seed {seed}] wrote {out}'


def cell(v: list[float], pct: bool = False) -> str:
    """``mean (min..max)`` of per-seed values."""
    def f(x: float) -> str:
        return f'{100 * x:.1f} %' if pct else f'{x:.2f}' if abs(x) < 10 else f'{x:.1f}'

    return f'{f(float(np.mean(v)))} ({f(min(v))}..{f(max(v))})' if len(v) > 1 else f(v[0])


def summarise(folder: Path = OUT) -> None:
    """``results/evaluation/README.md``: mean and spread over the training seeds."""
    by_task: dict[str, list[dict]] = {}
    for f in sorted(folder.glob('*_seed*.json')):
        r = json.loads(f.read_text())
        by_task.setdefault(r['task'], []).append(r)
    lines = ['# Closed-loop results: the paper protocol and this project\'s', '',
             'Made by `python scripts/reproduce_paper.py` (see its docstring). Each cell: mean over the training',
             'seeds of the per-seed value, with the spread (min..max). Steps are capped at the step limit (a failure',
             'counts the cap). "x optimum": mean steps over the first starts divided by the optimum\'s mean on the',
             'same starts; the optimum row is the exact fewest steps (`ppsr_ros/optimal.py`), with the share of starts',
             'where the search proved it and the mean of what it proved elsewhere. `best` settings are chosen on',
             'selection starts, never on the reported ones. What the numbers say: [NOTES.md](NOTES.md).', '']
    for task, runs in sorted(by_task.items()):
        r0 = runs[0]
        world, layout = TASKS.get(task, (task, 'paper'))
        title = world.capitalize() + (f', {layout} layout' if len(get_world(world).layouts) > 1 else '')
        lines += [f'## {title} — {r0["episodes"]} starts, cap {r0["max_steps"]} steps, {len(runs)} training seed(s) '
                  f'({", ".join(str(r["seed"] - 100) for r in runs)})', '',
                  _made_by(runs), '',
                  '| agent | protocol | state, rewards, k, gamma, explore | mean steps | success | x optimum |',
                  '| --- | --- | --- | --- | --- | --- |']
        for i, a in enumerate(r0['agents']):
            vals = {m: [r['agents'][i][m] for r in runs] for m in ('mean_steps', 'success_rate', 'ratio_to_optimal')}
            settings = ''
            if a['method'] in ('ppsr', 'spectral'):
                settings = ', '.join(str(x) for x in dict.fromkeys(  # distinct, in the order of the seeds
                    (r['agents'][i]['state'], r['agents'][i]['rewards'], r['agents'][i]['neighbours'],
                     r['agents'][i]['gamma'], r['agents'][i].get('explore', 0.0)) + _memory(r['agents'][i])
                    for r in runs))
            elif a['method'] == 'oracle':
                settings = ', '.join(str(x) for x in dict.fromkeys(
                    (r['agents'][i]['rewards'], r['agents'][i]['neighbours'], r['agents'][i]['gamma'],
                     r['agents'][i].get('explore', 0.0)) + _memory(r['agents'][i]) for r in runs))
            name = a['name'].split(' (')[0] if a['method'] not in ('oracle', 'optimal') else a['name']
            if a['method'] == 'optimal':
                low = np.mean([r['agents'][i]['lower_bound_mean_steps'] for r in runs])
                exact = np.mean([r['agents'][i].get('exact_share', float('nan')) for r in runs])
                name += f' on {a["starts"]} starts; exact on {100 * exact:.1f} %, proven ≥ {low:.2f}'
            lines.append(f'| {name} | {a.get("protocol", "")} | {settings} | {cell(vals["mean_steps"])} | '
                         f'{cell(vals["success_rate"], True)} | {cell(vals["ratio_to_optimal"])} |')
        components = {r.get('history_components', 0) for r in runs}
        if components != {0}:
            lines += ['', 'History observations projected on '
                      + ' / '.join(str(c) for c in sorted(components)) + ' principal axes (`--history-components`).']
        paired = []
        for proto in ('paper', 'best'):
            have = [{x.get('model') for x in r['agents']} for r in runs]
            if not all({f'ppsr_{proto}_seed{r["seed"] - 100}', f'spectral_{proto}_seed{r["seed"] - 100}'} <= h
                       for r, h in zip(runs, have, strict=True)):  # both methods, every seed (--methods may omit one)
                continue
            d = paired_all(runs, proto)
            paired.append(f'| {proto} | {d[0]:+.2f} | {d[1]:+.2f} .. {d[2]:+.2f} |')
        if paired:
            lines += ['', 'P-PSR against spectral, paired over the same starts and seeds (mean difference of steps, '
                      'negative: P-PSR needs fewer; 95 % bootstrap interval):', '',
                      '| protocol | P-PSR - spectral steps | 95 % interval |', '| --- | --- | --- |', *paired]
        lines += ['', 'Belief quality (10-NN R² of the pose after 10 steps of held-out simulated walks; '
                  'mean over seeds):', '',
                  '| model | state | ' + ('angle R² | — |' if world == 'pen' else 'position R² | heading R² |'),
                  '| --- | --- | --- | --- |']
        for name in r0['belief_quality']:
            method = name.split('_')[0]
            for kind in r0['belief_quality'][name]:
                pos = np.mean([list(r['belief_quality'].values())[list(r0['belief_quality']).index(name)][kind]
                               ['position_r2'] for r in runs])
                hd = [list(r['belief_quality'].values())[list(r0['belief_quality']).index(name)][kind]['heading_r2']
                      for r in runs]
                hd_s = '—' if hd[0] is None else f'{np.mean(hd):.2f}'
                lines.append(f'| {method} | {kind} | {pos:.2f} | {hd_s} |')
        lines.append('')
    from ppsr_ros.figures import bars

    for task, runs in sorted(by_task.items()):  # one figure per task: each agent's means over the seeds
        r0 = runs[0]
        agents = [{'name': a['name'].split(' (')[0] if a['method'] in ('ppsr', 'spectral') else a['name'],
                   'method': a['method'],
                   **{m: float(np.mean([r['agents'][i][m] for r in runs]))
                      for m in ('mean_steps', 'success_rate', 'ratio_to_optimal')}}
                  for i, a in enumerate(r0['agents'])]
        figure = bars({'agents': agents, 'world': r0['world'], 'layout': r0['layout'],
                       'episodes': r0['episodes'], 'max_steps': r0['max_steps']}, folder)
        lines += [f'![{task}]({figure.name})', '']
    (folder / 'README.md').write_text('\n'.join(lines) + '\n')
    print(f'wrote {folder / "README.md"}')


def _memory(agent: dict) -> tuple[str, ...]:
    """``('revisit next',)`` (``'revisit next within R'``) for an agent that remembers its states, else nothing
    (the cells before it had none)."""
    return (f'revisit {revisit_label(agent)}',) if agent.get('revisit', 'same') != 'same' else ()


def _made_by(runs: list[dict]) -> str:
    """Which code made a task's cells (older cells carry no commit: they predate exploration, greedy agents)."""
    commits = [r.get('commit') for r in runs]
    if not any(commits):
        return 'Made before the exploration setting existed: every agent greedy (explore 0).'
    return 'Made at commit ' + ', '.join(f'{c or "unknown"} (seed {r["seed"] - 100})' for c, r in zip(commits, runs,
                                                                                                   strict=True)) + '.'


def paired_all(runs: list[dict], proto: str, n_boot: int = 2000) -> tuple[float, float, float]:
    """Mean of ``steps(P-PSR) - steps(spectral)`` over the same starts and seeds of one protocol, and a
    95 % bootstrap interval (starts resampled within each seed)."""
    diffs = []
    for r in runs:
        s = r['seed'] - 100
        rows = {x.get('model'): x for x in r['agents']}
        diffs.append(np.asarray(rows[f'ppsr_{proto}_seed{s}']['steps'], float)
                     - np.asarray(rows[f'spectral_{proto}_seed{s}']['steps'], float))
    return interval(diffs, n_boot)


if __name__ == '__main__':
    if len(sys.argv) > 1 and sys.argv[1] == '--summarise':
        summarise(Path(sys.argv[2]) if len(sys.argv) > 2 else OUT)
    else:
        main()
