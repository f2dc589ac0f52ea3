"""``scripts/reproduce_paper.py --reuse-models``: a kept planned model is reused only when it was planned from
the very learned model of the run, with the run's protocol and budget (no rclpy)."""

from __future__ import annotations

import json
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


def _args(*extra: str):  # noqa: ANN202
    return reproduce_paper.make_parser().parse_args(['--bag', 'paper=unused', *extra])


EVALUATION = REPO / 'results' / 'evaluation'


BAGS = {'paper': '/tmp/evalbags/room_paper_1000x25', 'swapped': '/tmp/evalbags/room_swapped_1000x25',
        'pen': '/tmp/evalbags/pen_1000x25'}  # the README's bags, as the cells record them
#: the previous round's room cells were learned from bags of an earlier recording
OLD_BAGS = {**BAGS, 'paper': '/tmp/exp/room_paper_1000', 'swapped': '/tmp/exp/room_swapped_1000'}


def _kept(folder: Path, task: str, seed: int, *extra: str, bags: dict[str, str] = BAGS) -> str | None:
    cell = json.loads((folder / f'{task}_seed{seed}.json').read_text())
    return reproduce_paper.kept_cell_differs(cell, reproduce_paper.cell_wanted(task, bags[task], seed, _args(*extra)))


def test_a_kept_cell_is_resumed_only_under_the_settings_it_was_made_with() -> None:
    # the committed round under every default is the default command's, each cell of it
    for task, extra in (('paper', ()), ('pen', ()), ('swapped', ('--optimum-starts', '300'))):
        for seed in (0, 1, 2):
            assert _kept(EVALUATION, task, seed, *extra) is None
    # the same cells are not another run's: each differing setting is named with both values
    said = _kept(EVALUATION, 'paper', 0, '--state-search', 'screen')
    assert said is not None and 'state_search each (this run: screen)' in said
    assert 'optimum_starts 1000 (this run: 300)' in str(_kept(EVALUATION, 'paper', 0,
                                                                '--optimum-starts', '300'))
    assert 'episodes 10000 (this run: 500)' in str(_kept(EVALUATION, 'pen', 1, '--episodes', '500'))
    assert 'dim 5 (this run: 8)' in str(_kept(EVALUATION, 'pen', 1, '--dim', '8'))
    assert 'history_components 56 (this run: 0)' in str(_kept(EVALUATION, 'paper', 2,
                                                               '--history-components', '0'))
    assert 'models' in str(_kept(EVALUATION, 'paper', 2, '--methods', 'ppsr'))
    # the round made before those settings existed (no memory, the state on the screen; no dim recorded): the
    # commands it was made with resume it, the defaults do not
    old = EVALUATION / 'screen_no_memory'
    for task, extra in (('paper', ()), ('pen', ()), ('swapped', ('--optimum-starts', '300'))):
        assert _kept(old, task, 1, '--state-search', 'screen', '--revisits', 'same', *extra, bags=OLD_BAGS) is None
        assert 'revisits' in str(_kept(old, task, 1, '--state-search', 'screen', *extra, bags=OLD_BAGS))
    assert 'dim 5 (this run: 8)' in str(_kept(old, 'paper', 0, '--state-search', 'screen', '--revisits', 'same',
                                              '--dim', '8', bags=OLD_BAGS))
    # nor from another bag: the same settings on the README's new recording are another cell
    assert 'bag /tmp/exp/room_paper_1000 (this run: /tmp/evalbags/room_paper_1000x25)' in str(
        _kept(old, 'paper', 1, '--state-search', 'screen', '--revisits', 'same'))
    # older still: its plans recorded no selection settings, so no run can say it is the same
    assert 'planned before its selection settings were recorded' in str(
        _kept(EVALUATION / 'greedy', 'pen', 0, '--state-search', 'screen', '--revisits', 'same', bags=OLD_BAGS))


def test_the_script_refuses_to_resume_a_cell_of_another_run(tmp_path: Path) -> None:
    import shutil
    import subprocess

    shutil.copy(EVALUATION / 'pen_seed0.json', tmp_path / 'pen_seed0.json')
    run = subprocess.run([sys.executable, str(REPO / 'scripts' / 'reproduce_paper.py'), '--bag', f'pen={BAGS["pen"]}',
                          '--seeds', '0', '--revisits', 'same', '--out', str(tmp_path)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode != 0
    assert 'pen_seed0.json was made with' in run.stderr
    assert "revisits ['same', 'next'] (this run: ['same'])" in run.stderr
    assert run.stderr.count('\n') == 1  # one line, no traceback
    (tmp_path / 'pen_seed0.json').write_text('{"agents": ')  # not a cell: said so, nothing run
    run = subprocess.run([sys.executable, str(REPO / 'scripts' / 'reproduce_paper.py'), '--bag', f'pen={BAGS["pen"]}',
                          '--seeds', '0', '--out', str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert run.returncode != 0 and 'not a cell this script wrote' in run.stderr
