"""The ``best`` protocol's state choice searched per state: another state's own k x gamma grid for a cell's model.

    python scripts/state_search.py plan --cell results/evaluation/screen_no_memory/paper_seed1.json \\
        --model spectral_best --learned MODELS/paper_spectral_learned_seed1.npz --state window \\
        --out results/evaluation/state_search
    python scripts/state_search.py finish --cell results/evaluation/screen_no_memory/paper_seed1.json \\
        --model spectral_best --planned MODELS/paper_spectral_best_seed1.npz --out results/evaluation/state_search

``best`` screens every state kind at k 4, gamma 0.9 on a fifth of the points and searches the k x gamma
grid of the winner only (``ppsr_ros.protocols``). ``plan`` runs the protocol with one other state kind
alone (``BestSettings(states=(STATE,))``: its rewards screen, its k x gamma grid, its exploration) on the
same selection starts and keeps the planned model in ``<out>/models/``. ``finish`` compares, on the
selection starts only, the k x gamma best of the cell's chosen state (from the cell's selection record)
with that of every state planned for it -- what ``BestSettings(state_search='each')`` compares; if another
state is better there, that model is evaluated on the cell's reported starts (after checking that the
cell's own model, ``--planned``, gives the cell's steps start for start) and its row replaces the
agent's in ``<out>/<task>_seed<s>.json`` (the cell, or that file when another model of the seed was
searched first), for ``scripts/paired_cells.py``; the choice is recorded in its ``state_search``. The
reported starts never enter the choice.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from paired_cells import read_cell  # noqa: E402  (this folder)

from ppsr_ros.evaluation import run_agent  # noqa: E402
from ppsr_ros.model import load_model  # noqa: E402
from ppsr_ros.protocols import BestSettings, plan_best  # noqa: E402
from ppsr_ros.states import STATE_KINDS  # noqa: E402
from ppsr_ros.worlds import get_world  # noqa: E402


def _grid_best(tried: list[dict]) -> tuple[float, dict]:
    """The k x gamma stage's best of a selection record (rows on all the points, before exploration)."""
    rows = [t for t in tried if t.get('points') != 'screen' and 'explore' not in t]
    best = min(rows, key=lambda t: t['mean_steps'])
    return float(best['mean_steps']), best


def _cell(path: Path) -> dict:
    return read_cell(path, 'state_search')


def _seed(cell: dict) -> int:
    return int(cell['seed']) - 100  # reproduce_paper.py evaluates seed S on starts of seed 100 + S


def plan(args: argparse.Namespace) -> int:
    cell = _cell(args.cell)
    seed = _seed(cell)
    learned = load_model(args.learned)
    name = f'{args.model}_seed{seed}'
    # the cell's budget, selection starts, grids and revisit rules and radii (a cell from before the rule:
    # 'same'; before the radius: 0; protocols.RECORD_BEFORE), for this one state
    try:
        cfg = replace(BestSettings.from_record(cell['policies'][name], cell['selection'][name]), states=(args.state,))
    except (KeyError, TypeError, ValueError) as exc:
        raise SystemExit(f'state_search: {args.cell}, {name}: {exc}') from None
    experience, policy, info = plan_best(learned, seed=seed, settings=cfg, report=lambda line: print(line, flush=True))
    model = copy.deepcopy(learned)
    model.attach_policy(experience, policy, **info)
    out = args.out / 'models' / f'{cell["task"]}_{args.model}_seed{seed}_{args.state}.npz'
    out.parent.mkdir(parents=True, exist_ok=True)
    model.save(out, overwrite=True)
    value, row = _grid_best(info['selection']['tried'])
    print(f'{args.state}: k x gamma best {value:.3f} steps at {row}; wrote {out}', flush=True)
    return 0


def finish(args: argparse.Namespace) -> int:
    cell = _cell(args.cell)
    seed, task = _seed(cell), cell['task']
    name = f'{args.model}_seed{seed}'
    chosen = cell['policies'][name]['state']
    value, _ = _grid_best(cell['selection'][name]['tried'])
    candidates = {chosen: (value, None)}
    for path in sorted((args.out / 'models').glob(f'{task}_{args.model}_seed{seed}_*.npz')):
        m = load_model(path)
        candidates[m.state_kind] = (_grid_best(m.meta['policy']['selection']['tried'])[0], m)
    for state, (v, _) in candidates.items():
        mark = " (the cell's choice)" if state == chosen else ''
        print(f'{name}: {state} k x gamma best {v:.3f} steps on the selection starts{mark}')
    winner = min(sorted(candidates, key=STATE_KINDS.index), key=lambda s: candidates[s][0])  # first of equals
    record = {'task': task, 'seed': seed, 'model': args.model, 'cell_state': chosen,
              'selection_grid_best': {s: v for s, (v, _) in candidates.items()}, 'per_state_choice': winner}
    path = args.out / f'{task}_seed{seed}.json'
    base = _cell(path) if path.exists() else cell  # a cell another model of this seed was searched for
    searched = dict(base.get('state_search') or {}, **{args.model: record})
    if winner == chosen:
        print(f'{name}: the per-state search keeps {chosen}: its row stands')
        out_cell = dict(base, state_search=searched)
    else:
        out_cell = dict(_replaced(base, name, candidates[winner][1], args.planned), state_search=searched)
    args.out.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out_cell) + '\n')
    print(f'wrote {path}')
    return 0


def _replaced(cell: dict, name: str, model, planned: Path) -> dict:  # noqa: ANN001
    """``cell`` with agent ``name``'s row from ``model`` on the cell's reported starts (after checking that
    the cell's own model, ``planned``, gives the row's steps start for start)."""
    world = cell['world']
    common = dict(world=world, layout=cell['layout'], episodes=cell['episodes'], seed=cell['seed'],
                  max_steps=cell['max_steps'])
    starts = get_world(world).make_env(cell['episodes'], layout=cell['layout'], seed=cell['seed']).poses.copy()
    rows = {a.get('model'): a for a in cell['agents']}
    own = run_agent('belief', model=load_model(planned), common=common, starts=starts)
    if not np.array_equal(own.steps, np.asarray(rows[name]['steps'])):
        raise SystemExit(f'state_search: {planned} does not give the steps of {name} in the cell')
    stats = run_agent('belief', model=model, common=common, starts=starts)
    opt = next(a for a in cell['agents'] if a['method'] == 'optimal')
    n_opt = len(opt['steps'])
    p = model.meta['policy']
    new = {**rows[name], **stats.summary(), 'steps': stats.steps.tolist(), 'state': p['state'],
           'rewards': p['rewards'], 'neighbours': p['neighbours'], 'gamma': p['gamma'],
           'explore': p.get('explore', 0.0),
           'ratio_to_optimal': float(stats.steps[:n_opt].mean()) / max(float(np.mean(opt['steps'])), 1e-9),
           'name': f'{rows[name]["name"]} (per-state search: {p["state"]})'}
    print(f'{name}: {p["state"]} on the reported starts {stats.steps.mean():.2f} steps, success '
          f'{new["success_rate"]:.4f} (the cell: {rows[name]["mean_steps"]:.2f}, {rows[name]["success_rate"]:.4f})')
    return dict(cell, agents=[new if a.get('model') == name else a for a in cell['agents']],
                policies=dict(cell['policies'], **{name: {k: v for k, v in p.items() if k != 'selection'}}),
                selection=dict(cell['selection'], **{name: p['selection']}))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest='command', required=True)
    for cmd in ('plan', 'finish'):
        p = sub.add_parser(cmd)
        p.add_argument('--cell', type=Path, required=True, help="a cell of reproduce_paper.py's results")
        p.add_argument('--model', required=True, help='METHOD_best of the cell (e.g. spectral_best)')
        p.add_argument('--out', type=Path, required=True)
        if cmd == 'plan':
            p.add_argument('--learned', type=Path, required=True, help='the learned model of the cell (no policy)')
            p.add_argument('--state', required=True, choices=STATE_KINDS, help='the state kind to search')
        else:
            p.add_argument('--planned', type=Path, required=True, help="the cell's planned model")
    args = parser.parse_args()
    return plan(args) if args.command == 'plan' else finish(args)


if __name__ == '__main__':
    sys.exit(main())
