"""Learning: consistency on a POMDP with known predictions, gradients, priors on room data, filter."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import REPO
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree
from scipy.stats import spearmanr

from ppsr_ros.learning import BeliefFilter, PriorData, PriorPSR, SpectralPSR, label_vectors, prior_losses
from ppsr_ros.traces import Traces, load_episodes, make_traces

# -- a small discrete POMDP whose exact predictions are known -------------------------------------
# 3 hidden states, 2 actions, 3 observations; T[a][s, s'] = P(s' | s, a), OBS[s', o] = P(o | s').
T = np.array([
    [[0.80, 0.15, 0.05], [0.10, 0.80, 0.10], [0.05, 0.15, 0.80]],
    [[0.10, 0.80, 0.10], [0.05, 0.10, 0.85], [0.85, 0.05, 0.10]],
])
OBS = np.array([[0.80, 0.15, 0.05], [0.20, 0.60, 0.20], [0.05, 0.15, 0.80]])
N_ACT, N_OBS = 2, 3


def _stationary() -> np.ndarray:
    P = T.mean(axis=0)  # uniform random policy
    vals, vecs = np.linalg.eig(P.T)
    pi = np.real(vecs[:, np.argmin(np.abs(vals - 1))])
    return pi / pi.sum()


def _sample(rng: np.random.Generator, n: int, length: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` sequences of ``length`` steps from the stationary distribution: actions, observations."""
    s = rng.choice(3, size=n, p=_stationary())
    acts = rng.integers(0, N_ACT, size=(n, length))
    obs = np.zeros((n, length), dtype=np.int64)
    for t in range(length):
        cum_t = np.cumsum(T[acts[:, t], s], axis=1)
        s = (rng.random(n)[:, None] > cum_t).sum(1)
        obs[:, t] = (rng.random(n)[:, None] > np.cumsum(OBS[s], axis=1)).sum(1)
    return acts, obs


def _traces(acts: np.ndarray, obs: np.ndarray) -> Traces:
    n, length = acts.shape
    onehot = np.eye(N_OBS)[obs]
    observations = np.concatenate([np.zeros((n, 1, N_OBS)), onehot], axis=1)
    return Traces(acts, observations, np.zeros((n, length + 1, 1)), np.zeros((n, length + 1), bool),
                  np.arange(n), np.zeros(n, np.int64))


def _exact_prediction_error(model: SpectralPSR, acts: np.ndarray, obs: np.ndarray) -> float:
    """Mean |P_learned(o | h, a) - P_true(o | h, a)| over held-out sequences and steps."""
    f = model.make_filter()
    order = np.argmax(f.obs_centres, axis=1)  # centre i is observation order[i]
    errors = []
    for a_seq, o_seq in zip(acts, obs, strict=True):
        belief = _stationary()
        f.reset()
        for a, o in zip(a_seq, o_seq, strict=True):
            true = (belief @ T[a]) @ OBS
            learned = np.zeros(N_OBS)
            learned[order] = f.predict_observation(int(a))
            errors.append(np.abs(true - learned).sum())
            post = (belief @ T[a]) * OBS[:, o]
            belief = post / post.sum()
            f.update(int(a), np.eye(N_OBS)[o])
    return float(np.mean(errors))


def _fit_pomdp(n_traces: int, seed: int) -> SpectralPSR:
    acts, obs = _sample(np.random.default_rng(seed), n_traces, 3)
    return SpectralPSR(dim=3, k=1, n_basis=100, n_obs_centres=10, n_actions=N_ACT, history_actions=True,
                       bandwidths=(0.1, 0.1, 0.1), ridge=1e-9, random_state=seed).fit(_traces(acts, obs))


def test_spectral_tpsr_is_consistent_on_a_known_pomdp() -> None:
    held_acts, held_obs = _sample(np.random.default_rng(99), 200, 12)
    small = [_exact_prediction_error(_fit_pomdp(5_000 // 3, s), held_acts, held_obs) for s in (1, 2)]
    large = [_exact_prediction_error(_fit_pomdp(100_000 // 3, s), held_acts, held_obs) for s in (1, 2)]
    assert max(large) < 0.5 * min(small), (small, large)
    # L1 error of the one-step predictive distributions; measured: 0.15 at 5k steps, 0.03 at 100k, 0.012 at 1M
    assert max(large) < 0.05, large
    # the scale of the problem: predicting without filtering (the stationary marginal) is far worse
    assert _exact_prediction_error(_Unfiltered(), held_acts, held_obs) > 10 * max(large)


class _Unfiltered:
    """A stand-in model whose filter never moves: predictions from the stationary state only."""

    def make_filter(self) -> object:
        class F:
            obs_centres = np.eye(N_OBS)

            def reset(self) -> None:
                pass

            def update(self, a: int, o: np.ndarray) -> bool:
                return True

            def predict_observation(self, a: int) -> np.ndarray:
                return (_stationary() @ T[a]) @ OBS

        return F()


# -- gradients -------------------------------------------------------------------------------------
@pytest.mark.parametrize('which', range(4))
def test_prior_gradients_match_finite_differences(which: int) -> None:
    rng = np.random.default_rng(which)
    rows, m = 3, 6
    data = PriorData(rng.normal(size=(40, m)), rng.normal(size=(60, m)) * 0.5, rng.random(60) * 2)
    weights = tuple(1.0 if i == which else 0.0 for i in range(4))
    x = rng.normal(size=rows * m) * 0.4
    _, g, _ = prior_losses(x, data, rows, weights)
    eps = 1e-6
    num = np.array([(prior_losses(x + eps * e, data, rows, weights, grad=False)[0]
                     - prior_losses(x - eps * e, data, rows, weights, grad=False)[0]) / (2 * eps)
                    for e in np.eye(len(x))])
    assert np.allclose(g, num, rtol=1e-5, atol=1e-8), np.abs(g - num).max()


# -- room data: priors and the filter ----------------------------------------------------------------
@pytest.fixture(scope='module')
def room_episodes():
    episodes, _ = load_episodes([REPO / 'bags' / 'room_paper'], 'room')
    return episodes


def _topology(model: SpectralPSR, train: Traces, test: Traces) -> tuple[float, float]:
    """(rank correlation of embedding vs label distances, 10-NN position error) on held-out traces."""
    e_tr, e_te = model.embed_histories(train), model.embed_histories(test)
    sd = e_tr.std(0)
    _, nn = cKDTree(e_tr / sd).query(e_te / sd, k=10)
    pos = np.linalg.norm(train.states[:, 3][nn][:, :, :2].mean(1) - test.states[:, 3, :2], axis=1).mean()
    labels = label_vectors(test.states[:, 3], 'room')
    i = np.random.default_rng(0).integers(0, len(e_te), size=(5000, 2))
    rho = spearmanr(np.linalg.norm((e_te[i[:, 0]] - e_te[i[:, 1]]) / sd, axis=1),
                    np.linalg.norm(labels[i[:, 0]] - labels[i[:, 1]], axis=1)).statistic
    return float(rho), float(pos)


@pytest.mark.slow
@pytest.mark.parametrize('layout', ['paper', 'swapped'])
def test_priors_preserve_pose_topology_better_and_do_not_collapse(layout: str) -> None:
    room_episodes, _ = load_episodes([REPO / 'bags' / f'room_{layout}'], 'room')
    train, test = make_traces(room_episodes[:200], 7), make_traces(room_episodes[200:], 7)
    sizes = dict(n_basis=800, n_obs_centres=150)
    spectral = SpectralPSR(**sizes).fit(train)
    ppsr = PriorPSR(**sizes, max_iter=150).fit(train)
    rho_s, pos_s = _topology(spectral, train, test)
    rho_p, pos_p = _topology(ppsr, train, test)
    assert rho_p > rho_s + 0.03, (rho_p, rho_s)
    assert pos_p < pos_s - 0.3, (pos_p, pos_s)
    # no collapse: the learned rows keep unit scale and the embedding keeps every direction
    sv = np.linalg.svd(ppsr.A_, compute_uv=False)
    assert sv.min() > 0.5 and sv.max() < 1.5, sv
    # the d - 1 learned directions all carry variance on held-out data (the fixed leading direction,
    # which carries the normaliser, is nearly constant on purpose)
    eig = np.linalg.eigvalsh(np.cov(ppsr.embed_histories(test).T))
    assert (eig > 0.05 * eig.max()).sum() >= ppsr.dim - 1, eig
    assert ppsr.losses_after_['label_consistency_1'] < ppsr.losses_before_['label_consistency_1']
    assert ppsr.optimizer_['objective_after'] < ppsr.optimizer_['objective_before']


def test_filter_predicts_observations_better_than_the_average_state(room_episodes) -> None:
    model = SpectralPSR(n_basis=600, n_obs_centres=120).fit(make_traces(room_episodes[:200], 7))
    f = model.make_filter()
    filtered, average = [], []
    for ep in room_episodes[200:]:
        f.reset()
        for t, a in enumerate(ep.actions):
            if t >= 3:
                observed = f.weights(ep.observations[t + 1])
                filtered.append(np.corrcoef(f.predict_observation(int(a)), observed)[0, 1])
                average.append(np.corrcoef(f.predict_observation(int(a), f.initial), observed)[0, 1])
            f.update(int(a), ep.observations[t + 1])
    assert np.mean(filtered) > np.mean(average) + 0.2, (np.mean(filtered), np.mean(average))
    assert f.resets <= 0.01 * sum(len(e.actions) for e in room_episodes[200:])


def test_filter_guard_never_propagates_nan() -> None:
    d, n_obs = 3, 4
    ops = np.tile(np.eye(d), (2, n_obs, 1, 1))
    f = BeliefFilter(ops, np.array([1.0, 0.5, 0.2]), np.array([1.0, 0.0, 0.0]), np.eye(n_obs), 0.5)
    assert f.update(0, np.eye(n_obs)[1]) and np.allclose(f.belief, f.initial)
    f.operators[1] = -np.eye(d)                       # negative normaliser
    assert not f.update(1, np.eye(n_obs)[0]) and f.resets == 1 and np.allclose(f.belief, f.initial)
    f.operators[1] = np.nan                           # non-finite state
    assert not f.update(1, np.eye(n_obs)[0]) and f.resets == 2 and np.isfinite(f.belief).all()
    f.operators[1] = 0.0                              # vanishing normaliser
    assert not f.update(1, np.eye(n_obs)[0]) and f.resets == 3


def test_estimators_follow_the_sklearn_contract(room_episodes) -> None:
    model = SpectralPSR(dim=3, n_basis=50, n_obs_centres=20)
    assert not hasattr(model, 'J_')
    with pytest.raises(RuntimeError, match='not fitted'):
        model.make_filter()
    traces = make_traces(room_episodes[:20], 7)
    before = traces.observations.copy()
    assert model.fit(traces) is model
    assert np.array_equal(traces.observations, before)    # fit does not mutate its input
    again = SpectralPSR(dim=3, n_basis=50, n_obs_centres=20).fit(traces)
    assert np.array_equal(model.J_, again.J_)              # seeded: repeatable
    with pytest.raises(ValueError, match='k = 4 needs 9'):
        SpectralPSR(k=4).fit(traces)  # needs 9-step traces


def _tiny_filter() -> BeliefFilter:
    d, n_obs = 3, 4
    ops = np.tile(np.eye(d), (2, n_obs, 1, 1)) * 0.5
    return BeliefFilter(ops, np.array([1.0, 0.5, 0.2]), np.array([1.0, 0.0, 0.0]), np.eye(n_obs), 0.5)


@pytest.mark.parametrize('obs', [np.zeros(3), np.zeros(0), np.zeros(5), np.zeros((2, 4)), np.array([0, 1, np.nan, 0])])
def test_the_filter_refuses_observations_of_the_wrong_shape_or_not_finite(obs: np.ndarray) -> None:
    f = _tiny_filter()
    with pytest.raises(ValueError, match='observation'):
        f.update(0, obs)
    with pytest.raises(ValueError):
        f.update_batch(np.tile(f.initial, (2, 1)), np.array([0, 1]), np.stack([obs, obs]) if obs.ndim == 1 else obs[:1])
    assert f.resets == 0 and np.array_equal(f.belief, f.initial)  # nothing was read or changed


@settings(max_examples=300, deadline=None)
@given(n=st.integers(0, 4), d=st.integers(1, 5), m=st.integers(0, 6), act=st.integers(-2, 3),
       fill=st.sampled_from([0.0, 1.0, -1e300, 1e300, np.inf, np.nan]))
def test_the_filter_and_look_up_refuse_or_answer_any_shape(n: int, d: int, m: int, act: int, fill: float) -> None:
    """Any shape, value and action: a ValueError, or finite beliefs of the right shape -- never a read past the end."""
    from ppsr_ros.planning import Transitions, value_iteration

    f = _tiny_filter()
    try:
        out, bad = f.update_batch(np.full((n, d), 0.3), np.full(n, act), np.full((n, m), fill))
    except ValueError:
        pass
    else:
        assert d == 3 and m == 4 and (n == 0 or (0 <= act < 2 and np.isfinite(fill)))  # no values: nothing to refuse
        assert out.shape == (n, 3) and np.isfinite(out).all() and bad.shape == (n,)
    rng = np.random.default_rng(0)
    exp = Transitions(rng.normal(size=(40, 3)), rng.integers(0, 2, 40), rng.normal(size=40), rng.normal(size=(40, 3)),
                      np.zeros(40, bool))
    policy = value_iteration(exp, n_actions=2, neighbours=3, gamma=0.5)
    try:
        actions, values = policy.act(np.full((n, d), fill))
    except ValueError:
        assert d != 3 or (np.isnan(fill) and n > 0)
    else:
        assert d == 3 and (n == 0 or not np.isnan(fill)) and actions.shape == (n,) and set(actions.tolist()) <= {0, 1}


def test_principal_axes_are_the_covariances_leading_eigenvectors() -> None:
    from ppsr_ros.features import principal_axes

    rng = np.random.default_rng(3)
    x = rng.normal(size=(400, 6)) @ np.diag([5.0, 3.0, 2.0, 1.0, 0.5, 0.1]) @ np.linalg.qr(rng.normal(size=(6, 6)))[0]
    p = principal_axes(x + 7.0, 3)  # the mean does not move them
    values, vectors = np.linalg.eigh(np.cov(x.T))
    want = vectors[:, ::-1][:, :3]
    np.testing.assert_allclose(np.abs(p.T @ want), np.eye(3), atol=1e-9)
    assert (p[np.argmax(np.abs(p), axis=0), np.arange(3)] > 0).all()  # the signs fixed
    np.testing.assert_allclose(principal_axes(-x, 3), p, atol=1e-12)  # the sign is not the SVD's


def test_projected_history_features_are_the_kernel_of_the_projected_observations() -> None:
    from ppsr_ros.features import KernelFeatures

    rng = np.random.default_rng(5)
    obs = rng.random((60, 2, 8))  # histories of k = 2 observations of 8 values
    rows = {'test_centres': obs[:5].reshape(5, -1), 'test_actions': np.zeros((5, 2), np.int64),
            'hist_centres': obs[:30].reshape(30, -1), 'hist_actions': np.zeros((30, 2), np.int64),
            'obs_centres': obs[:10, 0], 'median_test_obs': obs.reshape(60, -1), 'median_hist_obs': obs.reshape(60, -1),
            'median_mid_obs': obs[:, 0]}
    f = KernelFeatures.from_rows(rows, n_actions=2, history_components=3)
    x = obs[:30].reshape(60, 8)
    _, _, vt = np.linalg.svd(x - x.mean(0))
    np.testing.assert_allclose(np.abs(f.hist_projection.T @ vt[:3].T), np.eye(3), atol=1e-9)
    proj = obs @ f.hist_projection  # (60, 2, 3)
    h, c = proj[30:].reshape(30, 6), proj[:30].reshape(30, 6)
    d = np.sqrt(((proj.reshape(60, 1, 6) - proj.reshape(1, 60, 6)) ** 2).sum(-1))[np.triu_indices(60, 1)]
    assert f.sigma_hist == pytest.approx(0.5 * np.median(d), rel=1e-9)  # the median rule, on the projections
    want = np.exp(-((h[:, None] - c[None]) ** 2).sum(-1) / (2 * f.sigma_hist ** 2))
    got = f.histories(obs[30:].reshape(30, -1), np.zeros((30, 2), np.int64))
    np.testing.assert_allclose(got[:, 0], 1.0)
    np.testing.assert_allclose(got[:, 1:], want, rtol=1e-9, atol=1e-12)
    for bad in (8, 9, -1):
        with pytest.raises(ValueError, match=r'history_components must be in 1\.\.7 \(the observation has 8 values\)'):
            KernelFeatures.from_rows(rows, n_actions=2, history_components=bad)
