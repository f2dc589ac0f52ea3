"""Kernel features of histories, tests and observations (paper sections III-A and V-A; no rclpy).

A trace holds ``L = 2k + 1`` steps ``(a_1, o_1), ..., (a_L, o_L)``. Its history is steps ``1..k``,
its test at ``t`` steps ``k+1..2k``, its test at ``t+1`` steps ``k+2..2k+1``, and its middle pair
``(a, o)`` is step ``k+1``.

* **Test features** are action-conditioned RBF kernels on the stacked observations:
  ``phi_j(tau) = [a(tau) == alpha_j] * exp(-|o(tau) - c_j|^2 / (2 sigma_T^2))`` for basis tests
  ``(alpha_j, c_j)`` drawn from the training tests.
* **History features** are a constant 1 (index 0: the ``1_k`` of Eq. 4, which makes
  ``P_{T,H}[:, 0]`` the mean test feature) followed by RBF kernels on the stacked history
  observations, optionally conditioned on the history's actions like the tests.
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

__all__ = ['KernelFeatures', 'median_distance', 'split_trace', 'sq_dists']

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def sq_dists(x: FloatArray, c: FloatArray) -> FloatArray:
    """Squared Euclidean distances between the rows of ``x`` and ``c`` (clipped at 0)."""
    d = (x * x).sum(1)[:, None] - 2.0 * x @ c.T + (c * c).sum(1)[None, :]
    return np.maximum(d, 0.0)


def median_distance(x: FloatArray, rng: np.random.Generator, n: int = 1000) -> float:
    """Median pairwise distance of up to ``n`` random rows of ``x`` (distinct pairs only)."""
    idx = rng.choice(len(x), size=min(n, len(x)), replace=False)
    d = np.sqrt(sq_dists(x[idx], x[idx]))
    d = d[np.triu_indices(len(idx), 1)]
    d = d[d > 0]
    return float(np.median(d)) if d.size else 1.0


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


def _distinct_rows(x: FloatArray, codes: IntArray, rng: np.random.Generator, n: int) -> NDArray[np.intp]:
    key = np.concatenate([x, codes[:, None].astype(np.float64)], axis=1)
    _, first = np.unique(key, axis=0, return_index=True)
    if len(first) <= n:
        return np.sort(first)
    return np.sort(rng.choice(first, size=n, replace=False))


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

    @classmethod
    def fit(cls, parts: dict[str, NDArray], *, n_actions: int, n_basis: int, n_obs_centres: int,
            rng: np.random.Generator, bandwidth_factors: tuple[float, float, float] = (0.4, 0.5, 0.5),
            bandwidths: tuple[float, float, float] | None = None, history_actions: bool = False
            ) -> KernelFeatures:
        """Choose centres among the distinct training inputs and bandwidths by the median rule."""
        test_codes = _codes(parts['test_act'], n_actions)
        ti = _distinct_rows(parts['test_obs'], test_codes, rng, n_basis)
        hist_codes = _codes(parts['hist_act'], n_actions) if history_actions else np.zeros(len(test_codes), np.int64)
        hi = _distinct_rows(parts['hist_obs'], hist_codes, rng, n_basis)
        oi = _distinct_rows(parts['mid_obs'], np.zeros(len(parts['mid_obs']), np.int64), rng, n_obs_centres)
        if bandwidths is None:
            ft, fh, fo = bandwidth_factors
            bandwidths = (ft * median_distance(parts['test_obs'], rng), fh * median_distance(parts['hist_obs'], rng),
                          fo * median_distance(parts['mid_obs'], rng))
        return cls(n_actions, parts['test_obs'][ti].copy(), test_codes[ti], parts['hist_obs'][hi].copy(),
                   hist_codes[hi] if history_actions else np.zeros(0, np.int64), parts['mid_obs'][oi].copy(),
                   *map(float, bandwidths))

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
        """``(N, nH)`` history features, the constant first."""
        k = np.exp(-sq_dists(obs, self.hist_centres) / (2.0 * self.sigma_hist ** 2))
        if self.hist_codes.size:
            k = k * (_codes(actions, self.n_actions)[:, None] == self.hist_codes[None, :])
        return np.concatenate([np.ones((len(obs), 1)), k], axis=1)

    def observation_weights(self, obs: FloatArray) -> FloatArray:
        """``(N, nO)`` normalised kernel weights ``K(o, o^(i)) / Z`` (softmax in log space)."""
        return observation_weights(obs, self.obs_centres, self.sigma_obs)


def observation_weights(obs: FloatArray, centres: FloatArray, sigma: float) -> FloatArray:
    """Normalised RBF weights of each row of ``obs`` over ``centres``, computed in log space."""
    logits = -sq_dists(np.atleast_2d(obs), centres) / (2.0 * sigma ** 2)
    logits -= logits.max(axis=1, keepdims=True)
    w = np.exp(logits)
    return w / w.sum(axis=1, keepdims=True)
