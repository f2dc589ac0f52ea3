"""``scripts/reproduce_paper.py --reuse-models``: a kept planned model is reused only when it was planned from
the very learned model of the run, with the run's protocol and budget (no rclpy)."""

from __future__ import annotations

import sys
from pathlib import Path

from conftest import REPO

from ppsr_ros.model import load_model
from ppsr_ros.protocols import BestSettings

sys.path.insert(0, str(REPO / 'scripts'))
import reproduce_paper  # noqa: E402

# the small test models' planning (tests/conftest.py, _small_room_model)
SMALL_BEST = dict(traces=3000, steps=4, select_episodes=20, states=('window',), rewards=('scaled',),
                  neighbours=(4,), gammas=(0.9,), explores=(0.0,))


def test_a_kept_plan_is_reused_only_from_its_own_learned_model(small_room_model: Path,
                                                               projected_room_model: Path) -> None:
    raw, projected = load_model(small_room_model), load_model(projected_room_model)
    best = BestSettings(**SMALL_BEST)
    assert reproduce_paper._same_plan(raw, 'best', best, raw)
    assert reproduce_paper._same_plan(projected, 'best', best, projected)
    # learned with another history map (the projection the run asks for, or none): planned again
    assert not reproduce_paper._same_plan(raw, 'best', best, projected)
    assert not reproduce_paper._same_plan(projected, 'best', best, raw)
    # the same settings but other operators (another learned model): planned again
    other = load_model(small_room_model)
    other.arrays['operators'] = other.arrays['operators'] * (1 + 1e-12)
    assert not reproduce_paper._same_plan(raw, 'best', best, other)
    # another protocol or budget
    assert not reproduce_paper._same_plan(raw, 'paper', best, raw)
    assert not reproduce_paper._same_plan(raw, 'best', BestSettings(**{**SMALL_BEST, 'traces': 6000}), raw)
