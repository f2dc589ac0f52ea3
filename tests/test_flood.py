"""A live loop under a flood of bad images while some good ones are lost (``scripts/flood_and_drop.py``).

``room_sim`` and ``belief_runtime`` are separate processes; a relay in the test loses a fifth of the
simulator's images and a flooder sends thousands of images nobody asked for. The runtime must go on
(asking again for what was lost, ending an episode as failed when it stays lost), and no action may
come from an observation that did not reach it as the answer to its own action.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from conftest import REPO

sys.path.insert(0, str(REPO / 'scripts'))
from flood_and_drop import run_flood  # noqa: E402

pytestmark = pytest.mark.topic


def test_the_runtime_goes_on_through_a_flood_and_lost_images(small_room_model: Path, processes) -> None:
    result = run_flood(processes, small_room_model, flood=4000, drop=0.2, episodes=4, seed=3, ns='/flood_test',
                       observation_timeout=0.3, max_steps=20, deadline_s=240.0)
    assert result.returncode == 0, result.report
    assert result.flood_sent == 4000
    assert result.dropped > 0                      # good images were lost ...
    assert result.report['episodes'] >= 4          # ... and the runtime went on
    assert result.report['resent'] > 0             # by asking for them again
    assert result.actions and result.uncaused() == []
    rejected = result.report['rejected']
    assert rejected['encoding'] > 0 and rejected['size'] > 0 and rejected['stamp'] > 0, rejected
