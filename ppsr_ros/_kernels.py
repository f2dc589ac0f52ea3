"""Compiled inner loops of the belief filter and the policy look-up (numba; no rclpy).

Why compiled: one live step is a filter update plus a k-NN look-up over every action's belief
points, and in numpy it was a few dozen calls on tiny arrays whose overhead was the cost
(``benchmarks/filter_step.py``: 156 us against a 50 us target). Why these loops and not BLAS: the
live runtime (one row) and the vectorised evaluation (many rows) must compute the same beliefs
and actions bit for bit, and a BLAS matrix-vector product does not round like a row of a
matrix-matrix product. Every row here is computed by one row function in a fixed order, whatever
the batch; the batch entry points only spread rows over threads (the look-up takes a batch's rows
in Z order, nearby beliefs one after the other, for the caches), and for one live row the actions'
searches (the look-up; its products stay on one thread, :func:`_dots`): no sum's order depends
on how the work is spread. numpy's row sums and the filter's elementwise ``exp`` sit in between (they
too do not depend on the batch); the window state's ``exp`` is glibc's, formed inline in its compiled pass
(:func:`_exp`, :func:`window_rows`: the same bits as glibc's own on a machine with FMA and AVX2, and the
same on any machine; numpy's float64 ``exp`` is glibc's too where it has no AVX-512 path, as here:
the same bits on 10^7 values). The big products of a batch (the window state's 2000 history kernels over 900
values, the filter's logits) are summed in tiles of 4 rows x 16 columns (8 without AVX-512) held in
vector registers, written in LLVM IR (:func:`_tile_sums`), each entry's additions in the same order
as the scalar loop that takes the rest: 1.3-1.5 x the scalar loops on the evaluation's window states.

The k-NN is exact. Each action's points form a k-d tree (median splits along the widest
coordinate, leaves of 32), searched depth first, the nearer child first, opening a node only while
its box's lower bound does not exceed the k-th distance found. (An earlier flat list of leaves,
opened in the order of their bounds, cost a pass over every leaf per query: 90 us a query at
10^5 points an action.) Squared distances are summed
coordinate by coordinate (the sum ``scipy.spatial.cKDTree`` forms), and equal distances go to the
lower point index, so no result depends on the search order. The trees are laid out for a search
that finds them out of the caches, as a live step does (the state's centres have pushed them out):
a leaf's points one block (its first coordinates, then its second ...), a node's record its
children and point range, an inner node's boxes those of its two children side by side, so a visited
node reads a few adjacent cache lines instead of a handful of scattered ones (:class:`Index`).

No ``fastmath``: results must not depend on how LLVM reassociates sums.
"""

from __future__ import annotations

import decimal
import fractions
import math

import numba as nb
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import config
from numba.core.codegen import get_host_cpu_features
from numba.extending import intrinsic

__all__ = ['Index', 'dots', 'filter_one', 'filter_rows', 'logits', 'near_choose',
           'neighbours', 'q_values', 'ring_write', 'window_one', 'window_rows']

_JIT = {'cache': True, 'nogil': True, 'boundscheck': False}
LEAF = 32  # points per leaf of the look-up's index
_STACK = 256  # nodes a search holds at once: at most 2 per level of a tree far deeper than any here


# -- filter (Eq. 15) -----------------------------------------------------------------------------
def _vector_lanes() -> int:
    """Doubles in one of the machine's vectors as numba compiles for it: 8 with AVX-512, else 4.

    (LLVM splits a wider vector into the machine's, lane by lane, so either is exact; the width only
    decides how many vector registers a tile of sums takes: 8 of the 32 with AVX-512, 8 of 16 with AVX2.)
    """
    if config.CPU_NAME:  # compiling for a named CPU: its features are what NUMBA_CPU_FEATURES says
        features = config.CPU_FEATURES or ''
    else:
        features = config.CPU_FEATURES if config.CPU_FEATURES is not None else get_host_cpu_features()
    return 8 if '+avx512f' in features else 4


TILE_ROWS, _TILE_VECTORS, _LANES = 4, 2, _vector_lanes()  # a tile of sums: 4 rows x 2 vectors
TILE_COLUMNS = _LANES * _TILE_VECTORS


@intrinsic
def _tile_sums(typingctx, obs, ct, out, r0, j0, resume):  # noqa: ANN001, ANN202, ARG001
    """``out[r0:r0+4, j0:j0+w] (+)= obs[r0:r0+4] @ ct[:, j0:j0+w]``, ``w`` = :data:`TILE_COLUMNS`, in row order of ct.

    LLVM IR, because numba has no vector registers to hold a tile of sums in: its loops kept them in
    memory (11 x 10^9 operations a second on one core) or were not vectorised (6), against 25 here.
    The tile's 8 vectors of sums stay in registers for the whole pass over ``ct``; each step of a lane
    is ``sum + x * c``, the product rounded, then the sum (no fast-math flags, so no fused
    multiply-add): the roundings of :func:`_dots_scalar`'s loop, in the same order. Vectors wider than
    the machine's are split by LLVM, lane by lane, which changes no result. The caller checks that the
    last axis of each array is contiguous.
    """
    if not all(isinstance(a, types.Array) and a.ndim == 2 and a.dtype == types.float64 for a in (obs, ct, out)):
        return None  # float64 matrices only (the strides below are counted in doubles)
    sig = types.void(obs, ct, out, types.intp, types.intp, types.boolean)

    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202
        obs_v, ct_v, out_v, r0_v, j0_v, resume_v = args
        i32, i64, vec = ir.IntType(32), ir.IntType(64), ir.VectorType(ir.DoubleType(), _LANES)
        x_arr, c_arr, o_arr = (context.make_array(t)(context, builder, v)
                               for t, v in zip(signature.args[:3], (obs_v, ct_v, out_v), strict=True))

        def row_stride(a):  # noqa: ANN001, ANN202
            return builder.sdiv(builder.extract_value(a.strides, 0), ir.Constant(i64, 8))

        x_s, c_s, o_s = row_stride(x_arr), row_stride(c_arr), row_stride(o_arr)
        n_in = builder.extract_value(c_arr.shape, 0)

        def at(a, stride, row, col):  # noqa: ANN001, ANN202  the address of a[row, col] (last axis contiguous)
            return builder.gep(a.data, [builder.add(builder.mul(row, stride), col)])

        def sums_at(i):  # noqa: ANN001, ANN202
            row = builder.add(r0_v, ir.Constant(i64, i // _TILE_VECTORS))
            col = builder.add(j0_v, ir.Constant(i64, (i % _TILE_VECTORS) * _LANES))
            return builder.bitcast(at(o_arr, o_s, row, col), vec.as_pointer())

        tiles = TILE_ROWS * _TILE_VECTORS
        zero = ir.Constant(vec, [0.0] * _LANES)
        start = [builder.select(resume_v, builder.load(sums_at(i), align=8), zero) for i in range(tiles)]
        entry = builder.block
        loop, done = builder.append_basic_block('tile.loop'), builder.append_basic_block('tile.done')
        builder.cbranch(builder.icmp_signed('>', n_in, ir.Constant(i64, 0)), loop, done)

        builder.position_at_end(loop)
        p = builder.phi(i64)
        acc = [builder.phi(vec) for _ in range(tiles)]
        cs = [builder.load(builder.bitcast(at(c_arr, c_s, p, builder.add(j0_v, ir.Constant(i64, k * _LANES))),
                                           vec.as_pointer()), align=8) for k in range(_TILE_VECTORS)]
        undef, splat = ir.Constant(vec, ir.Undefined), ir.Constant(ir.VectorType(i32, _LANES), [0] * _LANES)
        nxt = []
        for a in range(TILE_ROWS):
            x = builder.load(at(x_arr, x_s, builder.add(r0_v, ir.Constant(i64, a)), p))
            xv = builder.shuffle_vector(builder.insert_element(undef, x, ir.Constant(i32, 0)), undef, splat)
            nxt += [builder.fadd(acc[a * _TILE_VECTORS + k], builder.fmul(xv, cs[k])) for k in range(_TILE_VECTORS)]
        p_next = builder.add(p, ir.Constant(i64, 1))
        p.add_incoming(ir.Constant(i64, 0), entry)
        p.add_incoming(p_next, loop)
        for ph, v0, v1 in zip(acc, start, nxt, strict=True):
            ph.add_incoming(v0, entry)
            ph.add_incoming(v1, loop)
        builder.cbranch(builder.icmp_signed('<', p_next, n_in), loop, done)

        builder.position_at_end(done)
        final = [builder.phi(vec) for _ in range(tiles)]
        for ph, v0, v1 in zip(final, start, nxt, strict=True):
            ph.add_incoming(v0, entry)
            ph.add_incoming(v1, loop)
        for i, v in enumerate(final):
            builder.store(v, sums_at(i), align=8)
        return context.get_dummy_value()

    return sig, codegen


@nb.njit(**_JIT)
def _dots_rows(obs, ct, out, lo, hi, j_lo, j_hi, resume):  # noqa: ANN001, ANN202
    """``out[r, j] (+)= obs[r] @ ct[:, j]``, rows ``lo..hi-1``, columns ``j_lo..j_hi-1``, each sum in row order of ct.

    From 0, or continuing the sums already in ``out`` with ``resume``: the sums over a window's
    first values then over the rest are the sums over all of it, bit for bit. The order of the
    additions within an entry does not depend on how many rows or columns are computed together,
    so one row alone (the live step) and a block of rows (the evaluation) agree bit for bit, which a
    BLAS matrix-vector and matrix-matrix product do not. Blocks of :data:`TILE_ROWS` x :data:`TILE_COLUMNS`
    are summed in vector registers (:func:`_tile_sums`), the columns of a block outermost so that its share of ``ct``
    is read from cache by every tile of rows; the rest (a few rows, the last columns) by
    :func:`_dots_scalar`. Either gives each entry the same additions in the same order.
    """
    r_hi = lo + (hi - lo) // TILE_ROWS * TILE_ROWS
    t_hi = j_lo + (j_hi - j_lo) // TILE_COLUMNS * TILE_COLUMNS
    size = out.itemsize
    if r_hi == lo or t_hi == j_lo or obs.strides[1] != size or ct.strides[1] != size or out.strides[1] != size:
        _dots_scalar(obs, ct, out, lo, hi, j_lo, j_hi, resume)
        return
    for j in range(j_lo, t_hi, TILE_COLUMNS):
        for r in range(lo, r_hi, TILE_ROWS):
            _tile_sums(obs, ct, out, r, j, resume)
    _dots_scalar(obs, ct, out, lo, r_hi, t_hi, j_hi, resume)
    _dots_scalar(obs, ct, out, r_hi, hi, j_lo, j_hi, resume)


@nb.njit(**_JIT)
def _dots_scalar(obs, ct, out, lo, hi, j_lo, j_hi, resume):  # noqa: ANN001, ANN202
    """:func:`_dots_rows` by scalar loops: one row at a time, eight rows of ``ct`` per pass (the accumulators
    stay in cache; the additions stay in order)."""
    n_in = ct.shape[0]
    w = j_hi - j_lo
    if not resume:
        for r in range(lo, hi):
            for j in range(j_lo, j_hi):
                out[r, j] = 0.0
    # the columns as views indexed from 0: with the offset inside the index the loops ran at half the speed
    n8 = n_in - n_in % 8
    for p in range(0, n8, 8):
        c0, c1, c2_, c3 = ct[p, j_lo:j_hi], ct[p + 1, j_lo:j_hi], ct[p + 2, j_lo:j_hi], ct[p + 3, j_lo:j_hi]
        c4, c5, c6, c7 = ct[p + 4, j_lo:j_hi], ct[p + 5, j_lo:j_hi], ct[p + 6, j_lo:j_hi], ct[p + 7, j_lo:j_hi]
        for r in range(lo, hi):
            x0, x1, x2, x3 = obs[r, p], obs[r, p + 1], obs[r, p + 2], obs[r, p + 3]
            x4, x5, x6, x7 = obs[r, p + 4], obs[r, p + 5], obs[r, p + 6], obs[r, p + 7]
            o = out[r, j_lo:j_hi]
            for j in range(w):
                o[j] = (((((((o[j] + x0 * c0[j]) + x1 * c1[j]) + x2 * c2_[j]) + x3 * c3[j]) + x4 * c4[j])
                         + x5 * c5[j]) + x6 * c6[j]) + x7 * c7[j]
    for p in range(n8, n_in):
        row = ct[p, j_lo:j_hi]
        for r in range(lo, hi):
            x = obs[r, p]
            o = out[r, j_lo:j_hi]
            for j in range(w):
                o[j] += x * row[j]


@nb.njit(**_JIT)
def _less_top(out, c2, tops, lo, hi):  # noqa: ANN001, ANN202
    """``out[r] -= c2``, then less its maximum ``tops[r]``, for rows ``lo..hi-1``."""
    n_out = out.shape[1]
    for r in range(lo, hi):
        top = -np.inf
        for j in range(n_out):
            out[r, j] -= c2[j]
            top = max(top, out[r, j])
        for j in range(n_out):
            out[r, j] -= top
        tops[r] = top


@nb.njit(**_JIT)
def _logits_rows(obs, ct, c2, out, tops, lo, hi):  # noqa: ANN001, ANN202
    """``out[r] = obs[r] @ ct - c2`` less its maximum ``tops[r]`` for rows ``lo..hi-1`` (:func:`_dots_rows`)."""
    _dots_rows(obs, ct, out, lo, hi, 0, ct.shape[1], False)
    _less_top(out, c2, tops, lo, hi)


@nb.njit(parallel=True, **_JIT)
def _logits_parallel(obs, ct, c2, out, tops, block):  # noqa: ANN001, ANN202
    n = obs.shape[0]
    for b in nb.prange((n + block - 1) // block):
        _logits_rows(obs, ct, c2, out, tops, b * block, min(n, (b + 1) * block))


@nb.njit(**_JIT)
def _logits_serial(obs, ct, c2, out, tops, block):  # noqa: ANN001, ANN202
    _logits_rows(obs, ct, c2, out, tops, 0, obs.shape[0])


_MAX_BLOCK = 64  # rows a thread sums at once: each block of ct's columns is then read from cache by 16 tiles of rows,
# and the block's rows (64 x 900 values: 460 kB) stay in the core's cache while ct's columns go by


def _row_block(n: int) -> int:
    """Rows per block of a batch: no more than :data:`_MAX_BLOCK`, the same number of blocks for every thread."""
    threads = nb.get_num_threads()
    blocks = threads * max(1, -(-n // (threads * _MAX_BLOCK)))
    return max(1, -(-n // blocks))


def _dots(obs: np.ndarray, ct: np.ndarray, out: np.ndarray, resume: bool) -> None:
    """``out (+)= obs @ ct`` (:func:`_dots_rows`), rows over threads in a batch, a few rows on this thread.

    A live row's products (the window state's newest share, then its prepared share) were spread
    over both cores by columns until 2026-12-24; on one thread, in ``benchmarks/runtime_latency.py``
    (three turns with the split, the same model), ``belief_runtime`` took 1.50-1.58 x its echo node
    against 1.68-1.84 x (filter + look-up 309-394 against 348-575 us in the node): the cores that
    waited for an image woke for the split slower than it saved, and back to back in one process
    too the state took 81-90 against 92-99 us.
    """
    if len(obs) > 8:
        _dots_parallel(obs, ct, out, _row_block(len(obs)), resume)
    else:
        _dots_rows(obs, ct, out, 0, len(obs), 0, ct.shape[1], resume)


@nb.njit(parallel=True, **_JIT)
def _dots_parallel(obs, ct, out, block, resume):  # noqa: ANN001, ANN202
    n = obs.shape[0]
    for b in nb.prange((n + block - 1) // block):
        _dots_rows(obs, ct, out, b * block, min(n, (b + 1) * block), 0, ct.shape[1], resume)


def dots(obs: np.ndarray, ct: np.ndarray, acc: np.ndarray | None = None) -> np.ndarray:
    """``obs @ ct`` in a fixed order (each sum over ``ct``'s rows in order), continuing the sums ``acc`` when given.

    ``dots(x[:, m:], ct[m:], dots(x[:, :m], ct[:m]))`` equals ``dots(x, ct)`` bit for bit: the live
    runtime sums a window's older observations before the newest one comes (:meth:`StateTracker.prepare
    <ppsr_ros.states.StateTracker.prepare>`).
    """
    obs = np.ascontiguousarray(obs, dtype=np.float64)
    out = np.zeros((len(obs), ct.shape[1])) if acc is None else np.array(acc, dtype=np.float64, order='C')
    _dots(obs, ct, out, acc is not None)
    return out


def logits(obs: np.ndarray, ct: np.ndarray, c2: np.ndarray) -> np.ndarray:
    """``obs @ ct - c2`` for ``(N, D)`` observations, less each row's maximum, in a fixed order (:func:`_dots_rows`)."""
    obs = np.ascontiguousarray(obs, dtype=np.float64)
    tops = np.empty(len(obs))
    out = np.empty((len(obs), ct.shape[1]))
    run = _logits_parallel if len(obs) > 8 else _logits_serial  # one call either way: the filter's live step
    run(obs, ct, c2, out, tops, _row_block(len(obs)))
    return out


# -- exp, as glibc forms it -------------------------------------------------------------------------
def _exp_table() -> np.ndarray:
    """glibc's table for ``exp`` (``__exp_data.tab``, 128 entries of 2 words): for k in 0..127, the bits of
    ``t_k`` and of ``h_k`` less ``k << 45``, with ``h_k`` = 2^(k/128) rounded to a double and ``t_k`` = (2^(k/128)
    - h_k) / h_k rounded, 2^(k/128) taken to 60 digits. Built here rather than copied: on glibc 2.36 it
    equals the library's table word for word."""
    words = []
    with decimal.localcontext(decimal.Context(prec=60)):
        ln2 = decimal.Decimal(2).ln()
        for k in range(128):
            exact = fractions.Fraction((ln2 * k / 128).exp())
            head = float(exact)
            words += [_bits(float((exact - fractions.Fraction(head)) / fractions.Fraction(head))),
                      (_bits(head) - (k << 45)) % 2 ** 64]
    return np.array(words, dtype=np.uint64)


def _bits(x: float) -> int:
    return int(np.float64(x).view(np.uint64))


_EXP_TAB = _exp_table()
_INV_LN2_N = float.fromhex('0x1.71547652b82fep+7')  # 128 / ln 2
_NEG_LN2_HI_N, _NEG_LN2_LO_N = float.fromhex('-0x1.62e42fefa0000p-8'), float.fromhex('-0x1.cf79abc9e3b3ap-47')
_EXP_C2, _EXP_C3 = float.fromhex('0x1.ffffffffffdbdp-2'), float.fromhex('0x1.555555555543cp-3')
_EXP_C4, _EXP_C5 = float.fromhex('0x1.55555cf172b91p-5'), float.fromhex('0x1.1111167a4d017p-7')
_EXP_SHIFT = float.fromhex('0x1.8p52')


@intrinsic
def _fma(typingctx, a, b, c):  # noqa: ANN001, ANN202, ARG001
    """``a * b + c`` rounded once (``llvm.fma``: the instruction where the machine has one, else libm's ``fma``)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202, ARG001
        f64 = ir.DoubleType()
        fn = builder.module.declare_intrinsic('llvm.fma', [f64], ir.FunctionType(f64, [f64, f64, f64]))
        return builder.call(fn, args)

    return sig, codegen


def _bitcast(to: ir.Type):  # noqa: ANN202
    return lambda context, builder, signature, args: builder.bitcast(args[0], to)  # noqa: ARG005


@intrinsic
def _as_bits(typingctx, x):  # noqa: ANN001, ANN202, ARG001
    """The bits of a double."""
    return types.uint64(types.float64), _bitcast(ir.IntType(64))


@intrinsic
def _as_double(typingctx, x):  # noqa: ANN001, ANN202, ARG001
    """The double of these bits."""
    return types.float64(types.uint64), _bitcast(ir.DoubleType())


@nb.njit(**_JIT)
def _exp(x):  # noqa: ANN001, ANN202
    """``exp(x)`` bit for bit as glibc's (2.28 and later: ``sysdeps/ieee754/dbl-64/e_exp.c``) forms it where the
    machine has FMA and AVX2 (its ``__exp_fma``, which glibc picks on such machines), inline.

    The same operations in the same order, each product fused with its sum where that build fuses it
    (read from its machine code), so the same roundings; ``x`` outside 2^-54 <= |x| < 512 goes to glibc's
    own (its special cases: underflow, overflow, tiny, not a number). A call to glibc's cost the window
    state 5 ns a kernel value: 2000 of them, about 10 us a state. Why not numpy's ``exp``: on a
    machine with AVX-512 it has a vector path of its own that rounds otherwise. Being the package's own,
    the states no longer depend on which ``exp`` a machine's library picks.
    """
    top = (_as_bits(x) >> np.uint64(52)) & np.uint64(0x7FF)
    if top - np.uint64(969) >= np.uint64(63):  # |x| < 2^-54 or >= 512 (unsigned: both in one test)
        return math.exp(x)
    kd = _fma(x, _INV_LN2_N, _EXP_SHIFT)  # x = k ln2/128 + r, |r| <= ln2/256
    ki = _as_bits(kd)
    kd -= _EXP_SHIFT
    r = _fma(kd, _NEG_LN2_LO_N, _fma(kd, _NEG_LN2_HI_N, x))
    i = (ki & np.uint64(127)) << np.uint64(1)
    tail = _as_double(_EXP_TAB[i])
    scale = _as_double(_EXP_TAB[i + np.uint64(1)] + (ki << np.uint64(45)))  # 2^(k/128) ~ scale (1 + tail)
    r2 = r * r
    tmp = _fma(r2 * r2, _fma(r, _EXP_C5, _EXP_C4), _fma(r2, _fma(r, _EXP_C3, _EXP_C2), r + tail))
    return _fma(scale, tmp, scale)


@nb.njit(**_JIT)
def _kernel_embed(out, c2, hh, h_scale, mt, res, tops, lo, hi):  # noqa: ANN001, ANN202
    """``res[r] = [1, exp(out[r] - c2 - top + (top - hh[r] h_scale))] @ mt`` rows ``lo..hi-1``, from the sums ``out``.

    ``top`` is the row's largest ``out[r] - c2``, left in ``tops[r]`` (:func:`_less_top` forms the
    logits less it in ``out``); the kernel values are written over ``out[r]``, then summed into the
    row's state after the constant feature's row of ``mt``, feature after feature (the roundings of
    the logits less their maximum, the norm term added, glibc's ``exp`` (:func:`_exp`; numpy's here) and
    :func:`_dots_scalar`'s order of additions). Four of the state's coordinates are summed at
    once in registers (five when five are left), the rest one by one (each coordinate's sum is its own:
    the same additions in the same order either way).
    """
    _less_top(out, c2, tops, lo, hi)
    n_out = out.shape[1]
    d = mt.shape[1]
    for r in range(lo, hi):
        w = out[r]
        term = tops[r] - hh[r] * h_scale
        for p in range(n_out):
            w[p] = _exp(w[p] + term)
        head = mt[0]
        j = 0
        while j + 4 <= d:
            if d - j == 5:  # five left (the room's and the pen's d = 5): one pass, five chains side by side
                s0, s1 = 0.0 + 1.0 * head[j], 0.0 + 1.0 * head[j + 1]
                s2, s3, s4 = 0.0 + 1.0 * head[j + 2], 0.0 + 1.0 * head[j + 3], 0.0 + 1.0 * head[j + 4]
                for p in range(n_out):
                    v = w[p]
                    row = mt[p + 1]
                    s0 += v * row[j]
                    s1 += v * row[j + 1]
                    s2 += v * row[j + 2]
                    s3 += v * row[j + 3]
                    s4 += v * row[j + 4]
                res[r, j], res[r, j + 1], res[r, j + 2], res[r, j + 3], res[r, j + 4] = s0, s1, s2, s3, s4
                j += 5
                continue
            s0, s1 = 0.0 + 1.0 * head[j], 0.0 + 1.0 * head[j + 1]
            s2, s3 = 0.0 + 1.0 * head[j + 2], 0.0 + 1.0 * head[j + 3]
            for p in range(n_out):
                v = w[p]
                row = mt[p + 1]
                s0 += v * row[j]
                s1 += v * row[j + 1]
                s2 += v * row[j + 2]
                s3 += v * row[j + 3]
            res[r, j], res[r, j + 1], res[r, j + 2], res[r, j + 3] = s0, s1, s2, s3
            j += 4
        for c in range(j, d):
            s0 = 0.0 + 1.0 * head[c]
            for p in range(n_out):
                s0 += w[p] * mt[p + 1, c]
            res[r, c] = s0


@nb.njit(parallel=True, **_JIT)
def _window_parallel(obs, ct, c2, hh, h_scale, mt, out, res, tops, block, resume):  # noqa: ANN001, ANN202
    n = obs.shape[0]
    for b in nb.prange((n + block - 1) // block):
        lo, hi = b * block, min(n, (b + 1) * block)
        _dots_rows(obs, ct, out, lo, hi, 0, ct.shape[1], resume)
        _kernel_embed(out, c2, hh, h_scale, mt, res, tops, lo, hi)


def window_rows(obs: np.ndarray, ct: np.ndarray, c2: np.ndarray, hh: np.ndarray, h_scale: float, mt: np.ndarray,
                acc: np.ndarray | None = None) -> np.ndarray:
    """The window state ``[1, exp(obs @ ct - c2 - hh h_scale)] @ mt`` of each row, in one fixed order.

    ``hh``: each row's squared norm (the window's stacked values, as numpy sums them). The exponent is
    formed less the row's largest ``obs @ ct - c2`` and plus it again with the norm term, as
    :mod:`ppsr_ros.states` did with numpy. With ``acc``, the sums continue from it (:func:`dots`:
    ``obs`` and ``ct`` are then the values and rows not summed yet). A row alone (the live step, on this
    thread) equals the same row in a batch (blocks of rows over threads, each block's products, kernel
    values and embedding in one pass) bit for bit. One compiled call instead of the logits, numpy's
    ``exp`` and the embedding apart: no temporaries of (rows, centres), and a batch's ``exp`` is
    spread over the threads.
    """
    obs = np.ascontiguousarray(obs, dtype=np.float64)
    mt = np.ascontiguousarray(mt, dtype=np.float64)
    if mt.shape[0] != ct.shape[1] + 1:
        raise ValueError(f'{ct.shape[1]} features and a constant need {ct.shape[1] + 1} rows, got {mt.shape[0]}')
    n = len(obs)
    out = np.empty((n, ct.shape[1])) if acc is None else np.array(acc, dtype=np.float64, order='C')
    res = np.empty((n, mt.shape[1]))
    tops = np.empty(n)
    hh = np.ascontiguousarray(hh, dtype=np.float64)
    if n > 8:
        _window_parallel(obs, ct, c2, hh, h_scale, mt, out, res, tops, _row_block(n), acc is not None)
    else:
        _dots(obs, ct, out, acc is not None)
        _kernel_embed(out, c2, hh, h_scale, mt, res, tops, 0, n)
    return res


@nb.njit(**_JIT)
def _pairwise_block(a, lo, n):  # noqa: ANN001, ANN202
    """numpy's sum of at most 128 contiguous doubles: eight accumulators, then the rest in order."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = lo + 8
    end = lo + n - n % 8
    while i < end:
        r0 += a[i]
        r1 += a[i + 1]
        r2 += a[i + 2]
        r3 += a[i + 3]
        r4 += a[i + 4]
        r5 += a[i + 5]
        r6 += a[i + 6]
        r7 += a[i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < lo + n:
        res += a[i]
        i += 1
    return res


@nb.njit(**_JIT)
def _pairwise_sum(a, lo, n):  # noqa: ANN001, ANN202
    """``a[lo:lo+n].sum()`` as numpy sums a contiguous float64 array (``pairwise_sum`` in numpy's
    ``loops_utils.h.src``): blocks of at most 128 by :func:`_pairwise_block`, longer runs cut in halves at a
    multiple of 8 and the halves' sums added; the same bits as numpy 2.4 on every size tried, 1-D and along
    the rows of a matrix. The halves are walked with a stack, not by recursion (a recursive function loaded
    from numba's cache crashed)."""
    if n <= 128:
        return _pairwise_block(a, lo, n)
    los, ns, stage = np.empty(64, np.intp), np.empty(64, np.intp), np.zeros(64, np.intp)
    sums = np.empty(64)
    top, held = 0, 0
    los[0], ns[0] = lo, n
    while top >= 0:
        m = ns[top]
        if m <= 128:
            sums[held] = _pairwise_block(a, los[top], m)
            held += 1
            top -= 1
            continue
        half = m // 2
        half -= half % 8
        if stage[top] == 2:  # both halves summed: their sums are the last two held
            held -= 1
            sums[held - 1] = sums[held - 1] + sums[held]
            top -= 1
            continue
        first = stage[top] == 0
        stage[top] += 1
        los[top + 1] = los[top] if first else los[top] + half
        ns[top + 1] = half if first else m - half
        stage[top + 1] = 0
        top += 1
    return sums[0]


@nb.njit(**_JIT)
def ring_write(ring, slot, obs, proj, project):  # noqa: ANN001, ANN201
    """``ring[slot] = obs[0] @ proj`` (:func:`_dots_rows`: the bits :func:`dots` gives), or ``obs[0]`` itself when
    not ``project``: the live step's observation into its window's ring in one call (numpy around it took 8 us)."""
    if project:
        _dots_rows(obs, proj, ring[slot:slot + 1], 0, 1, 0, proj.shape[1], False)
    else:
        ring[slot, :] = obs[0]


@nb.njit(**_JIT)
def window_one(ring, oldest, ct, c2, h_scale, mt, acc, resume):  # noqa: ANN001, ANN201
    """One row's window state (the live step) from the ring ``(k, w)`` of its last k observations, the oldest in
    slot ``oldest``: :func:`window_rows` of the stacked window, its squared norm as numpy sums it, in one call.

    With ``resume``, the sums of the window's older values are ``acc`` (``(n_out,)``, :func:`dots`) and only the
    newest observation's share is summed on. The same arithmetic in the same order as ``window_rows`` on the
    window (bit for bit), without the dozen numpy calls around it (13 us of a 44 us live state).
    """
    k, w = ring.shape
    n = k * w
    h = np.empty(n)
    sq = np.empty(n)
    for s in range(k):
        slot = ring[(oldest + s) % k]
        for v in range(w):
            h[s * w + v] = slot[v]
            sq[s * w + v] = slot[v] * slot[v]
    hh = np.empty(1)
    hh[0] = _pairwise_sum(sq, 0, n)
    done = (k - 1) * w if resume else 0
    out = np.empty((1, ct.shape[1]))
    if resume:
        out[0, :] = acc
    x = np.empty((1, n - done))
    x[0, :] = h[done:]
    _dots_rows(x, ct[done:], out, 0, 1, 0, ct.shape[1], resume)
    res = np.empty((1, mt.shape[1]))
    _kernel_embed(out, c2, hh, h_scale, mt, res, np.empty(1), 0, 1)
    return res


@nb.njit(**_JIT)
def _filter_row(e, total, ops_flat, belief, beta_inf, initial, inf_norm, out):  # noqa: ANN001, ANN202
    """One update from the kernel responses ``e / total``; returns True when the guard reset it."""
    n_obs = e.shape[0]
    dd = ops_flat.shape[1]
    d = belief.shape[0]
    bt = np.zeros(dd)
    for i in range(n_obs):
        wi = e[i] / total
        for j in range(dd):
            bt[j] += wi * ops_flat[i, j]
    z = 0.0
    sq = 0.0
    finite = True
    for r in range(d):
        s = 0.0
        for c in range(d):
            s += bt[r * d + c] * belief[c]
        out[r] = s
        z += s * beta_inf[r]
        sq += s * s
        finite = finite and np.isfinite(s)
    if not (finite and np.isfinite(z) and z > inf_norm * np.sqrt(sq)):
        out[:] = initial
        return True
    for r in range(d):
        out[r] = out[r] / z
    return False


@nb.njit(**_JIT)
def filter_one(e, total, ops_flat, action, belief, beta_inf, initial, inf_norm, out):  # noqa: ANN001, ANN201
    """The live step: :func:`filter_rows` for one row, without the array plumbing (True: guard reset)."""
    return _filter_row(e, total, ops_flat[action], belief, beta_inf, initial, inf_norm, out)


@nb.njit(**_JIT)
def _filter_serial(e, totals, ops_flat, actions, beliefs, beta_inf, initial, inf_norm, out, bad):  # noqa: ANN001, ANN202
    for n in range(beliefs.shape[0]):
        bad[n] = _filter_row(e[n], totals[n], ops_flat[actions[n]], beliefs[n], beta_inf, initial, inf_norm, out[n])


@nb.njit(parallel=True, **_JIT)
def _filter_parallel(e, totals, ops_flat, actions, beliefs, beta_inf, initial, inf_norm, out, bad):  # noqa: ANN001, ANN202
    for n in nb.prange(beliefs.shape[0]):
        bad[n] = _filter_row(e[n], totals[n], ops_flat[actions[n]], beliefs[n], beta_inf, initial, inf_norm, out[n])


def filter_rows(e: np.ndarray, totals: np.ndarray, ops_flat: np.ndarray, actions: np.ndarray, beliefs: np.ndarray,
                beta_inf: np.ndarray, initial: np.ndarray, inf_norm: float) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (15) for each row from its kernel responses ``e / totals``: the weighted operator sum, the step, the guard.

    Returns the new beliefs and the mask of rows the guard reset to ``initial``.
    """
    out = np.empty_like(beliefs)
    bad = np.empty(len(beliefs), np.bool_)
    run = _filter_parallel if len(beliefs) > 64 else _filter_serial
    run(e, totals, ops_flat, actions, beliefs, beta_inf, initial, inf_norm, out, bad)
    return out, bad


# -- the memory of the visited states (the near-revisit rule) -------------------------------------
@nb.njit(**_JIT)
def _near_mask(states, actions, n, x, radius2):  # noqa: ANN001, ANN201
    """The bitmask of the actions taken at the first ``n`` of an episode's ``states`` within squared distance
    ``radius2`` of ``x`` (0: none), each squared distance summed coordinate by coordinate
    (:class:`ppsr_ros.planning.Visits`: the near-revisit rule, the same for a live row and a batch row)."""
    mask = 0
    for i in range(n):
        d2 = 0.0
        for c in range(x.shape[0]):
            diff = states[i, c] - x[c]
            d2 += diff * diff
        if d2 <= radius2:
            mask |= 1 << actions[i]
    return mask


@nb.njit(**_JIT)
def _near_row(states, actions, count, s, x, q, first, radius2):  # noqa: ANN001, ANN202
    """One row of :func:`near_choose`: the action episode slot ``s`` takes at the scaled state ``x`` (``q``: the
    allowed actions' values, ``first``: the choice at a first visit), remembered; and 1 for a revisit, else 0."""
    n = count[s]
    mask = _near_mask(states[s], actions[s], n, x, radius2)
    j = first
    if mask:
        best = -1
        for a in range(q.shape[0]):
            if not mask >> a & 1 and (best < 0 or q[a] > q[best]):
                best = a
        if best >= 0:
            j = best
    for c in range(x.shape[0]):
        states[s, n, c] = x[c]
    actions[s, n] = j
    count[s] = n + 1
    return j, 1 if mask else 0


@nb.njit(**_JIT)
def near_choose(states, actions, count, slots, x, q, first, radius2, out):  # noqa: ANN001, ANN201
    """The near-revisit rule for rows ``x`` (scaled states) of the episodes in ``slots``, in row order.

    Each episode ``slots[r]`` keeps its first ``count`` scaled states and the actions taken at them in
    ``states[slot]`` / ``actions[slot]`` (room for one more: the caller grows them). Row ``r`` takes
    ``first[r]`` unless a state of its episode lies within squared distance ``radius2``
    (:func:`_near_mask`); then the best-valued action of ``q[r]`` not taken near it (the first of equal
    values; ``first[r]`` when every one has been), and the state and the action are remembered. Returns
    how many rows were revisits (:class:`ppsr_ros.planning.Visits`).
    """
    revisits = 0
    for r in range(slots.shape[0]):
        out[r], hit = _near_row(states, actions, count, slots[r], x[r], q[r], first[r], radius2)
        revisits += hit
    return revisits


@nb.njit(**_JIT)
def near_choose_one(states, actions, count, slot, state, scale, q, first, radius2):  # noqa: ANN001, ANN201
    """:func:`near_choose` for one state (the live step), divided by ``scale`` here (the bits numpy's division
    gives a batch): the action taken, and 1 for a revisit, else 0."""
    x = np.empty(state.shape[0])
    for c in range(state.shape[0]):
        x[c] = state[c] / scale[c]
    return _near_row(states, actions, count, slot, x, q, first, radius2)


# -- k-NN look-up over merged belief points ------------------------------------------------------
def tree(points: np.ndarray, starts: np.ndarray, size: int = LEAF) -> tuple[np.ndarray, ...]:
    """Each action's points as a k-d tree: median splits along the widest coordinate down to leaves of ``size``.

    Returns ``order`` (the points' order, leaf after leaf), per node ``left``/``right`` (children;
    -1 at a leaf), ``first``/``last`` (its points are ``order[first:last]``, a node's points being
    its children's) and ``roots`` (action ``a``'s tree is rooted at ``roots[a]``; -1: no points).
    """
    order: list[np.ndarray] = []
    left: list[int] = []
    right: list[int] = []
    first: list[int] = []
    last: list[int] = []
    roots = []
    placed = 0

    def build(idx: np.ndarray) -> int:
        nonlocal placed
        node = len(left)
        left.append(-1), right.append(-1), first.append(placed), last.append(placed)
        if len(idx) <= size:
            order.append(idx)
            placed += len(idx)
        else:
            x = points[idx]
            axis = int(np.argmax(x.max(0) - x.min(0)))
            split = np.argsort(x[:, axis], kind='stable')
            half = len(idx) // 2
            left[node] = build(idx[split[:half]])
            right[node] = build(idx[split[half:]])
        last[node] = placed
        return node

    for a in range(len(starts) - 1):
        idx = np.arange(starts[a], starts[a + 1])
        roots.append(build(idx) if len(idx) else -1)
    as_ip = [np.asarray(v, np.intp) for v in (left, right, first, last, roots)]
    return ((np.concatenate(order) if order else np.zeros(0, np.intp)).astype(np.intp), *as_ip)


@nb.njit(**_JIT)
def _gap(boxes, row, at, q):  # noqa: ANN001, ANN202
    """Squared distance from ``q`` to the box ``boxes[row, at:at + 2d]`` (its lower corner, then its upper),
    summed like a point's distance from gaps no larger.

    Each coordinate's gap is the larger of ``lower - q`` and ``q - upper``, or 0 inside: the same value
    as branching on which side ``q`` lies (the other difference is then negative; an empty box's
    infinite corners give an infinite gap either way), without the branches, which the search could
    not predict: a batch's search on one thread 11.6 against 13.9 us (the fastest of six, in one
    process with the code before), the same neighbours (2026-12-24).
    """
    d = q.shape[0]
    g = 0.0
    for c in range(d):
        x = max(max(boxes[row, at + c] - q[c], q[c] - boxes[row, at + d + c]), 0.0)
        g += x * x
    return g


@nb.njit(**_JIT)
def _nearest(points, order, nodes, child_boxes, root, root_gap, q, k, nn, dist, stack, gaps,
             buf):  # noqa: ANN001, ANN202
    """The k nearest points of the tree at ``root`` by (distance, index) into ``nn``/``dist``, exactly.

    Depth first, the nearer child first; a node is opened only while its box's lower bound does not
    exceed the k-th distance found. The bound is summed like a distance from per-coordinate gaps no
    larger than any point's, and rounding is monotone, so no point that belongs among the k is
    skipped, and the result (the k smallest by distance, then index) does not depend on the order.
    ``root_gap``: the bound of the root's own box (:class:`Index`).
    """
    d = q.shape[0]
    sentinel = order.shape[0]
    for t in range(k):
        nn[t] = sentinel
        dist[t] = np.inf
    if root < 0:
        return
    worst = np.inf
    worst_i = sentinel
    filled = 0
    stack[0] = root
    gaps[0] = root_gap
    top = 1
    while top > 0:
        top -= 1
        node = stack[top]
        if gaps[top] > worst:
            continue
        a = nodes[node, 0]
        if a >= 0:
            b = nodes[node, 1]
            ga, gb = _gap(child_boxes, node, 0, q), _gap(child_boxes, node, 2 * d, q)
            swap = ga > gb
            near, far = (b, a) if swap else (a, b)
            g_near, g_far = (gb, ga) if swap else (ga, gb)
            # the farther child below, the nearer on top, each only within the k-th distance: written
            # always, kept by moving the top (no branch to predict)
            stack[top] = far
            gaps[top] = g_far
            top += g_far <= worst
            stack[top] = near
            gaps[top] = g_near
            top += g_near <= worst
            continue
        start = nodes[node, 2]
        m = nodes[node, 3] - start
        block = start * d  # the leaf's points: coordinate c of its i-th at block + c * m + i
        for i in range(m):
            diff = points[block + i] - q[0]
            buf[i] = diff * diff
        for c in range(1, d):
            qc = q[c]
            at = block + c * m
            for i in range(m):
                diff = points[at + i] - qc
                buf[i] += diff * diff
        for i in range(m):
            s = buf[i]
            if s < worst or (s == worst and order[start + i] < worst_i):
                p = order[start + i]
                # below the filled places all are (inf, sentinel): start there, not at the last place (the
                # same list: shifting those moved nothing)
                t = filled if filled < k else k - 1
                filled += 1
                while t > 0 and (dist[t - 1] > s or (dist[t - 1] == s and nn[t - 1] > p)):
                    dist[t] = dist[t - 1]
                    nn[t] = nn[t - 1]
                    t -= 1
                dist[t] = s
                nn[t] = p
                worst = dist[k - 1]
                worst_i = nn[k - 1]


@nb.njit(**_JIT)
def _query(belief, scale, limit):  # noqa: ANN001, ANN202
    """The belief as the points are stored: divided by ``scale``, clipped to ``+-limit``."""
    d = belief.shape[0]
    q = np.empty(d)
    for c in range(d):
        q[c] = min(max(belief[c] / scale[c], -limit), limit)
    return q


@nb.njit(**_JIT)
def _action_row(index, counts, kk, a, k, q, nn, take, dist, stack, gaps, buf):  # noqa: ANN001, ANN202
    """Action ``a``'s neighbours of the stored query ``q`` and their weights (multiplicity, the farthest counted
    fractionally)."""
    points, order, nodes, child_boxes, root_boxes, roots = index
    n = order.shape[0]
    root = roots[a]
    _nearest(points, order, nodes, child_boxes, root, _gap(root_boxes, a, 0, q) if root >= 0 else 0.0, q, k, nn,
             dist, stack, gaps, buf)
    before = 0.0
    for t in range(k):
        m = counts[nn[t]] if nn[t] < n else 0.0
        x = min(max(kk[a] - before, 0.0), m)
        take[t] = x / kk[a] if kk[a] > 0 else 0.0
        before += m


@nb.njit(**_JIT)
def _action_q(counts, kk, a, k, values, nn, take):  # noqa: ANN001, ANN202
    """Action ``a``'s Q: the weighted mean value of its neighbours (``-inf`` without transitions)."""
    if kk[a] <= 0:
        return -np.inf
    n = counts.shape[0]
    s = 0.0
    for t in range(k):
        if nn[t] < n:
            s += take[t] * values[nn[t]]
    return s


@nb.njit(**_JIT)
def _row(index, counts, kk, queried, k, belief, scale, limit, nn, take, buf):  # noqa: ANN001, ANN202
    """Neighbours and their weights (multiplicity, the farthest counted fractionally) for one belief."""
    q = _query(belief, scale, limit)
    dist = np.empty(k)
    stack = np.empty(_STACK, np.intp)
    gaps = np.empty(_STACK)
    for j in range(queried.shape[0]):
        _action_row(index, counts, kk, queried[j], k, q, nn[j], take[j], dist, stack, gaps, buf)


@nb.njit(parallel=True, **_JIT)
def q_one(index, counts, kk, queried, k, values, belief, scale, limit):  # noqa: ANN001, ANN201
    """One belief ``(d,)`` (the live step): the queried actions' Q values (their searches spread over threads; the
    same values as :func:`_q_rows`) and the first position of the largest, or -1, nothing searched, for a
    belief that holds NaN. One call from the policy instead of the batch's checks and arrays around it."""
    q = np.empty(queried.shape[0])
    for c in range(belief.shape[0]):
        if np.isnan(belief[c]):
            return q, -1
    query = _query(belief, scale, limit)
    for j in nb.prange(queried.shape[0]):
        nn = np.empty(k, np.intp)
        take = np.empty(k)
        _action_row(index, counts, kk, queried[j], k, query, nn, take, np.empty(k), np.empty(_STACK, np.intp),
                    np.empty(_STACK), np.empty(LEAF))
        q[j] = _action_q(counts, kk, queried[j], k, values, nn, take)
    j_best = 0
    for j in range(1, queried.shape[0]):
        if q[j] > q[j_best]:
            j_best = j
    return q, j_best


@nb.njit(**_JIT)
def _q_rows(index, counts, kk, queried, k, values, beliefs, order, scale, limit, q, best, lo, hi):  # noqa: ANN001, ANN202
    """Rows ``order[lo..hi-1]``: Q values and the first action of largest Q (``np.argmax``'s choice).

    Action after action over the rows (one action's tree in the caches at a time), the rows in
    ``order`` (:func:`_z_order`: nearby beliefs one after the other); both only for the caches, each
    row's Q being its own searches.
    """
    nn = np.empty(k, np.intp)
    take = np.empty(k)
    dist = np.empty(k)
    stack = np.empty(_STACK, np.intp)
    gaps = np.empty(_STACK)
    buf = np.empty(LEAF)
    stored = np.empty((hi - lo, beliefs.shape[1]))
    for i in range(lo, hi):
        stored[i - lo] = _query(beliefs[order[i]], scale, limit)
    for j in range(queried.shape[0]):
        for i in range(lo, hi):
            _action_row(index, counts, kk, queried[j], k, stored[i - lo], nn, take, dist, stack, gaps, buf)
            q[order[i], j] = _action_q(counts, kk, queried[j], k, values, nn, take)
    for i in range(lo, hi):
        n = order[i]
        j_best = 0
        for j in range(1, queried.shape[0]):
            if q[n, j] > q[n, j_best]:
                j_best = j
        best[n] = j_best


@nb.njit(**_JIT)
def _q_serial(index, counts, kk, queried, k, values, beliefs, order, scale, limit, q, best, chunks):  # noqa: ANN001, ANN202
    _q_rows(index, counts, kk, queried, k, values, beliefs, order, scale, limit, q, best, 0, beliefs.shape[0])


@nb.njit(parallel=True, **_JIT)
def _q_parallel(index, counts, kk, queried, k, values, beliefs, order, scale, limit, q, best, chunks):  # noqa: ANN001, ANN202
    rows = beliefs.shape[0]
    for c in nb.prange(chunks):
        _q_rows(index, counts, kk, queried, k, values, beliefs, order, scale, limit, q, best, c * rows // chunks,
                (c + 1) * rows // chunks)


def _z_order(beliefs: np.ndarray, scale: np.ndarray, limit: float) -> np.ndarray:
    """The rows in Z order of their stored queries (a Morton code of up to 64 bits, 10 a coordinate), so
    that consecutive rows lie near each other and their searches open the same nodes.

    Only the order of the work: no result depends on it. In the evaluation (10,000 rows a step, 3 x
    10^5 points) it and the action-after-action loop cut the look-up by a third.
    """
    n, d = beliefs.shape
    bits = min(10, 64 // d) if d else 0
    if n < 2 or bits == 0:
        return np.arange(n, dtype=np.intp)
    stored = np.clip(beliefs / scale, -limit, limit)
    lo, span = stored.min(0), np.ptp(stored, axis=0)
    cells = ((stored - lo) / np.where(span > 0, span, 1.0) * (2**bits - 1)).astype(np.uint64)
    code = np.zeros(n, np.uint64)
    for bit in range(bits):
        for c in range(d):
            code |= ((cells[:, c] >> np.uint64(bit)) & np.uint64(1)) << np.uint64(bit * d + c)
    return np.argsort(code, kind='stable').astype(np.intp)


@nb.njit(parallel=True, **_JIT)
def _neighbours_parallel(index, counts, kk, queried, k, beliefs, order, scale, limit, nn, take, chunks):  # noqa: ANN001, ANN202
    rows = beliefs.shape[0]
    for c in nb.prange(chunks):
        buf = np.empty(LEAF)
        for i in range(c * rows // chunks, (c + 1) * rows // chunks):
            n = order[i]
            _row(index, counts, kk, queried, k, beliefs[n], scale, limit, nn[n], take[n], buf)


_SPLIT_ACTIONS = 1 << 14  # belief points from which one belief's actions are searched on several threads


class Index:
    """Merged points grouped by action, each action's a k-d tree (:func:`tree`), laid out as the search reads it.

    ``arrays`` (what the kernels take): ``points``, the points leaf by leaf, each leaf one block (the
    coordinate ``c`` of the leaf's ``i``-th point at ``first * d + c * m + i``, ``m`` its size);
    ``order``, the point index at each position; ``nodes``, per node ``(left, right, first, last)``
    (children, -1 at a leaf; its points are positions ``first..last-1``); ``child_boxes``, per inner
    node its children's boxes side by side (lower corner, upper corner of the left, then of the
    right; zeros at a leaf); ``root_boxes``, action ``a``'s root box (lower, upper); ``roots``, the
    root of action ``a``'s tree (-1: no points). Against the earlier layout (separate per-node
    arrays left, right, first, last and both corners; the points coordinate by coordinate over all
    leaves): the same neighbours, the live step's look-up 50 against 55-58 us
    (``benchmarks/filter_step.py``), a batch about 5 % faster.

    Args:
        points: ``(n, d)`` scaled points, each action's contiguous (``starts``, as ``np.unique`` sorts).
        starts: ``(A + 1,)`` action ``a`` owns rows ``starts[a]..starts[a+1]-1``.
    """

    def __init__(self, points: np.ndarray, starts: np.ndarray) -> None:
        order, left, right, first, last, roots = tree(points, starts)
        stored = points[order]
        d = points.shape[1]
        lo = np.empty((len(left), d))
        hi = np.empty((len(left), d))
        for node in range(len(left) - 1, -1, -1):  # children come after their parent: fill bottom up
            if left[node] < 0:
                lo[node] = stored[first[node]:last[node]].min(0) if last[node] > first[node] else np.inf
                hi[node] = stored[first[node]:last[node]].max(0) if last[node] > first[node] else -np.inf
            else:
                lo[node] = np.minimum(lo[left[node]], lo[right[node]])
                hi[node] = np.maximum(hi[left[node]], hi[right[node]])
        blocks = np.empty(len(stored) * d)
        for node in np.flatnonzero(left < 0):
            blocks[first[node] * d:last[node] * d] = stored[first[node]:last[node]].T.reshape(-1)
        nodes = np.stack([left, right, first, last], axis=1).astype(np.intp)
        child_boxes = np.zeros((len(left), 4 * d))
        inner = left >= 0
        child_boxes[inner] = np.concatenate([lo[left[inner]], hi[left[inner]], lo[right[inner]], hi[right[inner]]],
                                            axis=1)
        has = roots >= 0
        root_boxes = np.zeros((len(roots), 2 * d))
        root_boxes[has] = np.concatenate([lo[roots[has]], hi[roots[has]]], axis=1)
        self.arrays = (blocks, order, nodes, child_boxes, root_boxes, roots)
        self.n = len(points)


def use_threads(n: int) -> int:
    """Spread this thread's compiled loops (a live look-up's actions: :func:`q_one`) over ``n`` threads (0: all of
    numba's, ``NUMBA_NUM_THREADS``; more than that: that many), from now on; returns how many. Numba's count is
    the calling thread's own; the results do not depend on it."""
    threads = config.NUMBA_NUM_THREADS if n <= 0 else min(int(n), config.NUMBA_NUM_THREADS)
    nb.set_num_threads(threads)
    return threads


def one_call(index: Index, queried: np.ndarray) -> bool:
    """Whether one belief's look-up is :func:`q_one` (its actions over the threads): from ``_SPLIT_ACTIONS`` points,
    and more than one action; a smaller one is :func:`q_values`' serial search."""
    return len(queried) > 1 and index.n >= _SPLIT_ACTIONS


def q_values(index: Index, counts: np.ndarray, kk: np.ndarray, queried: np.ndarray, k: int, values: np.ndarray,
             beliefs: np.ndarray, scale: np.ndarray, limit: float) -> tuple[np.ndarray, np.ndarray]:
    """``(N, len(queried))`` Q values, and per row the first position of the largest.

    Each Q is an action's multiplicity-weighted mean value over its k nearest points; ``counts`` and
    ``values`` are per merged point; ``kk[a]`` is how many transitions action ``a``'s mean is over
    (``-inf`` where 0). Beliefs are divided by ``scale`` and clipped to ``+-limit``; a NaN is the caller's to
    refuse (``planning._rows``).
    """
    q = np.empty((len(beliefs), len(queried)))
    best = np.empty(len(beliefs), np.intp)
    if len(beliefs) == 1 and one_call(index, queried):  # the live step's search, when not through q_one itself
        q[0], best[0] = q_one(index.arrays, counts, kk, queried, k, values, beliefs[0], scale, limit)
        return q, best
    args = (index.arrays, counts, kk, queried, k, values, beliefs, _z_order(beliefs, scale, limit), scale, limit,
            q, best)
    if len(beliefs) > 16:
        _q_parallel(*args, 2 * nb.get_num_threads())
    else:
        _q_serial(*args, 1)
    return q, best


def neighbours(index: Index, counts: np.ndarray, kk: np.ndarray, queried: np.ndarray, k: int,
               beliefs: np.ndarray, scale: np.ndarray, limit: float) -> tuple[np.ndarray, np.ndarray]:
    """``(N, len(queried), k)`` merged-point indices (``index.n`` where missing) and weights of :func:`q_values`."""
    nn = np.empty((len(beliefs), len(queried), k), np.intp)
    take = np.empty((len(beliefs), len(queried), k))
    _neighbours_parallel(index.arrays, counts, kk, queried, k, beliefs, _z_order(beliefs, scale, limit), scale, limit,
                         nn, take, 8 * nb.get_num_threads())
    return nn, take
