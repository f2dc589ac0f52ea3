"""Planning on belief points: value iteration with nearest-neighbour look-up (paper V-A; no rclpy).

Experience is a set of transitions ``(b, a, r, b', terminal)``: beliefs from filtering sample traces
from the average initial state for a few steps (paper: 5000 traces, 3 steps), rewards from what was
observed. The value of a belief ``x`` under action ``a`` is the mean backed-up value of the ``k``
nearest transitions that took ``a``::

    Q(x, a) = mean_{j in kNN_a(x)} [ r_j + gamma * (1 - terminal_j) * V(b'_j) ],   V(x) = max_a Q(x, a)

Value iteration applies this to every ``b'_j`` until ``max |V_new - V| < tol`` (not a fixed number of
sweeps); a run that hits ``max_iter`` first is flagged ``converged = False`` and
:meth:`Policy.require_converged` refuses it. Distances are Euclidean after dividing each coordinate by
its standard deviation over the points. Transitions that start at the same point (all those from the
average initial state, for one) are one neighbour with their multiplicity and mean value, so ties
are never broken arbitrarily (:class:`_Lookup`). The greedy policy is the argmax over the *allowed* actions:
the room's no-op (index 1: no translation, no turn) is excluded by default, because a greedy policy
on a filtered belief can reach a fixed point and never move again (FINDINGS item 4).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from ppsr_ros.errors import ModelError

__all__ = ['LOOKUP', 'Policy', 'Transitions', 'value_iteration']

#: the look-up rule a policy's values were computed with; a stored policy from another rule is refused
LOOKUP = 'knn-merged-repeats'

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


class _Lookup:
    """The k-NN look-up of one policy: every action's distinct points in one k-d tree.

    Repeated points are merged (``np.unique`` on ``(action, scaled point)``): a merged point carries
    its multiplicity and the mean of its copies' values, and the ``k`` neighbours are taken by
    multiplicity, the farthest merged point counted fractionally. So ``Q`` does not depend on how a
    k-d tree breaks ties -- the thousands of transitions that start at the average initial state are
    one point whose value is the mean over all of them, not over an arbitrary ten.

    All actions live in one tree, each action's points moved ``offset`` apart along an extra
    coordinate, so one query call serves every action: the query of action ``a`` carries ``a *
    offset`` there, and any neighbour from another action is at least ``offset`` away and masked.
    That suits a single belief (the runtime: one call instead of one per action); large batches (the
    evaluation) query one tree per action, which is twice as fast per query. Both find the exact
    k nearest merged points by the same distance (the extra coordinate adds exactly 0), so the
    live and the vectorised paths choose the same neighbours.
    """

    def __init__(self, points: FloatArray, actions: NDArray[np.int64], scale: FloatArray, n_actions: int,
                 queried: NDArray[np.int64], neighbours: int) -> None:
        scaled = points / scale
        keys = np.concatenate([actions[:, None].astype(np.float64), scaled], axis=1)
        uniq, self.inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
        self.inverse = self.inverse.reshape(-1)
        self.counts = counts.astype(np.float64)
        self.point_action = uniq[:, 0].astype(np.int64)
        # far beyond any distance between points of one action (queries are clipped to the same box)
        self.limit = 1e3 * (1.0 + float(np.abs(scaled).max(initial=0.0)))
        self.offset = 1e3 * self.limit
        # leaf sizes measured on filtered (drifting) beliefs: 64 / 48 are 35 % / 20 % faster than 16
        self.tree = cKDTree(np.concatenate([uniq[:, 1:], uniq[:, :1] * self.offset], axis=1), leafsize=64)
        self._points = uniq[:, 1:]
        self._per_action: dict[int, tuple[cKDTree, NDArray[np.intp]]] = {}
        self.queried = np.asarray(queried, np.int64)
        unique_per_action = np.bincount(self.point_action, minlength=n_actions)
        self.k = min(neighbours, int(unique_per_action.max(initial=0)))
        # neighbours each action's mean is over (fewer when an action has fewer transitions)
        self.kk = np.minimum(np.bincount(actions, minlength=n_actions).astype(np.float64), float(neighbours))
        # the usual case: every queried action has k distinct points, so no neighbour needs masking
        self.plain = bool(len(self.queried)) and bool((unique_per_action[self.queried] >= self.k).all()) and \
            bool((self.kk[self.queried] == self.k).all())

    def merged_values(self, values: FloatArray) -> FloatArray:
        """Mean of each merged point's copies."""
        return np.bincount(self.inverse, weights=values, minlength=len(self.counts)) / self.counts

    def _action_tree(self, a: int) -> tuple[cKDTree, NDArray[np.intp]]:
        if a not in self._per_action:
            idx = np.flatnonzero(self.point_action == a)
            # a missing neighbour (local index len(idx)) maps to the combined tree's sentinel
            self._per_action[a] = (cKDTree(self._points[idx], leafsize=48), np.append(idx, self.tree.n))
        return self._per_action[a]

    def neighbours_of(self, scaled: FloatArray) -> tuple[NDArray[np.intp], FloatArray]:
        """``(N, A', k)`` merged-point indices and weights (summing to 1 per row) for the queried actions."""
        n, na = len(scaled), len(self.queried)
        clipped = np.clip(scaled, -self.limit, self.limit)
        if n * na < 256:
            q = np.empty((n, na, scaled.shape[1] + 1))
            q[:, :, :-1] = clipped[:, None, :]
            q[:, :, -1] = self.queried[None, :] * self.offset
            _, nn = self.tree.query(q.reshape(n * na, -1), k=self.k, workers=1)
            nn = np.asarray(nn).reshape(n, na, self.k)
        else:
            nn = np.empty((n, na, self.k), np.intp)
            for j, a in enumerate(self.queried):
                tree, to_global = self._action_tree(int(a))
                if tree.n == 0:
                    nn[:, j] = self.tree.n
                    continue
                _, local = tree.query(clipped, k=self.k, workers=-1)
                nn[:, j] = to_global[np.asarray(local).reshape(n, self.k)]
        if self.plain:
            m = self.counts[nn]
            take = np.minimum(m, self.k - np.cumsum(m, axis=2) + m)
            np.maximum(take, 0.0, out=take)
            take /= self.k
            return nn, take
        valid = nn < self.tree.n
        nn = np.where(valid, nn, 0)
        valid &= self.point_action[nn] == self.queried[None, :, None]
        m = np.where(valid, self.counts[nn], 0.0)
        kk = self.kk[self.queried][None, :, None]
        take = np.clip(kk - (np.cumsum(m, axis=2) - m), 0.0, m)
        return nn, take / np.where(kk > 0, kk, 1.0)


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
    _cache: dict[str, tuple[_Lookup, FloatArray]] = field(default_factory=dict, repr=False)

    def _lookup(self, which: str) -> tuple[_Lookup, FloatArray]:
        """The look-up over all actions or only the allowed ones, and its merged values (built once)."""
        if which not in self._cache:
            queried = np.arange(self.n_actions) if which == 'all' else self.allowed
            look = _Lookup(self.points, self.actions, self.scale, self.n_actions, queried, self.neighbours)
            self._cache[which] = (look, look.merged_values(self.backed_up))
        return self._cache[which]

    def _q(self, beliefs: FloatArray, which: str) -> FloatArray:
        look, values = self._lookup(which)
        nn, w = look.neighbours_of(np.atleast_2d(beliefs) / self.scale)
        q = (w * values[nn]).sum(axis=2)
        return q if look.plain else np.where(look.kk[look.queried][None, :] > 0, q, -np.inf)

    def q_values(self, beliefs: FloatArray) -> FloatArray:
        """``(N, n_actions)`` Q values; ``-inf`` for actions never seen in the experience."""
        return self._q(beliefs, 'all')

    def act(self, beliefs: FloatArray) -> tuple[NDArray[np.int64], FloatArray]:
        """Greedy actions among the allowed ones, and their values."""
        q = self._q(beliefs, 'allowed')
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
                'residual': self.residual, 'allowed': self.allowed.tolist(), 'lookup': LOOKUP}

    @classmethod
    def from_parts(cls, experience: Transitions, backed_up: FloatArray, scale: FloatArray,
                   meta: dict[str, object]) -> Policy:
        """Rebuild a stored policy from its experience, backed-up values and settings.

        Raises:
            ModelError: when its values were computed with another look-up rule (an older planner).
        """
        if meta.get('lookup') != LOOKUP:
            raise ModelError(f'the policy was planned with look-up {meta.get("lookup", "plain knn")!r}, this code '
                             f'uses {LOOKUP!r}: train the model again')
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
    actions = experience.actions.astype(np.int64)
    look = _Lookup(experience.states, actions, scale, n_actions, allowed_arr, neighbours)
    seen = look.kk[allowed_arr] > 0
    if not seen.any():
        raise ValueError('the experience holds none of the allowed actions')
    nn, w = look.neighbours_of(experience.next_states / scale)  # the same look-up as Policy.act
    nn, w = nn[:, seen], w[:, seen]
    r = experience.rewards
    cont = gamma * (~experience.terminal)
    V = np.zeros(len(experience))
    residual = np.inf
    it = 0
    while it < max_iter:
        it += 1
        values = look.merged_values(r + cont * V)  # value of each transition given V at its next state
        V_new = (w * values[nn]).sum(axis=2).max(axis=1)
        residual = float(np.max(np.abs(V_new - V)))
        V = V_new
        if residual < tol:
            break
    backed = r + cont * V
    return Policy(experience.states.copy(), actions, backed, scale, allowed_arr,
                  n_actions, neighbours, gamma, tol, it, residual < tol, residual)
