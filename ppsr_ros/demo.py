"""``make demo``: record, learn, plan, evaluate and drive the robot live, then write a report.

    python -m ppsr_ros.demo [--preset default|paper|tiny] [--out results/demo]

Stages (each shows its progress and time):

1. record room episodes with the real nodes over DDS (``ppsr record``: room_sim + explorer + recorder);
2. train a spectral and a P-PSR model from that bag (``ppsr_ros.training``, the pipeline of ``ppsr train``),
   each planned under the paper protocol and under ours (``ppsr_ros.protocols``);
3. evaluate them in the vectorised closed loop beside the optimum, the random agent and the true-pose oracle;
4. run ``room_sim`` + ``belief_runtime`` live for a few episodes from fixed start poses (our protocol's models);
5. write ``<out>/README.md`` (the evaluation table, the live episodes) and PNG figures.

Ctrl-C stops every process it started; a bag interrupted mid-recording stays ``*.partial`` and a
model is only ever written whole (temporary name, then rename), so nothing half-made is presented as
complete. The output folder is replaced at the start of a run (its previous report is moved aside to
``<out>.previous``).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from ppsr_ros.supervise import Supervisor

__all__ = ['PRESETS', 'main']

PRESETS: dict[str, dict[str, Any]] = {
    # scaled to finish in a few minutes on 2 cores
    'default': {'episodes': 300, 'steps': 20, 'basis': 1000, 'centres': 200, 'traces': 5000, 'iters': 300,
                'eval_episodes': 2000, 'max_steps': 100, 'live_episodes': 3, 'plan_traces': 10000,
                'select_episodes': 300, 'optimum_starts': 200},
    # the paper's sizes (5000 traces x 7 steps, 2000 basis, 500 centres, 10,000 evaluation episodes)
    'paper': {'episodes': 1000, 'steps': 25, 'basis': 2000, 'centres': 500, 'traces': 5000, 'iters': 300,
              'eval_episodes': 10000, 'max_steps': 100, 'live_episodes': 5, 'plan_traces': 20000,
              'select_episodes': 1000, 'optimum_starts': 500},
    # seconds: what the test suite runs
    'tiny': {'episodes': 40, 'steps': 12, 'basis': 200, 'centres': 40, 'traces': 400, 'iters': 30,
             'eval_episodes': 100, 'max_steps': 25, 'live_episodes': 2, 'plan_traces': 300,
             'select_episodes': 30, 'optimum_starts': 20},
}
LIVE_STARTS = np.array([[22.5, 36.0, 1.3], [12.0, 40.0, 0.3], [35.0, 38.0, 2.6], [40.0, 10.0, 1.6],
                        [6.0, 30.0, 0.8]])


def _stage(name: str):  # noqa: ANN202
    class Stage:
        def __enter__(self) -> Stage:
            self.t = time.monotonic()
            print(f'\n== {name}', flush=True)
            return self

        def __exit__(self, *exc: object) -> None:
            self.seconds = time.monotonic() - self.t
            if exc[0] is None:
                print(f'== {name}: done in {self.seconds:.1f} s', flush=True)

    return Stage()


def _run(cmd: list[str]) -> None:
    """Run a ``ppsr`` step in its own process; its output goes to the terminal."""
    proc = subprocess.Popen(cmd)
    try:
        code = proc.wait()
    except KeyboardInterrupt:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)
        raise
    if code in (130, -signal.SIGINT):  # the step saw the Ctrl-C first: the demo is interrupted too
        raise KeyboardInterrupt
    if code != 0:
        raise SystemExit(f'demo: step failed (exit {code}): {" ".join(cmd)}')


_READY_TIMEOUT_S = 120.0  # for the live stage's nodes to discover each other (a few seconds when idle)


def _wait_for_log(sup: Supervisor, name: str, lines: list[str], alive: tuple[str, ...], timeout: float) -> None:
    """Wait until process ``name``'s log holds every one of ``lines``, while the processes ``alive`` run.

    Raises:
        SystemExit: when one of them exits first, or after ``timeout`` seconds, saying which.
    """
    deadline = time.monotonic() + timeout
    while True:
        log = sup.log(name)
        missing = [line for line in lines if line not in log]
        if not missing:
            return
        gone = [n for n in alive if n in sup.exited()]
        if gone:
            raise SystemExit(f'demo: {gone[0]} exited early; see {sup.log_path(gone[0])}')
        if time.monotonic() > deadline:
            raise SystemExit(f'demo: {name} did not log {missing[0].strip()!r} within {timeout:.0f} s; '
                             f'see {sup.log_path(name)}')
        time.sleep(0.05)


def _live(model: Path, starts: np.ndarray, max_steps: int, log_dir: Path) -> list[dict[str, Any]]:
    """room_sim + belief_runtime as separate processes; episodes read back from a recording."""
    from ppsr_ros.traces import load_episodes
    from sim_nodes.room import RoomWorld, goal_mask

    ns = '/demo_live'
    bag = log_dir / 'live_bag'
    flat = '[' + ', '.join(repr(float(v)) for v in starts.ravel()) + ']'
    py = sys.executable
    from ppsr_ros.supervise import Supervisor

    with Supervisor(log_dir, new_session=False) as sup:  # stops every node, in reverse order, whatever happens
        sup.start('room_sim', [py, '-m', 'sim_nodes.room_node', '--ros-args', '-r', f'__ns:={ns}'])
        sup.start('recorder', [py, '-m', 'ppsr_ros.recorder_node', '--ros-args', '-r', f'__ns:={ns}',
                               '-p', f'output:={bag}', '-p', "topics:=['action', 'ground_truth', 'camera/image_raw']"])
        # the runtime waits for the recorder on its action topic, but the recorder subscribes to the
        # simulator's topics only once it has discovered them (on a loaded machine, after the episodes
        # were over): start the runtime once the recorder says it has them
        _wait_for_log(sup, 'recorder', [f'subscribed to {ns}/{t} ' for t in ('ground_truth', 'camera/image_raw')],
                      ('room_sim', 'recorder'), _READY_TIMEOUT_S)
        runtime = sup.start('belief_runtime', [py, '-m', 'ppsr_ros.runtime_node', '--ros-args', '-r', f'__ns:={ns}',
                                               '-p', f'model:={model}', '-p', f'episodes:={len(starts)}',
                                               '-p', f'max_steps:={max_steps}', '-p', f'start_states:={flat}',
                                               '-p', 'wait_for_subscribers:=2'])
        code = runtime.wait(timeout=60 + 2 * max_steps * len(starts))
        if code != 0:
            raise SystemExit(f'demo: belief_runtime failed (exit {code}); see {sup.log_path("belief_runtime")}')
    episodes, _ = load_episodes([bag], 'room', min_steps=0)
    world = RoomWorld()
    out = []
    for ep in episodes:
        reached = bool(goal_mask(world.render(ep.states[-1:]))[0])
        out.append({'episode': int(ep.episode), 'start': [round(float(v), 2) for v in ep.states[0]],
                    'steps': int(len(ep.actions)), 'reached_goal': reached,
                    'actions': ep.actions.tolist()})
        print(f'  live episode {ep.episode}: start {out[-1]["start"]}, {len(ep.actions)} actions, '
              f'{"reached the goal" if reached else "did not reach the goal"}', flush=True)
    return out


def _report(out: Path, preset: str, cfg: dict[str, Any], result: dict[str, Any], live: dict[str, list],
            timings: dict[str, float], figures: list[Path]) -> Path:
    from ppsr_ros.training import history_components_for

    lines = [f'# ppsr_ros demo report (preset `{preset}`)', '',
             f'Recorded {cfg["episodes"]} room episodes x {cfg["steps"]} random actions with the real nodes, trained a '
             f'spectral TPSR and a P-PSR (d = 5, {cfg["basis"]} basis functions, {cfg["centres"]} observation '
             f'centres, each history image on its {history_components_for("room")} leading '
             f'principal axes, at most {cfg["traces"]} traces of 7 steps), planned each under the paper protocol and '
             f'ours (`best`: {cfg["plan_traces"]} simulated walks for the belief points, settings chosen on '
             f'{cfg["select_episodes"]} selection starts, as the `best` oracle\'s) and evaluated on '
             f'{result["episodes"]} random starts (cap {result["max_steps"]} steps; the optimum on the first '
             f'{result["optimum_starts"]}).', '',
             '| agent | mean steps | median steps | success | x optimum | mean reward |',
             '| --- | --- | --- | --- | --- | --- |']
    for a in result['agents']:
        lines.append(f'| {a["name"]} | {a["mean_steps"]:.1f} | {a["median_steps"]:.1f} | '
                     f'{100 * a["success_rate"]:.1f} % | {a["ratio_to_optimal"]:.2f} | {a["mean_reward"]:.1f} |')
    lines += ['', '## Live: room_sim + belief_runtime over DDS', '']
    for method, eps in live.items():
        for e in eps:
            lines.append(f'- {method}: start {e["start"]}, {e["steps"]} actions, '
                         f'{"**reached the goal**" if e["reached_goal"] else "did not reach the goal"}')
    lines += ['', '## Figures', ''] + [f'![{f.stem}]({f.name})' for f in figures]
    lines += ['', '## Time per stage', ''] + [f'- {k}: {v:.1f} s' for k, v in timings.items()]
    lines += ['', 'One run, one seed: see `results/evaluation/` for the paper-size comparison over several seeds.']
    path = out / 'README.md'
    path.write_text('\n'.join(lines) + '\n')
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='python -m ppsr_ros.demo', description=__doc__.splitlines()[0])
    parser.add_argument('--preset', choices=sorted(PRESETS), default=os.environ.get('PRESET') or 'default')
    parser.add_argument('--out', default='results/demo')
    parser.add_argument('--seed', type=int, default=0)
    args = parser.parse_args(argv)
    cfg = PRESETS[args.preset]
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', str(os.getpid() % 100 + 1))
    out = Path(args.out)
    if out.exists():
        previous = out.with_name(out.name + '.previous')
        shutil.rmtree(previous, ignore_errors=True)
        out.rename(previous)
    out.mkdir(parents=True)
    work = out / 'work'
    work.mkdir()
    ppsr = [sys.executable, '-m', 'ppsr_ros.cli']
    timings: dict[str, float] = {}
    started = time.monotonic()
    try:
        with _stage('1/5 record room episodes (room_sim + explorer + recorder over DDS)') as s:
            bag = work / 'room_bag'
            _run(ppsr + ['record', '--world', 'room', '--episodes', str(cfg['episodes']), '--steps', str(cfg['steps']),
                         '--seed', str(args.seed), '--out', str(bag)])
        timings['record'] = s.seconds
        models = {}
        with _stage('2/5 train spectral and P-PSR, each planned under the paper protocol and ours') as s:
            import copy

            from ppsr_ros.model import load_model
            from ppsr_ros.planning import revisit_label
            from ppsr_ros.protocols import BestSettings
            from ppsr_ros.traces import load_episodes, make_traces
            from ppsr_ros.training import plan_model, subsample, train_model

            episodes, _ = load_episodes([bag], 'room')
            traces = subsample(make_traces(episodes, 7), cfg['traces'], args.seed)
            for method in ('spectral', 'ppsr'):
                learned = train_model(traces, world='room', method=method, dim=5, seed=args.seed, layout='paper',
                                      n_basis=cfg['basis'], n_obs_centres=cfg['centres'], iters=cfg['iters'],
                                      protocol=None, sources=[{'bag': str(bag)}])
                for proto in ('paper', 'best'):
                    best = BestSettings(traces=cfg['plan_traces'], select_episodes=cfg['select_episodes'])
                    model = plan_model(copy.deepcopy(learned), traces, protocol=proto, seed=args.seed, best=best)
                    key = f'{method}_{proto}'
                    models[key] = model.save(work / f'{key}.npz')
                    p = model.meta['policy']
                    print(f'  {key}: state {p["state"]}, rewards {p["rewards"]}, k {p["neighbours"]}, '
                          f'gamma {p["gamma"]}, explore {p.get("explore", 0.0):g}, revisit {revisit_label(p)}',
                          flush=True)
        timings['train'] = s.seconds
        with _stage('3/5 evaluate: optimum, random, oracle, spectral, P-PSR') as s:
            from ppsr_ros.evaluation import run_evaluation
            from ppsr_ros.figures import bars, embedding

            loaded = [(m, load_model(p)) for m, p in models.items()]
            result = run_evaluation(loaded, episodes=cfg['eval_episodes'], seed=args.seed + 100,
                                    max_steps=cfg['max_steps'], optimum_starts=cfg['optimum_starts'],
                                    report=lambda r: print(f'  {r["name"]:44s} mean steps {r["mean_steps"]:6.1f}  '
                                                           f'success {r["success_rate"]:6.1%}  x optimum '
                                                           f'{r["ratio_to_optimal"]:5.2f}', flush=True))
            (out / 'evaluation.json').write_text(json.dumps(result, indent=2) + '\n')
            figures = [bars(result, out)]
            figures += [embedding(m, traces, out / f'embedding_{name}.png', title=name) for name, m in loaded
                        if name.endswith('_best')]
        timings['evaluate'] = s.seconds
        live: dict[str, list] = {}
        with _stage('4/5 live: room_sim + belief_runtime (the best-protocol models)') as s:
            for method, path in ((k, v) for k, v in models.items() if k.endswith('_best')):
                log_dir = work / f'live_{method}'
                log_dir.mkdir()
                print(f'  {method}:', flush=True)
                live[method] = _live(path, LIVE_STARTS[:cfg['live_episodes']], cfg['max_steps'], log_dir)
        timings['live'] = s.seconds
        with _stage('5/5 report') as s:
            timings['total'] = time.monotonic() - started
            report = _report(out, args.preset, cfg, result, live, timings, figures)
        print(f'\nreport: {report}  ({timings["total"]:.0f} s in all)')
        return 0
    except KeyboardInterrupt:
        print('\ndemo interrupted: every process it started is stopped; nothing unfinished is presented as '
              f'complete (a partial recording stays *.partial under {work})', file=sys.stderr)
        return 130


if __name__ == '__main__':
    raise SystemExit(main())
