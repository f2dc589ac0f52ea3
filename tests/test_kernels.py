"""The compiled look-up and filter against plain numpy references: the exact k nearest points (ties
to the lower index), far and near queries, actions with few or no points, and the filter's single
and batch paths bit for bit."""

from __future__ import annotations

import math
import platform

import numba as nb
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba.core.codegen import get_host_cpu_features

from ppsr_ros import _kernels
from ppsr_ros.learning import BeliefFilter
from ppsr_ros.planning import Transitions, value_iteration


def _reference_neighbours(points: np.ndarray, actions: np.ndarray, query: np.ndarray, a: int, k: int) -> np.ndarray:
    """The k nearest points of action ``a`` by (squared distance summed coordinate by coordinate, index)."""
    idx = np.flatnonzero(actions == a)
    d2 = np.zeros(len(idx))
    for c in range(points.shape[1]):
        d2 = d2 + (points[idx, c] - query[c]) ** 2
    return idx[np.lexsort((idx, d2))[:k]]


def _index(points: np.ndarray, actions: np.ndarray, n_actions: int) -> tuple[_kernels.Index, np.ndarray]:
    order = np.argsort(actions, kind='stable')
    assert (order == np.arange(len(order))).all(), 'the test keeps points grouped by action'
    starts = np.searchsorted(actions, np.arange(n_actions + 1)).astype(np.intp)
    return _kernels.Index(points, starts), starts


@pytest.mark.parametrize('dim', [1, 3, 5])
def test_nearest_points_are_exact_far_and_near(dim: int) -> None:
    rng = np.random.default_rng(dim)
    n_actions, k = 4, 10
    actions = np.sort(rng.integers(0, n_actions, size=3000))
    points = rng.normal(size=(3000, dim)) * rng.uniform(0.2, 3.0, size=dim)
    points[100:140] = points[50]  # repeated coordinates: equal distances, ties go to the lower index
    index, _ = _index(points, actions, n_actions)
    queries = np.vstack([points[rng.integers(0, 3000, 100)],                          # on points
                         points[rng.integers(0, 3000, 100)] + rng.normal(0, 0.05, (100, dim)),  # near
                         rng.normal(size=(100, dim)) * 60.0])                          # far outside
    counts = np.ones(3000)
    kk = np.full(n_actions, float(k))
    queried = np.arange(n_actions)
    nn, take = _kernels.neighbours(index, counts, kk, queried, k, queries, np.ones(dim), 1e9)
    for i, q in enumerate(queries):
        for j in range(n_actions):
            assert np.array_equal(nn[i, j], _reference_neighbours(points, actions, q, j, k)), (i, j)
    assert np.allclose(take, 1.0 / k)


@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_nearest_points_are_exact_for_any_points_ties_and_k(data: st.DataObject) -> None:
    """Any dimension, action sizes (empty ones too), k above an action's points, coordinates on a coarse grid (many
    equal distances and repeated points) or spread, at any magnitude: the tree gives the brute force's k nearest,
    padded with the missing index."""
    dim = data.draw(st.integers(1, 6), label='dim')
    sizes = data.draw(st.lists(st.integers(0, 120), min_size=1, max_size=4), label='sizes')
    if not sum(sizes):
        sizes[0] = 1
    n_actions, n = len(sizes), sum(sizes)
    unit = data.draw(st.sampled_from([1e-300, 1e-3, 1.0, 1e150]), label='unit')
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1), label='seed'))
    actions = np.repeat(np.arange(n_actions), sizes)
    points = rng.integers(-3, 4, size=(n, dim)).astype(np.float64)
    if data.draw(st.booleans(), label='spread'):
        points += rng.normal(size=(n, dim))
    points *= unit
    k = data.draw(st.integers(1, 45), label='k')
    queries = np.vstack([points[rng.integers(0, n, 6)],
                         points[rng.integers(0, n, 6)] + rng.normal(0, 0.3, (6, dim)) * unit,
                         rng.integers(-4, 5, size=(4, dim)) * unit / 2])
    index, _ = _index(points, actions, n_actions)
    nn, _ = _kernels.neighbours(index, np.ones(n), np.minimum(np.array(sizes, float), k), np.arange(n_actions), k,
                                queries, np.ones(dim), 1e300)
    for i, q in enumerate(queries):
        for a in range(n_actions):
            want = _reference_neighbours(points, actions, q, a, k)
            assert np.array_equal(nn[i, a], np.concatenate([want, np.full(k - len(want), n)])), (i, a)
    # a batch (its rows in Z order, over threads past 16 rows) gives each row the values it has searched
    # alone, at every magnitude (subnormal distances too)
    values = rng.normal(size=n)
    kk = np.minimum(np.array(sizes, float), k)
    rows = np.vstack([queries, queries + rng.normal(0, 1e-3, queries.shape) * unit])  # 32 rows: the threaded path
    args = (index, np.ones(n), kk, np.arange(n_actions), k, values)
    batch, _ = _kernels.q_values(*args, rows, np.ones(dim), 1e300)
    alone = np.vstack([_kernels.q_values(*args, rows[i:i + 1], np.ones(dim), 1e300)[0] for i in range(len(rows))])
    assert np.array_equal(batch, alone)


def test_symmetric_ties_go_to_the_lower_index() -> None:
    """Points at exactly the same distance on both sides of the query: the lower indices win."""
    points = np.array([[-1.0], [1.0], [-2.0], [2.0], [3.0]])
    index, _ = _index(points, np.zeros(5, np.int64), 1)
    nn, _ = _kernels.neighbours(index, np.ones(5), np.array([3.0]), np.array([0]), 3, np.zeros((1, 1)),
                                np.ones(1), 1e9)
    assert nn[0, 0].tolist() == [0, 1, 2]


def test_few_points_and_unseen_actions() -> None:
    """An action with 2 transitions averages over 2; an action with none is -inf and never chosen."""
    states = np.array([[0.0], [1.0], [5.0], [6.0], [7.0]])
    actions = np.array([0, 0, 1, 1, 1])
    rewards = np.array([10.0, 20.0, 1.0, 2.0, 3.0])
    exp = Transitions(states, actions, rewards, states.copy(), np.ones(5, bool))
    policy = value_iteration(exp, n_actions=3, neighbours=3, gamma=0.5)
    q = policy.q_values(np.array([[0.5]]))[0]
    assert q[0] == pytest.approx(15.0) and q[1] == pytest.approx(2.0) and q[2] == -np.inf
    assert policy.act(np.array([[0.5], [6.0]]))[0].tolist() == [0, 0]


def test_one_beliefs_q_values_equal_its_batch_row_bit_for_bit() -> None:
    """One belief among many points is searched an action per thread (the live step); a batch row by row: the
    same Q values and choices, bit for bit, and they are the means over the exact neighbours."""
    rng = np.random.default_rng(11)
    n_actions, k, n = 4, 7, 20000
    assert n >= _kernels._SPLIT_ACTIONS
    actions = np.sort(rng.integers(0, n_actions, size=n))
    actions[actions == 2] = 1  # action 2 never seen: -inf
    points, values = rng.normal(size=(n, 3)), rng.normal(size=n)
    index, _ = _index(points, actions, n_actions)
    counts = np.ones(n)
    kk = np.array([k if (actions == a).any() else 0.0 for a in range(n_actions)])
    queried = np.arange(n_actions)
    beliefs = rng.normal(size=(40, 3))
    beliefs[5] = beliefs[30]  # the same belief twice, and far outside the points (clipped where infinite)
    beliefs[7], beliefs[8] = 1e6, [-1e7, 0.0, 3.0]
    beliefs[9], beliefs[10] = np.inf, [-np.inf, 1e308, 0.5]
    q_all, best_all = _kernels.q_values(index, counts, kk, queried, k, values, beliefs, np.ones(3), 1e9)
    q_few, best_few = _kernels.q_values(index, counts, kk, queried, k, values, beliefs[::-4], np.ones(3), 1e9)
    np.testing.assert_array_equal(q_few, q_all[::-4])  # a small batch (one thread) alike
    np.testing.assert_array_equal(best_few, best_all[::-4])
    for i in range(len(beliefs)):  # every row: a batch's rows are searched in another order than they come
        q_one, best_one = _kernels.q_values(index, counts, kk, queried, k, values, beliefs[i:i + 1], np.ones(3), 1e9)
        np.testing.assert_array_equal(q_one[0], q_all[i])
        assert best_one[0] == best_all[i] == int(np.argmax(q_all[i]))
    for i in (0, 17, 39):
        q_one = q_all[i:i + 1]
        for a in (0, 1, 3):
            want = values[_reference_neighbours(points, actions, beliefs[i], a, k)].mean()
            assert q_one[0, a] == pytest.approx(want, rel=1e-12)
        assert q_one[0, 2] == -np.inf


def test_filter_single_steps_equal_the_batch_bit_for_bit() -> None:
    """The runtime's one-row updates and the evaluation's batches: the same beliefs over a long run."""
    rng = np.random.default_rng(3)
    n_act, n_obs, d, dim_o, n = 3, 40, 4, 30, 64
    ops = rng.normal(size=(n_act, n_obs, d, d)) * 0.3 + np.eye(d)
    beta_star, beta_inf = np.abs(rng.normal(size=d)) + 0.5, np.r_[1.0, np.zeros(d - 1)]
    centres = rng.random((n_obs, dim_o))
    batch = BeliefFilter(ops, beta_star, beta_inf, centres, 0.8)
    singles = [BeliefFilter(ops, beta_star, beta_inf, centres, 0.8) for _ in range(n)]
    beliefs = np.tile(batch.initial, (n, 1))
    for _ in range(40):
        acts, obs = rng.integers(0, n_act, n), rng.random((n, dim_o))
        beliefs, bad = batch.update_batch(beliefs, acts, obs)
        for i, f in enumerate(singles):
            assert f.update(int(acts[i]), obs[i]) == (not bad[i])
        assert np.array_equal(np.array([f.belief for f in singles]), beliefs)
    # and the step is Eq. (15): a numpy reference, to rounding
    f = singles[0]
    prev, o = f.belief.copy(), rng.random(dim_o)
    w = np.exp(-((centres - o) ** 2).sum(1) / (2 * 0.8 ** 2))
    w /= w.sum()
    v = np.einsum('i,ide->de', w, ops[1]) @ prev
    if f.update(1, o):
        assert np.allclose(f.belief, v / (beta_inf @ v), rtol=1e-9, atol=1e-12)
    with pytest.raises(ValueError, match='action out of range'):
        f.update(3, o)


def _reference_dots(x: np.ndarray, ct: np.ndarray) -> np.ndarray:
    """``x @ ct`` with each sum formed over ``ct``'s rows in order, one rounding per product and per addition."""
    acc = np.zeros((len(x), ct.shape[1]))
    for p in range(ct.shape[0]):
        acc = acc + x[:, p:p + 1] * ct[p]
    return acc


@pytest.mark.parametrize('rows, n_in, n_out', [(1, 7, 5), (3, 45, 33), (1, 600, 1500), (2, 900, 301), (20, 37, 70),
                                               (4, 16, 16), (6, 50, 40), (23, 300, 517), (200, 9, 2000)])
def test_dots_sum_in_row_order_and_resume_bit_for_bit(rows: int, n_in: int, n_out: int) -> None:
    """Serial (a few rows, one big row) and rows over threads, in vector tiles of rows x columns
    and the rows and columns left over: all the in-order sums, bit for bit; summing on from the sums over
    the first values gives the same bits as summing at once."""
    rng = np.random.default_rng(rows * 1000 + n_in)
    x, ct = rng.normal(size=(rows, n_in)), rng.normal(size=(n_in, n_out))
    want = _reference_dots(x, ct)
    np.testing.assert_array_equal(_kernels.dots(x, ct), want)
    for m in (1, n_in // 3, n_in - 1):  # a cut inside a pass of eight rows, too
        np.testing.assert_array_equal(_kernels.dots(x[:, m:], ct[m:], _kernels.dots(x[:, :m], ct[:m])), want)
    c2 = rng.normal(size=n_out)
    want_logit = want - c2
    np.testing.assert_array_equal(_kernels.logits(x, ct, c2), want_logit - want_logit.max(1)[:, None])


def _reference_window(x: np.ndarray, ct: np.ndarray, c2: np.ndarray, h_scale: float, mt: np.ndarray) -> np.ndarray:
    """The window state's roundings spelled out: the in-order sums less ``c2``, less the row's maximum,
    the maximum less the norm term added back, ``exp`` value by value, then ``[1, w] @ mt`` summed in order.
    The ``exp`` is the package's (glibc's bits, checked against the C library below), not numpy's, whose
    own vector path on a machine with AVX-512 rounds otherwise."""
    logit = _reference_dots(x, ct) - c2
    top = logit.max(1)
    e = ((logit - top[:, None]) + (top - (x * x).sum(axis=1) * h_scale)[:, None]).ravel()
    w = np.empty_like(e)
    _exp_each(e, w)
    return _reference_dots(np.concatenate([np.ones((len(x), 1)), w.reshape(len(x), -1)], axis=1), mt)


@pytest.mark.parametrize('rows, n_in, n_out', [(1, 7, 5), (1, 70, 1000), (8, 30, 64), (9, 30, 64), (40, 45, 300),
                                               (3, 200, 400)])
def test_window_rows_form_the_state_in_one_order_bit_for_bit(rows: int, n_in: int, n_out: int) -> None:
    """The window state in one compiled pass (a row alone and a few rows
    serial, a batch in blocks over threads) equals the same roundings done one after the other, and
    summing on from the first values' sums (the live step's prepared share) gives the same bits."""
    rng = np.random.default_rng(rows * 7 + n_out)
    x = rng.normal(size=(rows, n_in))
    ct = rng.normal(size=(n_in, n_out)) / n_in
    c2 = rng.uniform(0, 3, size=n_out)
    mt = rng.normal(size=(n_out + 1, 5)) * 10.0 ** rng.integers(-3, 4, size=(n_out + 1, 1))  # magnitudes apart
    want = _reference_window(x, ct, c2, 0.3, mt)
    hh = (x * x).sum(axis=1)
    np.testing.assert_array_equal(_kernels.window_rows(x, ct, c2, hh, 0.3, mt), want)
    np.testing.assert_array_equal(_kernels.window_rows(x[-1:], ct, c2, hh[-1:], 0.3, mt), want[-1:])
    m = n_in // 3
    np.testing.assert_array_equal(_kernels.window_rows(x[:, m:], ct[m:], c2, hh, 0.3, mt,
                                                       _kernels.dots(x[:, :m], ct[:m])), want)
    for d in (1, 3, 4, 9):  # other state sizes: coordinates four (or five) at once and one by one
        mt_d = rng.normal(size=(n_out + 1, d))
        np.testing.assert_array_equal(_kernels.window_rows(x, ct, c2, hh, 0.3, mt_d),
                                      _reference_window(x, ct, c2, 0.3, mt_d))
    with pytest.raises(ValueError, match=f'need {n_out + 1} rows'):
        _kernels.window_rows(x, ct, c2, hh, 0.3, mt[1:])


@nb.njit(cache=False)
def _exp_each(x, out):  # noqa: ANN001, ANN202
    for p in range(x.shape[0]):
        out[p] = _kernels._exp(x[p])


@nb.njit(cache=False)
def _libm_exp_each(x, out):  # noqa: ANN001, ANN202  numba's math.exp is a call to the C library's exp
    for p in range(x.shape[0]):
        out[p] = math.exp(x[p])


def _glibc_with_fma() -> bool:
    features = get_host_cpu_features()
    return platform.libc_ver()[0] == 'glibc' and '+fma' in features and '+avx2' in features


@pytest.mark.skipif(not _glibc_with_fma(), reason="the reference: glibc's exp on a machine with FMA and AVX2")
def test_exp_is_glibcs_bit_for_bit() -> None:
    """The window state's inline exp against the C library's (glibc picks its FMA build on such a machine):
    the same bits on logits as the states form them, on the whole range, on raw bit patterns and at the
    edges (where it hands over to glibc, underflow into the subnormals, overflow, infinities, NaN)."""
    rng = np.random.default_rng(11)
    n = 400_000
    edges = np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 2.0 ** -54, -(2.0 ** -54), np.nextafter(2.0 ** -54, 0),
                      512.0, -512.0, np.nextafter(512.0, 0), np.nextafter(-512.0, 0), -708.39, -708.4, -745.13,
                      -745.14, 709.78, 709.79, 5e-324, -1e-300, 1e-20, np.log(2.0) / 256, -np.log(2.0) / 256])
    parts = [edges, -rng.exponential(30.0, n), rng.uniform(-1100.0, 1100.0, n),
             -rng.exponential(1e-3, n) * rng.choice([1.0, 1e-8, 1e-15], n), rng.normal(0.0, 5.0, n),
             rng.integers(0, 2 ** 64, n, dtype=np.uint64).view(np.float64),
             np.arange(-4096, 4096) * (np.log(2.0) / 256)]  # the ends of the table's intervals
    x = np.concatenate(parts)
    got, want = np.empty_like(x), np.empty_like(x)
    _exp_each(x, got)
    _libm_exp_each(x, want)
    same = (got.view(np.uint64) == want.view(np.uint64)) | (np.isnan(got) & np.isnan(want))
    assert same.all(), f'{(~same).sum()} values differ, first x = {x[~same][:3].tolist()}'


@pytest.mark.parametrize('n', [0, 1, 7, 8, 9, 127, 128, 129, 168, 257, 900, 4099])
def test_pairwise_sum_is_numpys_bit_for_bit(n: int) -> None:
    """The live window's squared norm is summed as numpy sums (blocks of 128 by eight accumulators, halves at a
    multiple of 8), from any offset, and as numpy sums along the rows of a batch."""
    rng = np.random.default_rng(n)
    for _ in range(40):
        h = rng.normal(size=n + 3) * 10.0 ** rng.integers(-6, 6, size=n + 3)
        sq = h * h
        assert _kernels._pairwise_sum(sq, 0, n) == (h[:n] * h[:n]).sum()
        assert _kernels._pairwise_sum(sq, 3, n) == sq[3:].sum()
    rows = rng.normal(size=(5, n))
    sums = (rows * rows).sum(axis=1)
    assert all(_kernels._pairwise_sum(rows[i] * rows[i], 0, n) == sums[i] for i in range(5))
