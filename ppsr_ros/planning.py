"""Planning on belief points: value iteration with nearest-neighbour look-up (paper V-A; no rclpy).

Experience is a set of transitions ``(b, a, r, b', terminal)``: beliefs from filtering sample traces
from the average initial state for a few steps (paper: 5000 traces, 3 steps), rewards from what was
observed. The value of a belief ``x`` under action ``a`` is the mean backed-up value of the ``k``
nearest transitions that took ``a``::

    Q(x, a) = mean_{j in kNN_a(x)} [ r_j + gamma * (1 - terminal_j) * V(b'_j) ],   V(x) = max_a Q(x, a)

Value iteration applies this to every ``b'_j`` until ``max |V_new - V| < tol`` (not a fixed number of
sweeps); a run that hits ``max_iter`` first is flagged ``converged = False`` and
:meth:`Policy.require_converged` refuses it. Distances are Euclidean after dividing each coordinate by
its standard deviation over the points. The greedy policy is the argmax over the *allowed* actions:
the room's no-op (index 1: no translation, no turn) is excluded by default, because a greedy policy
on a filtered belief can reach a fixed point and never move again (FINDINGS item 4).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from ppsr_ros.errors import ModelError

__all__ = ['Policy', 'Transitions', 'value_iteration']

FloatArray = NDArray[np.float64]


@dataclass
class Transitions:
    """Experience in some state space (belief, or true pose for the oracle)."""

    states: FloatArray          # (n, d)
    actions: NDArray[np.int64]  # (n,)
    rewards: FloatArray         # (n,)
    next_states: FloatArray     # (n, d)
    terminal: NDArray[np.bool_]  # (n,)

    def __len__(self) -> int:
        return int(len(self.actions))


@dataclass
class Policy:
    """A greedy policy over belief points; what the model file stores."""

    points: FloatArray          # (n, d) transition start points
    actions: NDArray[np.int64]  # (n,)
    backed_up: FloatArray       # (n,) r + gamma (1 - terminal) V(b')
    scale: FloatArray           # (d,)
    allowed: NDArray[np.int64]  # actions the greedy policy may choose
    n_actions: int
    neighbours: int
    gamma: float
    tolerance: float
    iterations: int
    converged: bool
    residual: float
    _trees: dict[int, tuple[cKDTree | None, FloatArray]] = field(default_factory=dict, repr=False)

    def _lookup(self, a: int) -> tuple[cKDTree | None, FloatArray]:
        """The k-d tree of action ``a``'s start points and their backed-up values (built once)."""
        if a not in self._trees:
            idx = np.flatnonzero(self.actions == a)
            self._trees[a] = (cKDTree(self.points[idx] / self.scale) if len(idx) else None, self.backed_up[idx])
        return self._trees[a]

    def q_values(self, beliefs: FloatArray) -> FloatArray:
        """``(N, n_actions)`` Q values; ``-inf`` for actions never seen in the experience."""
        beliefs = np.atleast_2d(beliefs)
        scaled = beliefs / self.scale
        workers = -1 if len(beliefs) > 256 else 1
        q = np.full((len(beliefs), self.n_actions), -np.inf)
        for a in range(self.n_actions):
            tree, backed = self._lookup(a)
            if tree is None:
                continue
            k = min(self.neighbours, len(backed))
            _, nn = tree.query(scaled, k=k, workers=workers)
            q[:, a] = backed[nn.reshape(len(beliefs), k)].mean(axis=1)
        return q

    def act(self, beliefs: FloatArray) -> tuple[NDArray[np.int64], FloatArray]:
        """Greedy actions among the allowed ones, and their values."""
        q = self.q_values(beliefs)[:, self.allowed]
        best = np.argmax(q, axis=1)
        return self.allowed[best], q[np.arange(len(q)), best]

    def require_converged(self) -> None:
        """Refuse a policy whose value iteration did not reach its tolerance.

        Raises:
            ModelError: saying how far it got.
        """
        if not self.converged:
            raise ModelError(f'the policy did not converge: residual {self.residual:.3g} > tolerance '
                             f'{self.tolerance:.3g} after {self.iterations} iterations')

    def meta(self) -> dict[str, object]:
        """The scalar settings and the convergence record (for the model file)."""
        return {'n_actions': self.n_actions, 'neighbours': self.neighbours, 'gamma': self.gamma,
                'tolerance': self.tolerance, 'iterations': self.iterations, 'converged': self.converged,
                'residual': self.residual, 'allowed': self.allowed.tolist()}

    @classmethod
    def from_parts(cls, experience: Transitions, backed_up: FloatArray, scale: FloatArray,
                   meta: dict[str, object]) -> Policy:
        """Rebuild a stored policy from its experience, backed-up values and settings."""
        return cls(np.asarray(experience.states, float), np.asarray(experience.actions, np.int64),
                   np.asarray(backed_up, float), np.asarray(scale, float),
                   np.asarray(meta['allowed'], np.int64), int(meta['n_actions']),  # type: ignore[arg-type]
                   int(meta['neighbours']), float(meta['gamma']), float(meta['tolerance']),  # type: ignore[arg-type]
                   int(meta['iterations']), bool(meta['converged']), float(meta['residual']))  # type: ignore[arg-type]


def value_iteration(experience: Transitions, *, n_actions: int, allowed: list[int] | None = None,
                    neighbours: int = 10, gamma: float = 0.95, tol: float = 1e-3, max_iter: int = 5000) -> Policy:
    """Value iteration on the experience's next states with k-NN look-up (module docstring).

    Args:
        experience: the transitions.
        n_actions: number of actions.
        allowed: actions the greedy backup and policy may choose (default: all).
        neighbours: ``k`` of the look-up.
        gamma: discount.
        tol: stop when the largest change of V falls below this.
        max_iter: give up (and flag the policy) after this many sweeps.
    """
    if len(experience) == 0:
        raise ValueError('no experience to plan on')
    allowed_arr = np.array(sorted(set(range(n_actions)) if allowed is None else sorted(set(allowed))), np.int64)
    scale = np.concatenate([experience.states, experience.next_states]).std(axis=0)
    scale = np.where(scale > 1e-12, scale, 1.0)
    nodes = experience.next_states / scale
    per_action = []
    for a in allowed_arr:
        idx = np.flatnonzero(experience.actions == a)
        if len(idx) == 0:
            continue
        k = min(neighbours, len(idx))
        _, nn = cKDTree(experience.states[idx] / scale).query(nodes, k=k)
        per_action.append(idx[nn.reshape(len(nodes), k)])  # (n, k) transition indices
    if not per_action:
        raise ValueError('the experience holds none of the allowed actions')
    r = experience.rewards
    cont = gamma * (~experience.terminal)
    V = np.zeros(len(nodes))
    residual = np.inf
    it = 0
    while it < max_iter:
        it += 1
        backed = r + cont * V  # value of each transition given V at its next state
        V_new = np.max(np.stack([backed[nn].mean(axis=1) for nn in per_action]), axis=0)
        residual = float(np.max(np.abs(V_new - V)))
        V = V_new
        if residual < tol:
            break
    backed = r + cont * V
    return Policy(experience.states.copy(), experience.actions.astype(np.int64), backed, scale, allowed_arr,
                  n_actions, neighbours, gamma, tol, it, residual < tol, residual)
