"""Kernel features of histories, tests and observations (paper sections III-A and V-A; no rclpy).

A trace holds ``L = 2k + 1`` steps ``(a_1, o_1), ..., (a_L, o_L)``. Its history is steps ``1..k``,
its test at ``t`` steps ``k+1..2k``, its test at ``t+1`` steps ``k+2..2k+1``, and its middle pair
``(a, o)`` is step ``k+1``.

* **Test features** are action-conditioned RBF kernels on the stacked observations:
  ``phi_j(tau) = [a(tau) == alpha_j] * exp(-|o(tau) - c_j|^2 / (2 sigma_T^2))`` for basis tests
  ``(alpha_j, c_j)`` drawn from the training tests.
* **History features** are a constant 1 (index 0: the ``1_k`` of Eq. 4, which makes
  ``P_{T,H}[:, 0]`` the mean test feature) followed by RBF kernels on the stacked history
  observations, optionally conditioned on the history's actions like the tests. Optionally
  (``history_components = r``) each of a history's ``k`` observations is first projected on the
  ``r`` leading principal axes of the history centres' observations, and the kernels act on the
  ``k r`` projected values: the window state then costs ``k r`` instead of ``k D`` multiplies a
  centre (README: *Learning*).
* **Observation weights** for the indicator of Eqs. (3)/(14): ``w_i(o) = K(o, o^(i)) / Z`` over
  observation centres ``o^(i)``, computed as a softmax in log space (over 900-dimensional stacks the
  kernel values underflow otherwise).

Bandwidths follow the median heuristic: ``sigma = factor * median pairwise distance`` of a sample of
the inputs, unless given. Centres are drawn from the *distinct* inputs, so when there are fewer
distinct inputs than basis functions (a discrete world) every one of them is a centre and, with a
small bandwidth, the features are exact indicators.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ['KernelFeatures', 'choose_among', 'distinct_first', 'median_distance', 'median_of', 'median_sample',
           'principal_axes', 'project_stacked', 'row_keys', 'split_trace', 'sq_dists']

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def sq_dists(x: FloatArray, c: FloatArray) -> FloatArray:
    """Squared Euclidean distances between the rows of ``x`` and ``c`` (clipped at 0)."""
    d = (x * x).sum(1)[:, None] - 2.0 * x @ c.T + (c * c).sum(1)[None, :]
    return np.maximum(d, 0.0)


def median_sample(n_rows: int, rng: np.random.Generator, n: int = 1000) -> NDArray[np.intp]:
    """The rows :func:`median_distance` measures: up to ``n`` of ``n_rows``, drawn from ``rng``."""
    return rng.choice(n_rows, size=min(n, n_rows), replace=False)


def median_of(rows: FloatArray) -> float:
    """Median pairwise distance between ``rows`` (distinct pairs at a positive distance only; 1 if none)."""
    d = np.sqrt(sq_dists(rows, rows))
    d = d[np.triu_indices(len(rows), 1)]
    d = d[d > 0]
    return float(np.median(d)) if d.size else 1.0


def median_distance(x: FloatArray, rng: np.random.Generator, n: int = 1000) -> float:
    """Median pairwise distance of up to ``n`` random rows of ``x`` (distinct pairs only)."""
    return median_of(x[median_sample(len(x), rng, n)])


def split_trace(actions: IntArray, observations: FloatArray, k: int) -> dict[str, NDArray]:
    """The parts of traces used for learning.

    Args:
        actions: ``(N, L)`` actions ``a_1..a_L``.
        observations: ``(N, L + 1, D)``: ``o_0`` (before ``a_1``, unused) then ``o_1..o_L``.
        k: history length; ``L`` must be at least ``2k + 1``.

    Returns:
        ``hist_obs (N, kD)``, ``hist_act (N, k)``, ``test_obs``/``test_act`` (at t),
        ``next_obs``/``next_act`` (at t+1), ``mid_act (N,)``, ``mid_obs (N, D)``,
        ``shift_obs``/``shift_act`` (the history at t+1: steps 2..k+1).
    """
    n, length = actions.shape
    if length < 2 * k + 1:
        raise ValueError(f'traces of {length} steps are too short for k = {k} (need {2 * k + 1})')
    obs = observations[:, 1:, :]  # o_1..o_L at indices 0..L-1, like the actions
    flat = lambda a, b: obs[:, a:b, :].reshape(n, -1)  # noqa: E731
    return {
        'hist_obs': flat(0, k), 'hist_act': actions[:, 0:k],
        'test_obs': flat(k, 2 * k), 'test_act': actions[:, k:2 * k],
        'next_obs': flat(k + 1, 2 * k + 1), 'next_act': actions[:, k + 1:2 * k + 1],
        'shift_obs': flat(1, k + 1), 'shift_act': actions[:, 1:k + 1],
        'mid_act': actions[:, k], 'mid_obs': obs[:, k, :],
    }


def _codes(actions: IntArray, n_actions: int) -> IntArray:
    """One integer per action sequence (base ``n_actions``)."""
    weights = n_actions ** np.arange(actions.shape[1])[::-1]
    return (actions.astype(np.int64) * weights).sum(axis=1)


def distinct_first(keys: NDArray) -> NDArray[np.intp]:
    """Where each distinct row of ``keys`` first occurs, in the order of the rows.

    The order (by position, not by value) lets a trainer that sees its rows in partitions find the
    same rows from a digest of each row (:mod:`ppsr_ros.partitions`).
    """
    _, first = np.unique(keys, axis=0, return_index=True)
    return np.sort(first)


def choose_among(first: NDArray[np.intp], rng: np.random.Generator, n: int) -> NDArray[np.intp]:
    """``n`` of the rows ``first`` (all when there are no more), drawn from ``rng``, in order."""
    if len(first) <= n:
        return first
    return np.sort(rng.choice(first, size=n, replace=False))


def row_keys(parts: dict[str, NDArray], n_actions: int, history_actions: bool) -> dict[str, NDArray]:
    """What makes a test, a history and an observation distinct (its values, and its actions' code)."""
    def keyed(x: FloatArray, codes: IntArray) -> FloatArray:
        return np.concatenate([x, codes[:, None].astype(np.float64)], axis=1)

    hist_codes = (_codes(parts['hist_act'], n_actions) if history_actions
                  else np.zeros(len(parts['hist_act']), np.int64))
    return {'test': keyed(parts['test_obs'], _codes(parts['test_act'], n_actions)),
            'hist': keyed(parts['hist_obs'], hist_codes),
            'obs': keyed(parts['mid_obs'], np.zeros(len(parts['mid_obs']), np.int64))}


@dataclass
class KernelFeatures:
    """Fitted feature maps: centres and bandwidths (all plain arrays, saved in the model file)."""

    n_actions: int
    test_centres: FloatArray        # (nT, kD)
    test_codes: IntArray            # (nT,)
    hist_centres: FloatArray        # (nH, kD)
    hist_codes: IntArray            # (nH,) or empty when histories ignore actions
    obs_centres: FloatArray         # (nO, D)
    sigma_test: float
    sigma_hist: float
    sigma_obs: float
    hist_projection: FloatArray | None = None  # (D, r): the histories' observations projected first, or None

    @classmethod
    def fit(cls, parts: dict[str, NDArray], *, n_actions: int, n_basis: int, n_obs_centres: int,
            rng: np.random.Generator, bandwidth_factors: tuple[float, float, float] = (0.4, 0.5, 0.5),
            bandwidths: tuple[float, float, float] | None = None, history_actions: bool = False,
            history_components: int = 0) -> KernelFeatures:
        """Choose centres among the distinct training inputs and bandwidths by the median rule."""
        wanted = cls.choose_rows(row_keys(parts, n_actions, history_actions), len(parts['mid_act']), rng,
                                 n_basis=n_basis, n_obs_centres=n_obs_centres, medians=bandwidths is None)
        rows = {name: parts[part][idx] for name, (part, idx) in wanted.items()}
        return cls.from_rows(rows, n_actions=n_actions, bandwidth_factors=bandwidth_factors, bandwidths=bandwidths,
                             history_actions=history_actions, history_components=history_components)

    @staticmethod
    def choose_rows(keys: dict[str, NDArray], n_rows: int, rng: np.random.Generator, *, n_basis: int,
                    n_obs_centres: int, medians: bool) -> dict[str, tuple[str, NDArray[np.intp]]]:
        """The training rows :meth:`from_rows` needs, as ``name: (part, row indices)``.

        ``keys``: per kind (``test``, ``hist``, ``obs``) one row per training row, equal exactly when the
        inputs are (:func:`row_keys`, or digests of them). Draws from ``rng`` in a fixed order.
        """
        ti = choose_among(distinct_first(keys['test']), rng, n_basis)
        hi = choose_among(distinct_first(keys['hist']), rng, n_basis)
        oi = choose_among(distinct_first(keys['obs']), rng, n_obs_centres)
        wanted = {'test_centres': ('test_obs', ti), 'test_actions': ('test_act', ti),
                  'hist_centres': ('hist_obs', hi), 'hist_actions': ('hist_act', hi),
                  'obs_centres': ('mid_obs', oi)}
        if medians:
            for part in ('test_obs', 'hist_obs', 'mid_obs'):
                wanted[f'median_{part}'] = (part, median_sample(n_rows, rng))
        return wanted

    @classmethod
    def from_rows(cls, rows: dict[str, NDArray], *, n_actions: int,
                  bandwidth_factors: tuple[float, float, float] = (0.4, 0.5, 0.5),
                  bandwidths: tuple[float, float, float] | None = None, history_actions: bool = False,
                  history_components: int = 0) -> KernelFeatures:
        """The features from the rows :meth:`choose_rows` named.

        ``history_components``: 0 for kernels on the raw stacked observations, else the number of
        principal axes each history observation is projected on (:func:`principal_axes` of the history
        centres' observations; fewer than the observation's values).
        """
        obs_dim = np.shape(rows['obs_centres'])[1]
        centres = np.array(rows['hist_centres'], np.float64)
        projection = None
        if history_components:
            if not 0 < history_components < obs_dim:
                raise ValueError(f'history_components must be in 1..{obs_dim - 1} (the observation has {obs_dim} '
                                 f'values), got {history_components}')
            projection = principal_axes(centres.reshape(-1, obs_dim), history_components)
            centres = project_stacked(centres, projection)
        if bandwidths is None:
            sample = {part: rows[f'median_{part}'] for part in ('test_obs', 'hist_obs', 'mid_obs')}
            if projection is not None:
                sample['hist_obs'] = project_stacked(np.asarray(sample['hist_obs'], np.float64), projection)
            bandwidths = tuple(f * median_of(sample[part])  # type: ignore[assignment]
                               for f, part in zip(bandwidth_factors, ('test_obs', 'hist_obs', 'mid_obs'), strict=True))
        hist_codes = _codes(rows['hist_actions'], n_actions) if history_actions else np.zeros(0, np.int64)
        return cls(n_actions, np.array(rows['test_centres']), _codes(rows['test_actions'], n_actions),
                   centres, hist_codes, np.array(rows['obs_centres']),
                   *map(float, bandwidths), hist_projection=projection)  # type: ignore[arg-type]

    @property
    def n_test(self) -> int:
        return len(self.test_centres)

    @property
    def n_hist(self) -> int:
        return len(self.hist_centres) + 1

    def tests(self, obs: FloatArray, actions: IntArray) -> FloatArray:
        """``(N, nT)`` test features."""
        k = np.exp(-sq_dists(obs, self.test_centres) / (2.0 * self.sigma_test ** 2))
        return k * (_codes(actions, self.n_actions)[:, None] == self.test_codes[None, :])

    def histories(self, obs: FloatArray, actions: IntArray) -> FloatArray:
        """``(N, nH)`` history features of stacked observations ``(N, kD)``, the constant first."""
        if self.hist_projection is not None:
            obs = project_stacked(obs, self.hist_projection)
        k = np.exp(-sq_dists(obs, self.hist_centres) / (2.0 * self.sigma_hist ** 2))
        if self.hist_codes.size:
            k = k * (_codes(actions, self.n_actions)[:, None] == self.hist_codes[None, :])
        return np.concatenate([np.ones((len(obs), 1)), k], axis=1)

    def observation_weights(self, obs: FloatArray) -> FloatArray:
        """``(N, nO)`` normalised kernel weights ``K(o, o^(i)) / Z`` (softmax in log space)."""
        return observation_weights(obs, self.obs_centres, self.sigma_obs)


def principal_axes(x: FloatArray, r: int) -> FloatArray:
    """``(D, r)``: the ``r`` leading principal axes of the rows of ``x`` (orthonormal columns).

    Each axis's sign is fixed (its largest entry in magnitude positive), so the axes do not depend
    on the sign the SVD happens to return.
    """
    _, _, vt = np.linalg.svd(x - x.mean(axis=0), full_matrices=False)
    axes = vt[:r].T.copy()
    flip = axes[np.argmax(np.abs(axes), axis=0), np.arange(r)] < 0
    axes[:, flip] *= -1.0
    return axes


def project_stacked(stacked: FloatArray, projection: FloatArray) -> FloatArray:
    """``(N, k r)``: each of the ``k`` observations of each stacked row ``(N, k D)`` times ``projection (D, r)``."""
    d, r = projection.shape
    n = len(stacked)
    return (np.asarray(stacked, np.float64).reshape(n, -1, d) @ projection).reshape(n, -1)


def observation_weights(obs: FloatArray, centres: FloatArray, sigma: float) -> FloatArray:
    """Normalised RBF weights of each row of ``obs`` over ``centres``, computed in log space."""
    logits = -sq_dists(np.atleast_2d(obs), centres) / (2.0 * sigma ** 2)
    logits -= logits.max(axis=1, keepdims=True)
    w = np.exp(logits)
    return w / w.sum(axis=1, keepdims=True)
