"""The planner's state kinds: what each computes, one live row equals a batch row, bad shapes refused."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ppsr_ros.evaluation import simulate_traces
from ppsr_ros.features import split_trace
from ppsr_ros.model import load_model
from ppsr_ros.states import STATE_KINDS, StateTracker


@pytest.fixture(scope='module')
def walks():
    return simulate_traces('room', 12, 6, seed=4)


def _track(tracker: StateTracker, traces, steps: int) -> np.ndarray:
    tracker.start(traces.observations[:, 0])
    for t in range(steps):
        tracker.step(traces.actions[:, t], traces.observations[:, t + 1])
    return tracker.states()


@pytest.mark.parametrize(('which', 'kind'), [('small_room_model', k) for k in STATE_KINDS]
                         + [('projected_room_model', 'window')])
def test_one_live_row_equals_its_batch_row_bit_for_bit(request: pytest.FixtureRequest, walks, which: str,
                                                      kind: str) -> None:
    model = load_model(request.getfixturevalue(which))
    batch = _track(StateTracker.from_model(model, kind), walks, 5)
    for i in (0, 7, 11):
        one = type(walks)(*(getattr(walks, f)[i:i + 1] for f in ('actions', 'observations', 'states', 'collided',
                                                                 'episode', 'start')))
        np.testing.assert_array_equal(_track(StateTracker.from_model(model, kind), one, 5)[0], batch[i])


@pytest.mark.parametrize('kind', STATE_KINDS)
def test_rows_stepped_one_at_a_time_equal_the_batch(small_room_model: Path, walks, kind: str) -> None:
    """An evaluation steps only the episodes still running (at its end often one): each row stepped alone, in any
    order, some prepared ahead, has the batch's state bit for bit."""
    model = load_model(small_room_model)
    batch = _track(StateTracker.from_model(model, kind), walks, 5)
    single = StateTracker.from_model(model, kind)
    single.start(walks.observations[:, 0])
    for t in range(5):
        for i in (7, 0, 11, 3, 1, 2, 4, 5, 6, 8, 9, 10):
            single.step(walks.actions[i:i + 1, t], walks.observations[i:i + 1, t + 1], rows=np.array([i]))
            if i % 2:
                single.prepare(np.array([i]))
    np.testing.assert_array_equal(single.states(), batch)


@pytest.fixture(params=['raw', 'projected'])
def window_model(request: pytest.FixtureRequest) -> Path:
    """The small room model, and one whose history observations are projected (``history_components``)."""
    return request.getfixturevalue('small_room_model' if request.param == 'raw' else 'projected_room_model')


def test_window_state_in_shares_equals_it_at_once(window_model: Path, walks, monkeypatch) -> None:
    """The window state is computed a share of rows at a time; the shares' edges change no bit, in any row order."""
    from ppsr_ros import states

    model = load_model(window_model)
    whole = _track(StateTracker.from_model(model, 'window'), walks, 5)
    tracker = StateTracker.from_model(model, 'window')
    _track(tracker, walks, 5)
    rows = np.array([11, 0, 7, 3, 3, 9, 1])
    monkeypatch.setattr(states, '_WINDOW_ROWS', 5)  # 12 rows: shares of 5, 5 and 2; the 7 picked: 5 and 2
    np.testing.assert_array_equal(tracker.states(), whole)
    np.testing.assert_array_equal(tracker.states(rows), whole[rows])


def test_prepared_window_state_equals_it_at_once(window_model: Path, walks) -> None:
    """``prepare`` sums the next window's older observations ahead; the state after the next step is the same bit
    for bit, in a batch and in one live row, and a prepared sum is never used for any other window."""
    model = load_model(window_model)
    plain, ahead = StateTracker.from_model(model, 'window'), StateTracker.from_model(model, 'window')
    one = StateTracker.from_model(model, 'window')
    for t in (plain, ahead):
        t.start(walks.observations[:, 0])
    one.start(walks.observations[:1, 0])
    for s in range(5):
        if s != 2:  # a step without a prepare before it
            ahead.prepare()
            one.prepare()
        if s == 3:  # prepared, not stepped yet: the sums are the next window's, not this one's
            np.testing.assert_array_equal(ahead.states(), plain.states())
            np.testing.assert_array_equal(one.states()[0], plain.states()[0])
        plain.step(walks.actions[:, s], walks.observations[:, s + 1])
        ahead.step(walks.actions[:, s], walks.observations[:, s + 1])
        one.step(walks.actions[:1, s], walks.observations[:1, s + 1])
        np.testing.assert_array_equal(ahead.states(), plain.states())
        np.testing.assert_array_equal(one.states()[0], plain.states()[0])
    ahead.prepare(np.array([4, 1]))  # some rows; the others then step twice on one stale sum
    for s in (0, 1):
        plain.step(walks.actions[:, s], walks.observations[:, s + 1])
        ahead.step(walks.actions[:, s], walks.observations[:, s + 1])
        np.testing.assert_array_equal(ahead.states(), plain.states())


def test_window_state_is_the_models_history_map(window_model: Path, walks) -> None:
    model = load_model(window_model)
    k = int(model.meta['k'])
    got = _track(StateTracker.from_model(model, 'window'), walks, 5)
    # the history of the last k observations o_3, o_4, o_5 (split_trace counts o_1 as its first)
    tail = type(walks)(walks.actions[:, 2:5], walks.observations[:, 2:6], walks.states[:, 2:6],
                       walks.collided[:, 2:6], walks.episode, walks.start)
    parts = split_trace(np.concatenate([tail.actions, tail.actions, tail.actions[:, :1]], 1),
                        np.concatenate([tail.observations, tail.observations[:, 1:], tail.observations[:, 1:2]], 1), k)
    want = model.features().histories(parts['hist_obs'], parts['hist_act']) @ model.arrays['history_embedding'].T
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)


def test_window_filter_is_the_filter_over_the_last_k_steps(small_room_model: Path, walks) -> None:
    model = load_model(small_room_model)
    k = int(model.meta['k'])
    got = _track(StateTracker.from_model(model, 'window-filter'), walks, 5)
    f = model.make_filter()
    for i in range(len(walks)):
        want = f.filter(walks.actions[i, 5 - k:5], walks.observations[i, 6 - k:6])[-1]
        np.testing.assert_allclose(got[i], want, rtol=1e-9, atol=1e-12)
    # early in an episode the window is padded with the first image under the no-op
    early = _track(StateTracker.from_model(model, 'window-filter'), walks, 0)
    want0 = f.filter(np.ones(k, np.int64), np.repeat(walks.observations[0, :1], k, 0))[-1]
    np.testing.assert_allclose(early[0], want0, rtol=1e-9, atol=1e-12)


def test_recursive_state_is_the_papers_filter(small_room_model: Path, walks) -> None:
    model = load_model(small_room_model)
    got = _track(StateTracker.from_model(model, 'recursive'), walks, 5)
    f = model.make_filter()
    np.testing.assert_array_equal(got[3], f.filter(walks.actions[3, :5], walks.observations[3, 1:6])[-1])


@pytest.mark.parametrize('kind', STATE_KINDS)
def test_wrong_shapes_are_refused(small_room_model: Path, kind: str) -> None:
    tracker = StateTracker.from_model(load_model(small_room_model), kind)
    with pytest.raises(ValueError, match='observations of 299 values; the model expects 300'):
        tracker.start(np.zeros((2, 299)))
    tracker.start(np.zeros((2, 300)))
    with pytest.raises(ValueError, match='1 actions and 2 observations for 2 episodes'):
        tracker.step(np.zeros(1, np.int64), np.zeros((2, 300)))
    with pytest.raises(ValueError, match='unknown state kind'):
        StateTracker.from_model(load_model(small_room_model), 'drifting')


def test_a_projected_window_state_is_the_kernel_on_the_projected_observations(projected_room_model: Path,
                                                                              walks) -> None:
    """Against the definition, written out: each of the last k observations times the projection, the RBF kernel
    of the stacked projections against the centres, the embedding of [1, kernels]."""
    model = load_model(projected_room_model)
    a, k = model.arrays, int(model.meta['k'])
    p = a['hist_projection']
    assert p.shape == (300, 20) and a['hist_centres'].shape[1] == k * 20
    np.testing.assert_allclose(p.T @ p, np.eye(20), atol=1e-12)  # orthonormal axes
    got = _track(StateTracker.from_model(model, 'window'), walks, 5)
    z = np.concatenate([walks.observations[:, t] @ p for t in (3, 4, 5)], axis=1)
    d2 = ((z[:, None, :] - a['hist_centres'][None, :, :]) ** 2).sum(-1)
    phi = np.exp(-d2 / (2 * model.meta['bandwidths']['history'] ** 2))
    want = np.concatenate([np.ones((len(z), 1)), phi], 1) @ a['history_embedding'].T
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)


def test_a_projection_that_does_not_fit_is_refused(small_room_model: Path) -> None:
    a = load_model(small_room_model).arrays
    f = load_model(small_room_model).make_filter()
    with pytest.raises(ValueError, match=r'a history projection of shape \(299, 20\) does not take 300'):
        StateTracker(f, 'window', k=3, hist_centres=np.zeros((5, 60)), sigma_hist=1.0,
                     embedding=np.zeros((4, 6)), hist_projection=np.zeros((299, 20)))
    with pytest.raises(ValueError, match='history centres of 900 values do not stack k = 3 observations of 20'):
        StateTracker(f, 'window', k=3, hist_centres=a['hist_centres'], sigma_hist=1.0,
                     embedding=a['history_embedding'], hist_projection=np.zeros((300, 20)))
