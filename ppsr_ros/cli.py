"""``ppsr``: the command-line tool (record, info, recover).

Every command exits non-zero with a one-line reason on bad arguments or unreadable input.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from ppsr_ros.errors import PpsrError

__all__ = ['main']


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


def _stop(proc: subprocess.Popen[bytes], timeout: float = 10.0) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            return proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            return proc.wait(timeout=5.0)
    return int(proc.returncode)


def cmd_record(args: argparse.Namespace) -> int:
    """Start sim + recorder + explorer as real nodes and record ``--traces`` episodes."""
    out = Path(args.out)
    if out.exists():
        raise PpsrError(f'{out}: exists; refusing to overwrite a bag')
    if args.traces < 1 or args.steps < 1:
        raise PpsrError('--traces and --steps must be >= 1')
    partial = out.with_name(out.name + '.partial')
    if partial.exists():
        raise PpsrError(f'{partial}: a partial recording is in the way; remove it first')
    out.parent.mkdir(parents=True, exist_ok=True)
    namespace = args.namespace or f'/{args.world}'
    sim_params: dict[str, object] = {'seed': args.seed}
    if args.world == 'room':
        sim_params['layout'] = args.layout
        sim_module, obs_topic = 'sim_nodes.room_node', 'camera/image_raw'
    else:
        sim_module, obs_topic = 'sim_nodes.pen_node', 'tactile/pressures'
    if args.noise is not None:
        sim_params['noise'] = args.noise
    topics = f"['action', 'ground_truth', '{obs_topic}']"
    log_dir = Path(args.log_dir) if args.log_dir else partial.with_name(partial.name + '.logs')
    log_dir.mkdir(parents=True, exist_ok=True)
    procs: dict[str, subprocess.Popen[bytes]] = {}
    logs = {}
    env = dict(os.environ, PYTHONUNBUFFERED='1')

    def start(name: str, cmd: list[str], pipe: bool = False) -> subprocess.Popen[bytes]:
        logs[name] = open(log_dir / f'{name}.log', 'wb')  # noqa: SIM115 (closed below)
        procs[name] = subprocess.Popen(cmd, stdout=subprocess.PIPE if pipe else logs[name],
                                       stderr=logs[name], env=env)
        return procs[name]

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
        start('sim', _node_cmd(sim_module, namespace, sim_params))
        start('recorder', _node_cmd('ppsr_ros.recorder_node', namespace, {
            'output': str(partial), 'file_stem': out.name, 'topics': topics, 'max_file_bytes': args.split_bytes,
            'max_file_seconds': args.split_seconds}))
        explorer = start('explorer', _node_cmd('sim_nodes.explorer_node', namespace, {
            'episodes': args.traces, 'steps': args.steps, 'seed': args.seed + 1,
            'wait_for_subscribers': 1, 'observation_topic': obs_topic, 'progress': 'true',
            'rate': args.rate}), pipe=True)
        done = [0]

        def read_progress() -> None:
            assert explorer.stdout is not None
            for line in explorer.stdout:
                text = line.decode(errors='replace').strip()
                if text.startswith('progress '):
                    done[0] = int(text.split()[1].split('/')[0])
                    if not args.quiet:
                        _progress(done[0], args.traces, started, 'recording')
                else:
                    logs['explorer'].write(line)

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
        for name in ('explorer', 'recorder', 'sim'):  # the recorder closes the bag on SIGINT
            if name in procs:
                codes[name] = _stop(procs[name])
        for f in logs.values():
            f.close()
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
    partial.rename(out)
    shutil.rmtree(log_dir, ignore_errors=True)
    from ppsr_ros.bagio import bag_info

    info = bag_info(out)
    print(f'recorded {args.traces} episodes x {args.steps} steps into {out} '
          f'({info.message_count} messages, {time.monotonic() - started:.1f} s)')
    return 0


# -- info / recover ---------------------------------------------------------------------------------
def cmd_info(args: argparse.Namespace) -> int:
    """Describe a bag (topics, counts, duration)."""
    from ppsr_ros.bagio import bag_info

    path = Path(args.path)
    if not path.exists():
        raise PpsrError(f'{path}: no such bag or model')
    info = bag_info(path)
    print(f'bag:       {info.path}')
    print(f'files:     {", ".join(info.files)}')
    print(f'duration:  {info.duration_s:.3f} s')
    print(f'messages:  {info.message_count}')
    for t in info.topics.values():
        print(f'  {t.name:40s} {t.type:36s} {t.count:8d}')
    return 0


def cmd_recover(args: argparse.Namespace) -> int:
    """Rebuild ``metadata.yaml`` (and MCAP indexes) of a bag whose recorder was killed."""
    from ppsr_ros.bagio import recover_bag

    info = recover_bag(args.path)
    print(f'recovered {info.path}: {info.message_count} messages on {len(info.topics)} topics')
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='ppsr', description='P-PSR for ROS 2: record, inspect, recover bags.')
    sub = parser.add_subparsers(dest='command', required=True)

    rec = sub.add_parser('record', help='record random-exploration episodes with the real nodes')
    rec.add_argument('--world', choices=['room', 'pen'], required=True)
    rec.add_argument('--traces', type=int, required=True, help='number of episodes')
    rec.add_argument('--out', required=True, help='bag directory to create (must not exist)')
    rec.add_argument('--steps', type=int, default=20, help='actions per episode (default 20)')
    rec.add_argument('--layout', choices=['paper', 'swapped'], default='paper', help='room layout')
    rec.add_argument('--seed', type=int, default=0)
    rec.add_argument('--noise', type=float, default=None, help='sensor noise (world default if omitted)')
    rec.add_argument('--rate', type=float, default=0.0, help='max actions per second (0 = as fast as possible)')
    rec.add_argument('--namespace', default='', help='node namespace (default /room or /pen)')
    rec.add_argument('--split-bytes', type=int, default=0, help='split .mcap files at this size')
    rec.add_argument('--split-seconds', type=float, default=0.0, help='split .mcap files at this duration')
    rec.add_argument('--log-dir', default='', help='where the nodes log (default next to the bag)')
    rec.add_argument('--quiet', action='store_true', help='no progress bar')
    rec.set_defaults(func=cmd_record)

    info = sub.add_parser('info', help='what is inside a bag')
    info.add_argument('path')
    info.set_defaults(func=cmd_info)

    recover = sub.add_parser('recover', help="rebuild a killed recorder's bag")
    recover.add_argument('path')
    recover.set_defaults(func=cmd_recover)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ppsr``."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except PpsrError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    raise SystemExit(main())
