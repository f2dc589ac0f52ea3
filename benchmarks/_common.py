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
    """Train the benchmarks' P-PSR model (d = 5) on the paper-layout sample bag with ``ppsr train``.

    Full: the paper's 2000 basis functions and 500 centres; quick: 300 and 100.
    """
    import subprocess
    import sys

    root = Path(__file__).resolve().parent.parent
    size = (['--basis', '300', '--obs-centres', '100', '--plan-traces', '2000', '--select-episodes', '100'] if quick
            else ['--plan-traces', '20000', '--select-episodes', '300'])
    # the best protocol at its budget (about 10^5 belief-point transitions), with the window state
    subprocess.run([sys.executable, '-m', 'ppsr_ros.cli', 'train', str(root / 'bags' / 'room_paper'), '--method',
                    'ppsr', '--out', str(path), '--quiet', '--protocol', 'best', '--state', 'window', '--rewards',
                    'scaled', '--neighbours', '10', '--gamma', '0.9', *size], check=True, capture_output=True)
    return path
