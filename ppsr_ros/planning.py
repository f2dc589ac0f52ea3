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
on a filtered belief can reach a fixed point and never move again.

A policy may also *explore*: with probability ``explore`` a step takes a uniformly random allowed
action instead of the greedy one (values stay those of the greedy backup). On a state that does
not fix the pose (a window of the last images is a finite memory, not the pose) a deterministic
policy can loop forever where a stochastic one escapes (Singh, Jaakkola and Jordan 1994, *Learning
without state-estimation in partially observable Markovian decision processes*); the ``best``
protocol chooses ``explore`` on selection starts, the paper's planner is greedy.

A policy may also remember where it has been (``revisit='next'``): at a state the episode has
already been in (the same state bit for bit), the step takes the best-valued allowed action not yet
taken there in this episode (the first of equal values), and once every allowed action has been
taken there, as on a first visit. The caller keeps the memory (:class:`Visits`, one per run of
episodes). In a noise-free world a greedy policy on a finite-memory state fails almost only by exact
loops (``results/evaluation/screen_no_memory/NOTES.md``, item 7); this rule leaves each loop without a random draw.
Where observations are noisy a state never repeats exactly and the exact rule never acts; with a
``revisit_radius`` r > 0 a step counts as a revisit where the episode has been within r of its state
(Euclidean, in the look-up's scaled coordinates), and the actions taken anywhere within r count as
tried there. The ``best`` protocol chooses the rule and r on selection starts.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ppsr_ros import _kernels
from ppsr_ros.errors import ModelError
from sim_nodes.streams import counter_integers, counter_uniform, counter_word, stream_key

__all__ = ['LOOKUP', 'REVISITS', 'Policy', 'QCache', 'Transitions', 'Visits', 'check_radius', 'finite_nonnegative',
           'noise_label', 'revisit_label', 'value_iteration']

#: the look-up rule a policy's values were computed with; a stored policy from another rule is refused
LOOKUP = 'knn-merged-repeats-index-ties'
#: salts of the exploration streams: whether a step explores, and which allowed action it takes
EXPLORE_SALTS = (23_456, 34_567)
#: what a step does at a state its episode has been in: as anywhere (``same``), or the next untried action
REVISITS = ('same', 'next')

FloatArray = NDArray[np.float64]
_Searched = tuple[FloatArray, NDArray[np.intp]]  # a look-up's Q values and each row's first argmax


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


@functools.lru_cache(maxsize=64)
def _explore_keys(seed: int) -> tuple[np.uint64, np.uint64]:
    """The exploration streams' keys of a seed (kept: deriving them costs more than a live step's look-up)."""
    return stream_key(seed, EXPLORE_SALTS[0]), stream_key(seed, EXPLORE_SALTS[1])


class Visits:
    """The allowed actions each episode has taken at each state it has been in (for ``revisit='next'``).

    With radius 0 (the exact rule) keyed by episode id and the state's bytes (float64): the live runtime
    (one row) and the evaluation (a batch) see bit-for-bit the same states, so they remember alike. With
    a radius r > 0 each episode keeps its scaled states and the action taken at each, and a state's tried
    actions are those taken within r of it (the same compiled rule, :func:`ppsr_ros._kernels._near_row`, for a
    live row, :func:`~ppsr_ros._kernels.near_choose_one`, and a batch's rows, :func:`~ppsr_ros._kernels.near_choose`).
    ``revisits`` counts the steps that met a state their episode had
    been in (or near).
    """

    def __init__(self) -> None:
        self._taken: dict[int, dict[bytes, int]] = {}
        self.revisits = 0
        self.forget()

    def forget(self, episodes: NDArray[np.integer] | None = None) -> None:
        """Drop what the given episodes (all when None) remember."""
        if episodes is None:
            self._taken.clear()
            self._pool(0)
            return
        for e in np.asarray(episodes).reshape(-1).tolist():
            self._taken.pop(int(e), None)
            slot = self._slot.pop(int(e), None)
            if slot is not None:
                self._count[slot] = 0
                self._free.append(slot)

    def choose(self, episode: int, state: FloatArray, q: FloatArray, first: int, *, radius: float = 0.0,
               scale: FloatArray | None = None) -> int:
        """The allowed-action index to take at ``state`` (``q``: the allowed actions' values), where a
        first visit takes ``first``; the choice is remembered. ``radius`` > 0: a state within ``radius``
        of one the episode has been in, after dividing by ``scale`` (when given), is a revisit of it."""
        if radius > 0.0:  # one row of choose_near in one compiled call, without its batch's conversions
            x = np.ascontiguousarray(state, np.float64).reshape(-1)
            slot = self._slot_of(int(episode), len(x))
            self._grow(int(self._count[slot]) + 1)
            j, hit = _kernels.near_choose_one(self._states, self._actions, self._count, slot, x,
                                              np.ones(len(x)) if scale is None else np.asarray(scale, np.float64),
                                              np.ascontiguousarray(q, np.float64).reshape(-1), first, radius * radius)
            self.revisits += hit
            return j
        seen = self._taken.setdefault(episode, {})
        key = np.ascontiguousarray(state, np.float64).tobytes()
        mask = seen.get(key)
        j = first
        if mask is not None:
            self.revisits += 1
            for a in sorted(range(len(q)), key=lambda i: -float(q[i])):  # stable: the first of equal values
                if not mask >> a & 1:
                    j = a
                    break
        seen[key] = (mask or 0) | 1 << j
        return j

    def choose_near(self, episodes: NDArray[np.integer], states: FloatArray, q: FloatArray,
                    first: NDArray[np.integer], *, radius: float, scale: FloatArray | None = None) -> NDArray[np.intp]:
        """:meth:`choose` with a radius for rows of episodes at once (as one after the other, in row order).

        Compiled (as a Python loop over a batch's rows it took 2.7 s of a 10,000-episode evaluation).
        """
        ids = np.asarray(episodes, np.int64).reshape(-1)
        x = np.asarray(states, np.float64).reshape(len(ids), -1)
        x = np.ascontiguousarray(x if scale is None else x / scale)
        slots = self._slots(ids, x.shape[1])
        out = np.empty(len(ids), np.intp)
        self.revisits += _kernels.near_choose(self._states, self._actions, self._count, slots, x,
                                              np.ascontiguousarray(np.reshape(q, (len(ids), -1)), np.float64),
                                              np.asarray(first, np.intp).reshape(-1), radius * radius, out)
        return out

    def _pool(self, dim: int) -> None:
        """An empty pool for states of ``dim`` values (radius > 0): each remembering episode one slot, its states
        ``(slot, step, coordinate)``, slots and steps grown by doubling."""
        self._slot: dict[int, int] = {}
        self._free: list[int] = []
        self._states = np.empty((0, 8, dim))
        self._actions = np.empty((0, 8), np.int64)
        self._count = np.empty(0, np.int64)

    def _slots(self, ids: NDArray[np.int64], dim: int) -> NDArray[np.intp]:
        """The pool's slot of each episode (new ones for episodes it has not seen), with room for one more state."""
        slots = np.array([self._slot_of(e, dim) for e in ids.tolist()], np.intp)
        self._room(slots)
        return slots

    def _slot_of(self, episode: int, dim: int) -> int:
        """The pool's slot of ``episode``; a free one (the pool's slots doubled when none is) for a new episode."""
        if self._states.shape[2] != dim:
            if self._slot:
                raise ValueError(f'states of {dim} values; this memory holds states of {self._states.shape[2]}')
            self._pool(dim)
        slot = self._slot.get(episode)
        if slot is not None:
            return slot
        if not self._free:
            n = len(self._count)
            grow = max(n, 8)
            self._states = np.concatenate([self._states, np.empty((grow, *self._states.shape[1:]))])
            self._actions = np.concatenate([self._actions, np.empty((grow, self._actions.shape[1]), np.int64)])
            self._count = np.concatenate([self._count, np.zeros(grow, np.int64)])
            self._free.extend(range(n + grow - 1, n - 1, -1))
        slot = self._slot[episode] = self._free.pop()
        return slot

    def _room(self, slots: NDArray[np.intp]) -> None:
        """Room for a state more per row of ``slots`` (the steps of every slot doubled while one would overflow):
        the compiled rule writes without bounds checks."""
        if not len(slots):
            return
        if len(slots) == 1:
            need = int(self._count[slots[0]]) + 1
        else:  # an episode twice in one call (the evaluation never does it) takes two states
            held, times = np.unique(slots, return_counts=True)
            need = int((self._count[held] + times).max())
        self._grow(need)

    def _grow(self, need: int) -> None:
        """Room for ``need`` states in every slot (the steps doubled while fewer)."""
        while need > self._states.shape[1]:
            self._states = np.concatenate([self._states, np.empty_like(self._states)], axis=1)
            self._actions = np.concatenate([self._actions, np.empty_like(self._actions)], axis=1)


class QCache:
    """The allowed actions' Q values of the states a run has met before, by the states' bytes (float64).

    A state met again (in a noise-free world an image, and so a window of them, repeats: of the 349,768
    states of a 10,000-episode room evaluation, 58,288 had been met in an earlier step and 13,155 more
    repeated one of the same step) takes the values its first search gave, which are the values a search
    gives it again: the look-up is a function of the state's bits (:class:`_Lookup`). So results do not
    change, only the searches saved (``hits``: rows met in an earlier call; a call's repeats are searched
    once). One cache serves one policy's look-up (:meth:`Policy.act` refuses another's) and keeps at most
    ``limit`` states (about 150 bytes each), then searches the new ones without keeping them. Where states
    do not repeat (noisy observations, the true pose) it costs without saving: once ``probe`` rows have
    been asked for and under 1 % of them were saved, it stops (every row searched, nothing more kept; the
    pen's 10,000 episodes, no repeats: deciding 0.91-0.98 s against 0.83-0.87 without a cache before this
    rule, 1.10-1.26 against 1.04-1.34 with it, four turns each).
    """

    def __init__(self, limit: int = 1 << 20, probe: int = 20_000) -> None:
        self.limit = int(limit)
        self.probe = int(probe)
        self.hits = 0
        self.asked = 0  # rows asked for while it was on
        self.saved = 0  # of them, rows not searched (met in an earlier call, or repeating one of their call)
        self.on = True
        self._at: dict[bytes, int] = {}
        self._q = np.empty((0, 0))
        self._best = np.empty(0, np.intp)
        self._owner: object = None

    def q_values(self, owner: object, beliefs: FloatArray, search: Callable[[FloatArray], _Searched]) -> _Searched:
        """``search(beliefs)``'s Q values and argmax, searching only the rows not met before (each once)."""
        if self._owner is None:
            self._owner = owner
        elif self._owner is not owner:
            raise ValueError("this QCache holds another policy's values")
        rows = np.ascontiguousarray(np.atleast_2d(beliefs), np.float64)
        if not self.on or rows.ndim != 2 or not rows.size:
            return search(rows)  # off, no rows, or refused there with its message
        keys = rows.view(np.dtype((np.void, rows.shape[1] * 8))).ravel().tolist()
        at = np.array([self._at.get(key, -1) for key in keys], np.intp)
        miss = np.flatnonzero(at < 0)
        hit = np.flatnonzero(at >= 0)
        self.hits += len(hit)
        if not len(miss):
            self.asked += len(rows)
            self.saved += len(rows)
            return self._q[at], self._best[at]
        new: dict[bytes, int] = {}  # the states not met before, each once, in the order of their first rows
        first: list[int] = []
        slot = np.empty(len(miss), np.intp)
        for n, i in enumerate(miss.tolist()):
            j = new.get(keys[i])
            if j is None:
                j = new[keys[i]] = len(first)
                first.append(i)
            slot[n] = j
        q_new, best_new = search(rows[first])
        self.asked += len(rows)
        self.saved += len(rows) - len(first)
        if self.asked >= self.probe and self.saved < 0.01 * self.asked:
            self.on = False
        base = len(self._at)
        keep = min(len(new), max(self.limit - base, 0))
        if keep:
            self._grow(base + keep, q_new.shape[1])
            self._q[base:base + keep] = q_new[:keep]
            self._best[base:base + keep] = best_new[:keep]
            self._at.update(zip(list(new)[:keep], range(base, base + keep), strict=True))
        q = np.empty((len(rows), q_new.shape[1]))
        best = np.empty(len(rows), np.intp)
        q[hit], best[hit] = self._q[at[hit]], self._best[at[hit]]
        q[miss], best[miss] = q_new[slot], best_new[slot]
        return q, best

    def _grow(self, n: int, width: int) -> None:
        if n > len(self._best):
            size = max(n, 2 * len(self._best), 1024)
            q = np.empty((size, width))
            best = np.empty(size, np.intp)
            if len(self._best):
                q[:len(self._best)], best[:len(self._best)] = self._q, self._best
            self._q, self._best = q, best


class _Lookup:
    """The k-NN look-up of one policy over every action's distinct belief points.

    Repeated points are merged (``np.unique`` on ``(action, scaled point)``): a merged point carries
    its multiplicity and the mean of its copies' values, and the ``k`` neighbours are taken by
    multiplicity, the farthest merged point counted fractionally. So ``Q`` does not depend on how
    ties are broken -- the thousands of transitions that start at the average initial state are one
    point whose value is the mean over all of them, not over an arbitrary ten.

    The search itself is the exact k-d tree search of :mod:`ppsr_ros._kernels` (depth first, nearer
    child first; equal distances go to the lower point index), one compiled row function for a single
    live belief and for the evaluation's batches alike, so both choose the same neighbours bit for bit.
    """

    def __init__(self, points: FloatArray, actions: NDArray[np.int64], scale: FloatArray, n_actions: int,
                 queried: NDArray[np.int64], neighbours: int) -> None:
        self.scale = np.ascontiguousarray(scale, np.float64)
        scaled = points / self.scale
        keys = np.concatenate([actions[:, None].astype(np.float64), scaled], axis=1)
        uniq, self.inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
        self.inverse = self.inverse.reshape(-1)
        self.counts = counts.astype(np.float64)
        point_action = uniq[:, 0].astype(np.int64)  # sorted: each action's points are contiguous
        starts = np.searchsorted(point_action, np.arange(n_actions + 1)).astype(np.intp)
        self.index = _kernels.Index(np.ascontiguousarray(uniq[:, 1:]), starts)
        # queries are clipped to a box far beyond any point, so a distance never overflows
        self.limit = 1e3 * (1.0 + float(np.abs(scaled).max(initial=0.0)))
        self.queried = np.asarray(queried, np.int64)
        self.k = max(1, min(neighbours, int(np.diff(starts).max(initial=0))))
        # neighbours each action's mean is over (fewer when an action has fewer transitions; 0: unseen)
        self.kk = np.minimum(np.bincount(actions, minlength=n_actions).astype(np.float64), float(neighbours))

    def merged_values(self, values: FloatArray) -> FloatArray:
        """Mean of each merged point's copies."""
        return np.bincount(self.inverse, weights=values, minlength=len(self.counts)) / self.counts

    def q_values(self, beliefs: FloatArray, merged: FloatArray) -> tuple[FloatArray, NDArray[np.intp]]:
        """``(N, A')`` Q values of the queried actions (``-inf`` for one with no transitions), and each row's argmax."""
        return _kernels.q_values(self.index, self.counts, self.kk, self.queried, self.k, merged,
                                 _rows(beliefs, len(self.scale)), self.scale, self.limit)

    def neighbours(self, beliefs: FloatArray) -> tuple[NDArray[np.intp], FloatArray]:
        """``(N, A', k)`` merged-point indices and their weights (summing to 1 per seen action)."""
        nn, take = _kernels.neighbours(self.index, self.counts, self.kk, self.queried, self.k,
                                       _rows(beliefs, len(self.scale)), self.scale, self.limit)
        nn[nn >= len(self.counts)] = 0  # a missing neighbour has weight 0
        return nn, take


def _rows(beliefs: FloatArray, dim: int) -> FloatArray:
    """``beliefs`` as contiguous ``(N, dim)`` float64, refused before the compiled look-up reads it.

    Raises:
        ValueError: for another shape, or a NaN (infinities are clipped like any far belief).
    """
    rows = np.ascontiguousarray(np.atleast_2d(beliefs), dtype=np.float64)
    if rows.ndim != 2 or rows.shape[1] != dim:
        raise ValueError(f'states of shape (N, {dim}) expected, got {np.shape(beliefs)}')
    if len(rows) == 1:  # the live step: its few values in Python (0.4 against 4 us); a NaN makes the sum NaN
        values = rows[0].tolist()
        if math.isnan(sum(values)) and any(math.isnan(v) for v in values):  # not only +inf and -inf
            raise ValueError('state holds NaN')
    elif np.isnan(rows).any():
        raise ValueError('state holds NaN')
    return rows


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
    explore: float = 0.0        # probability of a uniformly random allowed action instead of the greedy one
    revisit: str = 'same'       # at a state the episode has been in: as anywhere, or the next untried action
    revisit_radius: float = 0.0  # 'next': a state within this (scaled) distance of a visited one is a revisit
    _cache: dict[str, tuple[_Lookup, FloatArray]] = field(default_factory=dict, repr=False)

    def _lookup(self, which: str) -> tuple[_Lookup, FloatArray]:
        """The look-up over all actions or only the allowed ones, and its merged values (built once)."""
        if which not in self._cache:
            queried = np.arange(self.n_actions) if which == 'all' else self.allowed
            look = _Lookup(self.points, self.actions, self.scale, self.n_actions, queried, self.neighbours)
            self._cache[which] = (look, look.merged_values(self.backed_up))
        return self._cache[which]

    def _q(self, beliefs: FloatArray, which: str) -> tuple[FloatArray, NDArray[np.intp]]:
        look, values = self._lookup(which)
        return look.q_values(beliefs, values)

    def q_values(self, beliefs: FloatArray) -> FloatArray:
        """``(N, n_actions)`` Q values; ``-inf`` for actions never seen in the experience."""
        return self._q(beliefs, 'all')[0]

    def act(self, beliefs: FloatArray, *, seed: int = 0, episodes: NDArray[np.integer] | None = None,
            step: int = 0, visits: Visits | None = None, cache: QCache | None = None
            ) -> tuple[NDArray[np.int64], FloatArray]:
        """The actions among the allowed ones, and their values.

        Greedy (the first of equal values), except that with ``episodes`` given and ``explore`` > 0 each
        row takes, with probability ``explore``, a uniformly random allowed action instead. The draws
        are functions of ``(seed, episode, step)`` alone (:mod:`sim_nodes.streams`): the live runtime
        (one row, the run's episode count) and the evaluation (its episode ids) draw alike. With
        ``revisit='next'``, ``episodes`` and ``visits`` given, a row at a state its episode has been in
        (within ``revisit_radius``) takes the best allowed action not yet taken there instead (:class:`Visits`).
        With ``cache``, a state met before takes its values from there instead of a search (:class:`QCache`:
        the same values).
        """
        ids = None if episodes is None else np.asarray(episodes, np.int64).reshape(-1)
        if cache is None and (ids is None or len(ids) == 1) and (one := self._one(beliefs)) is not None:
            return self._choose_one(beliefs, *one, seed=seed, ids=ids, step=step, visits=visits)
        if cache is None:
            q, best = self._q(beliefs, 'allowed')
        else:
            q, best = cache.q_values(self._lookup('allowed')[0], beliefs, lambda rows: self._q(rows, 'allowed'))
        if len(q) == 1 and (ids is None or len(ids) == 1):
            return self._choose_one(beliefs, q[0], int(best[0]), seed=seed, ids=ids, step=step, visits=visits)
        remember = visits is not None and ids is not None and self.revisit == 'next'
        if self.explore > 0.0 and ids is not None:
            steps = np.full(len(ids), int(step), np.int64)
            coin_key, pick_key = _explore_keys(int(seed))
            coin = counter_uniform(coin_key, ids, steps)
            pick = counter_integers(pick_key, ids, steps, len(self.allowed))
            best = np.where(coin < self.explore, pick, best)
        if remember and self.revisit_radius > 0.0:
            best = visits.choose_near(ids, beliefs, q, best, radius=self.revisit_radius,  # type: ignore[union-attr]
                                      scale=self.scale)
        elif remember:
            rows = np.asarray(beliefs, np.float64).reshape(len(q), -1)
            best = np.array([visits.choose(e, rows[i], q[i], j)  # type: ignore[union-attr]
                             for i, (e, j) in enumerate(zip(ids.tolist(), best.tolist(), strict=True))], np.intp)  # type: ignore[union-attr]
        return self.allowed[best], q[np.arange(len(q)), best]

    def _one(self, beliefs: FloatArray) -> tuple[FloatArray, int] | None:
        """The live step's look-up: one float64 state in one compiled call (:func:`ppsr_ros._kernels.q_one`, the
        search a one-row :meth:`q_values` makes too), its allowed actions' Q and the first best; None when
        ``beliefs`` is not one contiguous float64 state of the policy's size, or the search is not that one.
        The batch path's checks and arrays around the search had taken a third of the live look-up (47-51 us
        in a walk, the search itself 31-34); through here it takes 40-43.

        Raises:
            ValueError: for a state that holds NaN (as :func:`_rows`).
        """
        d = len(self.scale)
        if (type(beliefs) is not np.ndarray or beliefs.dtype != np.float64 or not 1 <= beliefs.ndim <= 2
                or beliefs.shape[-1] != d or beliefs.size != d or not beliefs.flags.c_contiguous):
            return None
        look, values = self._lookup('allowed')
        if not _kernels.one_call(look.index, look.queried):
            return None
        q, j = _kernels.q_one(look.index.arrays, look.counts, look.kk, look.queried, look.k, values,
                              beliefs.reshape(-1), look.scale, look.limit)
        if j < 0:
            raise ValueError('state holds NaN')
        return q, j

    def _choose_one(self, beliefs: FloatArray, q: FloatArray, j: int, *, seed: int, ids: NDArray[np.int64] | None,
                    step: int, visits: Visits | None) -> tuple[NDArray[np.int64], FloatArray]:
        """:meth:`act` for one state (``q``: its allowed actions' values, ``j``: the first best) in Python scalars:
        the same draws and choice as a batch's row (numpy's per-call cost was a third of the look-up around
        the search: ``benchmarks/live_options.py``)."""
        if self.explore > 0.0 and ids is not None:
            coin_key, pick_key = _explore_keys(int(seed))
            if counter_word(coin_key, ids[0], step) * 2.0**-53 < self.explore:
                j = int(counter_word(pick_key, ids[0], step) * (len(self.allowed) / 2.0**53))
        if visits is not None and ids is not None and self.revisit == 'next':
            j = visits.choose(int(ids[0]), np.asarray(beliefs, np.float64).reshape(-1), q, j,
                              radius=self.revisit_radius, scale=self.scale)
        return self.allowed[j:j + 1].astype(np.int64), q[j:j + 1].copy()

    def with_explore(self, explore: float, revisit: str | None = None, radius: float | None = None) -> Policy:
        """A copy acting with exploration probability ``explore`` (and ``revisit``, ``radius`` when given): the
        same points and values, the look-up shared.

        Raises:
            ValueError: on an unknown revisit rule or a radius that is negative or not finite.
        """
        if revisit is not None and revisit not in REVISITS:
            raise ValueError(f'revisit {revisit!r}: expected one of {", ".join(REVISITS)}')
        return dataclasses.replace(self, explore=float(explore), revisit=self.revisit if revisit is None else revisit,
                                   revisit_radius=self.revisit_radius if radius is None else check_radius(radius),
                                   _cache=self._cache)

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
                'residual': self.residual, 'allowed': self.allowed.tolist(), 'lookup': LOOKUP, 'explore': self.explore,
                'revisit': self.revisit, 'revisit_radius': self.revisit_radius}

    @classmethod
    def from_parts(cls, experience: Transitions, backed_up: FloatArray, scale: FloatArray,
                   meta: dict[str, object]) -> Policy:
        """Rebuild a stored policy from its experience, backed-up values and settings.

        Raises:
            ModelError: when its values were computed with another look-up rule (an older planner).
        """
        if meta.get('revisit', 'same') not in REVISITS:
            raise ModelError(f'the policy revisit {meta.get("revisit")!r:.40} is not one of {", ".join(REVISITS)}')
        try:
            radius = check_radius(meta.get('revisit_radius', 0.0))  # files before it: the exact rule
        except ValueError as exc:
            raise ModelError(f'the policy {exc}') from None
        if meta.get('lookup') != LOOKUP:
            raise ModelError(f'the policy was planned with look-up {meta.get("lookup", "plain knn")!r}, this code '
                             f'uses {LOOKUP!r}: train the model again')
        return cls(np.asarray(experience.states, float), np.asarray(experience.actions, np.int64),
                   np.asarray(backed_up, float), np.asarray(scale, float),
                   np.asarray(meta['allowed'], np.int64), int(meta['n_actions']),  # type: ignore[arg-type]
                   int(meta['neighbours']), float(meta['gamma']), float(meta['tolerance']),  # type: ignore[arg-type]
                   int(meta['iterations']), bool(meta['converged']), float(meta['residual']),  # type: ignore[arg-type]
                   float(meta.get('explore', 0.0)),  # type: ignore[arg-type]  # files before it: greedy
                   str(meta.get('revisit', 'same')), radius)  # files before it: no memory


def revisit_label(policy: Mapping[str, Any]) -> str:
    """How a report names a policy's revisit rule (from its meta): ``same``, ``next`` (bit for bit) or
    ``next within R``."""
    revisit, radius = str(policy.get('revisit', 'same')), float(policy.get('revisit_radius', 0.0))
    return f'{revisit} within {radius:g}' if revisit == 'next' and radius > 0.0 else revisit


def noise_label(policy: Mapping[str, Any]) -> str:
    """How a report names the sensor noise a ``best`` policy was planned for (from its meta): nothing for the
    world's default."""
    settings = policy.get('selection', {}).get('settings', {}) if isinstance(policy.get('selection'), dict) else {}
    noise = settings.get('noise') if isinstance(settings, dict) else None
    if noise is None:
        return ''
    try:  # the record is informational (never acted on): a damaged one is shown, not refused
        return f', planned for sensor noise {finite_nonnegative(noise, "noise"):g}'
    except ValueError:
        return f', planned for sensor noise {noise!r:.20} (not a number)'


def finite_nonnegative(value: object, what: str) -> float:
    """``value`` as a float, refused unless it is a finite number >= 0 (a bool is not a number here).

    Raises:
        ValueError: naming ``what`` and saying what it was.
    """
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):  # OverflowError: a JSON integer past float's range
        v = float('nan')
    if isinstance(value, bool) or not np.isfinite(v) or v < 0.0:
        raise ValueError(f'{what} {value!r:.40} is not a finite number >= 0')
    return v


def check_radius(radius: object) -> float:
    """``radius`` as a float, refused unless it is a finite number >= 0.

    Raises:
        ValueError: saying what it was.
    """
    return finite_nonnegative(radius, 'revisit radius')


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
    nn, w = look.neighbours(experience.next_states)  # the same neighbours as Policy.act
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
