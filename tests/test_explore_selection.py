"""``scripts/explore_selection.py``: ε chosen again on selection starts only, the new ε measured on the cell's
reported starts and paired with the cell's own steps, and a model that is not the cell's refused (no rclpy)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO

from ppsr_ros.evaluation import evaluate_agent
from ppsr_ros.model import load_model

sys.path.insert(0, str(REPO / 'scripts'))
import explore_selection  # noqa: E402

PLACE = dict(world='room', layout='paper', max_steps=100)


def _cell(steps: np.ndarray, explore: float, neighbours: int, revisit: str, radius: float) -> dict:
    """A cell as reproduce_paper writes it, reduced to what the script reads (30 reported starts of seed 100;
    its selection searched the model's own radius alone)."""
    return {'task': 'paper', 'episodes': len(steps), 'seed': 100, **PLACE,
            'agents': [{'method': 'optimal', 'steps': [20] * 10},
                       {'method': 'ppsr', 'model': 'ppsr_best_seed0', 'steps': steps.tolist(), 'explore': explore,
                        'revisit': revisit, 'revisit_radius': radius, 'neighbours': neighbours,
                        'mean_steps': float(steps.mean()),
                        'success_rate': 0.5,
                        'ratio_to_optimal': float(steps[:10].mean() / 20)}],
            'policies': {'ppsr_best_seed0': {'protocol': 'best', 'plan_traces': 3000, 'plan_steps': 4}},
            'selection': {'ppsr_best_seed0': {'episodes': 20, 'screen': 0.2,
                                              'settings': {'explores': [0.0, 0.3], 'grow': False,
                                                           'max_explore': 0.5, 'revisit_radii': [radius]}}}}


def test_epsilon_is_chosen_on_selection_starts_and_measured_on_the_reported_ones(small_room_model: Path) -> None:
    model = load_model(small_room_model)
    policy = model.policy()

    def steps(explore: float, episodes: int, seed: int, revisit: str = 'same') -> np.ndarray:
        stats, _ = evaluate_agent('belief', policy=policy.with_explore(explore, revisit), tracker=model.make_tracker(),
                                  episodes=episodes, seed=seed, **PLACE)
        return stats.steps

    reported = steps(policy.explore, 30, 100, policy.revisit)
    cell = _cell(reported, policy.explore, policy.neighbours, policy.revisit, policy.revisit_radius)
    for revisits in (('same',), ('same', 'next')):
        rec = explore_selection.reselect(cell, small_room_model, 'ppsr', 0, select_episodes=40, revisits=revisits)
        tried = {(t.get('revisit', 'same'), t['explore']): t['mean_steps'] for t in rec['selection']['tried']}
        assert sorted(tried) == sorted((r, e) for r in revisits for e in (0.0, 0.3))
        for (revisit, eps), mean in tried.items():  # the selection seed's starts (1000 + seed), not the reported ones
            assert mean == pytest.approx(steps(eps, 40, 1000, revisit).mean())
        chosen = min(tried, key=tried.get)  # the first of equals, in grid order
        assert (rec.get('revisit_after', 'same'), rec['explore_after']) == chosen
        after = steps(chosen[1], 30, 100, chosen[0])
        assert rec['reported_after']['mean_steps'] == pytest.approx(after.mean())
        assert rec['paired_after_minus_before'][0] == pytest.approx((after - reported).mean())
    # the study's cell: the row as the selection makes it, the rest of the cell as it was
    rec = explore_selection.reselect(cell, small_room_model, 'ppsr', 0, select_episodes=40, revisits=('same', 'next'),
                                     check_own=True)
    row = explore_selection.study_cell(cell, [rec])['agents'][1]
    assert row['steps'] == steps(rec['explore_after'], 30, 100, rec['revisit_after']).tolist()
    assert (row['explore'], row.get('revisit', 'same')) == (rec['explore_after'], rec['revisit_after'])
    with pytest.raises(SystemExit, match='does not give the steps'):
        wrong = _cell(reported + 1, policy.explore, policy.neighbours, policy.revisit, policy.revisit_radius)
        explore_selection.reselect(wrong, small_room_model, 'ppsr', 0, select_episodes=10, check_own=True)


def test_a_model_that_is_not_the_cells_or_missing_is_refused(small_room_model: Path) -> None:
    policy = load_model(small_room_model).policy()
    other = {'same': 'next', 'next': 'same'}[policy.revisit]
    for cell in (_cell(np.full(30, 50), policy.explore + 0.1, policy.neighbours, policy.revisit, policy.revisit_radius),
                 _cell(np.full(30, 50), policy.explore, policy.neighbours, other, policy.revisit_radius)):
        with pytest.raises(SystemExit, match='is not the cell'):
            explore_selection.reselect(cell, small_room_model, 'ppsr', 0, select_episodes=10)
    with pytest.raises(SystemExit, match='no such model file'):
        explore_selection.reselect(cell, small_room_model.with_name('missing.npz'), 'ppsr', 0, select_episodes=10)


def test_the_revisit_radius_is_searched_as_the_protocol_searches_it(small_room_model: Path) -> None:
    model = load_model(small_room_model)
    policy = model.policy()

    def steps(explore: float, revisit: str, radius: float, episodes: int, seed: int) -> np.ndarray:
        stats, _ = evaluate_agent('belief', policy=policy.with_explore(explore, revisit, radius),
                                  tracker=model.make_tracker(), episodes=episodes, seed=seed, **PLACE)
        return stats.steps

    reported = steps(policy.explore, policy.revisit, policy.revisit_radius, 30, 100)
    cell = _cell(reported, policy.explore, policy.neighbours, policy.revisit, policy.revisit_radius)
    cell['agents'][1]['revisit_radius'] = policy.revisit_radius
    cell['selection']['ppsr_best_seed0']['settings']['revisit_radii'] = [0.0, 0.3]  # the cell's own radii
    rec = explore_selection.reselect(cell, small_room_model, 'ppsr', 0, select_episodes=40, revisits=('same', 'next'))
    tried = {(t['revisit'], t.get('revisit_radius', 0.0), t['explore']): t['mean_steps']
             for t in rec['selection']['tried']}
    # 'same' at the first radius only (a radius means nothing without the memory); 'next' at every radius
    assert sorted(tried) == sorted([('same', 0.0, 0.0), ('same', 0.0, 0.3), ('next', 0.0, 0.0), ('next', 0.0, 0.3),
                                    ('next', 0.3, 0.0), ('next', 0.3, 0.3)])
    for (revisit, radius, eps), mean in tried.items():  # on the selection starts, each as it acts
        assert mean == pytest.approx(steps(eps, revisit, radius, 40, 1000).mean())
    chosen = min(tried, key=tried.get)
    assert (rec['revisit_after'], rec['revisit_radius_after'], rec['explore_after']) == chosen
    after = steps(chosen[2], chosen[0], chosen[1], 30, 100)
    assert rec['reported_after']['mean_steps'] == pytest.approx(after.mean())
    # given radii replace the cell's; a cell whose row has another radius than the model is not its cell
    rec = explore_selection.reselect(cell, small_room_model, 'ppsr', 0, select_episodes=10, revisits=('same', 'next'),
                                     radii=(0.0,))
    assert {t.get('revisit_radius', 0.0) for t in rec['selection']['tried']} == {0.0}
    cell['agents'][1]['revisit_radius'] = policy.revisit_radius + 0.1
    with pytest.raises(SystemExit, match='is not the cell'):
        explore_selection.reselect(cell, small_room_model, 'ppsr', 0, select_episodes=10)


@pytest.mark.parametrize('memory', [True, False], ids=['cell with memory', 'cell before the memory'])
def test_the_oracle_is_replayed_with_the_cells_own_revisit_rule(memory: bool) -> None:
    from ppsr_ros.protocols import BestSettings, cached_oracle

    settings = BestSettings(select_episodes=40)
    planned, chosen = cached_oracle('room', layout='paper', protocol='best', seed=100, traces=300, steps=3,
                                    settings=settings)
    policy = planned  # the cell's oracle; a cell made before the memory: its row says nothing of a revisit rule
    if not memory:
        policy = planned.with_explore(planned.explore, 'same', 0.0)
    stats, _ = evaluate_agent('oracle', policy=policy, episodes=30, seed=100, **PLACE)
    row = {'method': 'oracle', 'protocol': 'best', 'steps': stats.steps.tolist(), 'rewards': chosen['rewards'],
           'neighbours': policy.neighbours, 'gamma': policy.gamma, 'explore': policy.explore,
           'mean_steps': float(stats.steps.mean()), 'success_rate': float(stats.success.mean()),
           'ratio_to_optimal': float(stats.steps[:10].mean() / 20)}
    if memory:
        row.update(revisit=policy.revisit, revisit_radius=policy.revisit_radius)
    cell = {'task': 'paper', 'episodes': 30, 'seed': 100, **PLACE,
            'agents': [{'method': 'optimal', 'steps': [20] * 10}, row],
            'policies': {'ppsr_best_seed0': {'protocol': 'best', 'plan_traces': 300, 'plan_steps': 3}}}
    rec = explore_selection.reselect_oracle(cell, 0, settings)
    assert (rec['revisit_before'], rec['revisit_radius_before']) == (row.get('revisit', 'same'),
                                                                      row.get('revisit_radius', 0.0))
    assert (rec['revisit_after'], rec['explore_after']) == (planned.revisit, planned.explore)
    if memory:  # planned again as the cell was: nothing changes, nothing is run again
        assert rec['reported_after'] == rec['reported_before'] and rec['paired_after_minus_before'][0] == 0.0
    elif (planned.revisit, planned.explore, planned.revisit_radius) != ('same', policy.explore, 0.0):
        after, _ = evaluate_agent('oracle', policy=planned, episodes=30, seed=100, **PLACE)  # the new choice, run
        assert rec['reported_after']['mean_steps'] == pytest.approx(after.steps.mean())
        assert rec['paired_after_minus_before'][0] == pytest.approx((after.steps - stats.steps).mean())
    row['steps'] = (stats.steps + 1).tolist()
    with pytest.raises(SystemExit, match="does not give the cell's steps"):
        explore_selection.reselect_oracle(cell, 0, settings)


def test_records_of_separate_runs_pool_as_one_run(small_room_model: Path, tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """``--pool``: the records runs wrote one model at a time, replayed on their cells' reported starts, give the
    records' own figures and the pooled interval one run makes; a record its model does not reproduce is refused."""
    import json
    import shutil

    model = load_model(small_room_model)
    policy = model.policy()
    cells, models = tmp_path / 'cells', tmp_path / 'models'
    cells.mkdir()
    models.mkdir()
    for seed in (0, 1):  # two seeds' cells of the same model (each its own reported starts)
        stats, _ = evaluate_agent('belief', policy=policy, tracker=model.make_tracker(), episodes=30, seed=100 + seed,
                                  **PLACE)
        cell = _cell(stats.steps, policy.explore, policy.neighbours, policy.revisit, policy.revisit_radius)
        cell['seed'] = 100 + seed
        cell['agents'][1]['model'] = f'ppsr_best_seed{seed}'
        cell['policies'] = {f'ppsr_best_seed{seed}': cell['policies'].pop('ppsr_best_seed0')}
        cell['selection'] = {f'ppsr_best_seed{seed}': cell['selection'].pop('ppsr_best_seed0')}
        (cells / f'paper_seed{seed}.json').write_text(json.dumps(cell))
        shutil.copy(small_room_model, models / f'paper_ppsr_best_seed{seed}.npz')

    def run(*extra: str) -> tuple[list[dict], str]:
        out = tmp_path / f'{len(list(tmp_path.glob("*.json")))}.json'
        monkeypatch.setattr(sys, 'argv', ['explore_selection.py', str(cells), str(models), '--tasks', 'paper',
                                          '--methods', 'ppsr', '--revisits', 'same', 'next', '--out', str(out),
                                          *extra])
        capsys.readouterr()
        assert explore_selection.main() == 0
        pooled = [line for line in capsys.readouterr().out.splitlines() if line.startswith('| paper | ppsr | all')]
        return json.loads(out.read_text()), pooled[0]

    together, pooled = run('--seeds', '0', '1', '--select-episodes', '40')
    apart = [tmp_path / 'seed0.json', tmp_path / 'seed1.json']
    for seed, path in enumerate(apart):
        path.write_text(json.dumps(run('--seeds', str(seed), '--select-episodes', '40')[0]))
    again, pooled_again = run('--pool', *map(str, apart))
    assert again == together and pooled_again == pooled
    # a record whose choice its model does not reproduce on the reported starts
    damaged = json.loads(apart[1].read_text())
    damaged[0]['explore_after'] = 0.5
    apart[1].write_text(json.dumps(damaged))
    with pytest.raises(SystemExit, match="run again does not give its record's figures"):
        run('--pool', *map(str, apart))
