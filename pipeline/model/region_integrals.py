"""Region integrals of one ``(St_L, N)`` level over the planetesimal-forming region ``R_N``.

docs/model.md#imf (HC20 §2.4); the IMF built from them is :mod:`pipeline.model.imf`. For one
``(St_L, N)`` the one-point distribution is a grid ``P[i, j]`` of probabilities per bin
(``i`` = log10 C bin, ``j`` = log10 S bin, docs/model.md#monte-carlo). The planetesimal-forming
region ``R_N`` (docs/model.md#thresholds) is, with ``c_i``/``s_j`` the bin centres in log10 and
**Decision (docs/model.md#imf)** a bin belonging to ``R_N`` when its centre does::

    rotation:  log10(<Phi>) + c_i >= log10(Phi_1/S) + s_j
    ram:       log10(<Phi>) + c_i >= log10(Phi_2)
    shear:     s_j >= log10(S_min)

evaluated exactly as written (float64, these operand orders) in both methods below, so that the
fast and the brute-force memberships are identical bin for bin.

The fast method rests on one observation: all three conditions are "C large enough" conditions,
so inside one S column ``j`` (with ``s_j >= log10 S_min``) the region is a *suffix* of rows
``i >= t_j``, where ``t_j`` is the first row with ``A_i >= max(B_j, log10 Phi_2)``,
``A_i = log10<Phi> + c_i`` and ``B_j = log10(Phi_1/S) + s_j``. Both ``A`` and ``B`` are
non-decreasing (rounding is monotone), so ``t_j`` is non-decreasing in ``j`` and one merge pass
finds all of them in O(bins). Suffix sums over the C axis (of ``P`` and of ``C_i P``), prepared
once per level, then give each column's contribution in O(1). Because the region in every column
is a suffix, no prefix sums are ever subtracted: every number added is a sum of non-negative
terms, so for ``P >= 0`` the result has a *relative* error of a few ulp times ``bins``, whatever
the dynamic range of ``P`` (I_P of 1e-30 next to a bulk of order 1 is still exact to ~1e-13).
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
import numpy.typing as npt
from numpy.typing import ArrayLike

from pipeline.model.grid import BinGrid

F64 = npt.NDArray[np.float64]

__all__ = ["LevelRegionIntegrator", "region_integrals_bruteforce"]


# --------------------------------------------------------------------------------------------
# Region integrals (docs/model.md#imf)
# --------------------------------------------------------------------------------------------


def _log10_thresholds(
    mean_phi: ArrayLike, phi1_over_S: ArrayLike, phi2: ArrayLike, s_min: ArrayLike
) -> tuple[tuple[int, ...], np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Broadcast the four threshold inputs and take their log10 (shared by both methods).

    Zero is allowed (log10 = -inf: that condition never excludes anything, or for ``mean_phi``
    nothing is loaded); negative or NaN inputs are rejected.
    """
    arrays = np.broadcast_arrays(
        *(np.asarray(x, dtype=np.float64) for x in (mean_phi, phi1_over_S, phi2, s_min))
    )
    shape = arrays[0].shape
    names = ("mean_phi", "phi1_over_S", "phi2", "s_min")
    logs = []
    for name, a in zip(names, arrays, strict=True):
        if np.isnan(a).any() or (a < 0).any():
            raise ValueError(f"{name} must be >= 0 and not NaN")
        with np.errstate(divide="ignore"):
            logs.append(np.ascontiguousarray(np.log10(a).ravel()))
    return shape, logs[0], logs[1], logs[2], logs[3]


def _check_P(P: np.ndarray, grid: BinGrid) -> np.ndarray:
    P = np.asarray(P, dtype=np.float64)
    if P.shape != (grid.bins, grid.bins):
        raise ValueError(f"P must have shape {(grid.bins, grid.bins)}, got {P.shape}")
    if not np.isfinite(P).all():
        raise ValueError("P must be finite")
    return P


@numba.njit(cache=True)
def _suffix_sums(P: np.ndarray, C: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover
    """Fill ``out[t, j, 0] = sum_{i >= t} P[i, j]`` and ``out[t, j, 1] = sum_{i >= t} C_i P[i, j]``
    (``P`` of any real or integer dtype, each value widened to float64).

    Row ``t = bins`` is zero (empty suffix). The two sums are interleaved in the last axis so a
    lookup touches one cache line instead of two. ``out`` has shape ``(bins + 1, bins, 2)``.
    """
    n_i = P.shape[0]
    out[n_i, :, :] = 0.0
    _extend_suffix_sums(P, C, out, n_i, 0)


@numba.njit(cache=True)
def _extend_suffix_sums(
    P: npt.NDArray[np.floating[Any]], C: npt.NDArray[np.float64], out: npt.NDArray[np.float64],
    row_done: int, row_to: int,
) -> None:  # fmt: skip  # pragma: no cover - numba
    """Continue :func:`_suffix_sums` downwards: ``out`` holds rows ``>= row_done``; fill rows
    ``row_to .. row_done - 1`` by the same recurrence (so the same bits as filling all)."""
    _extend_box_suffix_sums(P, C, out, 0, 0, row_done, row_to)


@numba.njit(cache=True)
def _extend_box_suffix_sums(
    P: npt.NDArray[np.floating[Any]], C: npt.NDArray[np.float64], out: npt.NDArray[np.float64],
    row0: int, col0: int, row_done: int, row_to: int,
) -> None:  # fmt: skip  # pragma: no cover - numba
    """:func:`_extend_suffix_sums` for the box of ``P`` whose first bin is ``(row0, col0)`` and
    whose width is ``out.shape[1]``: ``out[i - row0, j - col0]`` is the sum over the box's rows
    ``>= i`` of column ``j`` (``C`` is indexed by the row of ``P``). Rows ``row_to .. row_done
    - 1`` are filled from row ``row_done``, which ``out`` holds."""
    n_j = out.shape[1]
    for i in range(row_done - 1, row_to - 1, -1):
        ci = C[i]
        r = i - row0
        for j in range(n_j):
            p = np.float64(P[i, col0 + j])
            out[r, j, 0] = out[r + 1, j, 0] + p
            out[r, j, 1] = out[r + 1, j, 1] + ci * p


@numba.njit(cache=True)
def _nonzero_box(
    P: npt.NDArray[np.floating[Any]],
) -> tuple[int, int, int, int]:  # pragma: no cover - numba
    """``(row0, row_end, col0, col_end)``: the smallest box of ``P`` outside which every value
    is zero (``-0.0`` is zero; NaN is not); ``(0, 0, 0, 0)`` for a plane of zeros."""
    n_i, n_j = P.shape
    cols = np.zeros(n_j, dtype=np.bool_)
    row0, row_end = n_i, 0
    for i in range(n_i):
        row_any = False
        for j in range(n_j):
            nz = P[i, j] != 0
            row_any |= nz
            cols[j] |= nz
        if row_any:
            if row0 == n_i:
                row0 = i
            row_end = i + 1
    if row_end == 0:
        return 0, 0, 0, 0
    col0, col_end = 0, n_j
    while not cols[col0]:
        col0 += 1
    while not cols[col_end - 1]:
        col_end -= 1
    return row0, row_end, col0, col_end


@numba.njit(cache=True)
def _column_totals(
    P: npt.NDArray[np.floating[Any]], C: npt.NDArray[np.float64],
    row0: int, row_end: int, col0: int, col_end: int,
) -> npt.NDArray[np.float64]:  # fmt: skip  # pragma: no cover - numba
    """Row 0 of :func:`_suffix_sums` (``sum_i P[i, j]`` and ``sum_i C_i P[i, j]``, summed from
    the top down as there) without storing the other rows, for a ``P`` that is zero outside the
    box ``[row0, row_end) x [col0, col_end)``: the bins outside would add exact zeros, so
    leaving them out gives the same bits as summing the whole grid."""
    n_j = P.shape[1]
    out = np.zeros((2, n_j))
    for i in range(row_end - 1, row0 - 1, -1):
        ci = C[i]
        for j in range(col0, col_end):
            p = np.float64(P[i, j])
            out[0, j] = out[0, j] + p
            out[1, j] = out[1, j] + ci * p
    return out


@numba.njit(cache=True)
def _first_region_row(  # pragma: no cover - numba
    c: F64, s: F64, lm: F64, l1: F64, l2: F64, j_start: npt.NDArray[np.integer[Any]]
) -> int:
    """The lowest row any combination's region reaches (``len(c)`` if none): with the same
    float expressions as :func:`_region_sums_in_box`, whose row pointer for combination ``k``
    starts at the first row admitted in its first column and only moves up from there."""
    n = c.shape[0]
    lowest = n
    for k in range(lm.shape[0]):
        j0 = max(j_start[k], 0)
        if j0 >= s.shape[0]:
            continue
        a0 = lm[k]
        thr = l1[k] + s[j0]
        if l2[k] > thr:
            thr = l2[k]
        # a0 + c[i] is non-decreasing in i: bisect for its first row below the lowest so far
        # (lo ends there, or at `lowest` if there is none)
        lo, hi = 0, lowest
        while lo < hi:
            mid = (lo + hi) // 2
            if a0 + c[mid] >= thr:
                hi = mid
            else:
                lo = mid + 1
        lowest = lo
    return lowest


@numba.njit(cache=True)
def _region_sums_in_box(
    suffix: np.ndarray,
    row0: int,
    col0: int,
    c: np.ndarray,
    s: np.ndarray,
    lm: np.ndarray,
    l1: np.ndarray,
    l2: np.ndarray,
    j_start: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - numba
    """Sum of ``P`` and of ``C P`` over the region for each combination ``k`` (O(bins) each).

    ``suffix`` holds the suffix sums (:func:`_suffix_sums`) of a box of the grid whose first
    bin is ``(row0, col0)``; the whole grid is the box at ``(0, 0)``. ``c``, ``s`` are the grid's
    bin centres. Inside the box the region of column ``j`` is rows ``>= max(t_j, row0)``, so the
    row pointer starts at ``row0``.
    """
    n_r = suffix.shape[0] - 1
    n_c = suffix.shape[1]
    r_end = row0 + n_r
    K = lm.shape[0]
    total = np.zeros(K)
    moment = np.zeros(K)
    for k in range(K):
        a0 = lm[k]
        b0 = l1[k]
        ram = l2[k]
        p = row0
        acc = 0.0
        acc_c = 0.0
        j0 = max(j_start[k], col0)
        for j in range(j0, col0 + n_c):
            # Row i is in the region iff (a0 + c[i] >= b0 + s[j]) and (a0 + c[i] >= ram): the
            # exact float expressions of the brute-force mask. `thr` is non-decreasing in j, and
            # a0 + c[i] is non-decreasing in i, so the first admitted row only moves forward.
            thr = b0 + s[j]
            if ram > thr:
                thr = ram
            while p < r_end and not (a0 + c[p] >= thr):
                p += 1
            if p == r_end:
                break  # no row admitted here, hence none in any later column either
            acc += suffix[p - row0, j - col0, 0]
            acc_c += suffix[p - row0, j - col0, 1]
        total[k] = acc
        moment[k] = acc_c
    return total, moment


def _phibar(mean_phi_flat: np.ndarray, total: np.ndarray, moment: np.ndarray) -> np.ndarray:
    """``Phibar = <Phi> sum_R C P / I_P``; NaN where ``I_P == 0``."""
    out = np.full(total.shape, np.nan)
    ok = total != 0.0
    out[ok] = mean_phi_flat[ok] * (moment[ok] / total[ok])
    return out


class LevelRegionIntegrator:
    """Fast region integrals ``I_P`` and ``Phibar`` for one ``(St_L, N)`` grid (docs/model.md#imf).

    Construction prepares suffix sums of ``P`` and ``C_i P`` along the C axis (O(bins^2) time,
    memory ``2 (bins + 1) bins`` float64, i.e. about twice ``P``; ``P`` itself is not kept).
    Each combination then costs O(bins), vectorised over combinations inside a compiled kernel.
    For many levels on one grid, build one integrator and call :meth:`prepare` per level.
    Agreement with :func:`region_integrals_bruteforce` is exact in membership and to rounding
    (relative ~1e-13 for ``P >= 0``) in the sums; see the module docstring for why.

    Parameters
    ----------
    P : (bins, bins) float64
        Probability per bin, ``[i_C, j_S]``; need not be normalised. Must be finite; the
        accuracy statement assumes ``P >= 0``.
    grid : BinGrid
        The grid of both axes (log10 C and log10 S).
    """

    def __init__(self, P: ArrayLike, grid: BinGrid) -> None:
        self.grid = grid
        self._c = np.ascontiguousarray(grid.centers)  # log10 C centres [decades]
        self._s = np.ascontiguousarray(grid.centers)  # log10 S centres [decades]
        self._C = np.power(10.0, self._c)  # C_i at the bin centres [-]
        # one buffer for every level's suffix sums, laid out per level as the C-contiguous
        # (rows + 1, columns, 2) array of that level's box (see prepare)
        self._buffer = np.empty((grid.bins + 1) * grid.bins * 2)
        self.prepare(P)

    def prepare(self, P: ArrayLike) -> None:
        """Re-prepare this integrator, in place, for another level's grid ``P`` (same grid).

        Reusing the buffer across levels avoids allocating (and page-faulting) 64 MB per level
        at 2000 bins, which otherwise costs more than the suffix sums themselves. The sums are
        taken over the smallest box of bins outside which ``P`` is zero (a cascade level fills
        about a third of the C rows and two thirds of the S columns at 2000 bins): the bins
        outside would add exact zeros, so the sums have the same bits as over the whole grid,
        for a fraction of the memory traffic. The suffix sums are filled lazily, from the
        box's top row down only as far as a region reaches (:meth:`integrate`): the
        planetesimal-forming regions are high-C tails. ``P`` is kept by reference until the
        next ``prepare`` and must not change meanwhile. Arrays returned by earlier
        :meth:`integrate` calls are independent and stay valid.
        """
        P = np.asarray(P)
        # A float32 plane (the exact cube's dtype) is summed as it is: the kernel widens each
        # value to float64 exactly, so the sums equal those of a float64 copy, without the copy.
        P = np.ascontiguousarray(P, dtype=P.dtype if P.dtype == np.float32 else np.float64)
        if P.shape != (self.grid.bins, self.grid.bins):
            raise ValueError(f"P must have shape {(self.grid.bins,) * 2}, got {P.shape}")
        # (a NaN is not zero: it is inside the box)
        row0, row_end, col0, col_end = (int(v) for v in _nonzero_box(P))
        # A NaN or inf anywhere in a column reaches that column's full sum, so checking the
        # 2 x bins totals (the bits of the suffix sums' row 0) is equivalent to checking all of P.
        self._totals = _column_totals(P, self._C, row0, row_end, col0, col_end)
        if not np.isfinite(self._totals).all():
            raise ValueError("P must be finite (and its column sums representable)")
        self._P = P
        self._box = (row0, row_end, col0)
        n_rows, n_cols = row_end - row0, col_end - col0
        self._suffix = self._buffer[: (n_rows + 1) * n_cols * 2].reshape(n_rows + 1, n_cols, 2)
        self._suffix[-1] = 0.0
        self._row_done = row_end  # suffix rows >= this one (of the grid) are filled

    def _suffix_from(self, row: int) -> tuple[np.ndarray, int]:
        """The suffix sums of the box from grid row ``row`` up (filled down to it first if
        needed), and the grid row they start at: ``row`` moved into the box's rows (the rows
        below the box are zero, so their sums are its first row's; above it, zero)."""
        row0, row_end, col0 = self._box
        row = min(max(row, row0), row_end)
        if row < self._row_done:
            _extend_box_suffix_sums(self._P, self._C, self._suffix, row0, col0, self._row_done, row)
            self._row_done = row
        return self._suffix[row - row0 :], row

    @property
    def nbytes(self) -> int:
        """Memory held by the prepared level [bytes]."""
        return int(self._buffer.nbytes + self._c.nbytes + self._s.nbytes)

    @property
    def total(self) -> float:
        """``sum P`` over the whole grid (the region with no thresholds) [-]."""
        return float(self._totals[0].sum())

    def integrate(
        self,
        mean_phi: ArrayLike,
        phi1_over_S: ArrayLike,
        phi2: ArrayLike,
        s_min: ArrayLike,
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(I_P, Phibar)`` for each nebula combination (docs/model.md#thresholds to #imf).

        The four inputs broadcast together; all are dimensionless and >= 0 (zero makes that
        threshold inactive). Negative or NaN values raise ValueError.

        Parameters
        ----------
        mean_phi : ``<Phi>``, the mean mass loading (``Phi = <Phi> C``).
        phi1_over_S : ``Phi_1 / S``, the rotation threshold per unit S.
        phi2 : ``Phi_2``, the ram-pressure threshold.
        s_min : ``S_min``, the global-shear threshold.

        Returns
        -------
        I_P : ``sum_R P`` [-], and Phibar : ``sum_R Phi P / I_P`` [-] (NaN where ``I_P == 0``),
        both of the broadcast shape of the inputs.
        """
        shape, lm, l1, l2, ls = _log10_thresholds(mean_phi, phi1_over_S, phi2, s_min)
        # First S column with s_j >= log10 S_min (s sorted, 'left' = first index with s >= ls).
        j_start = np.searchsorted(self._s, ls, side="left").astype(np.int64)
        lowest = int(_first_region_row(self._c, self._s, lm, l1, l2, j_start))
        suffix, row0 = self._suffix_from(lowest)
        # the box's columns only: the others hold zeros and would add nothing
        total, moment = _region_sums_in_box(
            suffix, row0, self._box[2], self._c, self._s, lm, l1, l2, j_start
        )
        mean_phi_flat = np.broadcast_to(np.asarray(mean_phi, dtype=np.float64), shape).ravel()
        phibar = _phibar(mean_phi_flat, total, moment)
        return total.reshape(shape), phibar.reshape(shape)


def region_integrals_bruteforce(
    P: ArrayLike,
    grid: BinGrid,
    mean_phi: ArrayLike,
    phi1_over_S: ArrayLike,
    phi2: ArrayLike,
    s_min: ArrayLike,
) -> tuple[np.ndarray, np.ndarray]:
    """Reference ``(I_P, Phibar)``: a full boolean mask of ``R_N`` per combination
    (docs/model.md#imf).

    Same inputs and outputs as :meth:`LevelRegionIntegrator.integrate`. O(bins^2) per
    combination; meant for tests and benchmarks.
    """
    P = _check_P(np.asarray(P), grid)
    shape, lm, l1, l2, ls = _log10_thresholds(mean_phi, phi1_over_S, phi2, s_min)
    c = grid.centers[:, None]  # log10 C of row i
    s = grid.centers[None, :]  # log10 S of column j
    CP = np.power(10.0, c) * P
    total = np.empty(lm.shape)
    moment = np.empty(lm.shape)
    for k in range(lm.shape[0]):
        rotation = (lm[k] + c) >= (l1[k] + s)
        ram = (lm[k] + c) >= l2[k]
        shear = s >= ls[k]
        mask = rotation & ram & shear
        total[k] = P[mask].sum()
        moment[k] = CP[mask].sum()
    mean_phi_flat = np.broadcast_to(np.asarray(mean_phi, dtype=np.float64), shape).ravel()
    phibar = _phibar(mean_phi_flat, total, moment)
    return total.reshape(shape), phibar.reshape(shape)
