"""The demo pipeline on the tiny preset (seconds), and Ctrl-C in the middle of it."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import wait_for

pytestmark = [pytest.mark.topic, pytest.mark.slow, pytest.mark.timeout(900)]  # the demo has its own deadlines


def _session(sid: int) -> list[str]:
    """Processes still in the demo's session (every node it started inherits it)."""
    out = subprocess.run(['ps', '-eo', 'sid=,pid=,args='], capture_output=True, text=True).stdout
    return [line for line in out.splitlines() if line.split()[0] == str(sid)]


def _partial(out: Path) -> list[Path]:
    """The demo's recording in progress (its bag folder is ``room_bag.partial`` until the recording is complete)."""
    return sorted((out / 'work').glob('room_bag.partial/*.mcap'))


def test_tiny_demo_writes_the_report(tmp_path: Path) -> None:
    out = tmp_path / 'demo'
    done = subprocess.run([sys.executable, '-m', 'ppsr_ros.demo', '--preset', 'tiny', '--out', str(out)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    report = (out / 'README.md').read_text()
    for row in ('| optimal (exact fewest steps) |', '| random |', '| oracle (true pose, paper) |',
                '| oracle (true pose, best) |', '| spectral d=5 paper (spectral_paper) |',
                '| ppsr d=5 best (ppsr_best) |'):
        assert row in report, row
    assert report.count('- spectral_best: start') == 2 and report.count('- ppsr_best: start') == 2
    result = json.loads((out / 'evaluation.json').read_text())
    assert [a['method'] for a in result['agents']] == ['optimal', 'random', 'oracle', 'oracle', 'spectral',
                                                       'spectral', 'ppsr', 'ppsr']
    assert all(a['ratio_to_optimal'] >= 1.0 for a in result['agents'])
    # the best oracle is selected as the preset's best models were: on its 30 selection starts
    from ppsr_ros.demo import PRESETS

    oracle = next(a for a in result['agents'] if a['name'] == 'oracle (true pose, best)')
    assert oracle['select_episodes'] == PRESETS['tiny']['select_episodes'] == 30
    assert "settings chosen on 30 selection starts, as the `best` oracle's" in report
    for png in ('steps_room_paper.png', 'embedding_spectral_best.png', 'embedding_ppsr_best.png'):
        assert (out / png).stat().st_size > 5000, png
        assert f']({png})' in report


def test_ctrl_c_leaves_nothing_running_and_nothing_half_made(tmp_path: Path) -> None:
    out = tmp_path / 'interrupted'
    proc = subprocess.Popen([sys.executable, '-m', 'ppsr_ros.demo', '--preset', 'default', '--out', str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        assert wait_for(lambda: any(_partial(out)), 60.0)
        opened = _partial(out)[0].stat().st_size
        # interrupted once the recorder has flushed messages into the bag: mid-recording, not before it
        assert wait_for(lambda: _partial(out)[0].stat().st_size > opened, 60.0)
        os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the whole process group
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert 'demo interrupted' in err
    assert wait_for(lambda: not _session(proc.pid), 15.0), _session(proc.pid)
    assert not (out / 'work' / 'room_bag').exists()          # only the .partial recording, kept
    assert _partial(out) and _partial(out)[0].stat().st_size > opened
    assert not list((out / 'work').glob('*.npz')) and not (out / 'README.md').exists()
