"""The exact solver: iterated separable convolution, level by level (docs/model.md#exact-solver)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from scipy import fft as sfft

from pipeline.model.exact.convolution import (
    _add_clean_cols,
    _add_clean_rows,
    _conv_cols_into,
    _conv_rows_into,
    _fft_lines,
    _prune_bbox,
    _series_cols_into,
    _series_rows_into,
)
from pipeline.model.exact.lattice import (
    LN10,
    LatticeKernel,
    TailSeries,
    _level_kernels,
    default_margin_bins,
    origin_position,
    tail_series,
)
from pipeline.model.grid import BinGrid
from pipeline.model.parameters import DEFAULT_PARAMETERS, ModelParameters

PRUNE_TOL = 1e-30  # cells below this probability are set to zero after each level [-]
FFT_NOISE_REL = 1e-14  # FFT outputs below this times the column maximum are round-off [-]
DEFAULT_FFT_MIN_TAPS = 64  # taps of a negative part applied directly; the rest by recursion/FFT
SERIES_NEAR_CHOICES = (8, 16, 32)  # taps next to 0 applied directly before a tail's recursion
# Cost model of a far tail by recursion, in direct taps: SERIES_BASE_TAPS + SERIES_TAPS_PER_TERM
# * terms; tails it does not beat are applied directly. Tuned on this 2-core machine: the solver
# for St_L = 0.01 and 0.04 at paper resolution took 9.97, 9.62, 9.76 and 10.17 s (best of 3)
# with 3, 4, 6 and 10 taps per term.
SERIES_BASE_TAPS = 16
SERIES_TAPS_PER_TERM = 4


@dataclass(frozen=True, eq=False)
class ExactLevel:
    """One level of the exact solution (docs/model.md#exact-solver).

    ``probability`` (bins, bins) [i_C, j_S] is the probability per bin on the grid; ``lost``
    (2, 2) the probability off the grid per [axis (C, S), side (under, over)]; ``off_grid`` the
    probability outside the grid on either axis; ``truncated`` the cumulative probability removed
    by pruning and FFT round-off clean-up; ``mean`` (2,) ``(E[C], E[S])`` over the whole extended
    lattice (on and off the grid, each bin represented by its centre).
    """

    N: int
    probability: np.ndarray
    lost: np.ndarray
    off_grid: float
    truncated: float
    mean: np.ndarray


@dataclass
class _State:
    p: np.ndarray  # working array on the extended lattice (C-contiguous)
    r0: int  # lattice row index (C bin index) of p[0]
    c0: int  # lattice column index (S bin index) of p[:, 0]
    absorbed: np.ndarray  # (2, 2) cumulative probability absorbed at the hard limits
    truncated: float  # cumulative probability removed


def _split_far(k: LatticeKernel, near_taps: int) -> tuple[LatticeKernel, LatticeKernel | None]:
    """Split a negative-part kernel into its ``near_taps`` taps next to 0 (direct) and the far
    tail, or return it whole if it is short."""
    if k.weights.size <= near_taps:
        return k, None
    cut = k.weights.size - near_taps
    near = LatticeKernel(k.start + cut, k.weights[cut:], k.density)
    far = LatticeKernel(k.start, np.ascontiguousarray(k.weights[:cut]), k.density)
    return near, far


def _split_negative(
    k: LatticeKernel, near_taps: int
) -> tuple[LatticeKernel, LatticeKernel | None, TailSeries | None]:
    """``(near, far, series)``: how a negative part is applied (``_step``).

    A kernel of at most ``near_taps`` taps goes whole by direct convolution. Of a longer one the
    taps next to 0 go directly and the far tail by recursion if it has a closed form
    (:func:`tail_series`), by FFT if it has none (then split at ``near_taps``). With a closed
    form the split is the cheapest of ``SERIES_NEAR_CHOICES`` (up to ``near_taps``) by the cost
    model below: fewer direct taps mean more terms in the series (they fall off as
    ``(e^x/2)^q`` at the split), except for a whole-number ``beta`` (``beta_S = 3`` at most
    levels: 3 terms wherever the split is).
    """
    if k.weights.size <= near_taps:
        return k, None, None
    if k.density is None:
        near, far = _split_far(k, near_taps)
        return near, far, None
    best: tuple[float, LatticeKernel, LatticeKernel | None, TailSeries | None] = (
        float(k.weights.size),
        k,
        None,
        None,  # every tap directly
    )
    has_series = False
    for n in sorted({c for c in SERIES_NEAR_CHOICES if c < near_taps} | {near_taps}):
        near, far = _split_far(k, n)
        series = tail_series(far) if far is not None else None
        if far is None or series is None:
            continue
        has_series = True
        cost = n + SERIES_BASE_TAPS + SERIES_TAPS_PER_TERM * series.ratio.size
        if cost < best[0]:
            best = (cost, near, far, series)
    if not has_series:  # no split converges: the FFT
        near, far = _split_far(k, near_taps)
        return near, far, None
    return best[1], best[2], best[3]


def _series_args(s: TailSeries) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    return s.amplitude, s.ratio, s.beyond, s.size


def _step(
    st: _State,
    kernels: tuple[LatticeKernel, LatticeKernel, LatticeKernel, LatticeKernel],
    gamma: float,
    fft_min_taps: int,
) -> None:
    """Advance the working array by one split (docs/model.md#exact-solver; module docstring).

    The negative parts ``f-``, ``g-`` longer than ``fft_min_taps`` are split
    (:func:`_split_negative`): their taps next to 0, which carry almost all of the mass, are
    applied directly (exact to rounding in every cell), the far tail by recursion, which is exact
    to rounding in every cell too, or, without a closed form, by FFT. FFT round-off is absolute,
    of order 1e-16 of the largest value of a transformed line, so it is then 1e-16 of the (small)
    far-tail contribution; its values below ``FFT_NOISE_REL`` of their line maximum are dropped.
    This keeps the sparse upper tails, which carry E[S] with weights up to 1e10, clean.
    """
    fp, fm, gp, gm = kernels
    fm_near, fm_far, fm_series = _split_negative(fm, fft_min_taps)
    gm_near, gm_far, gm_series = _split_negative(gm, fft_min_taps)
    p = st.p
    n0, n1 = p.shape
    same, cross = 2.0 * gamma, 2.0 * (1.0 - gamma)

    # Along C: B1 = same f+ * P + cross f- * P, B2 = cross f+ * P + same f- * P.
    u_lo = min(fp.start, fm.start)
    u_hi = max(fp.stop, fm.stop) - 1 + n0
    nu = u_hi - u_lo
    # B2 is allocated with the padded FFT length along S so that its transform needs no copy.
    if gm_far is not None and gm_series is None:
        nfft_s = sfft.next_fast_len(n1 + gm_far.weights.size - 1, real=True)
    else:
        nfft_s = n1
    # The f+ pass sets the rows it reaches (no memset of ~100 MB per level); only the rest of
    # B1 and B2, and B2's FFT padding, are zeroed.
    r_a = fp.start - u_lo
    r_b = r_a + n0 + fp.weights.size - 1
    b1 = np.empty((nu, n1))
    b2 = np.empty((nu, nfft_s))
    for b in (b1, b2):
        b[:r_a] = 0.0
        b[r_b:] = 0.0
    b2[r_a:r_b, n1:] = 0.0
    _conv_rows_into(p, n1, fp.weights, b1, same, b2, cross, r_a, True)
    _conv_rows_into(p, n1, fm_near.weights, b1, cross, b2, same, fm_near.start - u_lo)
    if fm_far is not None and fm_series is not None:
        _series_rows_into(p, n1, *_series_args(fm_series), b1, cross, b2, same, fm_far.start - u_lo)
    elif fm_far is not None:
        length = n0 + fm_far.weights.size - 1
        a = _fft_lines(p, fm_far.weights, 0, sfft.next_fast_len(length, real=True))
        st.truncated += _add_clean_rows(
            a, length, FFT_NOISE_REL, b1, cross, b2, same, fm_far.start - u_lo
        )
        del a
    del p

    # Along S: P_N = g+ * B1 + g- * B2.
    v_lo = min(gp.start, gm.start)
    v_hi = max(gp.stop, gm.stop) - 1 + n1
    out = np.zeros((nu, v_hi - v_lo))
    _conv_cols_into(b1, n1, gp.weights, out, gp.start - v_lo)
    del b1
    _conv_cols_into(b2, n1, gm_near.weights, out, gm_near.start - v_lo)
    if gm_far is not None and gm_series is not None:
        _series_cols_into(b2, n1, *_series_args(gm_series), out, gm_far.start - v_lo)
        del b2
    elif gm_far is not None:
        length = n1 + gm_far.weights.size - 1
        a = _fft_lines(b2, gm_far.weights, 1, nfft_s)
        del b2
        st.truncated += _add_clean_cols(a, length, FFT_NOISE_REL, out, gm_far.start - v_lo)
        del a
    else:
        del b2
    st.p = out
    st.r0 += u_lo
    st.c0 += v_lo


def _cleanup(st: _State, lo: int, hi: int) -> None:
    """Prune tiny cells, absorb probability beyond the hard limits ``[lo, hi)`` (same on both
    axes), and crop the working array to its non-zero bounding box."""
    p = st.p
    removed, r_a, r_b, c_a, c_b = _prune_bbox(p, PRUNE_TOL)
    st.truncated += float(removed)
    if r_b <= r_a:  # nothing left (cannot happen for sane inputs)
        st.p = np.zeros((1, 1))
        return
    # Hard limits: rows first (C), then columns (S) of what is left.
    r_lo = max(r_a, min(r_b, lo - st.r0))
    r_hi = max(r_lo, min(r_b, hi - st.r0))
    if r_lo > r_a:
        st.absorbed[0, 0] += float(p[r_a:r_lo].sum())
    if r_hi < r_b:
        st.absorbed[0, 1] += float(p[r_hi:r_b].sum())
    c_lo = max(c_a, min(c_b, lo - st.c0))
    c_hi = max(c_lo, min(c_b, hi - st.c0))
    if c_lo > c_a:
        st.absorbed[1, 0] += float(p[r_lo:r_hi, c_a:c_lo].sum())
    if c_hi < c_b:
        st.absorbed[1, 1] += float(p[r_lo:r_hi, c_hi:c_b].sum())
    if (r_lo, r_hi, c_lo, c_hi) != (0, p.shape[0], 0, p.shape[1]):
        p = np.ascontiguousarray(p[r_lo:r_hi, c_lo:c_hi])
    st.p = p
    st.r0 += r_lo
    st.c0 += c_lo


def _report(st: _State, N: int, grid: BinGrid) -> ExactLevel:
    """Grid part, per-axis off-grid probability, moments and bookkeeping of the current state."""
    bins = grid.bins
    p = st.p
    n0, n1 = p.shape
    g_r = (max(0, -st.r0), max(0, min(n0, bins - st.r0)))  # rows of p on the grid
    g_c = (max(0, -st.c0), max(0, min(n1, bins - st.c0)))
    # Only the part of the grid the working array does not cover is zeroed (a memset of the
    # whole 32 MB plane per level otherwise).
    grid_p = np.empty((bins, bins))
    if g_r[1] > g_r[0] and g_c[1] > g_c[0]:
        i_a, i_b = st.r0 + g_r[0], st.r0 + g_r[1]
        j_a, j_b = st.c0 + g_c[0], st.c0 + g_c[1]
        grid_p[:i_a] = 0.0
        grid_p[i_b:] = 0.0
        grid_p[i_a:i_b, :j_a] = 0.0
        grid_p[i_a:i_b, j_b:] = 0.0
        grid_p[i_a:i_b, j_a:j_b] = p[g_r[0] : g_r[1], g_c[0] : g_c[1]]
    else:
        grid_p[:] = 0.0
    row_mass = p.sum(axis=1)
    col_mass = p.sum(axis=0)
    r_a, r_b = g_r[0], max(g_r)  # grid rows of p are [r_a, r_b)
    lost = st.absorbed.copy()
    lost[0, 0] += float(row_mass[:r_a].sum())
    lost[0, 1] += float(row_mass[r_b:].sum())
    lost[1, 0] += float(col_mass[: g_c[0]].sum())
    lost[1, 1] += float(col_mass[max(g_c) :].sum())
    # Off the grid on either axis: rows outside it, plus the columns outside it within its rows.
    off_grid = lost[0].sum() + float(p[r_a:r_b, : g_c[0]].sum() + p[r_a:r_b, max(g_c) :].sum())
    off_grid += float(st.absorbed[1].sum())
    # Moments over the whole extended lattice (absorbed probability excluded).
    x_r = grid.log10_min + (np.arange(st.r0, st.r0 + n0) + 0.5) * grid.width
    x_c = grid.log10_min + (np.arange(st.c0, st.c0 + n1) + 0.5) * grid.width
    mean = np.array([row_mass @ np.power(10.0, x_r), col_mass @ np.power(10.0, x_c)])
    return ExactLevel(N, grid_p, lost, off_grid, st.truncated, mean)


def _check_args(levels: int, params: ModelParameters) -> None:
    if int(levels) != levels or levels < 1:
        raise ValueError(f"levels must be an integer >= 1, got {levels!r}")
    if not isinstance(params, ModelParameters):
        raise TypeError(f"params must be ModelParameters, got {type(params).__name__}")


def exact_levels(
    St_L: float,
    levels: int,
    grid: BinGrid,
    *,
    params: ModelParameters = DEFAULT_PARAMETERS,
    fft_min_taps: int = DEFAULT_FFT_MIN_TAPS,
    margin_bins: int | None = None,
    kernel_method: str = "auto",
) -> Iterator[ExactLevel]:
    """Stream the exact solution level by level, ``N = 1..levels`` (docs/model.md#exact-solver).

    Each yielded :class:`ExactLevel` owns a fresh ``(bins, bins)`` array, so a caller can write it
    and drop it (peak memory: a few working arrays of about the support size). ``params`` are
    the model parameters: the anticorrelation ``params.gamma`` (docs/model.md#anticorrelation) and
    the multiplier widths and scales (§3.1–3.2) come from it. ``fft_min_taps`` how many taps next to
    0 of a negative part are applied directly (the rest of a longer tail goes by recursion or
    FFT, :func:`_split_negative`; ``10**9`` applies every tap directly),
    ``margin_bins`` the extension of the lattice beyond each grid edge (default
    :data:`~pipeline.model.exact.lattice.DEFAULT_MARGIN_DECADES` decades), ``kernel_method``
    the increment discretisation
    (:func:`increment_kernels`).
    """
    _check_args(levels, params)
    bins = grid.bins
    if margin_bins is None:
        margin_bins = default_margin_bins(grid)
    lo, hi = -int(margin_bins), bins + int(margin_bins)
    h_ln = grid.width * LN10
    i0, delta = origin_position(grid)
    if not lo <= i0 < hi:
        raise ValueError("log10 = 0 (level 0) must lie within the grid plus its margin")
    st = _State(np.ones((1, 1)), i0, i0, np.zeros((2, 2)), 0.0)
    for N in range(1, int(levels) + 1):
        # The first split maps the level-0 delta (at fractional position i0 + delta) onto centres.
        kernels = _level_kernels(St_L, N - 1, h_ln, delta if N == 1 else 0.0, kernel_method, params)
        _step(st, kernels, params.gamma, fft_min_taps)
        _cleanup(st, lo, hi)
        yield _report(st, N, grid)
