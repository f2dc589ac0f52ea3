"""``scripts/reproduce_paper.py --reuse-models``: a kept planned model is reused only when it was planned from
the very learned model of the run, with the run's protocol and budget (no rclpy)."""

from __future__ import annotations

import sys
from pathlib import Path

from conftest import REPO, SMALL_BEST

from ppsr_ros.model import load_model
from ppsr_ros.protocols import BestSettings

sys.path.insert(0, str(REPO / 'scripts'))
import reproduce_paper  # noqa: E402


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
    # the other state search: planned again; a record from before state_search existed was the screen's
    screen = BestSettings(**SMALL_BEST, state_search='screen')
    assert best.state_search == 'each' and not reproduce_paper._same_plan(raw, 'best', screen, raw)
    older = load_model(small_room_model)
    del older.meta['policy']['selection']['settings']['state_search']
    assert reproduce_paper._same_plan(older, 'best', screen, older)
    assert not reproduce_paper._same_plan(older, 'best', best, older)
    # a record from before the radius searched the exact rule alone; without the memory no radius is ever run
    before = load_model(small_room_model)
    for key in ('revisit_radii', 'max_revisit_radius'):
        del before.meta['policy']['selection']['settings'][key]
    assert reproduce_paper._same_plan(before, 'best', BestSettings(**SMALL_BEST, revisit_radii=(0.0,)), before)
    assert not reproduce_paper._same_plan(before, 'best', best, before)
    before.meta['policy']['selection']['settings']['revisits'] = ['same']
    assert reproduce_paper._same_plan(before, 'best', BestSettings(**SMALL_BEST, revisits=('same',)), before)
