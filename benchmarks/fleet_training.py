"""Training from a fleet's bags on a Dask LocalCluster: throughput with 1 and 2 workers, and peak memory
of the driver and of each worker against the single-process run, on many bags and on a tenth of them.

    python benchmarks/fleet_training.py --bags /tmp/fleet/bag_* [--few 4] [--basis 2000] [--centres 500]
    python benchmarks/fleet_training.py --quick        # the sample bags at toy sizes, two runs only (CI)

Make a fleet with ``ppsr record`` (e.g. 40 bags: ``for i in $(seq 40); do ppsr record --world room
--episodes 50 --out /tmp/fleet/bag_$i --seed $i; done``). Every configuration runs in a process of its
own, so each peak (``ru_maxrss``) is that configuration's: the single-process run is what ``ppsr
train`` does without ``--scheduler`` (every bag read into memory, all windows kept); the cluster runs
are ``ppsr train --scheduler local:N`` (the driver holds digests and statistics, a worker one bag at a
time). The model is P-PSR at d = 5 without planning; all windows of every bag are training traces
(``--traces 0``), so the data grows with the fleet.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import write  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def _peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def one(config: dict) -> dict:
    """Child process: train once as ``config`` says; report time, peaks and the arrays' digest."""
    import numpy as np

    from ppsr_ros.training import train_model

    started = time.perf_counter()
    common = dict(world='room', method='ppsr', dim=5, seed=0, protocol=None, iters=config['iters'],
                  n_basis=config['basis'], n_obs_centres=config['centres'])
    workers: dict = {}
    if config['workers'] == 0:
        from ppsr_ros.traces import load_episodes, make_traces

        episodes, _ = load_episodes(config['bags'], 'room', min_steps=7)
        traces = make_traces(episodes, 7)
        del episodes
        model = train_model(traces, **common)
        n = len(traces)
    else:
        from ppsr_ros.cluster import DaskRunner
        from ppsr_ros.partitions import BagPartitions

        with DaskRunner(f'local:{config["workers"]}') as runner:
            with BagPartitions(config['bags'], world='room', k=3, runner=runner) as source:
                model = train_model(source, **common)
                n = source.n_traces
            workers = runner.client.run(_peak_mib)
    seconds = time.perf_counter() - started
    out = Path(config['out'])
    model.save(out, overwrite=True)
    return {'seconds': seconds, 'traces': n, 'driver_peak_mib': _peak_mib(),
            'worker_peak_mib': max(workers.values()) if workers else None,
            'workers': config['workers'], 'bags': len(config['bags']), 'model': str(out),
            'nbytes': int(sum(np.asarray(a).nbytes for a in model.arrays.values()))}


def run(config: dict) -> dict:
    done = subprocess.run([sys.executable, __file__, '--one', json.dumps(config)], capture_output=True, text=True,
                          timeout=3600)
    if done.returncode != 0:
        raise RuntimeError(f'configuration {config["workers"]} workers, {len(config["bags"])} bags failed:\n'
                           + done.stderr[-3000:])
    result = json.loads(done.stdout.strip().splitlines()[-1])
    who = f'{config["workers"]} worker(s)' if config['workers'] else 'single process'
    print(f'  {len(config["bags"]):3d} bags, {who:15s}: {result["traces"]} traces in {result["seconds"]:.1f} s '
          f'({result["traces"] / result["seconds"]:.0f} traces/s), driver peak {result["driver_peak_mib"]:.0f} MiB'
          + (f', worker peak {result["worker_peak_mib"]:.0f} MiB' if result['worker_peak_mib'] else ''), flush=True)
    return result


def largest_difference(a: str, b: str) -> float:
    import numpy as np

    from ppsr_ros.model import load_model

    ma, mb = load_model(a), load_model(b)
    worst = 0.0
    for name, x in ma.arrays.items():
        x, y = np.asarray(x, np.float64), np.asarray(mb.arrays[name], np.float64)
        if x.size:
            worst = max(worst, float(np.abs(x - y).max() / max(np.abs(x).max(), 1e-300)))
    return worst


def main() -> None:
    if len(sys.argv) > 2 and sys.argv[1] == '--one':
        print(json.dumps(one(json.loads(sys.argv[2]))))
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--bags', nargs='+', default=None, help='the fleet (default with --quick: the sample bags)')
    parser.add_argument('--few', type=int, default=0, help='bags of the small run (default: a tenth, at least 1)')
    parser.add_argument('--basis', type=int, default=2000)
    parser.add_argument('--centres', type=int, default=500)
    parser.add_argument('--iters', type=int, default=300)
    parser.add_argument('--quick', action='store_true')
    args = parser.parse_args()
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    bags = args.bags or [str(ROOT / 'bags' / 'room_paper'), str(ROOT / 'bags' / 'room_swapped')]
    if args.quick:
        args.basis, args.centres, args.iters = 100, 30, 10
    few = bags[:args.few or max(1, len(bags) // 10)]
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        def config(workers: int, which: list[str], name: str) -> dict:
            return {'workers': workers, 'bags': which, 'basis': args.basis, 'centres': args.centres,
                    'iters': args.iters, 'out': str(Path(d) / f'{name}.npz')}

        single = run(config(0, bags, 'single'))
        two_w = run(config(2, bags, 'two'))
        if args.quick:  # only that the script works: the other runs are the same code at other sizes
            one_w, few_two, few_single = two_w, two_w, single
        else:
            one_w = run(config(1, bags, 'one'))
            few_two = run(config(2, few, 'few_two'))
            few_single = run(config(0, few, 'few_single'))
        diff = largest_difference(single['model'], two_w['model'])
        diff1 = largest_difference(single['model'], one_w['model'])
    print(f'largest relative difference of the arrays from the single-process model: 1 worker {diff1:.2g}, '
          f'2 workers {diff:.2g}')
    command = 'python benchmarks/fleet_training.py --bags BAGS'
    shared = {'bags': len(bags), 'few': len(few), 'traces': single['traces'], 'basis': args.basis,
              'centres': args.centres, 'largest_relative_difference': {'1 worker': diff1, '2 workers': diff},
              'runs': [single, one_w, two_w, few_two, few_single], 'command': command}
    rows = [
        {'figure': f'fleet training throughput with 2 workers, {len(bags)} bags, against 1 worker',
         'unit': 'traces/s',
         'median': two_w['traces'] / two_w['seconds'], 'floor': one_w['traces'] / one_w['seconds'],
         'floor_what': '1 worker of a LocalCluster, same bags, same run',
         'ratio_to_floor': one_w['seconds'] / two_w['seconds'],
         'single_process_traces_per_s': single['traces'] / single['seconds'],
         'target': 'none set (issue 18 asks for 1 and 2 workers side by side)', **shared},
        {'figure': f'fleet training peak memory per worker, {len(bags)} bags against {len(few)}', 'unit': 'MiB',
         'median': two_w['worker_peak_mib'], 'floor': few_two['worker_peak_mib'],
         'floor_what': f'the same with {len(few)} bags',
         'ratio_to_floor': two_w['worker_peak_mib'] / few_two['worker_peak_mib'],
         'target': f'must not grow like the data ({len(bags) / len(few):.0f}x)', **shared},
        {'figure': f'fleet training peak memory of the driver, {len(bags)} bags, against the single process',
         'unit': 'MiB', 'median': two_w['driver_peak_mib'], 'floor': single['driver_peak_mib'],
         'floor_what': f'ppsr train in one process on the same bags ({few_single["driver_peak_mib"]:.0f} MiB on '
                       f'{len(few)} bags); the driver on {len(few)} bags: {few_two["driver_peak_mib"]:.0f} MiB',
         'ratio_to_floor': two_w['driver_peak_mib'] / single['driver_peak_mib'],
         'target': f'must not grow like the data ({len(bags) / len(few):.0f}x)', **shared},
    ]
    write('fleet_training', rows)


if __name__ == '__main__':
    main()
