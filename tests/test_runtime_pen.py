"""belief_runtime against pen_sim over DDS: the tactile path acts exactly like the offline path."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, await_labels, listen, run_episodes

from ppsr_ros.evaluation import evaluate_agent
from ppsr_ros.model import load_model
from sim_nodes.pen import GOAL, PenWorld

pytestmark = [pytest.mark.topic]
MAX_STEPS = 15


@pytest.fixture(scope='module')
def pen_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A P-PSR pen model with a policy, learned from the pen sample bag by the one training pipeline; the
    best protocol on the window-filter state (Eq. 15 over the last k steps), acting with exploration, so the
    live path is checked on both (a few seconds)."""
    from ppsr_ros.protocols import BestSettings
    from ppsr_ros.traces import load_episodes, make_traces
    from ppsr_ros.training import train_model

    episodes, _ = load_episodes([REPO / 'bags' / 'pen'], 'pen')
    best = BestSettings(traces=2000, steps=5, select_episodes=20, states=('window-filter',), rewards=('paper',),
                        neighbours=(10,), gammas=(0.95,), explores=(0.1,))  # explores: the live draws are checked
    model = train_model(make_traces(episodes, 7), world='pen', method='ppsr', dim=4, n_basis=342, n_obs_centres=12,
                        iters=60, protocol='best', best=best)
    return model.save(tmp_path_factory.mktemp('model') / 'pen.npz')


def _offline(model_path: Path, starts: np.ndarray):  # noqa: ANN202
    model = load_model(model_path)
    return evaluate_agent('belief', world='pen', layout='paper', episodes=len(starts), seed=0, max_steps=MAX_STEPS,
                          policy=model.policy(), tracker=model.make_tracker(), record_actions=True,
                          starts=starts, noise=0.0)


def test_live_pen_actions_equal_the_offline_evaluation(pen_model: Path, executor, processes) -> None:
    from ppsr_msgs.msg import Action, GroundTruth

    from ppsr_ros.qos import RELIABLE

    # deterministic starts: the first 2 offline successes and 2 failures among seeded angles
    candidates = PenWorld().sample_angles(np.random.default_rng(7), 120)
    candidates = candidates[np.abs(candidates) > 2 * GOAL][:, None]  # a few pushes from the goal at least
    stats, _ = _offline(pen_model, candidates)
    ok, bad = np.flatnonzero(stats.success & (stats.steps >= 2))[:2], np.flatnonzero(~stats.success)[:2]
    assert len(ok) == 2 and len(bad) >= 1, stats.success
    starts = candidates[np.concatenate([ok, bad])]
    stats, offline = _offline(pen_model, starts)
    assert offline is not None

    ns = '/runtime_pen'
    probe, got = listen(executor, 'pen_probe', {'action': (Action, f'{ns}/action', RELIABLE),
                                            'gt': (GroundTruth, f'{ns}/ground_truth', RELIABLE)})
    actions, truth = got['action'], got['gt']
    flat = ', '.join(repr(float(v)) for v in starts.ravel())
    sim = processes.start('pen_sim', '--ros-args', '-r', f'__ns:={ns}', '-p', 'noise:=0.0')
    await_labels(executor, probe, ns, truth)
    run_episodes(executor, processes, ['--ros-args', '-r', f'__ns:={ns}', '-p', f'model:={pen_model}',
                                       '-p', f'max_steps:={MAX_STEPS}', '-p', f'start_states:=[{flat}]',
                                       '-p', 'wait_for_subscribers:=2'], actions, len(starts), truth)
    processes.stop(sim)

    episodes = sorted({a.episode for a in actions})[:len(starts)]
    assert len(episodes) == len(starts)
    for i, e in enumerate(episodes):
        mine = [a for a in actions if a.episode == e]
        # an action sent again (its observation was late) is the same action: same step, index and stamp
        by_step = {a.step: (a.index, a.header.stamp.sec, a.header.stamp.nanosec) for a in mine}
        assert len({(a.step, a.index, a.header.stamp.sec, a.header.stamp.nanosec) for a in mine}) == len(by_step)
        live = [by_step[s][0] for s in sorted(by_step)]
        expected = [int(a) for a in offline[i] if a >= 0]
        # the pen's goal is judged on the true angle, which the runtime cannot see: it acts on for
        # its max_steps, so the offline episode is a prefix of the live one
        assert live[:len(expected)] == expected, (i, live, expected)
        states = {g.step: g.state[0] for g in truth if g.episode == e}
        assert states[0] == pytest.approx(float(starts[i, 0]))
        if stats.success[i]:
            assert abs(states[int(stats.steps[i])]) <= GOAL, (i, states)
        else:
            assert len(live) == MAX_STEPS
            assert all(abs(states[t]) > GOAL for t in range(1, MAX_STEPS + 1)), (i, states)
