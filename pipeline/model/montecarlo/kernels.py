"""numba kernels of the Monte-Carlo shard: random streams, table lookup, the hot loop.

Semantics, random numbers and memory layout: see :mod:`pipeline.model.montecarlo`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic as _numba_intrinsic

from pipeline.model.montecarlo.tables import _SCALE

# numba passes an intrinsic's ``typingctx`` itself, so its call sites have one argument fewer than
# its definition; typed as Any so a type checker does not count them.
intrinsic: Any = _numba_intrinsic
# the shard key: uint64 words (typed loosely, as the sampler builds it from a uint32 or uint64 seed)
U64Array = npt.NDArray[np.unsignedinteger[Any]]


@intrinsic
def _bit_length(typingctx: Any, x: Any) -> tuple[Any, Any]:
    """Number of significant bits of a uint64 (``64 - ctlz(x)``), one LLVM instruction."""
    sig = types.int64(types.uint64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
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
    exactly for Gamma < 1 (docs/model.md#anticorrelation). Gamma = 1 saturates at ``2^64 - 1``: the
    opposite
    assignment then has probability ``2^-64``, never met in practice."""
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must lie in [0, 1], got {gamma!r}")
    return np.uint64(min(int(gamma * 2.0**64), 2**64 - 1))


@njit(cache=True)
def _mix64(z: np.uint64) -> np.uint64:
    """splitmix64 finaliser (a bijection of uint64)."""
    z = (z ^ (z >> _U30)) * _MIX1
    z = (z ^ (z >> _U27)) * _MIX2
    return z ^ (z >> _U31)


@njit(cache=True)
def _rotl(x: np.uint64, k: int) -> np.uint64:
    return (x << np.uint64(k)) | (x >> np.uint64(64 - k))


@njit(cache=True)
def _seed_cascade(key: U64Array, c: int) -> tuple[np.uint64, np.uint64, np.uint64, np.uint64]:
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
def _next(
    s0: np.uint64, s1: np.uint64, s2: np.uint64, s3: np.uint64
) -> tuple[np.uint64, np.uint64, np.uint64, np.uint64, np.uint64]:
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
def _table_point(w: np.uint64) -> tuple[int, np.int64, np.float64]:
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
def _select(typingctx: Any, cond: Any, a: Any, b: Any) -> tuple[Any, Any]:
    """``a if cond else b`` for floats as an LLVM ``select`` (branch-free: the choices made
    per split are random, so branches on them are mispredicted half of the time)."""
    sig = types.float64(types.boolean, types.float64, types.float64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        c, x, y = args
        return builder.select(c, x, y)

    return sig, codegen


@njit(cache=True)
def _pair_children(
    w1: np.uint64, w3: np.uint64, gamma_thr: np.uint64,
    c_small: float, c_large: float, s_small: float, s_large: float,
) -> tuple[float, float, float, float]:  # fmt: skip
    """Increments ``(dC_kept, dS_kept, dC_other, dS_other)`` in log10 of one split.

    docs/model.md#anticorrelation: the larger-C child gets the larger S share with probability Gamma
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


@intrinsic
def _prefetch_write(typingctx: Any, arr: Any, index: Any) -> tuple[Any, Any]:
    """Ask the CPU to bring ``arr[index]`` (C-contiguous 1-D) into cache for writing
    (``llvm.prefetch``; a hint only, it never changes a value)."""
    sig = types.void(arr, index)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        i8p = ir.IntType(8).as_pointer()
        ptr = builder.bitcast(builder.gep(ary.data, [args[1]]), i8p)
        i32 = ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.prefetch.p0i8")
        # rw = 1 (write), locality = 3 (keep in all cache levels), cache type = 1 (data)
        builder.call(fn, [ptr, ir.Constant(i32, 1), ir.Constant(i32, 3), ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return sig, codegen


_BLOCK = 128  # splits drawn, then binned, together (see _run_cascades)


@njit(cache=True)
def _run_cascades(
    key: U64Array, c_begin: int, c_end: int, levels: int, n_p: int,
    tables: npt.NDArray[np.float64], gamma_thr: np.uint64, lo: float, width: float, bins: int,
    live_x: npt.NDArray[np.float64], live_y: npt.NDArray[np.float64],
    acc: npt.NDArray[np.uint8], carry: npt.NDArray[np.uint32],
    n_gen: npt.NDArray[np.int64], under: npt.NDArray[np.int64], over: npt.NDArray[np.int64],
    off: npt.NDArray[np.int64], carry_box: npt.NDArray[np.int64],
) -> None:  # fmt: skip
    """Run cascades ``c_begin .. c_end - 1`` of a shard, accumulating into ``acc`` etc.

    Counts are ``256 carry + acc`` (``acc`` uint8, ``carry`` uint32; see "Memory" above).

    Cascades run in groups of ``G = live_x.shape[0]``, level by level: level ``n`` of every
    cascade of the group, then level ``n + 1``, so that one level's tables and count plane stay
    in cache while they are used (measured ~1.3x faster than cascade by cascade at 2000 x 2000
    bins). Each cascade draws from its own stream in its own fixed order, so the grouping does
    not change any value. Complete levels expand a cascade's live values in place from the back
    (children of ``i`` at ``2i, 2i+1``); pruned levels replace each live value by its kept
    child. Binning: ``t = (x - lo) / width``, bin ``floor(t)`` if ``0 <= t < bins``
    (``BinGrid.index``), else under/overflow on that axis; ``off`` counts values off the grid on
    either axis (a value can be off on both), so ``sum(counts) + off == n_gen`` per level.

    Within a cascade, blocks of ``_BLOCK`` live values go through three short loops: draw the
    random words (the stream's serial chain alone), compute the children, then find their bins
    (prefetching each bin's cache line) and only then increment the counts. Short loops without
    dependencies between iterations let the CPU overlap the count plane's cache misses, which
    dominated the one-loop version (measured 1.4-1.5x faster at 2000 x 2000 bins, St_L 0.04).
    Words, children and increments keep their order, so every value and count is unchanged.
    """
    fbins = np.float64(bins)
    group = live_x.shape[0]
    state = np.empty((group, 4), dtype=np.uint64)
    words = np.empty(3 * _BLOCK, dtype=np.uint64)  # w1, w2, w3 of each split of a block
    kid_x = np.empty(2 * _BLOCK, dtype=np.float64)  # children a, b of each split
    kid_y = np.empty(2 * _BLOCK, dtype=np.float64)
    flat = np.empty(2 * _BLOCK, dtype=np.int64)  # flat bin index of each child on the grid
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
            pflat = acc[n].reshape(bins * bins)
            cflat = carry[n].reshape(bins * bins)
            ng = 0
            uc = 0
            us = 0
            oc = 0
            os_ = 0
            og = 0
            for g in range(gn):
                lx = live_x[g]
                ly = live_y[g]
                s0 = state[g, 0]
                s1 = state[g, 1]
                s2 = state[g, 2]
                s3 = state[g, 3]
                for b0 in range(0, n_live, _BLOCK):
                    bn = min(_BLOCK, n_live - b0)
                    # 1. the block's random words (the stream's serial chain, in order)
                    for q in range(bn):
                        w, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
                        words[3 * q] = w
                        w, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
                        words[3 * q + 1] = w
                        w, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
                        words[3 * q + 2] = w
                    # 2. the children of the block's live values
                    for q in range(bn):
                        ii = b0 + q
                        i = n_live - 1 - ii if complete else ii
                        x = lx[i]
                        y = ly[i]
                        w1 = words[3 * q]
                        w2 = words[3 * q + 1]
                        w3 = words[3 * q + 2]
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
                        kid_x[2 * q] = xa
                        kid_y[2 * q] = ya
                        kid_x[2 * q + 1] = xb
                        kid_y[2 * q + 1] = yb
                        if complete:
                            lx[2 * i] = xa
                            ly[2 * i] = ya
                            lx[2 * i + 1] = xb
                            ly[2 * i + 1] = yb
                        else:
                            lx[i] = xa
                            ly[i] = ya
                    # 3. the children's bins (prefetched), then the counts, in the same order
                    ng += 2 * bn
                    nk = 0
                    for q in range(2 * bn):
                        ti = (kid_x[q] - lo) / width
                        tj = (kid_y[q] - lo) / width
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
                            f = np.int64(ti) * bins + np.int64(tj)
                            _prefetch_write(pflat, f)
                            flat[nk] = f
                            nk += 1
                        else:
                            og += 1
                    for q in range(nk):
                        f = flat[q]
                        v = pflat[f]
                        if v == 255:  # carry into the (rarely touched) uint32 plane
                            pflat[f] = 0
                            cflat[f] += np.uint32(1)
                            bi = f // bins
                            bj = f - bi * bins
                            carry_box[n, 0] = min(carry_box[n, 0], bi)
                            carry_box[n, 1] = max(carry_box[n, 1], bi)
                            carry_box[n, 2] = min(carry_box[n, 2], bj)
                            carry_box[n, 3] = max(carry_box[n, 3], bj)
                        else:
                            pflat[f] = v + np.uint8(1)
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
            off[n] += og


@njit(cache=True)
def _occupied_box(plane: npt.NDArray[Any]) -> tuple[int, int, int, int]:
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
