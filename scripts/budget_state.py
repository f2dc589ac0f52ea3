"""What a smaller history map costs: P-PSR ``best`` with fewer basis functions, on the reported starts (no rclpy).

    python scripts/budget_state.py --bag /tmp/evalbags/room_paper_1000x25 [--basis 500] [--seeds 0 1 2]

The window state's arithmetic is one kernel per history centre (the ``--basis`` of ``ppsr train``:
the paper's 2000 in the reported results) over the ``k`` stacked observations, and that is what
keeps the live step and the evaluation above their speed targets (README, *Benchmarks*). This
script answers the other half of the trade: how well a P-PSR with fewer centres acts. Each seed is
the reported cell of ``scripts/reproduce_paper.py`` (paper layout) with only ``n_basis`` changed:
the same 5000 training traces of the same bag, the same ``best`` planning with every setting chosen
on selection starts, the same 10,000 reported starts (seed 100 + seed). It is compared, paired over
those starts, with that cell's own P-PSR ``best`` row read from ``results/evaluation/unprojected/paper_seed<S>.json``
(the optimum's starts and steps too, for the ratio). One JSON per seed under
``results/evaluation/budget/`` (a seed whose file exists is skipped; the models go to its
``models/``, ignored by git). Time the models' live step with ``benchmarks/filter_step.py --model``.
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
sys.path.insert(0, str(ROOT / 'scripts'))

from exploration_effect import paired  # noqa: E402

from ppsr_ros.evaluation import evaluate_agent  # noqa: E402
from ppsr_ros.protocols import BestSettings  # noqa: E402
from ppsr_ros.traces import load_episodes, make_traces  # noqa: E402
from ppsr_ros.training import plan_model, subsample, train_model  # noqa: E402

REPORTED = ROOT / 'results' / 'evaluation' / 'unprojected'  # the 2000 x 900 map this study shrinks
OUT = ROOT / 'results' / 'evaluation' / 'budget'


def run_seed(bag: str, seed: int, basis: int, out_dir: Path) -> dict:
    reported = json.loads((REPORTED / f'paper_seed{seed}.json').read_text())
    rows = {r.get('model', r['name']): r for r in reported['agents']}
    full, optimum = rows[f'ppsr_best_seed{seed}'], rows['optimal (exact fewest steps)']
    episodes, _ = load_episodes([Path(bag)], 'room', min_steps=7)
    traces = subsample(make_traces(episodes, 7), 5000, seed)
    started = time.monotonic()
    learned = train_model(traces, world='room', method='ppsr', dim=5, seed=seed, layout='paper', protocol=None,
                          sources=[{'bag': bag}], n_basis=basis, history_components=0)  # the raw map, shrunk
    # the state kind on the screen and no memory, as the study was run (the defaults until 2026-12-20)
    as_run = BestSettings(state_search='screen', revisits=('same',))
    model = plan_model(learned, traces, protocol='best', seed=seed, best=as_run)
    model.save(out_dir / 'models' / f'paper_ppsr_best_basis{basis}_seed{seed}.npz', overwrite=True)
    planned = time.monotonic() - started
    stats, _ = evaluate_agent('belief', world='room', layout='paper', episodes=reported['episodes'],
                              seed=reported['seed'], max_steps=reported['max_steps'], policy=model.policy(),
                              tracker=model.make_tracker())
    n_opt = len(optimum['steps'])
    opt_mean = float(np.mean(optimum['steps']))
    ours = np.asarray(stats.steps, float)
    theirs = np.asarray(full['steps'], float)
    policy = {k: v for k, v in model.meta['policy'].items() if k != 'selection'}
    return {'seed': seed, 'bag': bag, 'basis': basis, 'history_centres': int(len(model.arrays['hist_centres'])),
            'starts': {'seed': reported['seed'], 'episodes': reported['episodes']},
            'policy': policy, 'learn_and_plan_seconds': round(planned, 1),
            'budget': {'mean_steps': float(ours.mean()), 'success_rate': float(np.mean(stats.success)),
                       'ratio_to_optimal': float(ours[:n_opt].mean() / opt_mean)},
            'reported_2000': {'mean_steps': full['mean_steps'], 'success_rate': full['success_rate'],
                              'ratio_to_optimal': full['ratio_to_optimal'],
                              'neighbours': reported['policies'][f'ppsr_best_seed{seed}']['neighbours']},
            'paired_steps_budget_minus_reported': paired(theirs, ours)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--bag', required=True, help='the paper-layout bag of the reported results')
    parser.add_argument('--basis', type=int, default=500, help='history (and test) centres (default 500)')
    parser.add_argument('--seeds', type=int, nargs='+', default=[0, 1, 2])
    parser.add_argument('--out', default=str(OUT))
    args = parser.parse_args()
    out_dir = Path(args.out)
    (out_dir / 'models').mkdir(parents=True, exist_ok=True)
    for seed in args.seeds:
        out = out_dir / f'paper_basis{args.basis}_seed{seed}.json'
        if out.exists():
            print(f'seed {seed}: done already ({out})', flush=True)
            continue
        result = run_seed(args.bag, seed, args.basis, out_dir)
        out.write_text(json.dumps(result, indent=1) + '\n')
        print(json.dumps({k: result[k] for k in ('seed', 'budget', 'reported_2000',
                                                  'paired_steps_budget_minus_reported')}), flush=True)


if __name__ == '__main__':
    main()
