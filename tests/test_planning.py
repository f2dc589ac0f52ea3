"""Planning: value iteration against an exactly solvable chain, refusal of unconverged policies,
the closed loop, and ``ppsr evaluate``."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ppsr_ros.errors import ModelError
from ppsr_ros.evaluation import evaluate_agent, reward_fn, simulate_traces
from ppsr_ros.model import load_model
from ppsr_ros.planning import Policy, QCache, Transitions, Visits, noise_label, revisit_label, value_iteration
from ppsr_ros.protocols import oracle_experience, plan

GAMMA = 0.9


def _chain() -> Transitions:
    """Positions 0..10 on a line; action 0 steps left, 1 right; reaching 10 pays 100 and ends."""
    xs, acts, rs, nxt, term = [], [], [], [], []
    for x in range(10):
        for a, step in ((0, -1), (1, 1)):
            y = min(max(x + step, 0), 10)
            xs.append([x])
            acts.append(a)
            rs.append(100.0 if y == 10 else 0.0)
            nxt.append([y])
            term.append(y == 10)
    return Transitions(np.array(xs, float), np.array(acts), np.array(rs), np.array(nxt, float), np.array(term))


def test_value_iteration_matches_the_exact_values_of_a_chain() -> None:
    policy = value_iteration(_chain(), n_actions=2, neighbours=1, gamma=GAMMA, tol=1e-9)
    assert policy.converged and policy.iterations < 100
    q = policy.q_values(np.arange(10, dtype=float)[:, None])
    exact_right = 100.0 * GAMMA ** (9 - np.arange(10))       # go right until 10
    assert np.allclose(q[:, 1], exact_right, atol=1e-6)
    exact_left = np.r_[GAMMA * exact_right[0], GAMMA * exact_right[:-1]]  # one step back first
    assert np.allclose(q[:, 0], exact_left, atol=1e-6)
    actions, values = policy.act(np.arange(10, dtype=float)[:, None])
    assert (actions == 1).all() and np.allclose(values, exact_right, atol=1e-6)



def test_a_q_cache_returns_the_searched_values_and_searches_each_new_state_once() -> None:
    """States met before (in this batch or an earlier one) are not searched again, and every row gets what
    its own search gives; past ``limit`` new states are searched and not kept; another owner is refused."""
    weights = np.array([[1.0, -2.0, 0.5], [0.25, 3.0, -1.0]])
    searched: list[np.ndarray] = []

    def values(rows: np.ndarray) -> np.ndarray:  # row by row, elementwise (a BLAS product rounds by batch)
        return rows[:, :1] * weights[0] + rows[:, 1:] * weights[1]

    def search(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        searched.append(rows.copy())
        q = values(rows)
        return q, q.argmax(1)

    rng = np.random.default_rng(0)
    pool = rng.normal(size=(30, 2))
    pool[1] = -0.0 * pool[1]  # -0.0 and 0.0 are other bytes: another state, and correctly its own values
    pool[2] = 0.0
    cache = QCache(limit=25)
    owner = object()
    met: set[bytes] = set()
    for _ in range(12):
        rows = pool[rng.integers(0, len(pool), size=int(rng.integers(1, 20)))]
        searched.clear()
        q, best = cache.q_values(owner, rows, search)
        assert np.array_equal(q, values(rows)) and np.array_equal(best, values(rows).argmax(1))
        asked = np.concatenate(searched) if searched else np.empty((0, 2))
        assert len({r.tobytes() for r in asked}) == len(asked)  # each new state once
        kept = {r.tobytes() for r in rows if r.tobytes() in met}
        assert not kept & {r.tobytes() for r in asked}  # none met (and kept) before
        for r in asked:
            if len(met) < 25:
                met.add(r.tobytes())
    assert len(met) == 25 and cache.hits > 0 and cache.on
    with pytest.raises(ValueError, match='another policy'):
        cache.q_values(object(), pool[:2], search)
    # states that never repeat: once 50 rows were asked for and none saved, it searches every row, keeps none
    once = QCache(probe=50)
    fresh = rng.normal(size=(90, 2))
    for part in (fresh[:30], fresh[30:60], fresh[:30]):
        searched.clear()
        q, _ = once.q_values(owner, part, search)
        assert np.array_equal(q, values(part)) and len(np.concatenate(searched)) == len(part)
    assert not once.on and once.hits == 0


def test_an_evaluation_takes_the_same_actions_with_its_q_cache_as_without(small_room_model: Path) -> None:
    """The evaluation's cache of states met before (a noise-free room repeats images) changes no action."""
    model = load_model(small_room_model)

    class Searched:  # every state searched, as without a cache
        def q_values(self, owner, beliefs, search):  # noqa: ANN001, ANN201, ARG002
            return search(beliefs)

    common = dict(world='room', layout='paper', episodes=60, seed=3, max_steps=40, record_actions=True)
    caches = (QCache(), Searched())
    (with_cache, acts_a), (without, acts_b) = (
        evaluate_agent('belief', policy=model.policy().with_explore(0.1), tracker=model.make_tracker(), cache=cache,
                       **common) for cache in caches)
    assert caches[0].hits > 0, 'no state met twice: the comparison tests nothing'
    assert np.array_equal(acts_a, acts_b) and np.array_equal(with_cache.steps, without.steps)


def test_repeated_points_count_with_their_multiplicity() -> None:
    """300 transitions from one point (as from the average initial state) are one neighbour whose
    value is the mean over all of them, not over whichever ten a search happens to return first."""
    rewards = np.random.default_rng(0).normal(size=300) * 10.0
    far = np.stack([10.0 + np.arange(40), np.zeros(40)], axis=1)  # (10, 0), (11, 0), ... reward 1000
    states = np.vstack([np.zeros((300, 2)), far])
    exp = Transitions(states, np.zeros(340, np.int64), np.r_[rewards, np.full(40, 1000.0)], states.copy(),
                      np.ones(340, bool))
    policy = value_iteration(exp, n_actions=1, neighbours=10, gamma=0.5)
    # scaled distances keep their order along the x axis (y has no spread)
    assert policy.q_values(np.zeros((1, 2)))[0, 0] == pytest.approx(rewards.mean(), abs=1e-9)
    assert policy.q_values(np.array([[30.0, 0.0]]))[0, 0] == pytest.approx(1000.0)
    # at x = 6.2 the three points 10..12 are nearer than the origin: 3 far neighbours, then the
    # repeated point fills the remaining 7 of the 10
    q = policy.q_values(np.array([[6.2, 0.0]]))[0, 0]
    assert q == pytest.approx((3 * 1000.0 + 7 * rewards.mean()) / 10.0)


def test_single_and_batch_look_ups_agree_exactly() -> None:
    """The runtime asks about one belief at a time (the serial kernel), the evaluation about
    thousands (the parallel one): the same Q values, bit for bit."""
    sim = simulate_traces('room', 2000, 3, seed=4)
    policy = plan(oracle_experience(sim, steps=3, rewards=reward_fn('room'), metric='room'), 'room')
    x = np.random.default_rng(1).normal(size=(400, 4)) * policy.scale + policy.points.mean(0)
    x[:20] = policy.points[:20]  # exactly on experience points, where ties would live
    batch = policy.q_values(x)
    single = np.vstack([policy.q_values(x[i:i + 1]) for i in range(len(x))])
    assert np.array_equal(batch, single)
    assert np.array_equal(policy.act(x)[0], np.array([policy.act(x[i:i + 1])[0][0] for i in range(len(x))]))


def test_exploration_is_a_function_of_seed_episode_and_step_alone() -> None:
    """With ``explore`` > 0 a step takes a uniformly random allowed action with that probability; the
    draw depends on (seed, episode, step) only, so one live row acts as its row of a batch."""
    sim = simulate_traces('room', 2000, 3, seed=4)
    policy = plan(oracle_experience(sim, steps=3, rewards=reward_fn('room'), metric='room'), 'room')
    x = np.random.default_rng(1).normal(size=(4000, 4)) * policy.scale + policy.points.mean(0)
    greedy, greedy_q = policy.act(x)
    ids = np.arange(4000) + 7
    policy.explore = 0.0
    assert np.array_equal(policy.act(x, seed=3, episodes=ids, step=5)[0], greedy)  # explore 0: greedy
    copy = policy.with_explore(0.3)  # a copy acting otherwise; the original is left greedy
    assert policy.explore == 0.0 and copy.explore == 0.3 and copy._cache is policy._cache
    assert np.array_equal(policy.act(x, seed=3, episodes=ids, step=5)[0], greedy)
    copied = copy.act(x, seed=3, episodes=ids, step=5)[0]
    policy.explore = 0.3
    assert np.array_equal(policy.act(x, seed=3, episodes=ids, step=5)[0], copied)
    assert np.array_equal(policy.act(x)[0], greedy)  # no episodes given (a warm-up call): greedy
    acts, values = policy.act(x, seed=3, episodes=ids, step=5)
    # a random pick among the 5 allowed actions differs from the greedy one 4 times in 5: 0.3 x 0.8
    changed = acts != greedy
    assert 0.2 < changed.mean() < 0.28, changed.mean()
    assert set(acts.tolist()) <= set(policy.allowed.tolist())
    q = policy.q_values(x)
    assert np.array_equal(values, q[np.arange(len(x)), acts])  # the value of the action taken
    assert np.array_equal(values[~changed], greedy_q[~changed])
    # every action is picked about equally often when a step explores
    counts = np.bincount(acts[changed], minlength=6)[policy.allowed]
    assert counts.min() > 0.5 * counts.mean()
    single = [policy.act(x[i:i + 1], seed=3, episodes=ids[i:i + 1], step=5) for i in range(0, 4000, 37)]
    assert [a[0] for a, _ in single] == acts[::37].tolist()  # the live step's own path: the same action and value
    assert [v[0] for _, v in single] == values[::37].tolist()
    for other in (dict(seed=4, episodes=ids, step=5), dict(seed=3, episodes=ids + 1, step=5),
                  dict(seed=3, episodes=ids, step=6)):
        assert not np.array_equal(policy.act(x, **other)[0], acts)
    kept = Policy.from_parts(Transitions(policy.points, policy.actions, policy.backed_up, policy.points,
                                         np.zeros(len(policy.actions), bool)),
                             policy.backed_up, policy.scale, policy.meta())
    assert kept.explore == 0.3
    older = {k: v for k, v in policy.meta().items() if k != 'explore'}  # a file from before: greedy
    assert Policy.from_parts(Transitions(policy.points, policy.actions, policy.backed_up, policy.points,
                                         np.zeros(len(policy.actions), bool)),
                             policy.backed_up, policy.scale, older).explore == 0.0


def _two_state_policy(revisit: str = 'next') -> Policy:
    """Three allowed actions at two states (k = 1): Q(0) = (1, 3, 2), Q(1) = (5, 5, 0)."""
    points = np.array([[0.0]] * 3 + [[1.0]] * 3)
    actions = np.array([0, 1, 2, 0, 1, 2])
    backed_up = np.array([1.0, 3.0, 2.0, 5.0, 5.0, 0.0])
    return Policy(points, actions, backed_up, np.ones(1), np.arange(3), 3, 1, 0.9, 1e-3, 1, True, 0.0,
                  revisit=revisit)


def test_a_state_with_nan_is_refused_and_infinities_are_far_states() -> None:
    """One row (the live step, checked in Python) and a batch alike: a NaN anywhere is refused in one line; a
    state of +inf and -inf is a far state (clipped like any), not a NaN."""
    policy = dataclasses.replace(_two_state_policy(), points=np.array([[0.0, 0.0]] * 3 + [[1.0, 1.0]] * 3),
                                 scale=np.ones(2))
    for x in ([[np.nan, 0.0]], [[0.0, np.nan]], [[np.inf, np.nan]], [[0.0, 0.0], [1.0, np.nan]]):
        with pytest.raises(ValueError, match='^state holds NaN$'):
            policy.act(np.array(x))
    far = policy.act(np.array([[np.inf, -np.inf]]))
    assert far[0].shape == (1,) and np.isfinite(far[1]).all()
    np.testing.assert_array_equal(far[0], policy.act(np.array([[np.inf, -np.inf], [0.0, 0.0]]))[0][:1])


def test_a_live_row_acts_as_its_batch_row_bit_for_bit() -> None:
    """One state among many points (the live step: its search in one compiled call) acts as the same state in a
    batch, bit for bit: the same actions and values, exploring and remembering within a radius alike; the
    same for a row given 1-D or as a strided view; a NaN is refused in one line, a state of another shape too."""
    from ppsr_ros import _kernels

    rng = np.random.default_rng(8)
    n = 20000
    assert n >= _kernels._SPLIT_ACTIONS  # the live search (several actions' searches over threads)
    actions = rng.integers(0, 4, size=n)
    actions[actions == 2] = 1  # an allowed action never seen: -inf
    policy = Policy(rng.normal(size=(n, 3)), actions, rng.normal(size=n), np.full(3, 0.5), np.arange(4), 4, 7,
                    0.9, 1e-3, 1, True, 0.0, explore=0.2, revisit='next', revisit_radius=0.3)
    states = rng.integers(-1, 2, size=(8, 15, 3)) * 0.2 + rng.normal(0.0, 0.02, size=(8, 15, 3))
    assert policy._one(states[0, 0][None]) is not None  # the path under test, not the batch's
    ids = np.arange(8) + 100
    batch, single = Visits(), Visits()
    for t in range(15):
        a_all, v_all = policy.act(states[:, t], seed=3, episodes=ids, step=t, visits=batch)
        for i in range(8):
            a, v = policy.act(np.ascontiguousarray(states[i, t][None]), seed=3, episodes=ids[i:i + 1], step=t,
                              visits=single)
            assert a.tolist() == [a_all[i]] and v.tolist() == [v_all[i]], (t, i)
    assert batch.revisits == single.revisits > 20
    x = np.ascontiguousarray(states[3, 4])
    strided = np.zeros((1, 6))
    strided[0, ::2] = x
    for row in (x, strided[:, ::2]):
        assert policy.act(row)[0].tolist() == policy.act(x[None])[0].tolist()
        assert policy.act(row)[1].tolist() == policy.act(np.stack([x, x + 1.0]))[1][:1].tolist()
    with pytest.raises(ValueError, match='^state holds NaN$'):
        policy.act(np.array([[0.0, np.nan, 0.0]]))
    with pytest.raises(ValueError, match=r'^states of shape \(N, 3\) expected'):
        policy.act(x.reshape(3, 1))


def test_the_live_look_up_on_one_thread_acts_as_on_all() -> None:
    """``belief_runtime``'s ``lookup_threads``: a live row's look-up on one thread (a thread of its own, as the
    node's worker) gives the same actions and values as on all threads, bit for bit; 0 means all, and a
    count over numba's is numba's."""
    import threading

    import numba

    from ppsr_ros import _kernels

    rng = np.random.default_rng(9)
    n = 20000
    policy = Policy(rng.normal(size=(n, 3)), rng.integers(0, 4, size=n), rng.normal(size=n), np.full(3, 0.5),
                    np.arange(4), 4, 7, 0.9, 1e-3, 1, True, 0.0)
    states = [np.ascontiguousarray(rng.normal(size=(1, 3))) for _ in range(40)]
    assert policy._one(states[0]) is not None  # the live kernel, whose actions are spread over the threads
    want = [policy.act(x) for x in states]
    seen: dict[str, object] = {}

    def on_one_thread() -> None:
        seen['counts'] = [_kernels.use_threads(1)]
        seen['used'] = numba.get_num_threads()
        seen['got'] = [policy.act(x) for x in states]
        seen['counts'] += [_kernels.use_threads(0), _kernels.use_threads(10**6)]

    worker = threading.Thread(target=on_one_thread)
    worker.start()
    worker.join(timeout=60)
    assert seen['used'] == 1
    assert seen['counts'] == [1, numba.config.NUMBA_NUM_THREADS, numba.config.NUMBA_NUM_THREADS]
    for (a, v), (b, w) in zip(want, seen['got'], strict=True):  # type: ignore[arg-type]
        assert a.tolist() == b.tolist() and v.tolist() == w.tolist()


def test_a_revisited_state_takes_the_best_action_not_yet_taken_there() -> None:
    """``revisit='next'``: at a state its episode has been in, a step takes the best-valued allowed action not
    yet taken there (the first of equal values); once all have been taken, as on a first visit. Each
    episode remembers alone; without the memory, or with ``revisit='same'``, every visit is a first."""
    policy = _two_state_policy()
    visits = Visits()

    def act(x: float, episode: int, memory: Visits | None = visits, p: Policy = policy) -> int:
        return int(p.act(np.array([[x]]), episodes=np.array([episode]), step=0, visits=memory)[0][0])

    assert [act(0.0, 7) for _ in range(5)] == [1, 2, 0, 1, 1]   # by value 3, 2, 1; then greedy again
    assert visits.revisits == 4
    assert act(0.0, 8) == 1                                      # another episode: a first visit
    assert [act(1.0, 7) for _ in range(3)] == [0, 1, 2]          # equal values: the lower action first
    visits.forget([7])
    assert act(0.0, 7) == 1 and act(0.0, 8) == 2                 # forgotten; the other episode remembers
    assert [act(0.0, 9, None) for _ in range(3)] == [1, 1, 1]    # no memory given: greedy
    same = _two_state_policy('same')
    assert [act(0.0, 9, p=same) for _ in range(3)] == [1, 1, 1]
    # the value returned is the one of the action taken
    assert policy.act(np.array([[0.0]]), episodes=np.array([9]), step=0, visits=visits)[1][0] == 3.0
    assert policy.act(np.array([[0.0]]), episodes=np.array([9]), step=0, visits=visits)[1][0] == 2.0


@pytest.mark.parametrize('radius', [0.0, 0.3])
def test_the_memory_of_a_batch_is_the_memory_of_its_rows_one_by_one(radius: float) -> None:
    """The evaluation (a batch of episodes) and the live runtime (one row a call) remember alike, bit for bit
    and within a radius (the states then jitter as noisy sensors make them)."""
    policy = dataclasses.replace(_two_state_policy(), revisit_radius=radius)
    rng = np.random.default_rng(5)
    walk = rng.integers(0, 2, size=(12, 20)).astype(float)  # 12 episodes' states over 20 steps
    if radius:
        walk += rng.normal(0.0, 0.1, walk.shape)
    ids = np.arange(12) + 40
    batch, single = Visits(), Visits()
    for t in range(20):
        together = policy.act(walk[:, t:t + 1], seed=1, episodes=ids, step=t, visits=batch)[0]
        apart = [int(policy.act(walk[i:i + 1, t:t + 1], seed=1, episodes=ids[i:i + 1], step=t, visits=single)[0][0])
                 for i in range(12)]
        assert together.tolist() == apart, t
    assert batch.revisits == single.revisits > 100


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_the_near_memory_is_the_rule_written_plainly(seed: int) -> None:
    """``Visits`` within a radius against the rule written out in Python: many episodes at once (more than its
    pool's first slots), long ones (more steps than a slot first holds), one episode many times in a call,
    episodes forgotten and their slots taken by new ones, equal values and states on a grid (exact distances
    at the radius): the same actions and the same count of revisits."""
    rng = np.random.default_rng(seed)
    dim, n_actions, radius = 3, 4, 0.5
    visits, plain, revisits = Visits(), {}, 0
    for step in range(60):
        ids = rng.choice(40, size=int(rng.integers(1, 30)), replace=False)
        if step % 10 == 3:  # one episode many times in one call: as one call after the other
            ids = np.concatenate([ids, np.full(20, ids[0])])
        x = rng.integers(-2, 3, size=(len(ids), dim)) * 0.25 + (rng.random((len(ids), dim)) < 0.3) * 0.01
        q = rng.integers(0, 3, size=(len(ids), n_actions)).astype(float)
        q[rng.random(q.shape) < 0.1] = -np.inf
        first = rng.integers(0, n_actions, size=len(ids))
        got = visits.choose_near(ids, x, q, first, radius=radius, scale=np.full(dim, 0.5))
        for r, e in enumerate(ids.tolist()):
            y = x[r] / 0.5
            mask = 0
            for seen, j in plain.get(e, []):
                d2 = 0.0
                for c in range(dim):
                    d2 += (seen[c] - y[c]) ** 2
                if d2 <= radius * radius:
                    mask |= 1 << j
            j = int(first[r])
            if mask:
                revisits += 1
                untried = [a for a in range(n_actions) if not mask >> a & 1]
                if untried:
                    j = max(untried, key=lambda a: (q[r, a], -a))
            plain.setdefault(e, []).append((y, j))
            assert got[r] == j, (step, r)
        if step % 7 == 6:
            gone = rng.choice(40, size=10, replace=False)
            visits.forget(gone)
            for e in gone.tolist():
                plain.pop(e, None)
    assert visits.revisits == revisits > 50


def test_a_state_near_a_visited_one_is_a_revisit_within_the_radius() -> None:
    """``revisit_radius`` r > 0: a state within r of one its episode has been in (after dividing by the look-up's
    scale) is a revisit, and the actions taken anywhere within r of it count as tried; beyond r, or with r = 0
    and a state that differs in any bit, a first visit."""
    policy = dataclasses.replace(_two_state_policy(), revisit_radius=0.3)
    visits = Visits()

    def act(x: float, episode: int = 7, p: Policy = policy) -> int:
        return int(p.act(np.array([[x]]), episodes=np.array([episode]), step=0, visits=visits)[0][0])

    # all near state 0 (Q = 1, 3, 2): the first takes 1, then 0.2 (within 0.3 of 0) takes 2, then 0.1 (near both)
    # has tried 1 and 2 and takes 0; 0.35 is within 0.3 of 0.1 and 0.2 only (tried 0 and 2): 1
    assert [act(0.0), act(0.2), act(0.1), act(0.35)] == [1, 2, 0, 1]
    assert act(0.7) == 0 and visits.revisits == 3           # 0.35 from the nearest: a first visit (near state 1)
    # the scale: the same states with the look-up's scale 2 are half as far apart
    wide = dataclasses.replace(policy, scale=np.full(1, 2.0))
    assert [act(0.0, 8, wide), act(0.45, 8, wide)] == [1, 2]  # 0.225 apart once scaled
    exact = _two_state_policy()
    assert [act(0.0, 9, exact), act(1e-12, 9, exact), act(0.0, 9, exact)] == [1, 1, 2]
    visits.forget([7])
    assert act(0.2) == 1                                     # forgotten: a first visit


def test_the_revisit_rule_round_trips_and_an_unknown_one_is_refused() -> None:
    policy = _two_state_policy()
    parts = (Transitions(policy.points, policy.actions, policy.backed_up, policy.points, np.zeros(6, bool)),
             policy.backed_up, policy.scale)
    assert Policy.from_parts(*parts, policy.meta()).revisit == 'next'
    older = {k: v for k, v in policy.meta().items() if k not in ('revisit', 'revisit_radius')}  # before: no memory
    assert Policy.from_parts(*parts, older).revisit == 'same'
    with pytest.raises(ModelError, match="revisit 'sometimes'"):
        Policy.from_parts(*parts, dict(policy.meta(), revisit='sometimes'))
    with pytest.raises(ValueError, match="revisit 'sometimes': expected one of same, next"):
        policy.with_explore(0.0, 'sometimes')
    copy = policy.with_explore(0.1, 'same')
    assert (copy.explore, copy.revisit, policy.revisit) == (0.1, 'same', 'next') and copy._cache is policy._cache
    # the radius: stored, absent in older files (the exact rule), refused unless a finite number >= 0
    near = policy.with_explore(0.0, radius=0.25)
    assert (near.revisit, near.revisit_radius, policy.revisit_radius) == ('next', 0.25, 0.0)
    assert Policy.from_parts(*parts, near.meta()).revisit_radius == 0.25
    assert Policy.from_parts(*parts, older).revisit_radius == 0.0
    assert revisit_label(near.meta()) == 'next within 0.25' and revisit_label(older) == 'same'
    for bad in (-0.1, float('nan'), float('inf'), 'far', True, None):
        with pytest.raises(ModelError, match=r'revisit radius .* is not a finite number >= 0'):
            Policy.from_parts(*parts, dict(policy.meta(), revisit_radius=bad))
        if bad is not None:  # with_explore: None keeps the radius
            with pytest.raises(ValueError, match=r'revisit radius .* is not a finite number >= 0'):
                policy.with_explore(0.0, radius=bad)


def test_the_revisit_rule_is_chosen_with_the_exploration() -> None:
    """The last stage crosses the revisit rules with the exploration grid; only the exploration grows (for
    both rules), and of equal figures the first (no memory) is kept."""
    from ppsr_ros import protocols

    cfg = protocols.BestSettings()
    scores = {'tie': lambda r, e: abs(e - 0.1),
              'next wins': lambda r, e: abs(e - 0.1) if r == 'same' else e - 1.0,
              'next grows': lambda r, e: abs(e - 0.1) if r == 'same' else -e}
    for case, want, runs in (('tie', ('same', 0.1), 8), ('next wins', ('next', 0.0), 8),
                             ('next grows', ('next', 0.5), 14)):
        tried: list[tuple[str, float]] = []

        def run(c: dict, tried: list = tried, score=scores[case]) -> float:  # noqa: ANN001
            tried.append((c['revisit'], c['explore']))
            return score(c['revisit'], c['explore'])

        best, _ = protocols._grid({}, {'revisit': cfg.revisits, 'explore': cfg.explores}, run, cfg, lambda _: None)
        assert (best['revisit'], best['explore']) == want, case
        assert len(tried) == len(set(tried)) == runs, case
        assert {r for r, _ in tried} == {'same', 'next'}


def test_the_revisit_radius_is_chosen_in_the_last_stage_and_grows() -> None:
    """The last stage crosses the rules, the radii (for ``next`` alone: ``same`` at other radii is the same agent,
    never run) and the exploration; a best at the largest radius doubles it up to the cap."""
    from ppsr_ros import protocols

    cfg = protocols.BestSettings(neighbours=(4,), gammas=(0.9,))
    assert cfg.grown('revisit_radius', [0.0, 0.05, 0.1, 0.2]) == 0.4
    assert cfg.grown('revisit_radius', [0.0, 0.4, 0.8]) is None and cfg.grown('revisit_radius', [0.0, 0.0]) is None
    group = [[{'state': 'window', 'rewards': 'paper', 'neighbours': 4, 'gamma': 0.9}]]
    for case, score, want, runs in (
            ('exact wins', lambda c: 1.0 if c['revisit'] == 'next' and c['revisit_radius'] == 0.0 else 2.0,
             ('next', 0.0, 0.0), 1 + 4 + 16),
            ('wider wins', lambda c: -c['revisit_radius'] + c['explore'], ('next', 0.8, 0.0), 1 + 4 + 16 + 2 * 4),
            ('no memory', lambda c: 1.0 if c['revisit'] == 'same' else 2.0, ('same', 0.0, 0.0), 1 + 4 + 16)):
        tried: list[tuple] = []

        def run(screen: bool, c: dict, tried: list = tried, score=score) -> float:  # noqa: ANN001
            tried.append((screen, c['revisit'], c['revisit_radius'], c['explore']))
            return score(c)

        chosen, _ = protocols._staged(lambda c, screen: screen, group, cfg, run, lambda _: None)
        assert (chosen['revisit'], chosen['revisit_radius'], chosen['explore']) == want, case
        assert len(tried) == len(set(tried)) == runs, case
        assert not [t for t in tried if t[1] == 'same' and t[2] != 0.0], case
    with pytest.raises(ValueError, match='revisit_radii is empty'):
        protocols.plan_best(None, seed=0, settings=protocols.BestSettings(revisit_radii=()))
    with pytest.raises(ValueError, match='revisit radius -1 is not'):
        protocols.plan_oracle('room', layout='paper', protocol='best', seed=0, traces=10, steps=2,
                              settings=protocols.BestSettings(revisit_radii=(0.0, -1)))

def test_unconverged_policy_is_refused() -> None:
    policy = value_iteration(_chain(), n_actions=2, neighbours=1, gamma=GAMMA, tol=1e-9, max_iter=3)
    assert not policy.converged and policy.iterations == 3
    with pytest.raises(ModelError, match='did not converge'):
        policy.require_converged()


def test_policy_from_another_look_up_rule_is_refused() -> None:
    chain = _chain()
    policy = value_iteration(chain, n_actions=2, neighbours=1, gamma=GAMMA, tol=1e-9)
    assert Policy.from_parts(chain, policy.backed_up, policy.scale, policy.meta()).converged
    old = {k: v for k, v in policy.meta().items() if k != 'lookup'}  # as an older planner wrote it
    with pytest.raises(ModelError, match='train the model again'):
        Policy.from_parts(chain, policy.backed_up, policy.scale, old)


def test_allowed_actions_exclude_the_noop_in_the_room() -> None:
    sim = simulate_traces('room', 400, 3, seed=1)
    policy = plan(oracle_experience(sim, steps=3, rewards=reward_fn('room'), metric='room'), 'room')
    assert 1 not in policy.allowed.tolist()
    actions, _ = policy.act(np.random.default_rng(0).normal(size=(50, 4)))
    assert (actions != 1).all()


def test_oracle_beats_random_in_the_closed_loop() -> None:
    sim = simulate_traces('room', 8000, 3, seed=1)
    oracle = plan(oracle_experience(sim, steps=3, rewards=reward_fn('room'), metric='room'), 'room')
    common = dict(world='room', layout='paper', episodes=400, seed=3, max_steps=60)
    rand, _ = evaluate_agent('random', **common)
    orc, _ = evaluate_agent('oracle', policy=oracle, **common)
    assert orc.success.mean() > rand.success.mean() + 0.15
    assert orc.reward.mean() > rand.reward.mean()
    # steps are the action count up to the goal, the cap when it is not reached
    assert ((orc.steps == 60) | orc.success).all() and (orc.steps[orc.success] <= 60).all()


def test_evaluate_command_writes_the_json_report(small_room_model: Path, tmp_path: Path) -> None:
    out = tmp_path / 'eval.json'
    done = subprocess.run([sys.executable, '-m', 'ppsr_ros.cli', 'evaluate', str(small_room_model), '--episodes', '150',
                           '--max-steps', '30', '--subsets', '--json', str(out), '--figures', str(tmp_path / 'fig'),
                           '--noise', '0'],  # the room's own noise: the same episodes, and recorded
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    result = json.loads(out.read_text())
    assert (result['world'], result['layout'], result['episodes'], result['max_steps']) == ('room', 'paper', 150, 30)
    assert result['noise'] == 0.0
    methods = [a['method'] for a in result['agents']]
    # the optimum, random, the oracle of the model's protocol, the full model and its best subset
    assert methods == ['optimal', 'random', 'oracle', 'ppsr', 'ppsr']
    optimal = result['agents'][0]
    assert optimal['lower_bound_mean_steps'] <= optimal['mean_steps'] and optimal['starts'] == 150
    assert optimal['exact_share'] >= 0.95 and 'proven exact on' in done.stdout
    assert optimal['success_rate'] >= max(a['success_rate'] for a in result['agents'])  # no agent reaches more
    assert all(a['ratio_to_optimal'] >= 1.0 for a in result['agents'][1:])
    selection = result['subset_selection'][small_room_model.stem]
    assert len(selection['subsets']) == 2 ** 4 - 1           # every non-empty subset of 4 dimensions
    assert selection['seed'] != result['seed']                # chosen on other episodes
    best = result['agents'][-1]
    assert best['dims'] == min(selection['subsets'], key=lambda s: s['mean_steps'])['dims']
    for a in result['agents']:
        assert set(a) >= {'name', 'method', 'dims', 'mean_steps', 'median_steps', 'success_rate', 'mean_reward'}
        assert 0 <= a['success_rate'] <= 1 and 0 <= a['mean_steps'] <= 30 and 'ratio_to_optimal' in a
    assert (tmp_path / 'fig' / 'steps_room_paper.png').stat().st_size > 1000
    assert load_model(small_room_model).policy().converged
    # the oracle is selected as the model was (conftest.SMALL_BEST): on its 20 starts, over its one-value grids
    oracle = result['agents'][2]
    assert (oracle['name'], oracle['select_episodes'], oracle['rewards']) == ('oracle (true pose, best)', 20, 'scaled')
    assert (oracle['neighbours'], oracle['gamma'], oracle['explore']) == (4, 0.9, 0.0)


def test_the_selection_settings_round_trip_through_a_models_record(small_room_model: Path) -> None:
    """What ``best`` selected a model with is read back from its record (all but the state kinds, which it
    does not hold); a record made before a setting existed reads as what ran then."""
    from conftest import SMALL_BEST

    from ppsr_ros.protocols import RECORD_BEFORE, BestSettings, oracle_settings

    policy = load_model(small_room_model).meta['policy']
    wanted = BestSettings(**{**SMALL_BEST, 'states': BestSettings.states})
    assert BestSettings.from_record(policy) == wanted
    # the oracle's: without what its plan does not read (so models that differ only there share it)
    noisy = {**policy, 'selection': {**policy['selection'],
                                     'settings': {**policy['selection']['settings'], 'noise': 0.3,
                                                  'state_search': 'screen'}}}
    assert BestSettings.from_record(noisy).noise == 0.3
    assert oracle_settings(noisy) == oracle_settings(policy) == dataclasses.replace(wanted, noise=None)
    old = {'plan_traces': 60000, 'plan_steps': 5,
           'selection': {'episodes': 500, 'screen': 0.2, 'settings': {'neighbours': [4, 10], 'gammas': [0.9, 0.95]}}}
    legacy = BestSettings.from_record(old)
    assert (legacy.revisits, legacy.revisit_radii, legacy.state_search, legacy.noise) == (
        tuple(RECORD_BEFORE['revisits']), tuple(RECORD_BEFORE['revisit_radii']), 'screen', None) == (
        ('same',), (0.0,), 'screen', None)
    assert legacy.rewards == ('paper', 'scaled') and legacy.explores == BestSettings.explores
    bare = BestSettings.from_record({'plan_traces': 60000, 'plan_steps': 5})  # no selection kept: the defaults'
    assert (bare.select_episodes, bare.screen, bare.neighbours, bare.revisits) == (500, 0.2, (4, 10), ('same',))


def test_the_reported_rounds_oracles_are_the_defaults_oracles() -> None:
    """Every ``best`` model of the committed round was selected with the protocol's defaults, so the oracle
    beside it (planned as its record says) is the one the defaults plan: the round's oracle rows stand."""
    from ppsr_ros.protocols import BestSettings, oracle_settings

    cells = sorted((Path(__file__).resolve().parent.parent / 'results' / 'evaluation').glob('*_seed[0-9].json'))
    assert len(cells) == 9
    for path in cells:
        cell = json.loads(path.read_text())
        best = [n for n, p in cell['policies'].items() if p.get('protocol') == 'best']
        assert len(best) == 2, path.name
        for name in best:
            assert oracle_settings(cell['policies'][name], cell['selection'][name]) == BestSettings(), (path, name)


@pytest.mark.parametrize(('where', 'value', 'message'), [
    ('episodes', 0, 'selection episodes 0: not a whole number >= 1'),
    ('episodes', True, 'selection episodes True: not a whole number >= 1'),
    ('screen', 0, 'selection screen 0: not a share in (0, 1]'),
    ('neighbours', [], 'selection neighbours []: not a non-empty list'),
    ('neighbours', [4, 2.5], 'selection neighbours 2.5: not a whole number >= 1'),
    ('gammas', [1.0], 'selection gammas 1.0: not a discount in (0, 1)'),
    ('explores', ['0.1'], "selection explores '0.1': not a number in [0, 1]"),
    ('revisits', ['back'], "selection revisits 'back': expected one of same, next"),
    ('revisit_radii', [float('inf')], 'selection revisit_radii inf: not a finite number >= 0'),
    ('rewards', ['gold'], "selection rewards 'gold': expected one of paper, scaled"),
    ('grow', 'yes', "selection grow 'yes': not true or false"),
    ('noise', -1.0, 'selection sensor noise -1.0 is not a finite number >= 0'),
    ('settings', [1], 'its selection record is not a JSON object of settings'),
])
def test_a_damaged_selection_record_is_refused_in_one_line(small_room_model: Path, where: str, value: object,
                                                            message: str) -> None:
    """A model's record comes from elsewhere: one that is not a selection is refused before an oracle is planned
    from it, naming the model and the setting."""
    import copy

    from ppsr_ros.errors import PpsrError
    from ppsr_ros.evaluation import run_evaluation

    model = copy.deepcopy(load_model(small_room_model))
    selection = model.meta['policy']['selection']
    if where in ('episodes', 'screen', 'settings'):
        selection[where] = value
    else:
        selection['settings'][where] = value
    with pytest.raises(PpsrError) as caught:
        run_evaluation([('damaged', model)], episodes=5, seed=0, max_steps=5, optimum_starts=5)
    assert str(caught.value) == f'damaged: {message}'


@pytest.mark.parametrize(('where', 'value'), [('plan_traces', [3000]), ('plan_traces', 0), ('plan_steps', 2**1100),
                                             ('plan_traces', 3001), ('plan_steps', True)])
def test_a_budget_record_that_is_not_the_policys_is_refused_in_one_line(small_room_model: Path, where: str,
                                                                        value: object) -> None:
    """The oracle is planned with the budget the policy's record names: a record that does not name the policy's
    own points (3000 walks x 4 steps) is refused before any start is run, not planned at (a huge budget would
    never end)."""
    import copy

    from ppsr_ros.errors import PpsrError
    from ppsr_ros.evaluation import run_evaluation

    model = copy.deepcopy(load_model(small_room_model))
    model.meta['policy'][where] = value
    with pytest.raises(PpsrError, match=r'^damaged: its policy record says .* steps, not its 12000 belief points$'):
        run_evaluation([('damaged', model)], episodes=5, seed=0, max_steps=5, optimum_starts=5)


def test_models_selected_otherwise_each_get_their_own_oracle(small_room_model: Path) -> None:
    """Two ``best`` models selected on different start counts each stand beside an oracle selected as they were,
    named by its models; a model selected as another shares its oracle."""
    import copy

    from ppsr_ros.evaluation import run_evaluation

    model = load_model(small_room_model)
    fewer = copy.deepcopy(model)
    fewer.meta['policy']['selection']['episodes'] = 10
    result = run_evaluation([('a', model), ('b', fewer), ('c', copy.deepcopy(model))], episodes=30, seed=0,
                            max_steps=25, optimum_starts=10)
    oracles = {a['name']: a['select_episodes'] for a in result['agents'] if a['method'] == 'oracle'}
    assert oracles == {'oracle (true pose, best, as a, c)': 20, 'oracle (true pose, best, as b)': 10}


def test_a_selection_grid_grows_past_its_edge_until_the_best_is_inside() -> None:
    """The ``best`` selection's k x gamma and exploration grids: a best on the last value grows the grid
    (k doubles, 1 - gamma halves, the exploration steps on) until the best is inside or the cap is
    reached; a best inside, a grid of one value, or ``grow=False`` measure the grid alone."""
    from ppsr_ros import protocols

    def bowl(k0: float, g0: float) -> tuple[list[dict], object]:
        seen: list[dict] = []

        def run(c: dict) -> float:
            seen.append(c)
            return (np.log2(c['neighbours']) - np.log2(k0)) ** 2 + (np.log(1 - c['gamma']) - np.log(1 - g0)) ** 2
        return seen, run

    cfg = protocols.BestSettings()
    axes = {'neighbours': cfg.neighbours, 'gamma': cfg.gammas}
    seen, run = bowl(20, 0.975)          # the bowl's bottom is outside the grid (4, 10) x (0.9, 0.95)
    best, tried = protocols._grid({'state': 'window'}, axes, run, cfg, lambda line: None)
    assert (best['neighbours'], best['gamma']) == (20, 0.975) and best['state'] == 'window'
    combos = [(c['neighbours'], c['gamma']) for c in seen]
    assert len(combos) == len(set(combos)) == len(tried)          # each candidate measured once
    assert {40, 0.9875} <= {x for c in combos for x in c}          # grown one past the best, then stopped
    assert max(c[0] for c in combos) == 40 and max(c[1] for c in combos) == 0.9875
    seen, run = bowl(1000, 0.9999)       # beyond the caps: stops at k 40, gamma 0.9875
    best, _ = protocols._grid({}, axes, run, cfg, lambda line: None)
    assert (best['neighbours'], best['gamma']) == (40, 0.9875)
    seen, run = bowl(4, 0.9)             # the best inside (here on the first values): the grid alone
    protocols._grid({}, axes, run, cfg, lambda line: None)
    assert len(seen) == 4
    seen, run = bowl(20, 0.975)
    protocols._grid({}, {'neighbours': (10,), 'gamma': (0.95,)}, run, cfg, lambda line: None)
    assert len(seen) == 1                # one value is a fixed setting
    protocols._grid({}, axes, run, protocols.BestSettings(grow=False), lambda line: None)
    assert len(seen) == 5
    tries = []
    best, _ = protocols._grid({}, {'explore': cfg.explores}, lambda c: tries.append(c['explore']) or -c['explore'],
                              cfg, lambda line: None)
    assert tries == [0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5] and best['explore'] == 0.5



def test_the_state_search_each_grids_every_state_before_choosing() -> None:
    """``state_search='screen'`` chooses the state on the screen (k 4, gamma 0.9) and grids only the
    winner; ``'each'`` grids every state and chooses the one whose k x gamma best is lowest, then searches
    exploration for that state alone. Here ``'fast'`` wins the screen but ``'slow'`` improves with k."""
    from ppsr_ros import protocols

    def score(c: dict, screen: bool) -> float:
        k, g, e = c['neighbours'], c['gamma'], c['explore']
        base = {'fast': 10.0 - 0.1 * np.log2(k), 'slow': 11.0 - 1.5 * np.log2(k / 4)}[c['state']]
        return base + (0.5 if screen else 0.0) + abs(g - 0.95) + abs(e - 0.1) + (c['rewards'] == 'paper')

    first = [{'state': s, 'rewards': r, 'neighbours': 4, 'gamma': 0.9} for s in ('fast', 'slow')
             for r in ('paper', 'scaled')]
    for search, want in (('screen', 'fast'), ('each', 'slow')):
        seen: list[tuple[bool, dict]] = []
        cfg = protocols.BestSettings(state_search=search)
        groups = [first] if search == 'screen' else [[c for c in first if c['state'] == s] for s in ('fast', 'slow')]

        def run(points: tuple, c: dict, seen: list = seen) -> float:
            seen.append((points[1], c))
            return score(c, points[1])

        chosen, tried = protocols._staged(lambda c, screen: (c['state'], screen), groups, cfg, run, lambda line: None)
        assert chosen['state'] == want and chosen['rewards'] == 'scaled' and chosen['gamma'] == 0.95
        assert chosen['explore'] == 0.1 and chosen['neighbours'] == 40
        gridded = {c['state'] for screen, c in seen if not screen}
        assert gridded == ({'fast'} if search == 'screen' else {'fast', 'slow'})
        explored = {c['state'] for screen, c in seen if not screen and c['explore'] != cfg.explores[0]}
        assert explored == {want}                                   # exploration for the winner only
        keys = [(screen, tuple(sorted(c.items()))) for screen, c in seen]
        assert len(keys) == len(set(keys))                          # each candidate measured once
        assert len(tried) == len(seen) + 1   # all recorded; the exploration grid's first is the k x gamma winner
        assert min(t['mean_steps'] for t in tried if 'explore' in t) == score(chosen, False)
    with pytest.raises(ValueError, match="state_search 'both': expected one of screen, each"):
        protocols.plan_best(None, seed=0, settings=protocols.BestSettings(state_search='both'))
    for bad in (('sometimes',), ()):
        with pytest.raises(ValueError, match='revisits .*: expected some of same, next'):
            protocols.plan_best(None, seed=0, settings=protocols.BestSettings(revisits=bad))
        with pytest.raises(ValueError, match='revisits .*: expected some of same, next'):
            protocols.plan_oracle('room', layout='paper', protocol='best', seed=0, traces=10, steps=2,
                                  settings=protocols.BestSettings(revisits=bad))

@pytest.mark.parametrize('protocol', ['paper', 'best'])
def test_planned_oracles_are_kept_and_planned_again_when_damaged(protocol: str, tmp_path: Path,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """``ppsr evaluate`` plans its oracles once per setting: a kept one is the very policy, a damaged file is
    planned again, and another seed is another file."""
    from ppsr_ros import protocols

    monkeypatch.setenv('PPSR_CACHE_DIR', str(tmp_path))
    small = protocols.BestSettings(traces=300, steps=3, select_episodes=20, neighbours=(4,), gammas=(0.9,))
    args = dict(layout='paper', protocol=protocol, traces=300, steps=3, settings=small)
    planned, chosen = protocols.cached_oracle('pen', seed=0, **args)
    files = list((tmp_path / 'oracle').glob('*.npz'))
    assert len(files) == 1

    def refuse(*a: object, **k: object) -> None:
        raise AssertionError('planned again although it was kept')

    real = protocols.plan_oracle
    monkeypatch.setattr(protocols, 'plan_oracle', refuse)
    kept, kept_chosen = protocols.cached_oracle('pen', seed=0, **args)
    assert kept_chosen == json.loads(json.dumps(chosen, default=float))
    for name in ('points', 'actions', 'backed_up', 'scale', 'allowed'):
        assert np.array_equal(getattr(kept, name), getattr(planned, name)), name
        assert getattr(kept, name).dtype == getattr(planned, name).dtype
    assert (kept.neighbours, kept.gamma, kept.converged) == (planned.neighbours, planned.gamma, planned.converged)
    starts = np.linspace(-1.4, 1.4, 50)[:, None]
    assert np.array_equal(kept.act(starts)[0], planned.act(starts)[0])
    assert kept.converged is True and isinstance(kept.neighbours, int)
    with np.load(files[0], allow_pickle=False) as held:
        arrays = {k: held[k] for k in held.files}
    np.savez(files[0], **{**arrays, 'allowed': np.array([99])})  # readable, but an action the world lacks
    with pytest.raises(AssertionError, match='planned again'):
        protocols.cached_oracle('pen', seed=0, **args)
    monkeypatch.setattr(protocols, 'plan_oracle', real)
    files[0].write_bytes(files[0].read_bytes()[:200])  # damaged: planned again, the same policy
    again, _ = protocols.cached_oracle('pen', seed=0, **args)
    assert np.array_equal(again.backed_up, planned.backed_up)
    other, _ = protocols.cached_oracle('pen', seed=1, **args)
    assert len(list((tmp_path / 'oracle').glob('*.npz'))) == 2 and not np.array_equal(other.points, planned.points)


def test_a_loop_is_a_repeated_pose_with_the_same_window_of_images() -> None:
    """``scripts/exploration_effect.py`` counts a greedy failure as a loop when the pose and the window
    of the last k images repeat: turning in place comes back after 24 turns of 15 degrees, turning back
    and forth after 4 steps; a few turns one way, or back and forth for 3 steps (one image again, not a
    window), do not repeat; a window repeated at another pose is a window repeat, not a loop."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / 'scripts'))
    from exploration_effect import loops

    taken = np.full((4, 40), -1, np.int64)
    taken[0] = 0                                  # -15 degrees in place, 40 times
    taken[1, :6] = [0, 2, 0, 2, 0, 2]             # -15, +15, ...
    taken[2, :3] = 0                              # three turns one way
    taken[3, :3] = [0, 2, 0]                      # the first image again, but not the window of three
    # starts of seed 0, where every 15 degree turn changes the image (near a wall some do not: a loop too)
    windows, cycles = loops('room', 'paper', 0, taken, 3)
    assert windows.tolist() == cycles.tolist() == [True, True, False, False]
    windows, cycles = loops('room', 'paper', 0, taken[:, :20], 3)  # fewer than 24 turns
    assert windows.tolist() == cycles.tolist() == [False, True, False, False]
    # the fourth start of seed 5 sees the same image at two headings: one turn repeats its window, not its pose
    one_turn = np.full((4, 5), -1, np.int64)
    one_turn[3, 0] = 0
    windows, cycles = loops('room', 'paper', 5, one_turn, 3)
    assert windows.tolist() == [False, False, False, True] and not cycles.any()


def test_train_help_names_the_selection_grids_and_their_growth() -> None:
    """``ppsr train --help`` spells out the ``best`` grids and what they grow to; it must say what
    :class:`BestSettings` does (the CLI does not import it to build its options)."""
    import argparse

    from ppsr_ros import protocols
    from ppsr_ros.cli.train import add_arguments

    parser = argparse.ArgumentParser()
    add_arguments(parser, ['room', 'pen'], ['paper', 'swapped'])
    helps = {a.dest: ' '.join((a.help or '').split()) for a in parser._actions}
    cfg = protocols.BestSettings()

    def text(v: float) -> str:
        return f'{v:g}'

    for dest, values in (('neighbours', cfg.neighbours), ('gamma', cfg.gammas), ('explore', cfg.explores),
                         ('revisit_radius', cfg.revisit_radii)):
        grid, grown = list(values), []
        while (nxt := cfg.grown(dest, grid)) is not None:
            grid.append(nxt)
            grown.append(nxt)
        assert 'chosen from ' + ', '.join(text(v) for v in values) in helps[dest], (dest, helps[dest])
        if dest == 'explore':   # a constant step: its size and the cap
            assert f'by {text(grown[0] - values[-1])} to {text(grown[-1])}' in helps[dest], helps[dest]
        elif dest == 'revisit_radius':  # doubled up to the cap
            assert all(b == 2 * a for a, b in zip([values[-1], *grown], grown, strict=False))
            assert f'doubled to {text(grown[-1])}' in helps[dest], helps[dest]
        else:
            assert 'grown to ' + ', '.join(text(v) for v in grown) in helps[dest], (dest, helps[dest])


def test_a_plan_for_a_noisy_camera_sees_the_noise_in_its_walks_and_its_selection(small_room_model: Path,
                                                                                 monkeypatch: pytest.MonkeyPatch
                                                                                 ) -> None:
    """``BestSettings.noise``: the belief points' walks and every selection episode are simulated at that
    sensor noise (None: the world's default, the room's 0); the walks' poses and actions are the same."""
    from ppsr_ros import protocols

    model = load_model(small_room_model)
    seen: list[object] = []
    real = protocols.evaluate_agent

    def spy(*args: object, **kwargs: object) -> object:
        seen.append(kwargs.get('noise'))
        return real(*args, **kwargs)

    monkeypatch.setattr(protocols, 'evaluate_agent', spy)
    small = dict(traces=200, steps=3, select_episodes=15, states=('window',), rewards=('paper',), neighbours=(4,),
                 gammas=(0.9,), explores=(0.0,), revisits=('same',), max_steps=20)
    out = {}
    for noise in (None, 0.0, 6.0):
        seen.clear()
        experience, _, info = protocols.plan_best(model, seed=0, settings=protocols.BestSettings(noise=noise, **small))
        assert seen and all(s == noise for s in seen), seen
        assert info['selection']['settings']['noise'] == noise
        out[noise] = experience
    assert np.array_equal(out[None].states, out[0.0].states)
    assert np.array_equal(out[0.0].actions, out[6.0].actions)
    assert not np.allclose(out[0.0].states, out[6.0].states)
    # how the reports name it; a damaged record (never acted on) is shown as it is
    assert noise_label(model.meta['policy']) == '' and noise_label({'selection': 'lost'}) == ''
    assert noise_label({'selection': {'settings': {'noise': 6.0}}}) == ', planned for sensor noise 6'
    assert noise_label({'selection': {'settings': {'noise': 'x'}}}) == ", planned for sensor noise 'x' (not a number)"
    for bad in (-1.0, float('nan'), float('inf'), 'loud', True):
        with pytest.raises(ValueError, match='sensor noise .* is not a finite number >= 0'):
            protocols.plan_best(model, seed=0, settings=protocols.BestSettings(noise=bad, **small))  # type: ignore[arg-type]


def test_an_evaluation_at_a_sensor_noise_changes_only_the_agents_that_look(small_room_model: Path) -> None:
    """``run_evaluation(noise=)`` / ``ppsr evaluate --noise``: the model, which acts on the images, changes;
    the random agent and the true-pose oracle take the same actions at any noise (the goal is judged on the
    image as the robot sees it, so an episode may end a step sooner or later at the goal's edge); the optimum
    is the noiseless one; a bad noise is refused."""
    from ppsr_ros.evaluation import run_evaluation

    model = load_model(small_room_model)
    runs = {noise: run_evaluation([('m', model)], episodes=80, seed=0, max_steps=25, optimum_starts=80,
                                  keep_steps=True, noise=noise) for noise in (None, 30.0)}
    assert (runs[None]['noise'], runs[30.0]['noise']) == (None, 30.0)
    quiet, loud = ({a['method']: a['steps'] for a in r['agents']} for r in runs.values())
    assert quiet['optimal'] == loud['optimal'] and quiet['ppsr'] != loud['ppsr']
    oracle = plan(oracle_experience(simulate_traces('room', 2000, 3, seed=1), steps=3, rewards=reward_fn('room'),
                                    metric='room'), 'room')
    common = dict(world='room', layout='paper', episodes=80, seed=4, max_steps=25, record_actions=True)
    for kind, policy in (('random', None), ('oracle', oracle)):
        (a, acts_a), (b, acts_b) = (evaluate_agent(kind, policy=policy, noise=noise, **common) for noise in (0.0, 30.0))
        both = (acts_a >= 0) & (acts_b >= 0)  # the steps both runs took
        assert both.sum() > 500 and np.array_equal(acts_a[both], acts_b[both]), kind
    done = subprocess.run([sys.executable, '-m', 'ppsr_ros.cli', 'evaluate', str(small_room_model), '--noise', '-2'],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and '--noise' in done.stderr and done.stderr.count('\n') <= 3, done.stderr
