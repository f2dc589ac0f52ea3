"""``ppsr``: the command-line tool (record, train, evaluate, info, recover).

Every command exits with a one-line reason on bad input: status 2 for a bad argument or path
(:class:`~ppsr_ros.errors.UsageError`), 1 for bad data (a damaged bag or model). Any other failure is
a bug: it is printed as one ``internal error:`` line (status 70) unless ``ppsr --debug`` asks for
the traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import re
import shutil
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from ppsr_ros import __version__
from ppsr_ros.errors import PpsrError, UsageError, one_line

__all__ = ['build_parser', 'main']

#: exit status of a failure that is not bad input (a bug), as in sysexits.h
EX_SOFTWARE = 70


# -- argument values --------------------------------------------------------------------------------
def _integer(low: int, high: int | None = None) -> argparse._TypeFunc:  # type: ignore[name-defined]
    """An argparse type: an integer in ``[low, high]``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{text!r} is not an integer') from None
        if value < low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(
                f'must be {">= " + str(low) if high is None else f"in {low}..{high}"}, got {value}')
        return value
    return parse


def _number(low: float = -math.inf, high: float = math.inf, *, open_low: bool = False,
            open_high: bool = False) -> argparse._TypeFunc:  # type: ignore[name-defined]
    """An argparse type: a finite float in the interval (ends open or closed)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None
        inside = (value > low if open_low else value >= low) and (value < high if open_high else value <= high)
        if not math.isfinite(value) or not inside:
            interval = f'{"(" if open_low else "["}{low:g}, {high:g}{")" if open_high else "]"}'
            raise argparse.ArgumentTypeError(f'must be a finite number in {interval}, got {text}')
        return value
    return parse


_NAMESPACE = re.compile(r'(/[A-Za-z_][A-Za-z0-9_]*)+')


def _namespace(text: str) -> str:
    if text and not _NAMESPACE.fullmatch(text):
        raise argparse.ArgumentTypeError(f'{text!r} is not a ROS namespace (e.g. /room or /robot_1/room)')
    return text


def _scheduler(text: str) -> str:
    from ppsr_ros.cluster import parse_scheduler  # no Dask import: only the check of the value

    try:
        return parse_scheduler(text)
    except UsageError as exc:
        raise argparse.ArgumentTypeError(str(exc).split(': ', 1)[-1]) from exc


def _check_output(path: Path, what: str) -> None:
    """Refuse an output path that cannot be created: a parent that is a regular file."""
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise UsageError(f'{what} {path}: {parent} is a file, not a folder')
            return


SEED = _integer(0, 2**32 - 1)
COUNT = _integer(1)   # a size or count that must be positive
COUNT0 = _integer(0)  # one where 0 means 'the default' or 'none'


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (raised, printed by :func:`main`)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(f'{self.prog}: {message}')


def _progress(done: int, total: int, started: float, label: str) -> None:
    width = 30
    filled = int(width * done / max(total, 1))
    rate = done / max(time.monotonic() - started, 1e-9)
    sys.stderr.write(f'\r{label} [{"#" * filled}{"." * (width - filled)}] {done}/{total} '
                     f'({rate:.1f}/s)')
    sys.stderr.flush()


# -- record ---------------------------------------------------------------------------------------
def _node_cmd(module: str, namespace: str, params: dict[str, object]) -> list[str]:
    cmd = [sys.executable, '-m', module, '--ros-args', '-r', f'__ns:={namespace}']
    for key, value in params.items():
        cmd += ['-p', f'{key}:={value}']
    return cmd


def cmd_record(args: argparse.Namespace) -> int:
    """Start sim + recorder + explorer as real nodes and record ``--episodes`` episodes."""
    out = Path(args.out)
    if out.exists():
        raise UsageError(f'{out}: exists; refusing to overwrite a bag')
    _check_output(out, '--out')
    partial = out.with_name(out.name + '.partial')
    if partial.exists():
        raise UsageError(f'{partial}: a partial recording is in the way; remove it first')
    if args.log_dir:
        _check_output(Path(args.log_dir) / 'x', '--log-dir')
    out.parent.mkdir(parents=True, exist_ok=True)
    namespace = args.namespace or f'/{args.world}'
    from ppsr_ros.worlds import get_world

    world = get_world(args.world)
    layout = args.layout if len(world.layouts) > 1 else ''  # a world of one layout takes no parameter
    if layout and layout not in world.layouts:
        raise UsageError(f'--layout {layout}: the {world.name} world has layouts {", ".join(world.layouts)}')
    sim_params: dict[str, object] = {'seed': args.seed, **({'layout': layout} if layout else {})}
    sim_module, obs_topic = world.node_module, world.obs_topic
    if args.noise is not None:
        sim_params['noise'] = args.noise
    topics = f"['action', 'ground_truth', '{obs_topic}']"
    log_dir = Path(args.log_dir) if args.log_dir else partial.with_name(partial.name + '.logs')
    log_dir.mkdir(parents=True, exist_ok=True)
    from ppsr_ros.supervise import Supervisor

    # the nodes stay in this process's group: a terminal's Ctrl-C reaches them too, and whoever supervises
    # this command (the demo, a test) finds them in its session
    sup = Supervisor(log_dir, new_session=False)
    procs = sup.procs
    interrupted = False
    previous = signal.getsignal(signal.SIGINT)

    def on_signal(signum: int, frame: object) -> None:
        nonlocal interrupted
        interrupted = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    codes: dict[str, int] = {}
    started = time.monotonic()
    try:
        sup.start('sim', _node_cmd(sim_module, namespace, sim_params))
        custom = {'world': args.world, 'layout': layout, 'seed': args.seed, 'episodes': args.episodes,
                  'steps': args.steps}
        sup.start('recorder', _node_cmd('ppsr_ros.recorder_node', namespace, {
            'output': str(partial), 'file_stem': out.name, 'topics': topics, 'max_file_bytes': args.split_bytes,
            'max_file_seconds': args.split_seconds,
            'custom_data': '[' + ', '.join(f"'{k}={v}'" for k, v in custom.items()) + ']'}))
        explorer = sup.start('explorer', _node_cmd('sim_nodes.explorer_node', namespace, {
            'episodes': args.episodes, 'steps': args.steps, 'seed': args.seed + 1,
            'wait_for_subscribers': 1, 'observation_topic': obs_topic, 'progress': 'true',
            'rate': args.rate}), pipe_stdout=True)
        done = [0]

        def read_progress() -> None:
            assert explorer.stdout is not None
            for line in explorer.stdout:
                text = line.decode(errors='replace').strip()
                if text.startswith('progress '):
                    done[0] = int(text.split()[1].split('/')[0])
                    if not args.quiet:
                        _progress(done[0], args.episodes, started, 'recording')
                else:
                    sup.append_log('explorer', line)

        reader = threading.Thread(target=read_progress, daemon=True)
        reader.start()
        while explorer.poll() is None and not interrupted:
            for name in ('sim', 'recorder'):
                if procs[name].poll() is not None:
                    raise PpsrError(f'{name} exited early with code {procs[name].returncode}; '
                                    f'see {log_dir / (name + ".log")}')
            time.sleep(0.05)
        reader.join(timeout=2.0)
        if not args.quiet:
            sys.stderr.write('\n')
    finally:
        codes = sup.stop_all()  # explorer, recorder, sim: the recorder closes the bag on SIGINT
        signal.signal(signal.SIGINT, previous)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
    failed = {n: c for n, c in codes.items() if c != 0}
    if interrupted:
        print(f'interrupted: the recording so far is in {partial} (not presented as complete)', file=sys.stderr)
        return 130
    if failed:
        print(f'error: nodes failed {failed}; the recording so far is in {partial}; logs in {log_dir}',
              file=sys.stderr)
        return 1
    from ppsr_ros.bagio import bag_info

    partial.rename(out)
    shutil.rmtree(log_dir, ignore_errors=True)

    info = bag_info(out)
    print(f'recorded {args.episodes} episodes x {args.steps} steps into {out} '
          f'({info.message_count} messages, {time.monotonic() - started:.1f} s)')
    return 0


# -- train ----------------------------------------------------------------------------------------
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
    from ppsr_ros.traces import load_episodes, make_traces, subsample

    started = time.monotonic()
    out = Path(args.out if args.out.endswith('.npz') else args.out + '.npz')
    if out.exists() and not args.force:
        raise UsageError(f'{out}: exists; refusing to overwrite (use --force)')
    if out.is_dir():
        raise UsageError(f'--out {out}: is a folder')
    _check_output(out, '--out')
    paths = [Path(b) for b in args.bags]
    world = args.world or _detect_world(paths)
    layouts = {bag_info(p).custom.get('layout', '') for p in paths} - {''}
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
          f'bandwidths test {bw["test"]:.3g}, history {bw["history"]:.3g}, observation {bw["observation"]:.3g}')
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
              f'rewards {p["rewards"]}, k {p["neighbours"]}, gamma {p["gamma"]}; value iteration {state} after '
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
    best = BestSettings(select_episodes=args.select_episodes)
    for field, value in (('states', args.state), ('rewards', args.rewards), ('neighbours', args.neighbours),
                         ('gammas', args.gamma)):
        if value:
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
            n_obs_centres=args.obs_centres or None, m=args.m, iters=args.iters, weights=args.weights,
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


# -- evaluate -------------------------------------------------------------------------------------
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
                                report=show, runner=runner, shares=shares)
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


# -- info / recover ---------------------------------------------------------------------------------
def cmd_info(args: argparse.Namespace) -> int:
    """Describe a bag (topics, counts, duration) after checking it through, or a model file."""
    from ppsr_ros.bagio import check_bag

    path = Path(args.path)
    if not path.exists():
        raise PpsrError(f'{path}: no such bag or model')
    if path.is_file():
        return _model_info(path)
    info = check_bag(path)
    print(f'bag:       {info.path}')
    print(f'files:     {", ".join(info.files)}')
    print(f'duration:  {info.duration_s:.3f} s')
    print(f'messages:  {info.message_count}')
    for t in info.topics.values():
        print(f'  {t.name:40s} {t.type:36s} {t.count:8d}')
    if info.custom:
        print('recorded:  ' + ', '.join(f'{k} {v}' for k, v in sorted(info.custom.items())))
    from ppsr_ros.worlds import WORLDS

    world = info.custom.get('world')
    if world and world not in WORLDS:
        known = ', '.join(sorted(WORLDS))
        print(f'note:      recorded in world {world!r:.40}, which this ppsr_ros does not know ({known}); '
              'ppsr train refuses it')
    print('checked:   every record and chunk checksum; counts and types as in metadata.yaml')
    return 0


def _model_info(path: Path) -> int:
    from ppsr_ros.model import load_model

    model = load_model(path)
    m = model.meta
    print(f'model:     {path} (id {model.model_id}, format {m["format_version"]}, ppsr_ros {m["code_version"]})')
    print(f'method:    {m["method"]}, d = {m["dim"]}, m = {m.get("m")}, k = {m["k"]}')
    print(f'world:     {m["world"]}{" (" + m["layout"] + " layout)" if m.get("layout") else ""}, '
          f'{m["obs_dim"]} values per observation, {m["n_actions"]} actions')
    a = model.arrays
    print(f'features:  {a["test_centres"].shape[0]} test and {a["hist_centres"].shape[0]} history basis functions, '
          f'{a["obs_centres"].shape[0]} observation centres')
    print('bandwidths: ' + ', '.join(f'{k} {v:.4g}' for k, v in m['bandwidths'].items()))
    t = m['training']
    bags = ', '.join(src['bag'] for src in m['sources'])
    print(f'data:      {t["traces"]} traces from {t["episodes"]} episodes of {bags}')
    if 'losses_after' in t:
        losses = ', '.join(f'{k} {t["losses_before"][k]:.4g} -> {v:.4g}' for k, v in t['losses_after'].items())
        print(f'priors:    {losses}')
    if model.has_policy:
        p = m['policy']
        print(f'policy:    {p.get("protocol", "paper")} protocol, state {p.get("state", "recursive")}, rewards '
              f'{p.get("rewards", "paper")}, k {p["neighbours"]}, gamma {p["gamma"]}, '
              f'{len(a["plan_actions"])} belief-point transitions')
    print(f'created:   {m["created"]}, training took {t["seconds"]:.1f} s')
    return 0


def cmd_recover(args: argparse.Namespace) -> int:
    """Rebuild ``metadata.yaml`` (and MCAP indexes) of a bag whose recorder was killed."""
    from ppsr_ros.bagio import recover_bag
    from ppsr_ros.traces import world_of_bag

    info = recover_bag(args.path)
    print(f'recovered {info.path}: {info.message_count} messages on {len(info.topics)} topics')
    kept = {k: v for k, v in info.custom.items() if k != 'writer'}
    if kept:
        print('custom data (from the files): ' + ', '.join(f'{k} {v}' for k, v in sorted(kept.items())))
    else:
        try:
            world = f'the world ({world_of_bag(info)}) follows from the topics'
        except PpsrError:
            world = 'no topic names a known world'
        print(f'no custom data in the files (not recorded by ppsr record?): {world}; layout and seed are unknown')
    return 0


def build_parser() -> argparse.ArgumentParser:
    from ppsr_ros.worlds import WORLDS

    worlds = sorted(WORLDS)
    layouts = sorted({layout for w in WORLDS.values() for layout in w.layouts})
    parser = _Parser(prog='ppsr', description='P-PSR for ROS 2: record bags, learn models, evaluate them, '
                     'inspect and recover bags.')
    parser.add_argument('--version', action='version', version=f'ppsr {__version__}')
    parser.add_argument('--debug', action='store_true', help='show the traceback of any failure')
    sub = parser.add_subparsers(dest='command', required=True, parser_class=_Parser)

    def verb(name: str, text: str) -> argparse.ArgumentParser:
        return sub.add_parser(name, help=text, description=text[0].upper() + text[1:] + '.')

    rec = verb('record', 'record random-exploration episodes with the real nodes')
    rec.add_argument('--world', choices=worlds, required=True, help='which simulator to record')
    rec.add_argument('--episodes', '--traces', dest='episodes', type=COUNT, required=True,
                     help='episodes to record (--traces is the old name)')
    rec.add_argument('--out', required=True, help='bag directory to create (must not exist)')
    rec.add_argument('--steps', type=COUNT, default=20, help='actions per episode (default 20)')
    rec.add_argument('--layout', choices=layouts, default='paper', help='room layout (default paper)')
    rec.add_argument('--seed', type=SEED, default=0, help='seed of the starts and the explorer (default 0)')
    rec.add_argument('--noise', type=_number(0.0), default=None, help='sensor noise (world default if omitted)')
    rec.add_argument('--rate', type=_number(0.0), default=0.0,
                     help='max actions per second (default 0: as fast as the simulator answers)')
    rec.add_argument('--namespace', type=_namespace, default='', help='node namespace (default /room or /pen)')
    rec.add_argument('--split-bytes', type=COUNT0, default=0,
                     help='split .mcap files at this many bytes (default 0: never)')
    rec.add_argument('--split-seconds', type=_number(0.0), default=0.0,
                     help='split .mcap files at this many seconds of data (default 0: never)')
    rec.add_argument('--log-dir', default='', help='where the nodes log (default next to the bag)')
    rec.add_argument('--quiet', action='store_true', help='no progress bar')
    rec.set_defaults(func=cmd_record)

    train = verb('train', 'learn a spectral TPSR or a P-PSR from bags and plan its policy')
    train.add_argument('bags', nargs='+', metavar='BAG')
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
    train.add_argument('--m', type=COUNT, default=20, help='P-PSR: singular vectors parameterising J (default 20)')
    train.add_argument('--iters', type=COUNT0, default=300, help='P-PSR: L-BFGS iterations (default 300)')
    train.add_argument('--weights', type=_number(0.0), nargs=3, default=[1.0, 1.0, 1.0],
                       metavar=('TC', 'LC1', 'LC2'), help='P-PSR: prior weights (default 1 1 1)')
    train.add_argument('--seed', type=SEED, default=0, help='seed of centres, subsampling and planning (default 0)')
    train.add_argument('--no-plan', action='store_true', help='learn only; no policy in the model')
    train.add_argument('--protocol', choices=['paper', 'best'], default='best',
                       help="planning protocol: 'paper' (5000 training traces x 3 steps, recursive filter, the paper's "
                            "rewards, k 10, gamma 0.95) or 'best' (simulated walks from uniform starts, state kind, "
                            "rewards, k and gamma chosen on selection starts) (default best)")
    train.add_argument('--plan-traces', type=COUNT, default=None,
                       help='traces for belief points (default 5000 paper; best: 60000 simulated walks)')
    train.add_argument('--plan-steps', type=COUNT, default=None, help='steps of each (default 3 paper, 5 best)')
    train.add_argument('--state', choices=['recursive', 'window-filter', 'window'], default=None,
                       help='best: fix the state kind instead of choosing it')
    train.add_argument('--rewards', choices=['paper', 'scaled'], default=None,
                       help='best: fix the reward scheme instead of choosing it')
    train.add_argument('--neighbours', type=COUNT, default=None,
                       help='k of the nearest-neighbour look-up (paper 10; best: chosen from 4, 10)')
    train.add_argument('--gamma', type=_number(0.0, 1.0, open_low=True, open_high=True), default=None,
                       help='discount of the value iteration (paper 0.95; best: chosen from 0.9, 0.95)')
    train.add_argument('--select-episodes', type=COUNT, default=500,
                       help='best: selection starts each candidate is run on (default 500)')
    train.add_argument('--scheduler', type=_scheduler, default=None, metavar='ADDRESS',
                       help='train on a Dask cluster, one bag per partition: a scheduler address (tcp://HOST:8786) '
                            'or local:N for N worker processes on this machine (default: in this process)')
    train.add_argument('--force', action='store_true', help='overwrite an existing model file')
    train.add_argument('--quiet', action='store_true', help='no progress bar')
    train.set_defaults(func=cmd_train)

    ev = verb('evaluate', 'closed-loop evaluation of models beside the optimum, the random agent and the oracle')
    ev.add_argument('models', nargs='+', metavar='MODEL')
    ev.add_argument('--episodes', type=COUNT, default=1000,
                    help='random start poses (default 1000, a few seconds; the reported results use 10000)')
    ev.add_argument('--seed', type=SEED, default=0, help='seed of the start poses (default 0)')
    ev.add_argument('--max-steps', type=COUNT, default=100, help='step cap per episode (default 100)')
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
    ev.set_defaults(func=cmd_evaluate)

    info = verb('info', 'check a bag through and say what is inside it, or what a model file holds')
    info.add_argument('path')
    info.set_defaults(func=cmd_info)

    recover = verb('recover', "rebuild the index and metadata of a killed recorder's bag")
    recover.add_argument('path')
    recover.set_defaults(func=cmd_recover)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ppsr``: the exit status (0, 1 bad data, 2 bad usage, 70 a bug, 130 interrupted)."""
    try:
        args = build_parser().parse_args(argv)
    except UsageError as exc:
        print(f'error: {one_line(exc)}', file=sys.stderr)
        return exc.exit_status
    try:
        return int(args.func(args))
    except PpsrError as exc:
        if args.debug:
            raise
        print(f'error: {one_line(exc)}', file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:
        print('interrupted', file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 -- a bug: one line unless --debug asks for the traceback
        if args.debug:
            raise
        print(f'internal error: {type(exc).__name__}: {one_line(exc)} (a bug in ppsr_ros; '
              f'ppsr --debug {args.command} ... shows the traceback)', file=sys.stderr)
        return EX_SOFTWARE


if __name__ == '__main__':
    raise SystemExit(main())
