"""``ppsr record``: record random-exploration episodes with the real nodes."""

from __future__ import annotations

import argparse
import shutil
import signal
import sys
import threading
import time
from pathlib import Path

from ppsr_ros.cli._args import (
    COUNT,
    COUNT0,
    SEED,
    _check_output,
    _namespace,
    _number,
    _progress,
)
from ppsr_ros.errors import PpsrError, UsageError

HELP = 'record random-exploration episodes with the real nodes'


def add_arguments(rec: argparse.ArgumentParser, worlds: list[str], layouts: list[str]) -> None:
    """The verb's options."""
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
                  'steps': args.steps, **({'noise': args.noise} if args.noise is not None else {})}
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


main = cmd_record
