"""The benchmark scripts in their quick mode, so that they cannot rot (no timing is asserted)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO

# the quick benchmarks take about 40 s idle on the suite's small model (2.5 minutes when each trained its own)
# and longer with the cores busy: their own deadline (900 s)
# bounds them, not the suite's default per-test timeout
pytestmark = [pytest.mark.slow, pytest.mark.topic, pytest.mark.timeout(1200)]


def test_every_benchmark_runs_and_reports_against_its_floor(tmp_path: Path, small_room_model: Path) -> None:
    from ppsr_ros.model import load_model

    out = tmp_path / 'bench'
    done = subprocess.run([sys.executable, str(REPO / 'benchmarks' / 'run_all.py'), '--quick', '--out', str(out),
                           '--model', str(small_room_model)], capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    # the user's model, not the benchmarks' own, is the one evaluated
    points = f'{len(load_model(small_room_model).policy().actions)} belief points'
    assert points in json.loads((out / 'evaluation_time.json').read_text())['rows'][0]['figure']
    summary = json.loads((tmp_path / 'benchmarks.quick.json').read_text())
    assert summary['failed'] == []
    scripts = {r['script'] for r in summary['rows']}
    assert scripts == {f'benchmarks/{p.stem}.py' for p in (REPO / 'benchmarks').glob('*.py')
                       if not p.stem.startswith('_') and p.stem != 'run_all'}
    for row in summary['rows']:
        assert {'figure', 'unit', 'median', 'floor', 'ratio_to_floor', 'target', 'command'} <= set(row)
        assert row['median'] > 0 and row['floor'] > 0
    assert (tmp_path / 'benchmarks.quick.md').read_text().count('\n| ') >= len(summary['rows'])
    # the float32 prototype is the package's step in float32: its states near float64's, its choices nearly all
    # the same along the evaluation's trajectories (a prototype summing the wrong centres would be far off)
    f32 = next(r for r in summary['rows'] if r['figure'].startswith('float32 prototype along'))
    assert f32['states'] > 100 and f32['median'] < 1e-3 and f32['differ_share'] < 0.05


def test_the_benchmarks_own_model_is_a_planned_window_state_model(tmp_path: Path) -> None:
    """What ``make bench`` without ``MODEL`` measures (the test above passes the suite's model instead)."""
    sys.path.insert(0, str(REPO / 'benchmarks'))
    try:
        from _common import bench_model
    finally:
        sys.path.remove(str(REPO / 'benchmarks'))
    from ppsr_ros.model import load_model

    model = load_model(bench_model(tmp_path / 'm.npz', quick=True))
    assert model.meta['method'] == 'ppsr' and model.meta['dim'] == 5
    assert model.state_kind == 'window'
    assert len(model.policy().actions) > 0 and model.policy().converged
