"""``ppsr record`` end to end: real nodes, a bag of N episodes; Ctrl-C leaves nothing running."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import threading
from pathlib import Path

import pytest
from conftest import BIN, wait_for

from ppsr_ros.bagio import bag_info, read_messages
from ppsr_ros.traces import load_episodes

pytestmark = [pytest.mark.topic]


def _children_alive(ppid_marker: str) -> list[str]:
    out = subprocess.run(['ps', '-eo', 'pid,args'], capture_output=True, text=True).stdout
    return [line for line in out.splitlines() if ppid_marker in line and 'ps -eo' not in line]


def test_record_writes_n_episodes(tmp_path: Path) -> None:
    out = tmp_path / 'bags' / 'small'
    done = subprocess.run([str(BIN / 'ppsr'), 'record', '--world', 'pen', '--episodes', '4', '--steps', '5',
                           '--out', str(out), '--namespace', '/rec_cmd_pen', '--quiet', '--noise', '0.05'],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    episodes, report = load_episodes([out], 'pen')
    assert len(episodes) == 4 and report.steps == 20 and report.problems == []
    assert not (tmp_path / 'bags' / 'small.partial').exists()
    assert bag_info(out).custom['noise'] == '0.05'  # ppsr train names it (test_train_command.py)
    again = subprocess.run([str(BIN / 'ppsr'), 'record', '--world', 'pen', '--episodes', '1', '--out', str(out)],
                           capture_output=True, text=True, timeout=60)
    assert again.returncode != 0 and 'refusing to overwrite' in again.stderr
    # 4 x 5 actions, and 4 x 6 observations and labels; the simulator's startup state (episode 0, before the
    # first reset) is in the bag too when the recorder had matched it by then (about 1 run in 10 with the
    # cores busy): load_episodes leaves it out (no action follows it)
    labels = [(m.episode, m.step) for _, _, _, m in read_messages(out, ['/rec_cmd_pen/ground_truth'])]
    startup = labels.count((0, 0))
    assert labels[startup:] == [(e, s) for e in range(1, 5) for s in range(6)] and startup <= 1, labels
    assert bag_info(out).message_count == 4 * 5 * 3 + 4 * 2 + 2 * startup


def test_ctrl_c_stops_everything_and_marks_the_bag_partial(tmp_path: Path) -> None:
    out = tmp_path / 'interrupted'
    marker = str(out)
    proc = subprocess.Popen([str(BIN / 'ppsr'), 'record', '--world', 'room', '--episodes', '100000',
                             '--out', str(out), '--namespace', '/rec_cmd_int'],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    chunks: list[bytes] = []
    assert proc.stderr is not None
    reader = threading.Thread(target=lambda: chunks.extend(iter(lambda: os.read(proc.stderr.fileno(), 4096), b'')),
                              daemon=True)
    reader.start()

    def episodes_done() -> int:  # the progress bar: "recording [##...] N/100000 (r/s)"
        found = re.findall(r'recording \[[#.]*\] (\d+)/100000', b''.join(chunks).decode(errors='replace'))
        return int(found[-1]) if found else 0

    try:
        partial = tmp_path / 'interrupted.partial'
        # two episodes reported by the explorer: the recorder has had the first one's messages for a while
        assert wait_for(lambda: episodes_done() >= 2, 60.0), b''.join(chunks)
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    reader.join(timeout=10)
    err = b''.join(chunks).decode(errors='replace')
    assert proc.returncode == 130, err
    assert 'interrupted' in err and 'not presented as complete' in err
    assert not out.exists()
    info = bag_info(partial)  # closed cleanly: metadata written, readable
    assert info.message_count > 0
    assert wait_for(lambda: not _children_alive(marker), 10.0), _children_alive(marker)
