"""How much a `best` cell depends on the noise of its ε choice: ε chosen again on more selection starts (no rclpy).

    python scripts/explore_selection.py CELLS MODELS [--tasks paper swapped] [--seeds 0 1 2]
        [--methods ppsr spectral] [--select-episodes 2000] [--revisits same [next]] [--revisit-radii R ...]
        [--out FILE.json] [--cells-out DIR]
    python scripts/explore_selection.py CELLS MODELS --pool RECORDS.json [RECORDS.json ...] [--out FILE.json]

The `best` protocol chooses its exploration probability ε last, on the same 500 selection starts
(seed 1000 + training seed) as the rest, and ε needs no new plan (it only changes how the policy
acts). This script takes each `best` model of a folder of cells (``CELLS/<task>_seed<s>.json``, as
``scripts/reproduce_paper.py`` writes them; the models in ``MODELS/<task>_<method>_best_seed<s>.npz``),
searches the same ε grid again (the cell's own, grown past its last value as the protocol grows it)
on ``--select-episodes`` starts of the same selection seed, never on a reported start, and where the
choice changes, evaluates the new ε on the cell's reported starts: its mean steps, success and ratio
to the optimum beside the cell's, and the paired difference over the same starts with a 95 %
bootstrap interval (then pooled over the seeds, starts resampled within each seed). The cells
themselves are not changed. Prints one line per model and a Markdown table; ``--out`` writes the
records as JSON.

``--revisits same next`` crosses the grid with the revisit rules, as the ``best`` protocol's last stage
does since 2026-12-20 (:mod:`ppsr_ros.planning`: at a state its episode has been in, the best allowed
action not yet taken there), and ``next`` with the revisit radii of the cell's own selection (0 alone
where it predates them, as the cells of ``results/evaluation/screen_no_memory/`` do; ``--revisit-radii``
to give others): the protocol's own last stage (:func:`ppsr_ros.protocols.last_stage`), which with
``--select-episodes 500`` is the cell's own selection again (``results/evaluation/revisit/``).

``--pool`` selects nothing: it takes the records that runs made one model at a time wrote (``--out``), runs
each changed choice again on its cell's reported starts (refused unless it gives the record's figures) and
pools the paired differences over the seeds of each task and method, as one run over those seeds would.
"""

from __future__ import annotations

import argparse
import functools
import itertools
import json
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from exploration_effect import paired  # noqa: E402
from paired_cells import interval, read_cell  # noqa: E402
from reproduce_paper import _commit  # noqa: E402

from ppsr_ros.errors import ModelError  # noqa: E402
from ppsr_ros.evaluation import evaluate_agent  # noqa: E402
from ppsr_ros.model import load_model  # noqa: E402
from ppsr_ros.planning import REVISITS  # noqa: E402
from ppsr_ros.protocols import SELECT_SEED, BestSettings, last_stage  # noqa: E402
from ppsr_ros.worlds import get_world  # noqa: E402


def _cell(cells: Path, task: str, seed: int) -> dict:
    return read_cell(cells / f'{task}_seed{seed}.json', 'explore_selection')


def reselect(cell: dict, model_path: Path, method: str, seed: int, select_episodes: int,
             revisits: tuple[str, ...] = ('same',), check_own: bool = False,
             radii: tuple[float, ...] | None = None) -> dict:
    """One model's ε (and revisit rule and radius) chosen again, and (when it changes) the new choice on the
    cell's reported starts. ``radii``: the revisit radii crossed with ``next`` (None: the cell's own; 0 alone
    where its selection predates them)."""
    name = f'{method}_best_seed{seed}'
    model, row, optimum = _cells_model(cell, model_path, name, seed)
    policy = model.policy()
    try:  # the cell's own selection (its ε grid, growth and caps), with this study's revisit rules and radii
        own = BestSettings.from_record(cell['policies'][name], cell['selection'][name])
    except (KeyError, TypeError, ValueError) as exc:
        raise SystemExit(f'explore_selection: the {cell["task"]} cell of seed {seed}, {name}: {exc}') from None
    cfg = replace(own, revisits=tuple(revisits), revisit_radii=own.revisit_radii if radii is None else tuple(radii))
    place = dict(world=cell['world'], layout=cell['layout'], max_steps=cell['max_steps'])

    def acting(c: dict):  # noqa: ANN202
        return policy.with_explore(c['explore'], c['revisit'], c['revisit_radius'])

    def run(c: dict) -> float:
        stats, _ = evaluate_agent('belief', policy=acting(c), tracker=model.make_tracker(),
                                  episodes=select_episodes, seed=SELECT_SEED + seed, **place)
        return float(stats.steps.mean())

    chosen, tried = last_stage({}, run, cfg, lambda _: None)
    before_revisit, before_radius = _revisit(row)
    any_radius = any(t['revisit_radius'] for t in tried)  # a radius was searched: say which each trial had
    out = {'task': cell['task'], 'seed': seed, 'model': name, 'model_id': model.meta.get('model_id'),
           'selection': {'seed': SELECT_SEED + seed, 'episodes': select_episodes,
                         'tried': [{'explore': t['explore'], 'mean_steps': t['mean_steps']}
                                   | ({'revisit': t['revisit']} if len(revisits) > 1 else {})
                                   | ({'revisit_radius': t['revisit_radius']} if any_radius else {}) for t in tried]},
           'explore_before': row['explore'], 'explore_after': chosen['explore']}
    if len(revisits) > 1:
        out.update(revisit_before=before_revisit, revisit_after=chosen['revisit'])
    if any_radius or before_radius:
        out.update(revisit_radius_before=before_radius, revisit_radius_after=chosen['revisit_radius'])
    before = np.asarray(row['steps'])
    opt = np.asarray(optimum['steps'], float)
    reported = _reported(cell)
    if check_own:  # the paired difference is against the cell's steps: the model must give them
        own, _ = evaluate_agent('belief', policy=policy, tracker=model.make_tracker(), **reported)
        if not np.array_equal(own.steps, before):
            raise SystemExit(f'explore_selection: {model_path} does not give the steps of {name} in the cell')
    changed = (chosen['explore'], chosen['revisit'], chosen['revisit_radius']) != (row['explore'], before_revisit,
                                                                                  before_radius)
    return _after(out, row, opt, changed, chosen['explore'], chosen['revisit'],
                  lambda: evaluate_agent('belief', policy=acting(chosen), tracker=model.make_tracker(), **reported)[0],
                  radius=chosen['revisit_radius'])


def _cells_model(cell: dict, model_path: Path, name: str, seed: int) -> tuple[object, dict, dict]:
    """The model ``name`` of the cell (loaded from ``model_path``, refused unless it acts as the cell's row says),
    its row and the optimum's row."""
    rows = {a.get('model'): a for a in cell['agents']}
    if name not in rows or 'steps' not in rows[name]:
        raise SystemExit(f'explore_selection: the {cell["task"]} cell of seed {seed} has no agent {name} '
                         'with its steps')
    row, optimum = rows[name], next(a for a in cell['agents'] if a['method'] == 'optimal')
    try:
        model = load_model(model_path)
    except (OSError, ValueError, ModelError) as exc:
        raise SystemExit(f'explore_selection: {exc}') from None
    policy = model.policy()
    mine = (policy.explore, policy.neighbours, policy.revisit, policy.revisit_radius)
    theirs = (row['explore'], row['neighbours'], *_revisit(row))
    if mine != theirs:
        raise SystemExit(f'explore_selection: {model_path} is not the cell\'s {name} (ε, k, revisit, radius '
                         f'{mine} against {theirs})')
    return model, row, optimum


def _reported(cell: dict) -> dict:
    """How ``evaluate_agent`` runs the cell's reported starts."""
    return dict(world=cell['world'], layout=cell['layout'], max_steps=cell['max_steps'], episodes=cell['episodes'],
                seed=cell['seed'], starts=_starts(cell))


def replay(cell: dict, model_path: Path, record: dict) -> dict:
    """An earlier run's record of one model (what ``--out`` wrote), its choice run again on the cell's reported
    starts where it changed the cell's: the record with its per-start differences again (for ``--pool``)."""
    name, seed = record['model'], int(record['seed'])
    model, row, optimum = _cells_model(cell, model_path, name, seed)
    rule, r = _revisit(row)  # a record names the rule and radius only where its run searched them
    if (record['explore_before'], record.get('revisit_before', rule), record.get('revisit_radius_before', r)) \
            != (row['explore'], rule, r):
        raise SystemExit(f'explore_selection: the record of {name} (seed {seed}) was not made from this cell')
    explore, revisit = record['explore_after'], record.get('revisit_after', rule)
    radius = record.get('revisit_radius_after', r)
    changed = (explore, revisit, radius) != (row['explore'], rule, r)
    kept = {k: v for k, v in record.items() if k not in ('reported_after', 'paired_after_minus_before')}
    out = _after(kept, row, np.asarray(optimum['steps'], float), changed, explore, revisit,
                 lambda: evaluate_agent('belief', policy=model.policy().with_explore(explore, revisit, radius),
                                        tracker=model.make_tracker(), **_reported(cell))[0], radius=radius)
    if out['reported_after'] != record['reported_after']:
        raise SystemExit(f'explore_selection: {name} (seed {seed}) run again does not give its record\'s figures')
    return out


def _revisit(row: dict) -> tuple[str, float]:
    """A cell row's revisit rule and radius (``same``, 0 in a row written before the memory or the radius)."""
    return row.get('revisit', 'same'), float(row.get('revisit_radius', 0.0))


def _starts(cell: dict) -> np.ndarray:
    """The cell's reported starts, given to each run as ``run_evaluation`` gives them (where sensors are noisy, a
    run that draws its own starts sees other noise than one handed the same starts)."""
    return get_world(cell['world']).make_env(cell['episodes'], layout=cell['layout'], seed=cell['seed']).poses.copy()


def _after(out: dict, row: dict, optimum: np.ndarray, changed: bool, explore: float, revisit: str, run,  # noqa: ANN001
           radius: float = 0.0) -> dict:
    """``out`` with the new choice on the reported starts (``run()``, only when ``changed``), paired with the
    cell's ``row``: its figures, the paired difference, and (not written) the steps and the new row."""
    before = np.asarray(row['steps'])
    out['reported_before'] = {k: row[k] for k in ('mean_steps', 'success_rate', 'ratio_to_optimal')}
    if not changed:
        out['reported_after'], after, new_row = out['reported_before'], before, row
    else:
        stats = run()
        after = stats.steps
        out['reported_after'] = {'mean_steps': float(after.mean()), 'success_rate': float(stats.success.mean()),
                                 'ratio_to_optimal': float(after[:len(optimum)].mean() / optimum.mean())}
        new_row = {**row, **stats.summary(), 'steps': after.tolist(), 'explore': explore, 'revisit': revisit,
                   'revisit_radius': radius, 'ratio_to_optimal': out['reported_after']['ratio_to_optimal']}
    out['paired_after_minus_before'] = paired(before, after)
    out['steps_after_minus_before'] = np.asarray(after) - before  # for the pooled interval; not written
    out['row_after'] = new_row  # for --cells-out; not written
    return out


def reselect_oracle(cell: dict, seed: int, settings: BestSettings | None = None) -> dict:
    """The cell's ``best`` oracle planned again by the protocol as it now runs (its last stage with the revisit
    rules), checked to make the cell's choices of rewards, k and gamma and, replayed with the cell's own ε and
    revisit rule (``same`` in a cell made before the memory), to give the cell's steps; where its (revisit, ε,
    radius) differs from the cell's, run on the reported starts and paired with the cell's oracle steps.
    ``settings``: the protocol's (its defaults, as the cells were made, unless given)."""
    from ppsr_ros.protocols import cached_oracle

    row = next(a for a in cell['agents'] if a['method'] == 'oracle' and a.get('protocol') == 'best')
    optimum = np.asarray(next(a for a in cell['agents'] if a['method'] == 'optimal')['steps'], float)
    budget = [p for p in cell['policies'].values() if p.get('protocol') == 'best']
    traces, steps = max(int(p['plan_traces']) for p in budget), max(int(p['plan_steps']) for p in budget)
    policy, chosen = cached_oracle(cell['world'], layout=cell['layout'], protocol='best', seed=cell['seed'],
                                   traces=traces, steps=steps, settings=settings)
    mine = (chosen['rewards'], policy.neighbours, policy.gamma)
    if mine != (row['rewards'], row['neighbours'], row['gamma']):
        raise SystemExit(f'explore_selection: the {cell["task"]} oracle of seed {seed} planned again chose {mine}, '
                         f'the cell {(row["rewards"], row["neighbours"], row["gamma"])}')
    reported = _reported(cell)
    before = np.asarray(row['steps'])
    revisit, radius = _revisit(row)
    own, _ = evaluate_agent('oracle', policy=policy.with_explore(row['explore'], revisit, radius), **reported)
    if not np.array_equal(own.steps, before):
        raise SystemExit(f'explore_selection: the {cell["task"]} oracle of seed {seed} planned again does not give '
                         'the cell\'s steps')
    out = {'task': cell['task'], 'seed': seed, 'model': 'oracle_best', 'oracle': True,
           'selection': {'seed': SELECT_SEED + cell['seed'], 'tried': [t for t in chosen['selection']
                                                                        if 'revisit' in t]},
           'explore_before': row['explore'], 'explore_after': policy.explore,
           'revisit_before': revisit, 'revisit_after': policy.revisit,
           'revisit_radius_before': radius, 'revisit_radius_after': policy.revisit_radius}
    changed = (policy.revisit, policy.explore, policy.revisit_radius) != (revisit, row['explore'], radius)
    return _after(out, row, optimum, changed, policy.explore, policy.revisit,
                  lambda: evaluate_agent('oracle', policy=policy, **reported)[0], radius=policy.revisit_radius)


def study_cell(cell: dict, records: list[dict], commit: str = '') -> dict:
    """``cell`` with each reselected model's row as this selection makes it, and the records beside
    (``commit``: the code this ran at, named beside the cell's own)."""
    rows = {r['model']: r.pop('row_after') for r in records}
    oracle = rows.pop('oracle_best', None)
    what = ' and '.join([*(['best rows'] if rows else []), *(['best oracle'] if oracle is not None else [])])
    policies = {}
    for name, r in rows.items():
        revisit, radius = _revisit(r)
        policies[name] = dict(cell.get('policies', {}).get(name, {}), explore=r['explore'], revisit=revisit,
                              revisit_radius=radius)

    def new(a: dict) -> dict:
        if oracle is not None and a['method'] == 'oracle' and a.get('protocol') == 'best':
            return oracle
        return rows.get(a.get('model'), a)

    return dict(cell, agents=[new(a) for a in cell['agents']],
                policies=dict(cell.get('policies', {}), **policies),
                explore_selection=[*cell.get('explore_selection', []), *records],
                commit=f'{cell.get("commit") or "unknown"}, its {what} chosen again at {commit or "unknown"}')


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('cells', type=Path)
    parser.add_argument('models', type=Path)
    parser.add_argument('--tasks', nargs='+', default=['paper', 'swapped'])
    parser.add_argument('--seeds', type=int, nargs='+', default=[0, 1, 2])
    parser.add_argument('--methods', nargs='*', default=['ppsr', 'spectral'])
    parser.add_argument('--select-episodes', type=int, default=2000)
    parser.add_argument('--revisits', nargs='+', choices=REVISITS, default=['same'],
                        help='revisit rules crossed with the ε grid (default: same, the cells\' own)')
    parser.add_argument('--revisit-radii', type=float, nargs='+', default=None,
                        help='radii crossed with revisit next (default: the cell\'s own selection\'s; 0 alone where it '
                             'predates them)')
    parser.add_argument('--out', type=Path, default=None)
    parser.add_argument('--oracles', action='store_true',
                        help='also plan each cell\'s best oracle again as the protocol now runs (minutes each; '
                             'kept in the oracle cache) and run its new choice on the reported starts')
    parser.add_argument('--cells-out', type=Path, default=None,
                        help='also write each cell with the reselected rows to this folder (after checking that each '
                             'model gives its cell\'s steps), for paired_cells.py and reproduce_paper.py --summarise')
    parser.add_argument('--pool', type=Path, nargs='+', default=None, metavar='RECORDS.json',
                        help='select nothing: take the records earlier runs wrote (--out), run each changed choice '
                             'again on its cell\'s reported starts (checked to give the record\'s figures) and pool '
                             'them over the seeds of each task and method')
    args = parser.parse_args()
    if args.select_episodes < 1:
        parser.error('--select-episodes must be at least 1')
    records, table = [], []
    by_cell: dict[tuple[str, int], list[dict]] = {}
    methods = [*args.methods, *(['oracle'] if args.oracles else [])]

    def fresh(task: str, method: str, seed: int) -> dict:
        cell = _cell(args.cells, task, seed)
        if method == 'oracle':
            return reselect_oracle(cell, seed)
        return reselect(cell, args.models / f'{task}_{method}_best_seed{seed}.npz', method, seed, args.select_episodes,
                        tuple(dict.fromkeys(args.revisits)), check_own=args.cells_out is not None,
                        radii=None if args.revisit_radii is None else tuple(args.revisit_radii))

    def again(kept: dict, method: str) -> dict:
        seed = int(kept['seed'])
        return replay(_cell(args.cells, kept['task'], seed),
                      args.models / f'{kept["task"]}_{method}_best_seed{seed}.npz', kept)

    # each (task, method)'s runs, one per seed: selected again, or (--pool) an earlier record replayed
    groups: dict[tuple[str, str], list[Callable[[], dict]]] = {}
    if args.pool is not None:
        for path in args.pool:
            for kept in json.loads(path.read_text()):
                if kept.get('oracle'):
                    raise SystemExit(f'explore_selection: {path}: --pool takes models\' records, not an oracle\'s')
                method = kept['model'].split('_best_seed')[0]
                groups.setdefault((kept['task'], method), []).append(functools.partial(again, kept, method))
    else:
        for task, method, seed in itertools.product(args.tasks, methods, args.seeds):
            groups.setdefault((task, method), []).append(functools.partial(fresh, task, method, seed))
    for (task, method), runs in groups.items():
        diffs = []
        for run in runs:
            rec = run()
            seed = int(rec['seed'])
            diffs.append(rec.pop('steps_after_minus_before'))
            by_cell.setdefault((task, seed), []).append(rec)
            records.append(rec)
            b, a = rec['reported_before'], rec['reported_after']
            lo_hi = rec['paired_after_minus_before']
            change = f'{rec["explore_before"]} → {rec["explore_after"]}'
            if 'revisit_after' in rec:
                change += f', revisit {rec["revisit_before"]} → {rec["revisit_after"]}'
            if 'revisit_radius_after' in rec:
                change += f', radius {rec["revisit_radius_before"]:g} → {rec["revisit_radius_after"]:g}'
            table.append(f'| {task} | {method} | {seed} | {change} | '
                         f'{b["mean_steps"]:.2f} / {b["success_rate"]:.1%} / {b["ratio_to_optimal"]:.2f} | '
                         f'{a["mean_steps"]:.2f} / {a["success_rate"]:.1%} / {a["ratio_to_optimal"]:.2f} | '
                         f'{lo_hi[0]:+.2f} ({lo_hi[1]:+.2f} .. {lo_hi[2]:+.2f}) |')
            print(json.dumps({k: v for k, v in records[-1].items() if k != 'row_after'}), flush=True)
        m, lo, hi = interval(diffs)
        table.append(f'| {task} | {method} | all | | | | {m:+.2f} ({lo:+.2f} .. {hi:+.2f}) |')
    print('| task | method | seed | ε (the cell\'s → this selection\'s) | before: steps / success / x opt | after | '
          'after − before (95 %) |\n| --- | --- | --- | --- | --- | --- | --- |')
    print('\n'.join(table))
    if args.cells_out is not None:
        args.cells_out.mkdir(parents=True, exist_ok=True)
        for (task, seed), recs in by_cell.items():
            path = args.cells_out / f'{task}_seed{seed}.json'
            path.write_text(json.dumps(study_cell(_cell(args.cells, task, seed), recs, _commit())) + '\n')
            print(f'wrote {path}')
    for rec in records:
        rec.pop('row_after', None)
    if args.out is not None:
        args.out.write_text(json.dumps(records, indent=1) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
