"""``ppsr evaluate``: the closed loop beside the optimum, the random agent and the oracle."""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from ppsr_ros.cli._args import (
    COUNT,
    SEED,
    _check_output,
    _number,
    _scheduler,
)

HELP = 'closed-loop evaluation of models beside the optimum, the random agent and the oracle'


def add_arguments(ev: argparse.ArgumentParser, worlds: list[str], layouts: list[str]) -> None:
    """The verb's options."""
    ev.add_argument('models', nargs='+', metavar='MODEL', help='model files (.npz) written by ppsr train')
    ev.add_argument('--episodes', type=COUNT, default=1000,
                    help='random start poses (default 1000, a few seconds; the reported results use 10000)')
    ev.add_argument('--seed', type=SEED, default=0,
                    help='seed of the start poses, the sensor noise and the exploration draws (default 0)')
    ev.add_argument('--max-steps', type=COUNT, default=100, help='step cap per episode (default 100)')
    ev.add_argument('--noise', type=_number(0.0), default=None, metavar='SIGMA',
                    help="sensor noise of every episode (room: pixel noise in uint8 units, pen: pressure units; "
                         "default: the world's, room 0, pen 0.02); the goal is judged on the noisy image, the "
                         "optimum is the noiseless one")
    ev.add_argument('--layout', choices=layouts, default=None, help="default: the models' layout")
    ev.add_argument('--subsets', action='store_true',
                    help='also every subset of the belief dimensions, chosen on other episodes')
    ev.add_argument('--optimum-starts', type=COUNT, default=500,
                    help='starts the optimum is searched for (the first ones; default 500)')
    ev.add_argument('--scheduler', type=_scheduler, default=None, metavar='ADDRESS',
                    help="split each agent's starts across a Dask cluster (an address, or local:N); each start's "
                         'outcome is the one of a single process')
    ev.add_argument('--json', default='', help='write the result table here')
    ev.add_argument('--figures', default='', help='write PNG figures into this folder')


def cmd_evaluate(args: argparse.Namespace) -> int:
    """Closed-loop evaluation of models against the random agent and the true-pose oracle."""
    import json

    from ppsr_ros.evaluation import run_evaluation
    from ppsr_ros.model import load_model

    for option in ('json', 'figures'):
        if getattr(args, option):
            _check_output(Path(getattr(args, option)), f'--{option}')
    models = [(Path(p).stem, load_model(p)) for p in args.models]

    def show(row: dict[str, object]) -> None:
        extra = (f'  (on the first {row["starts"]} starts; proven exact on {row["exact_share"]:.1%} of them, '
                 f'proven mean >= {row["lower_bound_mean_steps"]:.2f})' if row['method'] == 'optimal' else '')
        print(f'{row["name"]:44s} mean {row["mean_steps"]:6.1f}  median {row["median_steps"]:5.1f}  '
              f'success {row["success_rate"]:6.1%}  x optimum {row["ratio_to_optimal"]:5.2f}  '
              f'reward {row["mean_reward"]:9.1f}{extra}', flush=True)

    with contextlib.ExitStack() as stack:
        runner, shares = None, 1
        if args.scheduler:
            from ppsr_ros.cluster import DaskRunner

            runner = stack.enter_context(DaskRunner(args.scheduler))
            shares = 2 * max(runner.workers, 1)  # a few tasks per worker, so that a slow one does not hold all
            print(f'scheduler {args.scheduler}: {runner.workers} worker(s); each agent in {shares} shares of the '
                  'starts', file=sys.stderr, flush=True)
        result = run_evaluation(models, episodes=args.episodes, seed=args.seed, max_steps=args.max_steps,
                                layout=args.layout, subsets=args.subsets, optimum_starts=args.optimum_starts,
                                report=show, runner=runner, shares=shares, noise=args.noise)
    result['models'] = list(args.models)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=2) + '\n')
        print(f'wrote {args.json}')
    if args.figures:
        from ppsr_ros.figures import bars, belief_space

        folder = Path(args.figures)
        print(f'wrote {bars(result, folder)}')
        for name, m in models:
            print(f'wrote {belief_space(m, folder / f"belief_{name}.png", layout=result["layout"], seed=args.seed)}')
    return 0


main = cmd_evaluate
