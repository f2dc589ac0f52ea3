"""``make bench``: run every benchmark script and collect their figures.

    python benchmarks/run_all.py [--quick] [--out DIR]
    python benchmarks/run_all.py --model MODEL  # the live-step, latency and evaluation figures of your model
    python benchmarks/run_all.py --summarise    # rebuild the summary after rerunning one script

Writes ``<DIR>/<name>.json`` per script, ``<DIR>/../benchmarks.json`` (all rows) and
``<DIR>/../benchmarks.md`` (figures, floors and targets; README.md's Benchmarks section summarises
it). ``--quick`` runs each script at toy sizes so that CI keeps them working; its figures mean
nothing and nothing asserts them.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

SCRIPTS: dict[str, tuple[list[str], list[str]]] = {
    # name: (full arguments, quick arguments)
    'filter_step': ([], ['--quick']),
    'live_options': ([], ['--quick']),
    'runtime_latency': ([], ['--quick']),
    'train_time': ([], ['--traces', '300', '--basis', '100', '--centres', '30', '--iters', '10', '--repeats', '1']),
    'recorder_throughput': ([], ['--rates', '500', '--seconds', '0.5']),
    'evaluation_time': ([], ['--quick']),
    'room_steps': ([], ['--robots', '200', '--steps', '5', '--repeats', '1']),
    # full: the two sample bags; the fleet figures in the README come from --bags of 40 recorded bags
    'fleet_training': ([], ['--quick']),
}
# without --model: the benchmarks' own
TAKES_MODEL = ('filter_step', 'live_options', 'runtime_latency', 'evaluation_time')


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true')
    parser.add_argument('--summarise', action='store_true',
                        help="only rebuild the summary from the scripts' JSON files (after rerunning one script)")
    parser.add_argument('--out', default=str(ROOT / 'results' / 'benchmarks'))
    parser.add_argument('--model', default='',
                        help=f'a model file (ppsr train) for {", ".join(TAKES_MODEL)} instead of the benchmarks\' own')
    args = parser.parse_args()
    if args.model and not Path(args.model).is_file():
        parser.error(f'--model {args.model}: no such file')
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PPSR_BENCH_OUT=str(out), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    env.setdefault('ROS_DOMAIN_ID', str(os.getpid() % 100 + 1))
    rows, failed = [], []
    for name, (full, quick) in SCRIPTS.items():
        t = time.monotonic()
        if not args.summarise:
            print(f'== {name}', flush=True)
            model = ['--model', str(Path(args.model).resolve())] if args.model and name in TAKES_MODEL else []
            done = subprocess.run([sys.executable, str(HERE / f'{name}.py'), *(quick if args.quick else full), *model],
                                  env=env)
            if done.returncode != 0:
                failed.append(name)
                continue
        for row in json.loads((out / f'{name}.json').read_text())['rows']:
            rows.append({'script': f'benchmarks/{name}.py', **row})
        if not args.summarise:
            print(f'== {name}: {time.monotonic() - t:.1f} s', flush=True)
    machine = json.loads((out / 'room_steps.json').read_text())['machine'] if (out / 'room_steps.json').exists() else {}
    summary = {'quick': args.quick, 'machine': machine, 'rows': rows, 'failed': failed}
    stem = 'benchmarks.quick' if args.quick else 'benchmarks'
    (out.parent / f'{stem}.json').write_text(json.dumps(summary, indent=2))
    lines = ['# Benchmarks' + (' (quick mode: toy sizes, figures meaningless)' if args.quick else ''), '',
             f'Machine: {machine.get("cpu", "?")}, {machine.get("cores", "?")} cores. Each row: the median, the '
             'floor measured in the same run, their ratio, the target. Reproduce with the command shown.', '',
             '| figure | median | floor | ratio | target | where the time goes (measured) | command |',
             '| --- | --- | --- | --- | --- | --- | --- |']
    for r in rows:
        extra = f', p99 {r["p99"]:.2f}' if 'p99' in r else ''
        stages = next(((k.rsplit('_', 1)[1], v) for k, v in r.items() if k.startswith('stages_') and v), None)
        where = ', '.join(f'{name} {value:.3g} {stages[0]}' for name, value in stages[1].items()
                          if value is not None) if stages else ''
        lines.append(f'| {r["figure"]} | {r["median"]:.4g} {r["unit"]}{extra} | {r["floor"]:.4g} {r["unit"]} '
                     f'({r["floor_what"]}) | {r["ratio_to_floor"]:.3g} | {r["target"]} | {where} | '
                     f'`{r["command"]}` |')
    (out.parent / f'{stem}.md').write_text('\n'.join(lines) + '\n')
    print(f'wrote {out.parent / (stem + ".md")}' + (f'; FAILED: {failed}' if failed else ''))
    return 1 if failed else 0


if __name__ == '__main__':
    raise SystemExit(main())
