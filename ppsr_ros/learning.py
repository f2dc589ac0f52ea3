"""Spectral TPSR and P-PSR learning from traces (paper sections III and IV; no rclpy).

Estimation (Eq. 3), as sums over batches of traces, so memory is bounded by the feature matrices::

    P_H      = E[phi_H]                          (nH,)
    P_TH     = E[phi_T(t) phi_H^T]               (nT, nH)
    B_ao(i)  = E[J phi_T(t+1) w_i(o) phi_H^T | a] (J P_TH)^+      (Eq. 14, one d x d per a, i)

Parameters (Eqs. 4-6, with the constant history feature as ``1_k``)::

    beta_star = J P_TH e_0          the average state after a k-step history (paper: beta_*)
    beta_inf  = ((J P_TH)^+)^T P_H
    spectral:   J = U_{1:d}^T        from the SVD P_TH = U S V^T
    P-PSR:      J~ = [u_1^T ; A W U_{2:m+1}^T]   (Eq. 9), J = U~^T J~   (Eq. 8)

where ``U~`` are the left singular vectors of ``J~ P_TH`` and ``A`` minimises the priors (Eqs. 11-13)
by L-BFGS with analytic gradients. How P-PSR is kept from collapsing (the losses (11) and (13) fall
to 0 as ``A -> 0``), stated and tested:

1. the m projected features are whitened (``W = Cov^{-1/2}``) and the penalty ``|A A^T - I|_F^2``
   fixes the embedding's scale (its covariance) to the identity;
2. the leading singular direction ``u_1``, which carries the normaliser ``beta_inf^T b``, is kept as
   a fixed first row; A learns the other ``d - 1`` rows (learning all d rows can drop the
   direction that carries the normaliser, and ``beta_inf^T b`` becomes ill-posed: 16-24 %
   normaliser failures in a prototype).

The priors act on pairs of training tests. By default on the *history-conditional* test features
``E[phi_T | h] = P_TH (P_HH + lambda I)^{-1} phi_H`` (single-sample,
action-conditioned test features of consecutive steps share no basis functions); ``'sample'`` uses
the raw features. Each loss is divided by its value at the spectral start, so the weights compare.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize

from ppsr_ros import _kernels
from ppsr_ros.features import KernelFeatures, split_trace
from ppsr_ros.partitions import TraceSource, TracesSource
from ppsr_ros.traces import Traces

__all__ = ['BeliefFilter', 'PriorPSR', 'SpectralPSR', 'estimate_sums', 'label_vectors', 'operator_sums', 'prior_losses']

FloatArray = NDArray[np.float64]
Progress = Callable[[str, float], None]

def label_vectors(states: FloatArray, metric: str) -> FloatArray:
    """Labels as vectors whose Euclidean distance is the stated label metric.

    ``metric``: ``'euclidean'`` (the state as it is) or the name of a world whose record gives its label
    vectors (:mod:`ppsr_ros.worlds`; e.g. the room's position in units of 10 and heading on the circle).
    """
    from ppsr_ros.worlds import WORLDS

    states = np.asarray(states, dtype=np.float64)
    if metric == 'euclidean':
        return states.reshape(len(states), -1)
    world = WORLDS.get(metric)
    if world is None or world.labels is None:
        raise ValueError(f'unknown label metric {metric!r}; expected euclidean or one of {sorted(WORLDS)}')
    return world.labels(states)


# -- priors --------------------------------------------------------------------------------------
@dataclass
class PriorData:
    """What the prior losses need: whitened features of test pairs and label distances."""

    dz_tc: FloatArray        # (n, m): z_t - z_{t+1} of the same trace
    dz_pair: FloatArray      # (p, m): z_p - z_q of random pairs
    dl2_pair: FloatArray     # (p,): |l_p - l_q|^2


def prior_losses(a_flat: FloatArray, data: PriorData, rows: int, weights: tuple[float, float, float, float],
                 norms: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0), *, grad: bool = True
                 ) -> tuple[float, FloatArray | None, dict[str, float]]:
    """The weighted prior loss, its gradient with respect to ``A`` and the parts.

    ``L = w_tc L_tc / n_tc + w_1 L_lc1 / n_1 + w_2 L_lc2 / n_2 + w_s |A A^T - I|^2 / n_s`` with::

        L_tc  = E |A (z_t - z_{t+1})|^2                       (Eq. 11)
        L_lc1 = E exp(-|A (z_p - z_q)|^2) |l_p - l_q|^2        (Eq. 12)
        L_lc2 = E exp(-|l_p - l_q|^2) |A (z_p - z_q)|^2        (Eq. 13)
    """
    m = data.dz_tc.shape[1]
    A = a_flat.reshape(rows, m)
    e_tc = data.dz_tc @ A.T
    tc = float(np.mean((e_tc * e_tc).sum(1)))
    e_p = data.dz_pair @ A.T
    sq = (e_p * e_p).sum(1)
    k_s = np.exp(-sq)
    k_l = np.exp(-data.dl2_pair)
    lc1 = float(np.mean(k_s * data.dl2_pair))
    lc2 = float(np.mean(k_l * sq))
    G = A @ A.T - np.eye(rows)
    scale = float((G * G).sum())
    w_tc, w_1, w_2, w_s = weights
    n_tc, n_1, n_2, n_s = norms
    total = w_tc * tc / n_tc + w_1 * lc1 / n_1 + w_2 * lc2 / n_2 + w_s * scale / n_s
    parts = {'temporal_coherence': tc, 'label_consistency_1': lc1, 'label_consistency_2': lc2, 'scale': scale}
    if not grad:
        return total, None, parts
    n, p = len(data.dz_tc), len(data.dz_pair)
    g_tc = 2.0 / n * e_tc.T @ data.dz_tc
    g_1 = -2.0 / p * (e_p * (k_s * data.dl2_pair)[:, None]).T @ data.dz_pair
    g_2 = 2.0 / p * (e_p * k_l[:, None]).T @ data.dz_pair
    g_s = 4.0 * G @ A
    g = w_tc * g_tc / n_tc + w_1 * g_1 / n_1 + w_2 * g_2 / n_2 + w_s * g_s / n_s
    return total, g.ravel(), parts


def left_singular(x: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Left singular vectors and singular values of ``x``, each vector signed so that its entry of
    largest magnitude is positive.

    LAPACK's signs are arbitrary: the same matrix summed in another order (a cluster's partitions)
    came back with some vectors negated, and the learned state with them.
    """
    U, S, _ = np.linalg.svd(x, full_matrices=False)
    big = np.abs(U).argmax(axis=0)
    return U * np.sign(U[big, np.arange(U.shape[1])]), S


def _whitener(z: FloatArray) -> tuple[FloatArray, FloatArray]:
    mu = z.mean(0)
    cov = np.cov(z, rowvar=False)
    vals, vecs = np.linalg.eigh(cov)
    vals = np.maximum(vals, vals.max() * 1e-10)
    return mu, (vecs / np.sqrt(vals)) @ vecs.T


# -- the belief filter -------------------------------------------------------------------------------
class BeliefFilter:
    """Eq. (15), one step at a time.

    ``update(a, o)``::

        B_t     = sum_i w_i(o) B_{a, i},   w_i(o) = K(o, o^(i)) / Z          (kernel responses)
        v       = B_t b_t
        b_{t+1} = v / (beta_inf^T v)

    Guard: when ``beta_inf^T v`` is not finite, or not larger than ``1e-9 |beta_inf| |v|`` (vanishing or
    negative normaliser), or ``v`` is not finite, the update is refused: the belief restarts from the
    average initial state ``beta_star`` (normalised), ``resets`` is incremented and ``update``
    returns False. A NaN or inf never reaches the belief.

    Args:
        operators: ``(A, nO, d, d)`` learned operators ``B_{a, i}``.
        beta_star: ``(d,)`` average initial state.
        beta_inf: ``(d,)`` normaliser.
        obs_centres: ``(nO, D)`` observation kernel centres; ``sigma_obs`` their bandwidth.
    """

    def __init__(self, operators: FloatArray, beta_star: FloatArray, beta_inf: FloatArray,
                 obs_centres: FloatArray, sigma_obs: float) -> None:
        self.operators = np.ascontiguousarray(operators, dtype=np.float64)
        self.beta_inf = np.asarray(beta_inf, dtype=np.float64)
        self.obs_centres = np.ascontiguousarray(obs_centres, dtype=np.float64)
        self.sigma_obs = float(sigma_obs)
        z = float(self.beta_inf @ beta_star)
        self.initial = np.asarray(beta_star, dtype=np.float64) / (z if abs(z) > 1e-300 else 1.0)
        # logits of the kernel responses, up to a per-row constant (|o|^2) the softmax drops:
        # (o . c_i - |c_i|^2 / 2) / sigma^2
        self._ct = np.ascontiguousarray(self.obs_centres.T / self.sigma_obs ** 2)
        self._c2 = (self.obs_centres ** 2).sum(1) / (2.0 * self.sigma_obs ** 2)
        n_act, n_obs, d, _ = self.operators.shape
        self._ops_flat = np.ascontiguousarray(self.operators.reshape(n_act, n_obs, d * d))
        self._inf_norm = 1e-9 * float(np.linalg.norm(self.beta_inf))
        self.belief = self.initial.copy()
        self.resets = 0

    @property
    def dim(self) -> int:
        return int(self.initial.shape[0])

    def reset(self) -> FloatArray:
        """Start from the average initial state."""
        self.belief = self.initial.copy()
        return self.belief

    def weights(self, obs: FloatArray) -> FloatArray:
        """Normalised kernel responses of one observation (log space)."""
        e, total = self._responses(self._observations(obs, 1))
        return e[0] / total[0]

    def _observations(self, obs: FloatArray, n: int) -> FloatArray:
        """``obs`` as ``(n, D)`` float64, refused before any compiled code reads it.

        Raises:
            ValueError: for another number of values than ``n`` x the model's ``D``, or a non-finite value.
        """
        out = np.asarray(obs, dtype=np.float64)
        dim = self.obs_centres.shape[1]
        rows_ok = (out.ndim == 1 and n == 1) or (out.ndim > 1 and out.shape[0] == n
                                                 and int(np.prod(out.shape[1:])) == dim)
        if not rows_ok or out.size != n * dim:
            raise ValueError(f'{n} observation(s) of {dim} values expected, got an array of shape {out.shape}')
        out = out.reshape(n, dim)
        if not np.isfinite(out).all():
            raise ValueError('observation holds a non-finite value')
        return out

    def _responses(self, obs: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Unnormalised kernel responses ``exp(logit - max)`` of each row and their sums."""
        e = np.exp(_kernels.logits(obs, self._ct, self._c2))
        return e, e.sum(axis=1)

    def update(self, action: int, obs: FloatArray) -> bool:
        """Condition the belief on ``(action, obs)``; False when the guard reset it.

        The same row function as :meth:`update_batch` (one row), so the live runtime and the
        vectorised evaluation compute bit-identical beliefs.
        """
        a = int(action)
        if not 0 <= a < len(self._ops_flat):
            raise ValueError(f'action out of range 0..{len(self._ops_flat) - 1}: {a}')
        e, total = self._responses(self._observations(obs, 1))
        out = np.empty_like(self.belief)
        reset = _kernels.filter_one(e[0], total[0], self._ops_flat, a, self.belief, self.beta_inf, self.initial,
                                    self._inf_norm, out)
        self.belief = out
        self.resets += int(reset)
        return not reset

    def update_batch(self, beliefs: FloatArray, actions: NDArray[np.integer], obs: FloatArray
                     ) -> tuple[FloatArray, NDArray[np.bool_]]:
        """:meth:`update` for N beliefs at once (same guard); returns the new beliefs and the reset mask.

        The same row functions whatever N is (:mod:`ppsr_ros._kernels`: the logits, then numpy's
        elementwise ``exp`` and row sums, then the operator sum, the step and the guard).
        """
        beliefs = np.ascontiguousarray(beliefs, dtype=np.float64)
        if beliefs.ndim != 2 or beliefs.shape[1] != self.dim:
            raise ValueError(f'beliefs of shape (N, {self.dim}) expected, got {beliefs.shape}')
        n = len(beliefs)
        actions = np.asarray(actions)
        if actions.shape != (n,) or not np.issubdtype(actions.dtype, np.integer):
            raise ValueError(f'{n} integer actions expected, got an array of shape {actions.shape} ({actions.dtype})')
        actions = actions.astype(np.intp)
        if n and (actions.min() < 0 or actions.max() >= len(self._ops_flat)):
            raise ValueError(f'action out of range 0..{len(self._ops_flat) - 1}: {actions.min()}..{actions.max()}')
        e, totals = self._responses(self._observations(obs, n))
        out, bad = _kernels.filter_rows(e, totals, self._ops_flat, actions, beliefs, self.beta_inf,
                                        self.initial, self._inf_norm)
        self.resets += int(bad.sum())
        return out, bad

    def predict_observation(self, action: int, belief: FloatArray | None = None) -> FloatArray:
        """Predicted distribution of the next observation over the centres: ``beta_inf^T B_{a,i} b``."""
        b = self.belief if belief is None else belief
        p = np.einsum('d,ide,e->i', self.beta_inf, self.operators[action], b)
        p = np.maximum(p, 0.0)
        s = p.sum()
        return p / s if s > 0 else np.full_like(p, 1.0 / len(p))

    def filter(self, actions: NDArray[np.integer], observations: FloatArray) -> FloatArray:
        """Beliefs after each ``(a_t, o_t)`` of one sequence, starting from the initial state."""
        self.reset()
        out = np.empty((len(actions), self.dim))
        for t, (a, o) in enumerate(zip(actions, observations, strict=True)):
            self.update(int(a), o)
            out[t] = self.belief
        return out


# -- estimators ----------------------------------------------------------------------------------
class SpectralPSR:
    """Spectral TPSR (Boots et al.): ``J = U_{1:d}^T``.

    Hyper-parameters (keyword-only, stored as given; scikit-learn contract): ``dim`` (d), ``k``
    (history/test length; traces need ``2k + 1`` steps), ``n_basis`` (test and history basis
    functions), ``n_obs_centres``, ``n_actions``, ``bandwidth_factors`` (tests, histories, observations:
    times the median distance), ``bandwidths`` (explicit, overriding the factors),
    ``history_actions`` (condition history features on their actions), ``history_components``
    (0, or the principal axes each history observation is projected on before its kernel:
    :class:`ppsr_ros.features.KernelFeatures`), ``batch_size``, ``random_state``, ``ridge``
    (relative ridge of ``P_HH`` for history-conditional test features).

    Fitted attributes end in ``_``: ``features_``, ``J_``, ``beta_star_``, ``beta_inf_``,
    ``operators_``, ``singular_values_``, ``history_embedding_`` (``J E[phi_T | h]`` as a map of
    ``phi_H``), ``n_traces_``, ``timings_``.
    """

    method = 'spectral'

    def __init__(self, *, dim: int = 5, k: int = 3, n_basis: int = 2000, n_obs_centres: int = 500,
                 n_actions: int = 6, bandwidth_factors: tuple[float, float, float] = (0.4, 0.5, 0.5),
                 bandwidths: tuple[float, float, float] | None = None, history_actions: bool = False,
                 batch_size: int = 1000, random_state: int | None = 0, ridge: float = 1e-3,
                 history_components: int = 0) -> None:
        self.dim = dim
        self.k = k
        self.n_basis = n_basis
        self.n_obs_centres = n_obs_centres
        self.n_actions = n_actions
        self.bandwidth_factors = bandwidth_factors
        self.bandwidths = bandwidths
        self.history_actions = history_actions
        self.batch_size = batch_size
        self.random_state = random_state
        self.ridge = ridge
        self.history_components = history_components

    # -- public ----------------------------------------------------------------------------------
    def fit(self, traces: Traces, *, progress: Progress | None = None) -> SpectralPSR:
        """Learn from fixed-length traces; ``progress(stage, fraction)`` is called along the way.

        Raises:
            ValueError: on traces that are too short or too few, or bad hyper-parameters.
        """
        return self.fit_source(TracesSource(traces), progress=progress)

    def fit_source(self, source: TraceSource, *, progress: Progress | None = None) -> SpectralPSR:
        """As :meth:`fit`, from a source of statistics (:mod:`ppsr_ros.partitions`: e.g. bags on a cluster)."""
        self._validate(source)
        report = progress or (lambda stage, frac: None)
        self.timings_: dict[str, float] = {}
        rng = np.random.default_rng(self.random_state)
        t = _Timer(self.timings_)
        with t('features'):
            wanted = KernelFeatures.choose_rows(
                source.row_keys(self.k, self.n_actions, self.history_actions), source.n_traces, rng,
                n_basis=self.n_basis, n_obs_centres=self.n_obs_centres, medians=self.bandwidths is None)
            self.features_ = KernelFeatures.from_rows(
                source.rows(self.k, wanted), n_actions=self.n_actions, bandwidth_factors=self.bandwidth_factors,
                bandwidths=self.bandwidths, history_actions=self.history_actions,
                history_components=self.history_components)
        with t('estimates'):
            self._estimate(source, rng, report)
        with t('svd'):
            U, S = left_singular(self.P_TH_)
            self.singular_values_ = S
            self._U = U
        with t('projection'):
            self.J_ = self._projection(source, rng, report)
        with t('operators'):
            self._operators(source, report)
        # J E[phi_T | h] as a linear map of phi_H: the embedding of a history's expected test features
        self.history_embedding_ = np.linalg.solve(self._P_HH_reg, (self.J_ @ self.P_TH_).T).T
        del self._P_HH_reg
        self.n_traces_ = source.n_traces
        report('done', 1.0)
        return self

    def make_filter(self) -> BeliefFilter:
        """A belief filter with the fitted parameters."""
        self._check_fitted()
        return BeliefFilter(self.operators_, self.beta_star_, self.beta_inf_, self.features_.obs_centres,
                            self.features_.sigma_obs)

    def embed_histories(self, traces: Traces) -> FloatArray:
        """``J E[phi_T | h]`` of each trace's history (ridge regression on the history features)."""
        self._check_fitted()
        parts = split_trace(traces.actions, traces.observations, self.k)
        return self.features_.histories(parts['hist_obs'], parts['hist_act']) @ self.history_embedding_.T

    def embed_tests(self, traces: Traces) -> FloatArray:
        """``J phi_T(t)`` of each trace: the embedding of its test at t (Figs. 2, 6)."""
        self._check_fitted()
        parts = split_trace(traces.actions, traces.observations, self.k)
        return self.features_.tests(parts['test_obs'], parts['test_act']) @ self.J_.T

    # -- internals -----------------------------------------------------------------------------
    def _validate(self, source: TraceSource) -> None:
        if self.dim < 1 or self.k < 1 or self.n_basis < 1 or self.n_obs_centres < 1 or self.batch_size < 1:
            raise ValueError('dim, k, n_basis, n_obs_centres and batch_size must be >= 1')
        if source.length < 2 * self.k + 1:
            raise ValueError(f'traces have {source.length} steps; k = {self.k} needs {2 * self.k + 1}')
        if source.n_traces < 2 * self.dim + 2:
            raise ValueError(f'{source.n_traces} traces are too few for d = {self.dim}')
        source.check(self.k, self.n_actions)

    def _check_fitted(self) -> None:
        if not hasattr(self, 'operators_'):
            raise RuntimeError(f'this {type(self).__name__} is not fitted yet; call fit first')

    def _estimate(self, source: TraceSource, rng: np.random.Generator, report: Progress) -> None:
        sums = source.reduce(estimate_sums, self.k, (self.features_,), self.batch_size, 'estimates', report)
        n = source.n_traces
        self.P_TH_ = sums['P_TH'] / n
        self.P_H_ = sums['P_H'] / n
        P_HH = sums['P_HH'] / n
        self._P_HH_reg = P_HH + self.ridge * np.trace(P_HH) / len(P_HH) * np.eye(len(P_HH))

    def _projection(self, source: TraceSource, rng: np.random.Generator, report: Progress) -> FloatArray:
        if self._U.shape[1] < self.dim:
            raise ValueError(f'P_TH has rank at most {self._U.shape[1]} < d = {self.dim}')
        return self._U[:, :self.dim].T.copy()

    def _operators(self, source: TraceSource, report: Progress) -> None:
        J = self.J_
        JP = J @ self.P_TH_
        pinv = np.linalg.pinv(JP)  # (nH, d)
        sums = source.reduce(operator_sums, self.k, (self.features_, J, pinv, self.n_actions), self.batch_size,
                             'operators', report)
        counts = sums['counts']
        if (counts == 0).any():
            raise ValueError(f'no trace has action(s) {np.flatnonzero(counts == 0).tolist()} in the middle')
        self.operators_ = sums['ops'] / counts[:, None, None, None]
        self.beta_star_ = JP[:, 0].copy()
        self.beta_inf_ = pinv.T @ self.P_H_


def estimate_sums(parts: dict[str, NDArray], f: KernelFeatures) -> dict[str, NDArray]:
    """A batch's share of ``n P_TH``, ``n P_HH`` and ``n P_H`` (Eq. 3)."""
    phi_t = f.tests(parts['test_obs'], parts['test_act'])
    phi_h = f.histories(parts['hist_obs'], parts['hist_act'])
    return {'P_TH': phi_t.T @ phi_h, 'P_HH': phi_h.T @ phi_h, 'P_H': phi_h.sum(0)}


def operator_sums(parts: dict[str, NDArray], f: KernelFeatures, J: FloatArray, pinv: FloatArray, n_actions: int
                  ) -> dict[str, NDArray]:
    """A batch's share of the operators' sums (Eq. 14) and of the count of each middle action."""
    x = f.tests(parts['next_obs'], parts['next_act']) @ J.T       # (B, d)
    g = f.histories(parts['hist_obs'], parts['hist_act']) @ pinv  # (B, d)
    w = f.observation_weights(parts['mid_obs'])                   # (B, nO)
    acts = parts['mid_act']
    d = J.shape[0]
    ops = np.zeros((n_actions, len(f.obs_centres), d, d))
    counts = np.zeros(n_actions)
    for a in np.unique(acts):
        sel = acts == a
        ops[a] += np.einsum('ni,nd,ne->ide', w[sel], x[sel], g[sel], optimize=True)
        counts[a] += sel.sum()
    return {'ops': ops, 'counts': counts}


class PriorPSR(SpectralPSR):
    """P-PSR: the projection optimised under priors (Eqs. 9-13); see the module docstring.

    Extra hyper-parameters: ``m`` (singular vectors parameterising ``J~``), ``weights`` (temporal
    coherence, label consistency I, II), ``scale_weight`` (the ``|A A^T - I|^2`` penalty),
    ``max_iter`` (L-BFGS iterations), ``n_prior`` (training tests the losses use), ``n_pairs``,
    ``prior_features`` (``'conditional'`` | ``'sample'``), ``label_metric`` (``'room'`` | ``'pen'`` |
    ``'euclidean'``).

    Extra fitted attributes: ``A_``, ``losses_before_``, ``losses_after_``, ``optimizer_``.
    """

    method = 'ppsr'

    def __init__(self, *, dim: int = 5, k: int = 3, n_basis: int = 2000, n_obs_centres: int = 500,
                 n_actions: int = 6, bandwidth_factors: tuple[float, float, float] = (0.4, 0.5, 0.5),
                 bandwidths: tuple[float, float, float] | None = None, history_actions: bool = False,
                 batch_size: int = 1000, random_state: int | None = 0, m: int = 20,
                 weights: tuple[float, float, float] = (1.0, 1.0, 1.0), scale_weight: float = 1.0,
                 max_iter: int = 300, n_prior: int = 2000, n_pairs: int = 20000,
                 prior_features: str = 'conditional', label_metric: str = 'room', ridge: float = 1e-3,
                 history_components: int = 0) -> None:
        super().__init__(dim=dim, k=k, n_basis=n_basis, n_obs_centres=n_obs_centres, n_actions=n_actions,
                         bandwidth_factors=bandwidth_factors, bandwidths=bandwidths,
                         history_actions=history_actions, batch_size=batch_size, random_state=random_state,
                         ridge=ridge, history_components=history_components)
        self.m = m
        self.weights = weights
        self.scale_weight = scale_weight
        self.max_iter = max_iter
        self.n_prior = n_prior
        self.n_pairs = n_pairs
        self.prior_features = prior_features
        self.label_metric = label_metric

    def fit_source(self, source: TraceSource, *, progress: Progress | None = None) -> PriorPSR:
        """As :meth:`SpectralPSR.fit_source`; the traces' ``states`` are the labels."""
        if self.prior_features not in ('conditional', 'sample'):
            raise ValueError(f"prior_features must be 'conditional' or 'sample', got {self.prior_features!r}")
        try:  # a known metric that fits the labels, or a ValueError
            label_vectors(np.zeros((1, source.state_dim)), self.label_metric)
        except IndexError as exc:
            raise ValueError(f'label_metric {self.label_metric!r} does not fit labels of '
                             f'{source.state_dim} values') from exc
        if self.m < self.dim - 1 or self.dim < 2:
            raise ValueError(f'P-PSR needs d >= 2 and m >= d - 1, got d = {self.dim}, m = {self.m}')
        super().fit_source(source, progress=progress)
        return self

    def _estimate(self, source: TraceSource, rng: np.random.Generator, report: Progress) -> None:
        super()._estimate(source, rng, report)
        n = source.n_traces
        idx = np.sort(rng.choice(n, size=min(self.n_prior, n), replace=False))
        pairs = ((('hist_obs', 'hist_act'), ('shift_obs', 'shift_act')) if self.prior_features == 'conditional'
                 else (('test_obs', 'test_act'), ('next_obs', 'next_act')))
        self._prior_rows = source.rows(self.k, {part: (part, idx) for part in (*pairs[0], *pairs[1], 'label')})
        self._prior_pairs = pairs

    def _projection(self, source: TraceSource, rng: np.random.Generator, report: Progress) -> FloatArray:
        f = self.features_
        m = min(self.m, self._U.shape[1] - 1)
        if m < self.dim - 1:
            raise ValueError(f'P_TH has rank at most {self._U.shape[1]}: too small for d = {self.dim}')
        u1, Um = self._U[:, 0], self._U[:, 1:m + 1]
        rows, ((obs_t, act_t), (obs_n, act_n)) = self._prior_rows, self._prior_pairs
        del self._prior_rows, self._prior_pairs
        if self.prior_features == 'conditional':
            X = np.linalg.solve(self._P_HH_reg, (Um.T @ self.P_TH_).T)  # (nH, m): phi_H X = Um^T E[phi_T | h]
            z_t = f.histories(rows[obs_t], rows[act_t]) @ X
            z_n = f.histories(rows[obs_n], rows[act_n]) @ X
        else:
            z_t = f.tests(rows[obs_t], rows[act_t]) @ Um
            z_n = f.tests(rows[obs_n], rows[act_n]) @ Um
        mu, W = _whitener(z_t)
        zw_t, zw_n = (z_t - mu) @ W.T, (z_n - mu) @ W.T
        labels = label_vectors(rows['label'], self.label_metric)
        p = rng.integers(0, len(labels), size=(self.n_pairs, 2))
        p = p[p[:, 0] != p[:, 1]]
        data = PriorData(zw_t - zw_n, zw_t[p[:, 0]] - zw_t[p[:, 1]],
                         ((labels[p[:, 0]] - labels[p[:, 1]]) ** 2).sum(1))
        rows = self.dim - 1
        a0 = np.eye(rows, m)  # the spectral directions 2..d, whitened
        w = (*self.weights, self.scale_weight)
        _, _, before = prior_losses(a0.ravel(), data, rows, w, grad=False)
        norms = tuple(max(before[key], 1e-12) for key in
                      ('temporal_coherence', 'label_consistency_1', 'label_consistency_2')) + (1.0,)
        self.losses_before_ = before
        iters = [0]

        def fun(x: FloatArray) -> tuple[float, FloatArray]:
            value, g, _ = prior_losses(x, data, rows, w, norms)
            return value, g  # type: ignore[return-value]

        def step(_: FloatArray) -> None:
            iters[0] += 1
            report('optimise', iters[0] / max(self.max_iter, 1))

        res = minimize(fun, a0.ravel(), jac=True, method='L-BFGS-B', callback=step,
                       options={'maxiter': self.max_iter, 'maxcor': 20})
        A = res.x.reshape(rows, m)
        _, _, after = prior_losses(res.x, data, rows, w, grad=False)
        self.losses_after_ = after
        self.optimizer_ = {'iterations': int(res.nit), 'converged': bool(res.success), 'message': str(res.message),
                           'objective_before': float(fun(a0.ravel())[0]), 'objective_after': float(res.fun)}
        self.A_ = A
        J_tilde = np.vstack([u1[None, :], A @ W @ Um.T])
        U_t, _ = left_singular(J_tilde @ self.P_TH_)
        return U_t.T @ J_tilde


class _Timer:
    def __init__(self, into: dict[str, float]) -> None:
        self._into = into
        self._stage = ''

    def __call__(self, stage: str) -> _Timer:
        self._stage = stage
        return self

    def __enter__(self) -> None:
        import time

        self._t = time.perf_counter()

    def __exit__(self, *exc: object) -> None:
        import time

        self._into[self._stage] = time.perf_counter() - self._t
