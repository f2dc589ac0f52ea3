"""``ppsr train``: learn a model from bags and plan its policy (the one pipeline: :mod:`ppsr_ros.training`)."""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from pathlib import Path

from ppsr_ros.cli._args import (
    COUNT,
    COUNT0,
    SEED,
    _check_output,
    _number,
    _progress,
    _scheduler,
)
from ppsr_ros.errors import PpsrError, UsageError

HELP = 'learn a spectral TPSR or a P-PSR from bags and plan its policy'


def add_arguments(train: argparse.ArgumentParser, worlds: list[str], layouts: list[str]) -> None:
    """The verb's options."""
    train.add_argument('bags', nargs='+', metavar='BAG', help='bag folders of one world (ppsr record or your own)')
    train.add_argument('--method', choices=['spectral', 'ppsr'], required=True)
    train.add_argument('--dim', type=COUNT, default=5, help='state dimension d (default 5)')
    train.add_argument('--out', required=True, help='model file to write (.npz)')
    train.add_argument('--world', choices=worlds, default=None, help='default: from the bags')
    train.add_argument('--k', type=COUNT, default=3, help='history/test length; traces have 2k+1 steps (default 3)')
    train.add_argument('--traces', type=COUNT0, default=0,
                       help='training traces (windows of 2k+1 steps cut from the episodes) to use at most '
                            '(default 0: all)')
    train.add_argument('--basis', type=COUNT0, default=0, help='basis functions (default: paper, 2000 room / 342 pen)')
    train.add_argument('--obs-centres', type=COUNT0, default=0, help='observation centres (default 500 room / 12 pen)')
    train.add_argument('--history-components', type=COUNT0, default=None, metavar='R',
                       help='project each history observation on its R leading principal axes before the history '
                            'kernels (a cheaper window state; default: the world\'s, room 56 / pen 0; 0: no '
                            'projection)')
    train.add_argument('--m', type=COUNT, default=20, help='P-PSR: singular vectors parameterising J (default 20)')
    train.add_argument('--iters', type=COUNT0, default=300, help='P-PSR: L-BFGS iterations (default 300)')
    train.add_argument('--weights', type=_number(0.0), nargs=3, default=[1.0, 1.0, 1.0],
                       metavar=('TC', 'LC1', 'LC2'), help='P-PSR: prior weights (default 1 1 1)')
    train.add_argument('--seed', type=SEED, default=0, help='seed of centres, subsampling and planning (default 0)')
    train.add_argument('--no-plan', action='store_true', help='learn only; no policy in the model')
    train.add_argument('--protocol', choices=['paper', 'best'], default='best',
                       help="planning protocol: 'paper' (5000 training traces x 3 steps, recursive filter, the paper's "
                            "rewards, k 10, gamma 0.95) or 'best' (simulated walks from uniform starts, state kind, "
                            "rewards, k, gamma and exploration chosen on selection starts) (default best)")
    train.add_argument('--plan-traces', type=COUNT, default=None,
                       help='traces for belief points (default 5000 paper; best: 60000 simulated walks)')
    train.add_argument('--plan-steps', type=COUNT, default=None, help='steps of each (default 3 paper, 5 best)')
    train.add_argument('--state', choices=['recursive', 'window-filter', 'window'], default=None,
                       help='best: fix the state kind instead of choosing it')
    train.add_argument('--state-search', choices=['each', 'screen'], default='each',
                       help="best: choose the state kind after each kind's own k x gamma grid (each), or on the screen "
                            "at k 4 with only the winner's grid searched (screen: about two thirds of the time; the "
                            "default until 2026-12-20) (default each)")
    train.add_argument('--rewards', choices=['paper', 'scaled'], default=None,
                       help='best: fix the reward scheme instead of choosing it')
    # The grids below are BestSettings' (ppsr_ros.protocols, imported only when training runs, to keep
    # `ppsr --help` fast); tests/test_planning.py checks that these texts name its values.
    train.add_argument('--neighbours', type=COUNT, default=None,
                       help='k of the nearest-neighbour look-up (paper 10; best: chosen from 4, 10, grown to 20, 40 '
                            'while the best is the largest)')
    train.add_argument('--gamma', type=_number(0.0, 1.0, open_low=True, open_high=True), default=None,
                       help='discount of the value iteration (paper 0.95; best: chosen from 0.9, 0.95, grown to 0.975, '
                            '0.9875 while the best is the largest)')
    train.add_argument('--explore', type=_number(0.0, 1.0, open_high=True), default=None,
                       help='probability of a random allowed action instead of the greedy one (paper 0; best: '
                            'chosen from 0, 0.05, 0.1, 0.2, grown by 0.1 to 0.5 while the best is the largest)')
    train.add_argument('--revisit', choices=['same', 'next'], default=None,
                       help='at a state the episode has already been in: act as anywhere (same) or take the best '
                            'allowed action not yet taken there (next) (paper same; best: chosen with the explore)')
    train.add_argument('--revisit-radius', type=_number(0.0), default=None, metavar='R',
                       help='with revisit next: a state within R of one the episode has been in (in the look-up\'s '
                            'scaled units) counts as that one; 0: bit for bit (best: chosen from 0, 0.05, 0.1, 0.2, '
                            'doubled to 0.8 while the best is the largest)')
    train.add_argument('--plan-noise', type=_number(0.0), default=None, metavar='SIGMA',
                       help="best: the sensor noise the plan is made for: its belief-point walks and selection "
                            "episodes are simulated with it (room: pixel noise in uint8 units, pen: pressure units; "
                            "default: the world's, room 0, pen 0.02, even for bags recorded at a noise: a plan for "
                            "the noise measured worse on such a camera too, README Results)")
    train.add_argument('--select-episodes', type=COUNT, default=500,
                       help='best: selection starts each candidate is run on (default 500; ppsr evaluate selects '
                            'the best oracle beside the model on as many)')
    train.add_argument('--scheduler', type=_scheduler, default=None, metavar='ADDRESS',
                       help='train on a Dask cluster, one bag per partition: a scheduler address (tcp://HOST:8786) '
                            'or local:N for N worker processes on this machine (default: in this process)')
    train.add_argument('--force', action='store_true', help='overwrite an existing model file')
    train.add_argument('--quiet', action='store_true', help='no progress bar')


def recorded_noise_note(customs: list[dict[str, str]]) -> str | None:
    """The line ``ppsr train`` prints for bags recorded at a sensor noise (``ppsr record --noise`` keeps it in
    their custom_data) when ``--plan-noise`` is not given, else None. The plan is then made at the world's
    default noise: on the room, plans made for the camera's noise needed more steps on that very camera,
    with models learned from clean traces and from noisy ones (README, *Results*: a plan for the camera's
    noise). The record is informational: whatever it holds is shown (cut short), never acted on."""
    noises = sorted({f'{" ".join(str(c["noise"]).split()):.20}' for c in customs if 'noise' in c})
    if not noises:
        return None
    return (f'the bags were recorded at sensor noise {", ".join(noises)}; planning for the world\'s default noise, '
            'which measured better on such a camera too (--plan-noise SIGMA plans for another)')


def _detect_world(paths: list[Path]) -> str:
    from ppsr_ros.bagio import bag_info
    from ppsr_ros.traces import world_of_bag

    worlds = {world_of_bag(bag_info(p)) for p in paths}
    if len(worlds) != 1:
        raise PpsrError(f'the bags are of different worlds: {sorted(worlds)}')
    return worlds.pop()


def _file_digest(path: Path) -> str:
    import hashlib

    return hashlib.sha256((path / 'metadata.yaml').read_bytes()).hexdigest()[:16]


def cmd_train(args: argparse.Namespace) -> int:
    """Learn a spectral TPSR or a P-PSR from bags, plan its policy and write the model file."""
    from ppsr_ros.bagio import bag_info
    from ppsr_ros.planning import noise_label, revisit_label
    from ppsr_ros.traces import load_episodes, make_traces, subsample

    started = time.monotonic()
    out = Path(args.out if args.out.endswith('.npz') else args.out + '.npz')
    if out.exists() and not args.force:
        raise UsageError(f'{out}: exists; refusing to overwrite (use --force)')
    if out.is_dir():
        raise UsageError(f'--out {out}: is a folder')
    _check_output(out, '--out')
    best_only = ('state', 'rewards', 'explore', 'revisit', 'revisit_radius', 'plan_noise')
    fixed = [f'--{name.replace("_", "-")}' for name in best_only if getattr(args, name) is not None]
    if args.protocol == 'paper' and fixed and not args.no_plan:
        raise UsageError(f'{", ".join(fixed)}: settings of the best protocol; the paper protocol fixes its own '
                         '(recursive filter, the paper\'s rewards, greedy, no memory)')
    paths = [Path(b) for b in args.bags]
    world = args.world or _detect_world(paths)
    customs = [bag_info(p).custom for p in paths]
    layouts = {c.get('layout', '') for c in customs} - {''}
    if args.protocol == 'best' and args.plan_noise is None and not args.no_plan:
        note = recorded_noise_note(customs)
        if note:
            print(note, file=sys.stderr)
    k = args.k
    with contextlib.ExitStack() as stack:
        if args.scheduler:
            traces, loaded = _partitioned(stack, args, paths, world)
        else:
            episodes, loaded = load_episodes(paths, world, min_steps=2 * k + 1)
            traces = subsample(make_traces(episodes, 2 * k + 1), args.traces, args.seed)
        model = _train(args, traces, loaded, paths, world, layouts)
    written = model.save(out, overwrite=args.force)
    bw, a, t = model.meta['bandwidths'], model.arrays, model.meta['training']
    print(f'trained {args.method} (d = {args.dim}) on {t["traces"]} traces of {2 * k + 1} steps '
          f'from {loaded.episodes} episodes of {len(paths)} bag(s), world {world}'
          + (f', on {args.scheduler}' if args.scheduler else ''))
    print(f'  features: {len(a["test_centres"])} basis functions, {len(a["obs_centres"])} observation centres; '
          f'bandwidths test {bw["test"]:.3g}, history {bw["history"]:.3g}, observation {bw["observation"]:.3g}'
          + (f'; history observations projected on {a["hist_projection"].shape[1]} principal axes'
             if 'hist_projection' in a else ''))
    if 'losses_after' in t:
        for key in t['losses_before']:
            print(f'  {key:20s} {t["losses_before"][key]:10.4g} -> {t["losses_after"][key]:10.4g}')
        print(f'  optimiser: {t["optimizer"]["iterations"]} iterations, {t["optimizer"]["message"]}')
    print('  time: ' + ', '.join(f'{k} {v:.2f} s' for k, v in t['timings_s'].items())
          + f'; total {time.monotonic() - started:.1f} s')
    if model.has_policy:
        p = model.meta['policy']
        state = 'converged' if p['converged'] else 'NOT converged'
        print(f'  policy ({p["protocol"]} protocol): {len(model.arrays["plan_actions"])} belief-point transitions '
              f'({p["plan_traces"]} traces x {p["plan_steps"]} steps, {p["points"]}), state {p["state"]}, '
              f'rewards {p["rewards"]}, k {p["neighbours"]}, gamma {p["gamma"]}, explore {p.get("explore", 0.0)}, '
              f'revisit {revisit_label(p)}{noise_label(p)}; value iteration {state} after '
              f'{p["iterations"]} sweeps (residual {p["residual"]:.2g}, tolerance {p["tolerance"]:.2g})')
    print(f'wrote {written} (model id {model.model_id})')
    return 0


def _partitioned(stack: contextlib.ExitStack, args: argparse.Namespace, paths: list[Path], world: str):  # noqa: ANN202
    """``--scheduler``: the bags as partitions on a Dask cluster (:mod:`ppsr_ros.cluster`)."""
    from ppsr_ros.cluster import DaskRunner
    from ppsr_ros.partitions import BagPartitions

    runner = stack.enter_context(DaskRunner(args.scheduler))
    if not args.quiet:
        print(f'scheduler {args.scheduler}: {runner.workers} worker(s); {len(paths)} bag(s) as partitions',
              file=sys.stderr, flush=True)
    source = stack.enter_context(BagPartitions([str(p) for p in paths], world=world, k=args.k, runner=runner,
                                               traces=args.traces, seed=args.seed))
    return source, source.load_report


def _train(args: argparse.Namespace, traces, loaded, paths: list[Path], world: str,  # noqa: ANN001, ANN202
           layouts: set[str]):
    from ppsr_ros.protocols import BestSettings
    from ppsr_ros.training import train_model

    k = args.k
    best = BestSettings(select_episodes=args.select_episodes, state_search=args.state_search, noise=args.plan_noise)
    for field, value in (('states', args.state), ('rewards', args.rewards), ('neighbours', args.neighbours),
                         ('gammas', args.gamma), ('explores', args.explore), ('revisits', args.revisit),
                         ('revisit_radii', args.revisit_radius)):
        if value is not None:
            setattr(best, field, (value,))
    stage_started = time.monotonic()

    def progress(stage: str, fraction: float) -> None:
        if not args.quiet:
            _progress(int(round(100 * min(fraction, 1.0))), 100, stage_started, f'train {stage:10s}')

    def report(line: str) -> None:
        if not args.quiet:
            print(f'\n  {line}', file=sys.stderr, flush=True)

    try:
        model = train_model(
            traces, world=world, method=args.method, dim=args.dim, seed=args.seed,
            layout=layouts.pop() if len(layouts) == 1 else None, k=k, n_basis=args.basis or None,
            n_obs_centres=args.obs_centres or None, history_components=args.history_components, m=args.m,
            iters=args.iters, weights=args.weights,
            protocol=None if args.no_plan else args.protocol, plan_traces=args.plan_traces,
            plan_steps=args.plan_steps, best=best, neighbours=args.neighbours or 10, gamma=args.gamma or 0.95,
            sources=[{'bag': str(p), 'metadata_sha256': _file_digest(p)} for p in paths],
            training={'episodes': loaded.episodes, 'steps': loaded.steps, 'dropped': loaded.problems[:20],
                      **({'scheduler': args.scheduler} if args.scheduler else {})},
            progress=progress, report=report)
    except ValueError as exc:
        raise PpsrError(f'cannot learn from {", ".join(map(str, paths))}: {exc}') from exc
    if not args.quiet:
        sys.stderr.write('\n')
    return model


main = cmd_train
