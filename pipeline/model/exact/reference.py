"""Slow reference for the exact solver: plain direct 2-D convolution
(docs/model.md#exact-solver)."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from pipeline.model.exact.lattice import LN10, LatticeKernel, _level_kernels, origin_position
from pipeline.model.exact.solver import _check_args
from pipeline.model.grid import BinGrid
from pipeline.model.parameters import DEFAULT_PARAMETERS, ModelParameters


def _dense_kernel_2d(
    kernels: tuple[LatticeKernel, LatticeKernel, LatticeKernel, LatticeKernel], gamma: float
) -> tuple[int, int, np.ndarray]:
    """The full 2-D lattice kernel ``K[a, b]`` (docs/model.md#exact-solver) from its four separable
    terms."""
    fp, fm, gp, gm = kernels
    r_lo, r_hi = min(fp.start, fm.start), max(fp.stop, fm.stop)
    c_lo, c_hi = min(gp.start, gm.start), max(gp.stop, gm.stop)

    def dense(k: LatticeKernel, lo: int, hi: int) -> np.ndarray:
        v = np.zeros(hi - lo)
        v[k.start - lo : k.stop - lo] = k.weights
        return v

    fpd, fmd = dense(fp, r_lo, r_hi), dense(fm, r_lo, r_hi)
    gpd, gmd = dense(gp, c_lo, c_hi), dense(gm, c_lo, c_hi)
    same, cross = 2.0 * gamma, 2.0 * (1.0 - gamma)
    k2 = same * (np.outer(fpd, gpd) + np.outer(fmd, gmd))
    k2 += cross * (np.outer(fpd, gmd) + np.outer(fmd, gpd))
    return r_lo, c_lo, k2


def direct_reference_levels(
    St_L: float,
    levels: int,
    grid: BinGrid,
    *,
    params: ModelParameters = DEFAULT_PARAMETERS,
    margin_bins: int = 0,
    kernel_method: str = "auto",
) -> Iterator[tuple[int, np.ndarray]]:
    """Slow reference: plain direct 2-D convolution with the dense 2-D kernel on a fixed array.

    Same lattice kernels as :func:`exact_levels`, but none of its machinery (no separable passes,
    no FFT, no pruning or cropping). The array is the grid plus ``margin_bins`` on each side;
    probability beyond it is dropped. Only for reduced grids: the cost per level is
    ``(bins + 2 margin)^2`` times the kernel area. Yields ``(N, P_N)`` on the grid.
    """
    from scipy.signal import convolve2d  # direct (non-FFT) 2-D convolution; only needed here

    _check_args(levels, params)
    bins, m = grid.bins, int(margin_bins)
    n = bins + 2 * m
    h_ln = grid.width * LN10
    i0, delta = origin_position(grid)
    p = np.zeros((n, n))
    p[i0 + m, i0 + m] = 1.0
    for N in range(1, int(levels) + 1):
        kernels = _level_kernels(St_L, N - 1, h_ln, delta if N == 1 else 0.0, kernel_method, params)
        r_lo, c_lo, k2 = _dense_kernel_2d(kernels, params.gamma)
        full = convolve2d(p, k2, mode="full")
        # full[a, b] sits at array position (a + r_lo, b + c_lo).
        new = np.zeros((n, n))
        src_r = np.arange(full.shape[0]) + r_lo
        src_c = np.arange(full.shape[1]) + c_lo
        keep_r = (src_r >= 0) & (src_r < n)
        keep_c = (src_c >= 0) & (src_c < n)
        new[src_r[keep_r][0] : src_r[keep_r][-1] + 1, src_c[keep_c][0] : src_c[keep_c][-1] + 1] = (
            full[np.ix_(keep_r, keep_c)]
        )
        p = new
        yield N, p[m : m + bins, m : m + bins].copy()
