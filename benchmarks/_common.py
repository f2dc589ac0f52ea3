"""Shared bits of the benchmark scripts: the machine description and the results file."""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path
from typing import Any

#: where each script writes ``<name>.json``; PPSR_BENCH_OUT overrides it (the quick mode of the tests)
RESULTS = Path(os.environ.get('PPSR_BENCH_OUT') or Path(__file__).resolve().parent.parent / 'results' / 'benchmarks')


def machine() -> dict[str, Any]:
    """What the figures were measured on."""
    cpu = platform.processor()
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                cpu = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    return {'cpu': cpu, 'cores': os.cpu_count(), 'python': platform.python_version(),
            'platform': platform.platform()}


def write(name: str, rows: list[dict[str, Any]]) -> Path:
    """Write ``results/benchmarks/<name>.json`` and print each row."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = RESULTS / f'{name}.json'
    out.write_text(json.dumps({'benchmark': name, 'when': time.strftime('%Y-%m-%dT%H:%M:%S'),
                               'machine': machine(), 'rows': rows}, indent=2) + '\n')
    for r in rows:
        print(json.dumps(r))
    print(f'written {out}')
    return out


def bench_model(path: Path, *, quick: bool) -> Path:
    """Train the benchmarks' P-PSR model (d = 5) on the paper-layout sample bag with the one training pipeline.

    The best protocol with the window state, scaled rewards, k 10, gamma 0.9; the history images projected on
    the room's default 56 axes (``ppsr_ros.worlds``). Full: the paper's 2000 basis
    functions and 500 centres, 20,000 simulated walks (about 10^5 belief-point transitions); quick: 300 and
    100 and 2000 walks.
    """
    from ppsr_ros.protocols import BestSettings
    from ppsr_ros.traces import load_episodes, make_traces
    from ppsr_ros.training import train_model

    root = Path(__file__).resolve().parent.parent
    episodes, _ = load_episodes([root / 'bags' / 'room_paper'], 'room', min_steps=7)
    sizes = {'n_basis': 300, 'n_obs_centres': 100} if quick else {}
    best = BestSettings(traces=2000 if quick else 20000, select_episodes=100 if quick else 300, states=('window',),
                        rewards=('scaled',), neighbours=(10,), gammas=(0.9,))
    model = train_model(make_traces(episodes, 7), world='room', method='ppsr', dim=5, layout='paper',
                        protocol='best', best=best, **sizes)
    return model.save(path, overwrite=True)


def walk_images() -> tuple[Any, Any]:
    """The live benchmarks' input: 256 random room actions (seed 0) and the images one robot sees after each,
    scaled as the learner sees them."""
    import numpy as np

    from sim_nodes.room import RoomEnv

    env = RoomEnv(1, seed=0)
    walk = np.random.default_rng(0).integers(0, 6, size=256)
    return walk, np.stack([env.step(walk[t:t + 1]).reshape(-1) for t in range(len(walk))]) / 255.0
