"""The solver's convolution passes: direct (numba; compiled lazily on first use, cached on disk)
and by FFT (docs/model.md#exact-solver)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numba import njit
from scipy import fft as sfft

F64 = npt.NDArray[np.float64]


@njit(cache=True, fastmath={"contract"})
def _conv_rows_into(
    p: F64, n1: int, k: F64, out1: F64, s1: float, out2: F64, s2: float, row_offset: int,
    assign: bool = False,
) -> None:  # fmt: skip
    """``out1[row_offset + i + t, :n1] += s1 k[t] p[i, :n1]``, and the same into ``out2`` with
    ``s2``: direct convolution along axis 0 (C), both outputs from one pass over ``p``.

    Each output row is accumulated in a buffer, eight taps per sweep (the buffer's load and store
    shared by eight multiply-adds; on this machine 0.79x the time of four per sweep for 64 taps on
    a 1670 x 2300 array, ~0.92x inside the solver), then four, then one; ``contract`` only lets
    LLVM fuse multiply-adds (no reassociation).
    ``assign``: the rows written (``row_offset`` to ``row_offset + n0 + k.size - 1``, columns
    ``:n1``) are set, not added to, so they need not be zeroed first; the values are the same
    bits as adding to 0 (every term is >= 0).
    """
    n0 = p.shape[0]
    nk = k.size
    acc = np.empty(n1)
    for io in range(n0 + nk - 1):
        t_lo = max(0, io - n0 + 1)
        t_hi = min(nk, io + 1)
        acc[:] = 0.0
        t = t_lo
        while t + 8 <= t_hi:
            w0, w1, w2, w3 = k[t], k[t + 1], k[t + 2], k[t + 3]
            w4, w5, w6, w7 = k[t + 4], k[t + 5], k[t + 6], k[t + 7]
            r0, r1, r2, r3 = p[io - t], p[io - t - 1], p[io - t - 2], p[io - t - 3]
            r4, r5, r6, r7 = p[io - t - 4], p[io - t - 5], p[io - t - 6], p[io - t - 7]
            for j in range(n1):
                acc[j] += (w0 * r0[j] + w1 * r1[j] + w2 * r2[j] + w3 * r3[j]) + (
                    w4 * r4[j] + w5 * r5[j] + w6 * r6[j] + w7 * r7[j]
                )
            t += 8
        while t + 4 <= t_hi:
            w0, w1, w2, w3 = k[t], k[t + 1], k[t + 2], k[t + 3]
            r0, r1, r2, r3 = p[io - t], p[io - t - 1], p[io - t - 2], p[io - t - 3]
            for j in range(n1):
                acc[j] += w0 * r0[j] + w1 * r1[j] + w2 * r2[j] + w3 * r3[j]
            t += 4
        while t < t_hi:
            w = k[t]
            prow = p[io - t]
            for j in range(n1):
                acc[j] += w * prow[j]
            t += 1
        o1 = out1[row_offset + io]
        o2 = out2[row_offset + io]
        if assign:
            for j in range(n1):
                o1[j] = s1 * acc[j]
                o2[j] = s2 * acc[j]
        else:
            for j in range(n1):
                o1[j] += s1 * acc[j]
                o2[j] += s2 * acc[j]


@njit(cache=True, fastmath={"contract"})
def _conv_cols_into(p: F64, n1: int, k: F64, out: F64, col_offset: int) -> None:
    """``out[i, col_offset + j + t] += k[t] p[i, j]`` for ``j < n1``: direct convolution along
    axis 1 (S), four taps per sweep over the row."""
    n0 = p.shape[0]
    nk = k.size
    nk4 = nk - nk % 4
    for i in range(n0):
        prow = p[i]
        orow = out[i]
        for t in range(0, nk4, 4):
            w0, w1, w2, w3 = k[t], k[t + 1], k[t + 2], k[t + 3]
            o = orow[col_offset + t : col_offset + t + n1 + 3]
            # o[m] += w0 p[m] + w1 p[m-1] + w2 p[m-2] + w3 p[m-3] (p = 0 outside [0, n1))
            for m in range(min(3, n1)):
                acc = w0 * prow[m]
                if m >= 1:
                    acc += w1 * prow[m - 1]
                if m >= 2:
                    acc += w2 * prow[m - 2]
                o[m] += acc
            if n1 > 3:
                a0, a1, a2, a3 = prow[3:], prow[2:], prow[1:], prow
                oo = o[3:]
                for m in range(n1 - 3):
                    oo[m] += w0 * a0[m] + w1 * a1[m] + w2 * a2[m] + w3 * a3[m]
            for m in range(n1, n1 + 3):
                acc = 0.0
                if 0 <= m - 1 < n1:
                    acc += w1 * prow[m - 1]
                if 0 <= m - 2 < n1:
                    acc += w2 * prow[m - 2]
                if 0 <= m - 3 < n1:
                    acc += w3 * prow[m - 3]
                o[m] += acc
        for t in range(nk4, nk):
            w = k[t]
            o = orow[col_offset + t : col_offset + t + n1]
            for j in range(n1):
                o[j] += w * prow[j]


@njit(cache=True, fastmath={"contract"})
def _series_rows_into(
    p: F64, n1: int, amplitude: F64, ratio: F64, beyond: F64, size: int,
    out1: F64, s1: float, out2: F64, s2: float, row_offset: int,
) -> None:  # fmt: skip
    """``out1[row_offset + i + t, :n1] += s1 k[t] p[i, :n1]`` (and ``out2`` with ``s2``) for a
    kernel ``k[t] = sum_q amplitude[q] ratio[q]^(size - 1 - t)``, ``t < size``: along axis 0 (C)
    by recursion, in O(terms) per cell whatever the kernel's length.

    Going up the rows, ``z_q[i] = p[i] + ratio[q] z_q[i + 1]`` is each sequence applied without
    its cut-off; the cut-off is ``k`` at ``i`` minus ``ratio^size`` times the same at ``i + size``,
    so row ``i`` adds ``sum_q amplitude[q] z_q[i]`` to output row ``i + size - 1`` and takes
    ``sum_q beyond[q] z_q[i]`` from output row ``i - 1``. Every value is a sum of positive terms
    with error relative to itself, not to a line's maximum as with an FFT.
    """
    n0 = p.shape[0]
    nq = ratio.size
    z = np.zeros((nq, n1))
    acc = np.empty(n1)
    sub = np.empty(n1)
    for i in range(n0 - 1, -size, -1):
        acc[:] = 0.0
        sub[:] = 0.0
        for q in range(nq):
            zq = z[q]
            r, a, b = ratio[q], amplitude[q], beyond[q]
            if i >= 0:
                prow = p[i]
                for j in range(n1):
                    v = prow[j] + r * zq[j]
                    zq[j] = v
                    acc[j] += a * v
                    sub[j] += b * v
            else:
                for j in range(n1):
                    v = r * zq[j]
                    zq[j] = v
                    acc[j] += a * v
        o1 = out1[row_offset + i + size - 1]
        o2 = out2[row_offset + i + size - 1]
        for j in range(n1):
            o1[j] += s1 * acc[j]
            o2[j] += s2 * acc[j]
        if i >= 1:
            o1 = out1[row_offset + i - 1]
            o2 = out2[row_offset + i - 1]
            for j in range(n1):
                o1[j] -= s1 * sub[j]
                o2[j] -= s2 * sub[j]


@njit(cache=True, fastmath={"contract"})
def _series_cols_into(
    p: F64, n1: int, amplitude: F64, ratio: F64, beyond: F64, size: int, out: F64, col_offset: int
) -> None:
    """``out[i, col_offset + j + t] += k[t] p[i, j]`` for ``j < n1`` and the kernel of
    :func:`_series_rows_into`: the same recursion along axis 1 (S), right to left in each row.

    Each step depends on the one before, so the pass runs at the latency of that chain: with at
    most four sequences (``beta_S = 3`` has three) they are kept in registers and two rows go
    side by side (for three sequences on a 1670 x 2300 array, 0.62x the time of one row at a
    time with the sequences in memory, this machine).
    """
    if ratio.size <= _FEW_SEQUENCES:
        _series_cols_few(p, n1, amplitude, ratio, beyond, size, out, col_offset)
        return
    n0 = p.shape[0]
    nq = ratio.size
    z = np.zeros(nq)
    top = col_offset + size - 1
    for i in range(n0):
        prow = p[i]
        orow = out[i]
        z[:] = 0.0
        for j in range(n1 - 1, -1, -1):
            v = prow[j]
            acc = 0.0
            sub = 0.0
            for q in range(nq):
                zq = v + ratio[q] * z[q]
                z[q] = zq
                acc += amplitude[q] * zq
                sub += beyond[q] * zq
            orow[top + j] += acc
            if j >= 1:
                orow[col_offset + j - 1] -= sub
        for j in range(-1, -size, -1):
            acc = 0.0
            for q in range(nq):
                zq = ratio[q] * z[q]
                z[q] = zq
                acc += amplitude[q] * zq
            orow[top + j] += acc


_FEW_SEQUENCES = 4


@njit(cache=True, fastmath={"contract"})
def _series_cols_few(
    p: F64, n1: int, amplitude: F64, ratio: F64, beyond: F64, size: int, out: F64, col_offset: int
) -> None:
    """:func:`_series_cols_into` for at most four sequences (unused ones with amplitude 0)."""
    n0 = p.shape[0]
    nq = ratio.size
    r = np.zeros(4)
    a = np.zeros(4)
    b = np.zeros(4)
    r[:nq] = ratio
    a[:nq] = amplitude
    b[:nq] = beyond
    r0, r1, r2, r3 = r[0], r[1], r[2], r[3]
    a0, a1, a2, a3 = a[0], a[1], a[2], a[3]
    b0, b1, b2, b3 = b[0], b[1], b[2], b[3]
    top = col_offset + size - 1
    # Rows go in pairs; an odd last row is paired with itself, its twin written to a scratch row.
    scratch = np.empty(out.shape[1])
    for i in range(0, n0, 2):
        pa = p[i]
        oa = out[i]
        pb = p[i + 1] if i + 1 < n0 else pa
        ob = out[i + 1] if i + 1 < n0 else scratch
        z0 = z1 = z2 = z3 = 0.0
        y0 = y1 = y2 = y3 = 0.0
        for j in range(n1 - 1, 0, -1):
            v = pa[j]
            w = pb[j]
            z0 = v + r0 * z0
            y0 = w + r0 * y0
            z1 = v + r1 * z1
            y1 = w + r1 * y1
            z2 = v + r2 * z2
            y2 = w + r2 * y2
            z3 = v + r3 * z3
            y3 = w + r3 * y3
            oa[top + j] += (a0 * z0 + a1 * z1) + (a2 * z2 + a3 * z3)
            ob[top + j] += (a0 * y0 + a1 * y1) + (a2 * y2 + a3 * y3)
            oa[col_offset + j - 1] -= (b0 * z0 + b1 * z1) + (b2 * z2 + b3 * z3)
            ob[col_offset + j - 1] -= (b0 * y0 + b1 * y1) + (b2 * y2 + b3 * y3)
        # j = 0, the first column (nothing to take off before it), then the far side: p = 0
        v, w = pa[0], pb[0]
        for j in range(0, -size, -1):
            z0 = v + r0 * z0
            y0 = w + r0 * y0
            z1 = v + r1 * z1
            y1 = w + r1 * y1
            z2 = v + r2 * z2
            y2 = w + r2 * y2
            z3 = v + r3 * z3
            y3 = w + r3 * y3
            oa[top + j] += (a0 * z0 + a1 * z1) + (a2 * z2 + a3 * z3)
            ob[top + j] += (a0 * y0 + a1 * y1) + (a2 * y2 + a3 * y3)
            v = w = 0.0


@njit(cache=True)
def _add_clean_rows(
    a: F64, length: int, rel: float, out1: F64, s1: float, out2: F64, s2: float, row_offset: int
) -> float:
    """Add the first ``length`` rows of an FFT result ``a`` (convolved along axis 0) into
    ``out1``/``out2`` with scales ``s1``/``s2``, skipping values below ``rel`` times their
    column's maximum (round-off); return the sum of the skipped values."""
    n1 = a.shape[1]
    thr = np.zeros(n1)
    for i in range(length):
        row = a[i]
        for j in range(n1):
            if row[j] > thr[j]:
                thr[j] = row[j]
    tiny = np.finfo(np.float64).tiny
    for j in range(n1):
        thr[j] = max(rel * thr[j], tiny)
    removed = 0.0
    for i in range(length):
        row = a[i]
        o1 = out1[row_offset + i]
        o2 = out2[row_offset + i]
        for j in range(n1):
            v = row[j]
            if v < thr[j]:
                removed += v
            else:
                o1[j] += s1 * v
                o2[j] += s2 * v
    return removed


@njit(cache=True)
def _add_clean_cols(a: F64, length: int, rel: float, out: F64, col_offset: int) -> float:
    """Add the first ``length`` columns of an FFT result ``a`` (convolved along axis 1) into
    ``out``, skipping values below ``rel`` times their row's maximum; return their sum."""
    n0 = a.shape[0]
    tiny = np.finfo(np.float64).tiny
    removed = 0.0
    for i in range(n0):
        row = a[i]
        m = 0.0
        for j in range(length):
            if row[j] > m:
                m = row[j]
        thr = max(rel * m, tiny)
        o = out[i]
        for j in range(length):
            v = row[j]
            if v < thr:
                removed += v
            else:
                o[col_offset + j] += v
    return removed


@njit(cache=True)
def _prune_bbox(p: F64, tol: float) -> tuple[float, int, int, int, int]:
    """Zero cells below ``tol``; return (sum removed, row_lo, row_hi, col_lo, col_hi) of the
    non-zero bounding box (empty box if everything is zero)."""
    n0, n1 = p.shape
    removed = 0.0
    r_lo, r_hi, c_lo, c_hi = n0, 0, n1, 0
    for i in range(n0):
        row = p[i]
        first, last = n1, -1
        for j in range(n1):
            v = row[j]
            if v < tol:
                if v != 0.0:
                    removed += v
                    row[j] = 0.0
            else:
                if first == n1:
                    first = j
                last = j
        if last >= 0:
            r_lo = min(r_lo, i)
            r_hi = i + 1
            c_lo = min(c_lo, first)
            c_hi = max(c_hi, last + 1)
    return removed, r_lo, r_hi, c_lo, c_hi


def _fft_lines(p: np.ndarray, k: np.ndarray, axis: int, nfft: int) -> np.ndarray:
    """Full FFT result of convolving every line of ``p`` along ``axis`` with ``k``
    (``nfft`` >= line length + kernel length - 1, so the first that many entries are linear)."""
    kk = sfft.rfft(k, n=nfft, workers=1)
    if axis == 0:
        # pocketfft along the contiguous axis of the transpose is ~1.6x faster than along axis
        # 0 and gives the same bits (the same 1-D transform of every line); with both
        # transposes the C pass is ~20% cheaper
        pk = sfft.rfft(np.ascontiguousarray(p.T), n=nfft, axis=1, workers=1)
        pk *= kk[None, :]
        return np.ascontiguousarray(sfft.irfft(pk, n=nfft, axis=1, workers=1, overwrite_x=True).T)
    pk = sfft.rfft(p, n=nfft, axis=axis, workers=1)
    pk *= kk[None, :]
    return sfft.irfft(pk, n=nfft, axis=axis, workers=1, overwrite_x=True)
