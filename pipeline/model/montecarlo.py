"""Seeded Monte-Carlo cascade shard kernel (MODEL.md §4; HC20 §2.2, Table 2).

A *shard* runs ``cascades`` independent cascades of ``levels`` (= ``N_max``) splits for one
``St_L`` and bins every value generated at every level ``N >= 1`` on the 2-D grid of
``log10 C`` by ``log10 S`` (:class:`pipeline.model.grid.BinGrid`). Counts are integers, so shards
combine exactly and in any order (:func:`combine_shards`).

Semantics
---------
* A cascade starts at ``(C, S) = (1, 1)`` at level 0. The split of a level-``N`` cell draws
  ``m_C ~ Beta(beta_C, beta_C)`` and ``m_S ~ Beta(beta_S, beta_S)`` independently with
  ``(beta_C, beta_S) = split_betas(St_L, N)`` (MODEL.md §3.4, parent-scale convention). The
  children get ``C 2 m_C`` and ``C 2 (1 - m_C)``; with probability ``Gamma`` the child with the
  larger C share also gets the larger S share, otherwise the smaller (§3.3). Gamma and the
  multiplier widths come from the shard's ``ModelParameters`` (``run_shard(..., params=...)``).
* Everything is done in ``log10``: a child's ``log10 C`` is its parent's plus ``log10(2 m)``.
* Binning uses the arithmetic of :meth:`BinGrid.index`, ``floor((x - log10_min) / width)``;
  values outside the grid are counted per level and per axis in ``underflow``/``overflow``
  (axis 0 = C, axis 1 = S; a value may be out on both axes) and are not put in the 2-D counts.
  They still propagate: only the binning is cropped, never the cascade.

**Decision (pruning, MODEL.md §4)**: levels ``N <= N_p`` are complete (``2^N`` values at level
``N``). Each split from level ``N_p`` on generates two children; both are binned, then exactly one
of them, chosen with probability 1/2 independently of the values, is followed. So a cascade bins
``2^N`` values at level ``N <= N_p`` and ``2^(N_p + 1)`` at every level ``N > N_p``, and the live
values stay ``2^N_p``. A random half chosen independently of the values is unbiased for one-point
statistics. ``prune_level >= levels`` means no pruning. (``N_max = 30, N_p = 10`` gives ~4.3e4
samples per cascade, ~1.1e13 for HC20's 256e6 cascades, MODEL.md's "about 1e13".)

Random numbers
--------------
Each cascade has its own xoshiro256** stream, seeded by splitmix64 from the four 64-bit words
``seed.generate_state(4, uint64)`` and the cascade's index in the shard. The result is therefore
bit-identical whatever the internal batch size, and depends only on the ``SeedSequence`` (the
sweep layer derives it from the spec seed and the shard key). Per split three 64-bit words are
drawn: word 1 gives the C multiplier (top 52 bits) and the pruning choice (lowest bit), word 2 the
S multiplier, word 3 the correlation choice (``word3 < round(Gamma 2^64)``).

Multipliers by quantile table
-----------------------------
``m`` and ``1 - m`` are drawn together: the smaller share is ``m_small = F^-1(u)`` with
``u = (k + 1/2) 2^-53`` uniform on ``(0, 1/2)`` (``k`` the top 52 bits of a word), the larger is
``1 - m_small``; which child gets which is immaterial (both are binned; the followed one is
chosen independently). For each beta a table holds ``log10(2 m_small)`` and
``log10(2 (1 - m_small))`` built from exact quantiles (``beta_quantile``). The table is organised
by octaves of ``u`` (``u`` in ``[2^-(q+1), 2^-q)``, read off the bit length of ``2k + 1``) with
``_SUB`` equal sub-intervals each, on which a quadratic in ``u`` through the exact values at the
start, middle and end is evaluated. The octaves reach down to the smallest ``u`` the generator
can produce (``2^-54``), so the extreme tail is tabulated, never extrapolated. In the deep
octaves ``ln m ~ ln(u)/beta``, and quadratic interpolation over an octave's sub-interval errs by
``~2/(125 _SUB^3 beta)`` in ``ln m``: measured at most 1e-8 decades (1e-6 of a 0.01-decade bin)
for beta from 2.8 to 1e6, and the two shares add up to 1 within ~1e-8.
Tests compare against scipy for ``beta`` from 2.8 to 1e6 and run Kolmogorov–Smirnov tests.

Memory
------
Each level accumulates into a ``uint8`` plane with a ``uint32`` carry plane (count =
``256 carry + low``; a wrapping ``uint8`` bin adds one carry). The small plane keeps the hot
working set of a deep level in cache (measured ~1.5x faster than one ``uint32`` plane at 2000 x
2000 bins); ``np.zeros`` maps pages lazily, so only the bins a level hits, and the carries of the
rare bins hit more than 255 times, become resident. Each level's bounding box of hit bins is
found by a scan after the run. The accumulators are flushed into ``uint64`` crop boxes at the
end (and before a carry could overflow, after ``2^40`` values in a level), so a
:class:`ShardResult` stores one box per level rather than dense planes.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from pipeline.model.grid import BinGrid
from pipeline.model.multipliers import beta_quantile, split_betas
from pipeline.model.parameters import DEFAULT_PARAMETERS, ModelParameters

__all__ = [
    "LevelCounts",
    "ShardResult",
    "combine_shards",
    "expected_samples_per_level",
    "run_shard",
]

# ---------------------------------------------------------------------------------------------
# Quantile tables of log10(2 m_small), log10(2 (1 - m_small))
# ---------------------------------------------------------------------------------------------

_SUB = 64  # equal sub-intervals (in u) per octave of u
_BITS = 53  # u = j 2^-54 with j = 2k + 1 odd, 1 <= j < 2^53: bit length of j is 1..53
# pos = r * _SCALE[lb] maps the mantissa r = j - 2^(lb-1) of j to [0, _SUB): exact powers of two
_SCALE = np.array([0.0] + [_SUB / 2.0 ** (lb - 1) for lb in range(1, _BITS + 1)])
MAX_LIVE_LEVEL = 24  # at most 2^24 live values per cascade (2 x 128 MB of float64)
MAX_LEVELS = 63  # deepest level the kernel supports (64-bit per-level bookkeeping)
_MAX_LIVE_LEVEL = MAX_LIVE_LEVEL
_FLUSH_LIMIT = 2**40  # values per level between flushes: carries stay < 2^32
_GROUP_LIVE_VALUES = 2**14  # live values of a group of cascades run level by level together


def _table_u() -> np.ndarray:
    """Node and mid-node positions ``u[lb, h] = 2^(lb - 55) (1 + h / (2 _SUB))`` [-].

    ``h = 2s`` is the start of sub-interval ``s`` of octave ``lb``, ``h = 2s + 1`` its middle.
    """
    lb = np.arange(_BITS + 1, dtype=np.float64)[:, None]
    h = np.arange(2 * _SUB + 1, dtype=np.float64)[None, :]
    u = np.ldexp(1.0 + h / (2 * _SUB), (lb - 55).astype(np.int64))
    u[0] = u[1]  # row 0 is never read (bit length >= 1); keep it finite
    return u


@functools.lru_cache(maxsize=512)
def _log10_share_table(beta: float) -> np.ndarray:
    """Quadratic-interpolation table ``(54, _SUB, 6)`` of the log10 shares for one ``beta``.

    For octave ``lb`` and sub-interval ``s`` at relative position ``t`` in [0, 1),
    ``log10(2 m_small) = c0 + t (c1 + t c2)`` with ``[c0, c1, c2] = table[lb, s, 0:3]``, and
    ``log10(2 (1 - m_small))`` likewise from ``table[lb, s, 3:6]``. The quadratic passes through
    the exact quantiles (``beta_quantile``, MODEL.md §3) at the start, middle and end of the
    sub-interval. Read-only; cached per beta.
    """
    if not (np.isfinite(beta) and beta > 0.0):
        raise ValueError(f"beta must be positive and finite, got {beta!r}")
    m = np.asarray(beta_quantile(_table_u(), beta), dtype=np.float64)
    m = np.minimum(m, 0.5)  # u <= 1/2 so m <= 1/2; guard against a last-ulp excursion
    small = np.log10(2.0 * m)
    # log1p keeps the larger share accurate when m is tiny
    large = np.log10(2.0) + np.log1p(-m) / np.log(10.0)
    table = np.empty((_BITS + 1, _SUB, 6), dtype=np.float64)
    for k, f in enumerate((small, large)):
        f0, fm, f1 = f[:, 0:-1:2], f[:, 1::2], f[:, 2::2]
        table[..., 3 * k] = f0
        table[..., 3 * k + 1] = 4.0 * fm - 3.0 * f0 - f1
        table[..., 3 * k + 2] = 2.0 * (f0 + f1) - 4.0 * fm
    if not np.all(np.isfinite(table)):
        raise ValueError(f"non-finite multiplier quantiles for beta={beta!r}")
    table.setflags(write=False)
    return table


def _level_tables(St_L: float, levels: int, params: ModelParameters) -> np.ndarray:
    """Per-parent-level tables ``(levels, 2, 54, _SUB, 6)``.

    ``[n, 0]`` is the C table and ``[n, 1]`` the S table of the split of a level-``n`` cell,
    with ``(beta_C, beta_S) = split_betas(St_L, n, params)`` (MODEL.md §3.4). The tables are
    cached per beta value, so whatever parameters produced a beta, its table is the same.
    """
    b_c, b_s = split_betas(St_L, np.arange(levels), params)
    b_c = np.broadcast_to(np.asarray(b_c, dtype=np.float64), (levels,))
    b_s = np.broadcast_to(np.asarray(b_s, dtype=np.float64), (levels,))
    tables = np.empty((levels, 2, _BITS + 1, _SUB, 6), dtype=np.float64)
    for k in range(levels):
        tables[k, 0] = _log10_share_table(float(b_c[k]))
        tables[k, 1] = _log10_share_table(float(b_s[k]))
    return tables


# ---------------------------------------------------------------------------------------------
# numba kernels
# ---------------------------------------------------------------------------------------------


@intrinsic
def _bit_length(typingctx, x):  # type: ignore[no-untyped-def]
    """Number of significant bits of a uint64 (``64 - ctlz(x)``), one LLVM instruction."""
    sig = types.int64(types.uint64)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        (val,) = args
        lz = builder.ctlz(val, ir.Constant(ir.IntType(1), 0))
        return builder.sub(ir.Constant(ir.IntType(64), 64), lz)

    return sig, codegen


_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_U1 = np.uint64(1)
_U5 = np.uint64(5)
_U9 = np.uint64(9)
_U12 = np.uint64(12)
_U17 = np.uint64(17)
_U27 = np.uint64(27)
_U30 = np.uint64(30)
_U31 = np.uint64(31)


def gamma_threshold(gamma: float) -> np.uint64:
    """``round(Gamma 2^64)`` as the uint64 a random word is compared with: ``P(w < thr) = Gamma``
    exactly for Gamma < 1 (MODEL.md §3.3). Gamma = 1 saturates at ``2^64 - 1``: the opposite
    assignment then has probability ``2^-64``, never met in practice."""
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must lie in [0, 1], got {gamma!r}")
    return np.uint64(min(int(gamma * 2.0**64), 2**64 - 1))


@njit(cache=True)
def _mix64(z):  # type: ignore[no-untyped-def]
    """splitmix64 finaliser (a bijection of uint64)."""
    z = (z ^ (z >> _U30)) * _MIX1
    z = (z ^ (z >> _U27)) * _MIX2
    return z ^ (z >> _U31)


@njit(cache=True)
def _rotl(x, k):  # type: ignore[no-untyped-def]
    return (x << np.uint64(k)) | (x >> np.uint64(64 - k))


@njit(cache=True)
def _seed_cascade(key, c):  # type: ignore[no-untyped-def]
    """xoshiro256** state of cascade ``c`` from the shard key (4 uint64 words)."""
    x = key[0] ^ _mix64(np.uint64(c) ^ key[1])
    x = x + _GOLDEN
    s0 = _mix64(x)
    x = x + _GOLDEN
    s1 = _mix64(x)
    x = x + _GOLDEN
    s2 = _mix64(x) ^ key[2]
    x = x + _GOLDEN
    s3 = _mix64(x) ^ key[3]
    return s0, s1, s2, s3


@njit(cache=True)
def _next(s0, s1, s2, s3):  # type: ignore[no-untyped-def]
    """One xoshiro256** output and the new state."""
    out = _rotl(s1 * _U5, 7) * _U9
    t = s1 << _U17
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = _rotl(s3, 45)
    return out, s0, s1, s2, s3


@njit(cache=True)
def _table_point(w):  # type: ignore[no-untyped-def]
    """Table row ``lb``, sub-interval ``s`` and weight ``t`` for the top 52 bits of word ``w``.

    ``u = (k + 1/2) 2^-53 = j 2^-54`` with ``j = 2k + 1``; the bit length ``lb`` of ``j`` is the
    octave of ``u`` and its lower bits give the position inside the octave (all exact).
    """
    j = ((w >> _U12) << _U1) | _U1
    lb = _bit_length(j)
    r = j - (_U1 << np.uint64(lb - 1))
    pos = np.float64(r) * _SCALE[lb]
    s = np.int64(pos)
    return lb, s, pos - s


@intrinsic
def _select(typingctx, cond, a, b):  # type: ignore[no-untyped-def]
    """``a if cond else b`` for floats as an LLVM ``select`` (branch-free: the choices made
    per split are random, so branches on them are mispredicted half of the time)."""
    sig = types.float64(types.boolean, types.float64, types.float64)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        c, x, y = args
        return builder.select(c, x, y)

    return sig, codegen


@njit(cache=True)
def _pair_children(w1, w3, gamma_thr, c_small, c_large, s_small, s_large):  # type: ignore[no-untyped-def]
    """Increments ``(dC_kept, dS_kept, dC_other, dS_other)`` in log10 of one split.

    MODEL.md §3.3: the larger-C child gets the larger S share with probability Gamma
    (``w3 < gamma_thr``); the "kept" child (the one followed from N_p on) is chosen by the
    lowest bit of ``w1``, independent of the 52 bits that gave the C share.
    """
    corr = w3 < gamma_thr
    s_of_large_c = _select(corr, s_large, s_small)
    s_of_small_c = _select(corr, s_small, s_large)
    keep_large = (w1 & _U1) != _U1 - _U1
    return (
        _select(keep_large, c_large, c_small),
        _select(keep_large, s_of_large_c, s_of_small_c),
        _select(keep_large, c_small, c_large),
        _select(keep_large, s_of_small_c, s_of_large_c),
    )


# Note on style: the hot loop below is written out by hand. Passing arrays to helper functions
# inside it costs reference-count updates per call (measured ~10x slower here, also with
# inline="always"), so helpers take and return scalars only.


@njit(cache=True)
def _run_cascades(  # type: ignore[no-untyped-def]
    key, c_begin, c_end, levels, n_p, tables, gamma_thr, lo, width, bins,
    live_x, live_y, acc, carry, n_gen, under, over, carry_box,
):  # fmt: skip
    """Run cascades ``c_begin .. c_end - 1`` of a shard, accumulating into ``acc`` etc.

    Counts are ``256 carry + acc`` (``acc`` uint8, ``carry`` uint32; see "Memory" above).

    Cascades run in groups of ``G = live_x.shape[0]``, level by level: level ``n`` of every
    cascade of the group, then level ``n + 1``, so that one level's tables and count plane stay
    in cache while they are used (measured ~1.3x faster than cascade by cascade at 2000 x 2000
    bins). Each cascade draws from its own stream in its own fixed order, so the grouping does
    not change any value. Complete levels expand a cascade's live values in place from the back
    (children of ``i`` at ``2i, 2i+1``); pruned levels replace each live value by its kept
    child. Binning: ``t = (x - lo) / width``, bin ``floor(t)`` if ``0 <= t < bins``
    (``BinGrid.index``), else under/overflow on that axis.
    """
    fbins = np.float64(bins)
    group = live_x.shape[0]
    state = np.empty((group, 4), dtype=np.uint64)
    for g0 in range(c_begin, c_end, group):
        gn = min(group, c_end - g0)
        for g in range(gn):
            s0, s1, s2, s3 = _seed_cascade(key, g0 + g)
            state[g, 0] = s0
            state[g, 1] = s1
            state[g, 2] = s2
            state[g, 3] = s3
            live_x[g, 0] = 0.0
            live_y[g, 0] = 0.0
        n_live = 1
        for n in range(levels):
            complete = n < n_p
            tc = tables[n, 0]
            ts = tables[n, 1]
            plane = acc[n]
            cplane = carry[n]
            ng = 0
            uc = 0
            us = 0
            oc = 0
            os_ = 0
            for g in range(gn):
                lx = live_x[g]
                ly = live_y[g]
                s0 = state[g, 0]
                s1 = state[g, 1]
                s2 = state[g, 2]
                s3 = state[g, 3]
                for ii in range(n_live):
                    i = n_live - 1 - ii if complete else ii
                    x = lx[i]
                    y = ly[i]
                    w1, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
                    w2, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
                    w3, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
                    lb, s, t = _table_point(w1)
                    c_small = tc[lb, s, 0] + t * (tc[lb, s, 1] + t * tc[lb, s, 2])
                    c_large = tc[lb, s, 3] + t * (tc[lb, s, 4] + t * tc[lb, s, 5])
                    lb, s, t = _table_point(w2)
                    s_small = ts[lb, s, 0] + t * (ts[lb, s, 1] + t * ts[lb, s, 2])
                    s_large = ts[lb, s, 3] + t * (ts[lb, s, 4] + t * ts[lb, s, 5])
                    dxa, dya, dxb, dyb = _pair_children(
                        w1, w3, gamma_thr, c_small, c_large, s_small, s_large
                    )
                    xa = x + dxa
                    ya = y + dya
                    xb = x + dxb
                    yb = y + dyb
                    ng += 2
                    for child in range(2):
                        if child == 0:
                            ti = (xa - lo) / width
                            tj = (ya - lo) / width
                        else:
                            ti = (xb - lo) / width
                            tj = (yb - lo) / width
                        inside = True
                        if ti < 0.0:
                            uc += 1
                            inside = False
                        elif ti >= fbins:
                            oc += 1
                            inside = False
                        if tj < 0.0:
                            us += 1
                            inside = False
                        elif tj >= fbins:
                            os_ += 1
                            inside = False
                        if inside:
                            bi = np.int64(ti)
                            bj = np.int64(tj)
                            v = plane[bi, bj]
                            if v == 255:  # carry into the (rarely touched) uint32 plane
                                plane[bi, bj] = 0
                                cplane[bi, bj] += np.uint32(1)
                                # bounding box of carries (a bin may then read 0 in ``plane``)
                                carry_box[n, 0] = min(carry_box[n, 0], bi)
                                carry_box[n, 1] = max(carry_box[n, 1], bi)
                                carry_box[n, 2] = min(carry_box[n, 2], bj)
                                carry_box[n, 3] = max(carry_box[n, 3], bj)
                            else:
                                plane[bi, bj] = v + np.uint8(1)
                    if complete:
                        lx[2 * i] = xa
                        ly[2 * i] = ya
                        lx[2 * i + 1] = xb
                        ly[2 * i + 1] = yb
                    else:
                        lx[i] = xa
                        ly[i] = ya
                state[g, 0] = s0
                state[g, 1] = s1
                state[g, 2] = s2
                state[g, 3] = s3
            if complete:
                n_live *= 2
            n_gen[n] += ng
            under[n, 0] += uc
            under[n, 1] += us
            over[n, 0] += oc
            over[n, 1] += os_


@njit(cache=True)
def _occupied_box(plane):  # type: ignore[no-untyped-def]
    """``(r0, r1, c0, c1)`` inclusive bounding box of the non-zero bins of ``plane``.

    ``r1 = -1`` when the plane is empty. Scanning after the run is cheaper than tracking the box
    per sample in the kernel (measured ~10%); reading never-written pages costs no memory.
    """
    rows, cols = plane.shape
    r0 = rows
    r1 = -1
    c0 = cols
    c1 = -1
    for i in range(rows):
        first = -1
        last = -1
        for j in range(cols):
            if plane[i, j] != 0:
                first = j
                break
        if first < 0:
            continue
        for j in range(cols - 1, first - 1, -1):
            if plane[i, j] != 0:
                last = j
                break
        r0 = min(r0, i)
        r1 = i
        c0 = min(c0, first)
        c1 = max(c1, last)
    return r0, r1, c0, c1


@njit(cache=True)
def _draw_split_increments(key, n, tables, gamma_thr):  # type: ignore[no-untyped-def]
    """``n`` splits by the kernel's steps (test helper): ``(n, 4)`` log10 increments.

    Columns: dC_kept, dS_kept, dC_other, dS_other, for the parent level 0 of ``tables``.
    Split ``k`` is the first split of the stream of cascade index ``k``.
    """
    out = np.empty((n, 4), dtype=np.float64)
    tc = tables[0, 0]
    ts = tables[0, 1]
    for k in range(n):
        s0, s1, s2, s3 = _seed_cascade(key, k)
        w1, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
        w2, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
        w3, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
        lb, s, t = _table_point(w1)
        c_small = tc[lb, s, 0] + t * (tc[lb, s, 1] + t * tc[lb, s, 2])
        c_large = tc[lb, s, 3] + t * (tc[lb, s, 4] + t * tc[lb, s, 5])
        lb, s, t = _table_point(w2)
        s_small = ts[lb, s, 0] + t * (ts[lb, s, 1] + t * ts[lb, s, 2])
        s_large = ts[lb, s, 3] + t * (ts[lb, s, 4] + t * ts[lb, s, 5])
        a, b, c, d = _pair_children(w1, w3, gamma_thr, c_small, c_large, s_small, s_large)
        out[k, 0] = a
        out[k, 1] = b
        out[k, 2] = c
        out[k, 3] = d
    return out


@njit(cache=True)
def _lookup_words(table, words):  # type: ignore[no-untyped-def]
    """Table sampler applied to given uint64 words (test helper): ``(n, 2)`` small/large."""
    out = np.empty((words.size, 2), dtype=np.float64)
    for k in range(words.size):
        lb, s, t = _table_point(words[k])
        out[k, 0] = table[lb, s, 0] + t * (table[lb, s, 1] + t * table[lb, s, 2])
        out[k, 1] = table[lb, s, 3] + t * (table[lb, s, 4] + t * table[lb, s, 5])
    return out


def _uniform_of_words(words: np.ndarray) -> np.ndarray:
    """The uniform ``u = (k + 1/2) 2^-53`` in (0, 1/2) that the kernel reads from each word."""
    k = (np.asarray(words, dtype=np.uint64) >> np.uint64(12)).astype(np.float64)
    return (k + 0.5) * 2.0**-53


def _sample_log10_shares(beta: float, words: np.ndarray) -> np.ndarray:
    """``(n, 2)`` of ``log10(2 m_small), log10(2 (1 - m_small))`` the kernel draws from words."""
    table = _log10_share_table(float(beta))
    return _lookup_words(table, np.ascontiguousarray(words, dtype=np.uint64))


def _draw_splits(
    St_L: float,
    N: int,
    n: int,
    seed: np.random.SeedSequence,
    params: ModelParameters = DEFAULT_PARAMETERS,
) -> np.ndarray:
    """``n`` independent splits of a level-``N`` cell through the kernel's code path.

    Returns ``(n, 4)`` log10 increments (``log10(2 m)``): C and S of the followed child, then
    C and S of the other child (test helper for the Gamma rule and the multiplier law).
    """
    b_c, b_s = split_betas(St_L, N, params)
    tables = np.empty((1, 2, _BITS + 1, _SUB, 6), dtype=np.float64)
    tables[0, 0] = _log10_share_table(float(b_c))
    tables[0, 1] = _log10_share_table(float(b_s))
    key = seed.generate_state(4, dtype=np.uint64)
    return _draw_split_increments(key, int(n), tables, gamma_threshold(params.gamma))


# ---------------------------------------------------------------------------------------------
# Results
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class LevelCounts:
    """Counts of one level in a crop box of the full ``(bins, bins)`` grid (MODEL.md §4).

    ``counts[a, b]`` is the number of values in bin ``(row0 + a, col0 + b)`` of
    ``(log10 C, log10 S)``; the box may be ``(0, 0)`` when nothing fell inside the grid.
    """

    row0: int
    col0: int
    counts: np.ndarray  # uint64 (n_rows, n_cols)

    @property
    def total(self) -> int:
        """Number of values counted in the box [-]."""
        return int(self.counts.sum(dtype=np.uint64))


def _empty_level() -> LevelCounts:
    return LevelCounts(0, 0, np.zeros((0, 0), dtype=np.uint64))


@dataclass(frozen=True, eq=False)
class ShardResult:
    """Binned counts of one shard (``cascades`` cascades at one ``St_L``), MODEL.md §4.

    ``level_counts[N - 1]`` holds level ``N`` (``N = 1 .. levels``); ``n_samples[N - 1]`` is the
    number of values generated at level ``N`` (in or out of the grid); ``underflow``/``overflow``
    ``[N - 1, axis]`` count values below/above the grid on axis 0 (log10 C) and 1 (log10 S).
    ``counts / n_samples`` estimates ``P(C, S, l_N)`` per bin. (``eq=False``: holds arrays.)
    """

    St_L: float
    levels: int
    prune_level: int
    cascades: int
    grid: BinGrid
    level_counts: tuple[LevelCounts, ...]
    n_samples: np.ndarray  # uint64 (levels,)
    underflow: np.ndarray  # uint64 (levels, 2)
    overflow: np.ndarray  # uint64 (levels, 2)

    def _level(self, N: int) -> LevelCounts:
        if not 1 <= N <= self.levels:
            raise ValueError(f"level N must be in 1..{self.levels}, got {N}")
        return self.level_counts[N - 1]

    def dense(self, N: int) -> np.ndarray:
        """Counts of level ``N`` on the full ``(bins, bins)`` grid, uint64."""
        out = np.zeros((self.grid.bins, self.grid.bins), dtype=np.uint64)
        self.add_into(N, out)
        return out

    def add_into(self, N: int, out: np.ndarray) -> None:
        """Add the counts of level ``N`` into ``out`` (uint64 ``(bins, bins)``) in place."""
        if out.shape != (self.grid.bins, self.grid.bins) or out.dtype != np.uint64:
            raise ValueError(
                f"out must be uint64 of shape {(self.grid.bins,) * 2}, got {out.dtype} {out.shape}"
            )
        lc = self._level(N)
        r, c = lc.counts.shape
        out[lc.row0 : lc.row0 + r, lc.col0 : lc.col0 + c] += lc.counts

    @property
    def nbytes(self) -> int:
        """Bytes held by the arrays of this result."""
        return int(
            sum(lc.counts.nbytes for lc in self.level_counts)
            + self.n_samples.nbytes
            + self.underflow.nbytes
            + self.overflow.nbytes
        )


# ---------------------------------------------------------------------------------------------
# Public functions
# ---------------------------------------------------------------------------------------------


def expected_samples_per_level(levels: int, prune_level: int, cascades: int) -> np.ndarray:
    """Values binned at each level ``N = 1 .. levels``: ``cascades 2^min(N, N_p + 1)``, uint64.

    MODEL.md §4 with this module's pruning decision (complete levels up to ``N_p``, then
    ``2^(N_p + 1)`` values per level).
    """
    _check_sizes(levels, prune_level, cascades)
    N = np.arange(1, levels + 1)
    per_cascade = np.left_shift(np.uint64(1), np.minimum(N, prune_level + 1).astype(np.uint64))
    return per_cascade * np.uint64(cascades)


def _check_sizes(levels: int, prune_level: int, cascades: int) -> None:
    for name, v, least in (("levels", levels, 1), ("prune_level", prune_level, 0),
                           ("cascades", cascades, 0)):  # fmt: skip
        if int(v) != v or v < least:
            raise ValueError(f"{name} must be an integer >= {least}, got {v!r}")
    if levels > MAX_LEVELS:
        raise ValueError(f"levels must be <= {MAX_LEVELS}, got {levels}")


def _grow_box(
    old: tuple[int, int, np.ndarray] | None, r0: int, r1: int, c0: int, c1: int
) -> tuple[int, int, np.ndarray]:
    """A uint64 box covering ``old`` and rows ``r0..r1``, columns ``c0..c1`` (inclusive)."""
    if old is not None:
        orow, ocol, oc = old
        if orow <= r0 and ocol <= c0 and orow + oc.shape[0] > r1 and ocol + oc.shape[1] > c1:
            return old
        nr0, nc0 = min(orow, r0), min(ocol, c0)
        nr1, nc1 = max(orow + oc.shape[0] - 1, r1), max(ocol + oc.shape[1] - 1, c1)
        box = np.zeros((nr1 - nr0 + 1, nc1 - nc0 + 1), dtype=np.uint64)
        box[orow - nr0 : orow - nr0 + oc.shape[0], ocol - nc0 : ocol - nc0 + oc.shape[1]] = oc
        return nr0, nc0, box
    return r0, c0, np.zeros((r1 - r0 + 1, c1 - c0 + 1), dtype=np.uint64)


def run_shard(
    St_L: float,
    levels: int,
    prune_level: int,
    cascades: int,
    grid: BinGrid,
    seed: np.random.SeedSequence,
    *,
    params: ModelParameters = DEFAULT_PARAMETERS,
    _batch_cascades: int | None = None,
    _flush_values: int | None = None,
) -> ShardResult:
    """Run one seeded Monte-Carlo shard of ``cascades`` cascades (MODEL.md §4, HC20 §2.2).

    Parameters: ``St_L`` large-eddy Stokes number [-]; ``levels`` = ``N_max``; ``prune_level`` =
    ``N_p`` (``>= levels``: no pruning); ``grid`` the log10 C by log10 S bins [decades];
    ``seed`` the shard's ``SeedSequence`` (the sweep layer uses
    ``SeedSequence(spec_seed, spawn_key=(st_index, shard_index))``); ``params`` the model
    parameters (Gamma and the multiplier widths and scales, MODEL.md §3).
    ``_batch_cascades`` (internal) sets how many cascades one kernel call runs; it never changes
    the result; ``_flush_values`` (internal, for tests) is the most values a level may receive
    between two flushes of its accumulator into the uint64 box (default ``2^40``, which keeps
    every uint32 carry below ``2^32``). The kernel runs single-threaded (Dask parallelises
    across shards).
    """
    _check_sizes(levels, prune_level, cascades)
    if not (np.isfinite(St_L) and St_L > 0.0):
        raise ValueError(f"St_L must be positive and finite, got {St_L!r}")
    if not isinstance(seed, np.random.SeedSequence):
        raise TypeError(f"seed must be a numpy SeedSequence, got {type(seed).__name__}")
    if not isinstance(grid, BinGrid):
        raise TypeError(f"grid must be a BinGrid, got {type(grid).__name__}")
    if not isinstance(params, ModelParameters):
        raise TypeError(f"params must be ModelParameters, got {type(params).__name__}")
    live_level = min(prune_level, levels)
    if live_level > _MAX_LIVE_LEVEL:
        raise ValueError(
            f"min(prune_level, levels) = {live_level} needs 2^{live_level} live values per "
            f"cascade; at most 2^{_MAX_LIVE_LEVEL} are supported"
        )
    per_cascade = expected_samples_per_level(levels, prune_level, 1).astype(np.int64)
    flush_limit = _FLUSH_LIMIT if _flush_values is None else int(_flush_values)
    # a batch must never add more values to a level than may go in between two flushes
    max_batch = flush_limit // int(per_cascade.max())
    if max_batch < 1:
        raise ValueError(f"_flush_values={flush_limit} is below one cascade's level size")
    if _batch_cascades is None:
        batch = max(1, min(max_batch, 2**30 // int(per_cascade.sum())))
    else:
        batch = int(_batch_cascades)
        if batch < 1 or batch > max_batch:
            raise ValueError(f"_batch_cascades must be in 1..{max_batch}, got {batch}")

    bins = grid.bins
    tables = _level_tables(float(St_L), levels, params)
    gamma_thr = gamma_threshold(params.gamma)
    key = seed.generate_state(4, dtype=np.uint64)
    # cascades advance level by level in groups of ~2^14 live values (see _run_cascades)
    group = max(1, min(batch, _GROUP_LIVE_VALUES >> live_level))
    live_x = np.zeros((group, 1 << live_level), dtype=np.float64)
    live_y = np.zeros((group, 1 << live_level), dtype=np.float64)
    # np.zeros maps zero pages lazily: only the bins a level actually hits become resident
    acc = np.zeros((levels, bins, bins), dtype=np.uint8)
    carry = np.zeros((levels, bins, bins), dtype=np.uint32)
    n_gen = np.zeros(levels, dtype=np.int64)
    under = np.zeros((levels, 2), dtype=np.int64)
    over = np.zeros((levels, 2), dtype=np.int64)
    carry_box = np.empty((levels, 4), dtype=np.int64)
    carry_box[:, 0::2] = bins
    carry_box[:, 1::2] = -1
    added = np.zeros(levels, dtype=np.int64)  # values put in each level since its last flush
    boxes: list[tuple[int, int, np.ndarray] | None] = [None] * levels

    def flush(lev: int, final: bool = False) -> None:
        r0, r1, c0, c1 = (int(v) for v in _occupied_box(acc[lev]))
        q0, q1, p0, p1 = (int(v) for v in carry_box[lev])
        r0, r1, c0, c1 = min(r0, q0), max(r1, q1), min(c0, p0), max(c1, p1)
        if r1 >= 0:
            boxes[lev] = _grow_box(boxes[lev], r0, r1, c0, c1)
            orow, ocol, box = boxes[lev]  # type: ignore[misc]
            # in row chunks, so that no temporary of the box's full size is needed
            for a in range(r0, r1 + 1, 256):
                z = min(a + 256, r1 + 1)
                low = acc[lev, a:z, c0 : c1 + 1]
                high = carry[lev, a:z, c0 : c1 + 1]
                dst = box[a - orow : z - orow, c0 - ocol : c1 + 1 - ocol]
                dst += low
                dst += high.astype(np.uint64) << np.uint64(8)
                if not final:  # (zeroing would make every page of the box resident)
                    low[...] = 0
                    high[...] = 0
        carry_box[lev, 0::2] = bins
        carry_box[lev, 1::2] = -1
        added[lev] = 0

    for b0 in range(0, cascades, batch):
        b1 = min(cascades, b0 + batch)
        incoming = (b1 - b0) * per_cascade
        for lev in np.flatnonzero(added + incoming > flush_limit):
            flush(int(lev))
        _run_cascades(
            key, b0, b1, levels, prune_level, tables, gamma_thr,
            float(grid.log10_min), float(grid.width), bins,
            live_x, live_y, acc, carry, n_gen, under, over, carry_box,
        )  # fmt: skip
        added += incoming
    level_counts = []
    for lev in range(levels):
        flush(lev, final=True)
        b = boxes[lev]
        level_counts.append(_empty_level() if b is None else LevelCounts(b[0], b[1], b[2]))
        boxes[lev] = None
    return ShardResult(
        St_L=float(St_L),
        levels=int(levels),
        prune_level=int(prune_level),
        cascades=int(cascades),
        grid=grid,
        level_counts=tuple(level_counts),
        n_samples=n_gen.astype(np.uint64),
        underflow=under.astype(np.uint64),
        overflow=over.astype(np.uint64),
    )


def combine_shards(results: Sequence[ShardResult]) -> ShardResult:
    """Exact integer sum of shards of one ``St_L``, ``levels``, ``prune_level`` and grid."""
    if len(results) == 0:
        raise ValueError("combine_shards needs at least one result")
    first = results[0]
    for k, r in enumerate(results):
        for name in ("St_L", "levels", "prune_level", "grid"):
            if getattr(r, name) != getattr(first, name):
                raise ValueError(
                    f"shard {k} has {name}={getattr(r, name)!r}, shard 0 has "
                    f"{getattr(first, name)!r}"
                )
    level_counts = []
    for lev in range(first.levels):
        parts = [r.level_counts[lev] for r in results if r.level_counts[lev].counts.size]
        if not parts:
            level_counts.append(_empty_level())
            continue
        r0 = min(p.row0 for p in parts)
        c0 = min(p.col0 for p in parts)
        r1 = max(p.row0 + p.counts.shape[0] for p in parts)
        c1 = max(p.col0 + p.counts.shape[1] for p in parts)
        box = np.zeros((r1 - r0, c1 - c0), dtype=np.uint64)
        for p in parts:
            nr, nc = p.counts.shape
            box[p.row0 - r0 : p.row0 - r0 + nr, p.col0 - c0 : p.col0 - c0 + nc] += p.counts
        level_counts.append(LevelCounts(r0, c0, box))
    return ShardResult(
        St_L=first.St_L,
        levels=first.levels,
        prune_level=first.prune_level,
        cascades=int(sum(r.cascades for r in results)),
        grid=first.grid,
        level_counts=tuple(level_counts),
        n_samples=np.sum([r.n_samples for r in results], axis=0, dtype=np.uint64),
        underflow=np.sum([r.underflow for r in results], axis=0, dtype=np.uint64),
        overflow=np.sum([r.overflow for r in results], axis=0, dtype=np.uint64),
    )


# ---------------------------------------------------------------------------------------------
# Plain-numpy reference (benchmarks and distribution tests)
# ---------------------------------------------------------------------------------------------


def _reference_shard_numpy(
    St_L: float,
    levels: int,
    prune_level: int,
    cascades: int,
    grid: BinGrid,
    rng: np.random.Generator,
    *,
    batch_values: int = 2**21,
    params: ModelParameters = DEFAULT_PARAMETERS,
) -> ShardResult:
    """Same model and pruning as :func:`run_shard`, written in plain numpy (not bit-identical).

    ``rng.beta`` multipliers, the Gamma rule by ``rng.random() < params.gamma``, binning by
    ``BinGrid.index`` and ``np.bincount`` on flat bin indices. An independent implementation to
    check the kernel against, and the baseline of ``benchmarks/cascade_mc.py``.
    """
    _check_sizes(levels, prune_level, cascades)
    bins = grid.bins
    b_c, b_s = split_betas(St_L, np.arange(levels), params)
    b_c = np.broadcast_to(b_c, (levels,))
    b_s = np.broadcast_to(b_s, (levels,))
    per_cascade = expected_samples_per_level(levels, prune_level, 1)
    batch = max(1, batch_values // int(per_cascade.max()))
    flat_acc = [np.zeros(bins * bins, dtype=np.uint64) for _ in range(levels)]
    n_gen = np.zeros(levels, dtype=np.uint64)
    under = np.zeros((levels, 2), dtype=np.uint64)
    over = np.zeros((levels, 2), dtype=np.uint64)
    log2 = np.log10(2.0)
    for b0 in range(0, cascades, batch):
        nb = min(cascades, b0 + batch) - b0
        x = np.zeros(nb)
        y = np.zeros(nb)
        for n in range(levels):
            size = x.size
            m_c = rng.beta(b_c[n], b_c[n], size)
            m_s = rng.beta(b_s[n], b_s[n], size)
            corr = rng.random(size) < params.gamma
            # child 1 gets the C share m_c; it has the larger C share when m_c > 1/2
            m_s_big = np.maximum(m_s, 1.0 - m_s)
            s1 = np.where((m_c > 0.5) == corr, m_s_big, 1.0 - m_s_big)
            x1 = x + log2 + np.log10(m_c)
            x2 = x + log2 + np.log10(1.0 - m_c)
            y1 = y + log2 + np.log10(s1)
            y2 = y + log2 + np.log10(1.0 - s1)
            xs = np.concatenate([x1, x2])
            ys = np.concatenate([y1, y2])
            i = grid.index(xs)
            j = grid.index(ys)
            n_gen[n] += np.uint64(xs.size)
            under[n, 0] += np.uint64(np.count_nonzero(i < 0))
            under[n, 1] += np.uint64(np.count_nonzero(j < 0))
            over[n, 0] += np.uint64(np.count_nonzero(i >= bins))
            over[n, 1] += np.uint64(np.count_nonzero(j >= bins))
            ok = (i >= 0) & (i < bins) & (j >= 0) & (j < bins)
            flat = i[ok] * bins + j[ok]
            if flat.size:
                f0 = int(flat.min())  # bincount over the occupied span only
                bc = np.bincount(flat - f0)
                flat_acc[n][f0 : f0 + bc.size] += bc.astype(np.uint64)
            if n < prune_level:
                x, y = xs, ys
            else:
                keep = rng.random(size) < 0.5
                x = np.where(keep, x1, x2)
                y = np.where(keep, y1, y2)
    level_counts = tuple(LevelCounts(0, 0, a.reshape(bins, bins)) for a in flat_acc)
    return ShardResult(
        St_L=float(St_L), levels=int(levels), prune_level=int(prune_level),
        cascades=int(cascades), grid=grid, level_counts=level_counts,
        n_samples=n_gen, underflow=under, overflow=over,
    )  # fmt: skip
