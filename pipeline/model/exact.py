"""Exact one-point distribution of the cascade by iterated convolution (MODEL.md §5, HC20 §2.2).

A uniformly chosen cell at level ``N`` is reached by ``N`` independent splits, so
``(ln C, ln S)`` at level ``N`` is a sum of ``N`` independent 2-D increments and ``P_N`` is
``P_{N-1}`` convolved with the increment density of the split ``N-1 -> N`` (MODEL.md §5):

    K(x, y) = 2 Gamma     f_C(x) g_S(y)   if sign(x) == sign(y)
            = 2 (1-Gamma) f_C(x) g_S(y)   otherwise,

with ``f_C``, ``g_S`` the densities of ``ln(2m)``, ``m ~ Beta(beta, beta)`` and
``(beta_C, beta_S) = split_betas(St_L, N - 1)`` (MODEL.md §3.4). Writing ``f = f+ + f-`` (the
parts on ``x > 0`` and ``x < 0``, mass 1/2 each) the kernel is a sum of four separable terms, so

    B1 = 2 Gamma f+ *_C P + 2 (1-Gamma) f- *_C P
    B2 = 2 (1-Gamma) f+ *_C P + 2 Gamma f- *_C P
    P_N = g+ *_S B1 + g- *_S B2

costs four 1-D convolutions per level. ``f+`` (support ``(0, ln 2]``) is always short and done
directly; ``f-`` has a long exponential lower tail (``m^beta`` near ``m = 0``) when ``beta`` is
small and is done by FFT when its lattice kernel has at least ``fft_min_taps`` taps.

Discretisation (**Decision**, documented here because MODEL.md leaves it open)
------------------------------------------------------------------------------
* The distribution lives on the lattice of bin *centres* of :class:`BinGrid` (spacing
  ``h = width ln 10`` in ``ln C``), extended beyond the grid by a margin so that probability that
  leaves the grid keeps cascading and can come back, like Monte-Carlo values (MODEL.md §4).
  ``P_N[i, j]`` is the probability represented by the centre of bin ``(i, j)``.
* Every part (``f+``, ``f-``, ``g+``, ``g-``) has mass exactly 1/2 and each increment has
  ``E[e^x] = 1`` exactly, so the total probability and the means of ``C`` and ``S`` (bins at their
  centres) stay 1 at every level, also when a kernel is far narrower than a bin
  (``beta_C ~ 1e5``). A bin-integrated kernel would err by ``O(h^2)`` per level in the means.
  Two lattice kernels do this (:func:`increment_kernels`):

  - *sampled* (used when ``std(ln 2m) >= SAMPLE_MIN_SIGMA h``): the density at the lattice
    points (trapezoidal rule; spectrally accurate for the smooth density, so the variance of
    ``ln C`` is not widened), normalised and tilted by a tiny ``e^(theta x)`` to make the mass and
    ``E[e^x]`` exact, then split at ``x = 0`` into the two parts of mass 1/2. The parts' own
    ``E[e^x]`` are then right to ``O(h^2)`` only.
  - *cloud in cell* (narrower kernels): an increment ``x`` between lattice points ``a < b`` goes
    to ``b`` with weight ``(e^x - e^a)/(e^b - e^a)`` and to ``a`` with the rest, integrated in
    closed form (``E[2m; m in J] = P_{Beta(beta+1, beta)}(J)``), so every part keeps its mass and
    ``E[e^x]`` exactly (and ``E[C S]``, which depends on ``Gamma``, too). It widens ``ln C`` by up
    to ``h^2/4`` per split, which is why it is only used where the kernel is below a bin anyway.

  Measured against Monte-Carlo (tests/test_cross_validation.py), cloud in cell everywhere at
  0.01-decade bins was already detectable at level 10 with ~1e7 samples; the sampled kernels
  are not.
* Level 0 is ``(C, S) = (1, 1)``, which with the default grid lies on a bin *edge*. The first split
  maps this delta onto bin centres with kernels built on a lattice offset by the fractional
  position of the origin (half a bin by default): sampled kernels then have every part strictly on
  its side of ``C = 1`` and ``S = 1``; cloud in cell moves increments within half a bin of 0 across
  it. All later splits are centre to centre.
* Kernel tails with probability below :data:`KERNEL_TAIL_TOL` are not represented (below the
  resolution of float64 sums of order 1). Cells below :data:`PRUNE_TOL` are set to zero (which
  keeps the working array cropped and avoids subnormal arithmetic), FFT outputs below their
  round-off level are set to zero; all removed probability is accumulated in ``truncated``.
* Probability that reaches the hard limit of the extended lattice (``margin_bins`` beyond the grid
  on each side) is absorbed: it is counted as lost on that side at every later level, never
  silently dropped (MODEL.md §4). Such mass would need to climb back a whole margin to re-enter.
  (It is not followed on the other axis, and ``mean`` excludes it.)

Probability bookkeeping per level: ``probability.sum() + off_grid + truncated = 1`` up to the
kernel-tail cut (``<= 4e-18`` per level). ``lost[axis, side]`` is the probability that ``log10 C``
(axis 0) or ``log10 S`` (axis 1) lies below (side 0) or at/above (side 1) the grid, matching the
Monte-Carlo underflow/overflow counts per axis.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy import fft as sfft
from scipy import special

from pipeline.model.grid import BinGrid
from pipeline.model.multipliers import split_betas
from pipeline.model.parameters import DEFAULT_PARAMETERS, ModelParameters

__all__ = [
    "DEFAULT_FFT_MIN_TAPS",
    "DEFAULT_MARGIN_DECADES",
    "KERNEL_TAIL_TOL",
    "PRUNE_TOL",
    "SAMPLE_MIN_SIGMA",
    "ExactLevel",
    "ExactResult",
    "LatticeKernel",
    "direct_reference_levels",
    "exact_distribution",
    "exact_level_probabilities",
    "exact_levels",
    "increment_kernels",
    "increment_sigma",
    "origin_position",
]

KERNEL_TAIL_TOL = 1e-18  # probability of an increment tail left out of the lattice kernel [-]
PRUNE_TOL = 1e-30  # cells below this probability are set to zero after each level [-]
FFT_NOISE_REL = 1e-14  # FFT outputs below this times the column maximum are round-off [-]
DEFAULT_FFT_MIN_TAPS = 64  # taps of a negative part applied directly; the rest by FFT
DEFAULT_MARGIN_DECADES = 4.0  # extended lattice beyond each grid edge [decades]
SAMPLE_MIN_SIGMA = 0.75  # sampled kernels when std(ln 2m) >= this many lattice spacings
_LN10 = math.log(10.0)


@dataclass(frozen=True, eq=False)
class LatticeKernel:
    """Lattice weights of one part of an increment: ``weights[t]`` goes to lattice offset
    ``start + t`` from the parent (probability, dimensionless)."""

    start: int
    weights: np.ndarray

    @property
    def stop(self) -> int:
        """One past the last lattice offset."""
        return self.start + self.weights.size


@dataclass(frozen=True, eq=False)
class ExactLevel:
    """One level of the exact solution (MODEL.md §5).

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


@dataclass(frozen=True, eq=False)
class ExactResult:
    """Exact one-point distribution for levels ``N = 1..levels`` (MODEL.md §5).

    ``probability`` (levels, bins, bins) float64; ``lost`` (levels, 2, 2) probability off the grid
    [level, axis (C, S), (under, over)]; ``off_grid`` (levels,) probability off the grid on either
    axis; ``truncated`` (levels,) cumulative probability removed (pruning below ``PRUNE_TOL``,
    FFT round-off); ``mean`` (levels, 2) ``(E[C], E[S])`` over the extended lattice. Index 0 is
    level 1. ``params`` are the model parameters it was computed with.
    """

    St_L: float
    grid: BinGrid
    params: ModelParameters
    probability: np.ndarray
    lost: np.ndarray
    off_grid: np.ndarray
    truncated: np.ndarray
    mean: np.ndarray

    @property
    def levels(self) -> int:
        """Number of levels stored."""
        return int(self.probability.shape[0])


# ---------------------------------------------------------------------------------------------
# Kernels


def origin_position(grid: BinGrid) -> tuple[int, float]:
    """Lattice position of ``log10 = 0`` (level 0, ``C = S = 1``): ``(i0, delta)``.

    The origin sits at fractional centre index ``i0 + delta``, ``0 <= delta < 1`` (bin ``i`` has its
    centre at index ``i``). ``delta = 1/2`` for the default grid, where ``C = 1`` is a bin edge.
    """
    u0 = (0.0 - grid.log10_min) / grid.width - 0.5
    i0 = math.floor(u0)
    delta = u0 - i0
    # Snap round-off so that an origin on a centre is exactly on it (and on an edge exactly 1/2).
    for target in (0.0, 0.5, 1.0):
        if abs(delta - target) < 1e-9:
            delta = target
    if delta == 1.0:
        i0, delta = i0 + 1, 0.0
    return int(i0), float(delta)


def _cic_weights(
    k_lo: int,
    k_hi: int,
    x_lat: np.ndarray,
    prob: np.ndarray,
    tilt: np.ndarray,
) -> np.ndarray:
    """Cloud-in-cell weights on lattice points ``k_lo..k_hi`` from per-interval moments.

    ``prob[k]`` and ``tilt[k]`` are the probability and ``E[e^x; x in interval]`` of the part of
    the increment between lattice points ``x_lat[k]`` and ``x_lat[k+1]``.
    """
    ea = np.exp(x_lat[:-1])
    eb = np.exp(x_lat[1:])
    # Share to the upper point: preserves both the mass and E[e^x] of the interval.
    to_b = (tilt - ea * prob) / (eb - ea)
    to_b = np.clip(to_b, 0.0, prob)
    to_a = prob - to_b
    w = np.zeros(k_hi - k_lo + 1)
    w[:-1] += to_a
    w[1:] += to_b
    return w


def increment_sigma(beta: float) -> float:
    """Standard deviation of ``x = ln(2m)`` for ``m ~ Beta(beta, beta)``,
    ``sqrt(psi'(beta) - psi'(2 beta))`` [units of ln]."""
    b = float(beta)
    return math.sqrt(float(special.polygamma(1, b) - special.polygamma(1, 2.0 * b)))


def increment_kernels(
    beta: float,
    h_ln: float,
    delta: float = 0.0,
    tail_tol: float = KERNEL_TAIL_TOL,
    method: str = "auto",
) -> tuple[LatticeKernel, LatticeKernel]:
    """Lattice kernels ``(positive, negative)`` of the increment ``x = ln(2m)`` (MODEL.md §5).

    ``m ~ Beta(beta, beta)`` (MODEL.md §3); the positive part is ``x in (0, ln 2]`` (``m > 1/2``),
    the negative part ``x < 0``; each has mass exactly 1/2 and together they have
    ``E[e^x] = E[2m] = 1`` exactly. Lattice offset ``k`` is the point ``x_k = (k - delta) h_ln``
    relative to the parent [``h_ln`` in units of ln]; tails with probability below ``tail_tol``
    are left out. ``method``:

    * ``"sampled"``: the density sampled at the lattice points (trapezoidal rule), normalised and
      exponentially tilted by a tiny amount so that mass and ``E[e^x]`` are exact, then split at
      0 so that each part has mass 1/2. Keeps the variance of ``x`` to ``<~ 0.02 h^2`` (spectral
      accuracy of the trapezoidal rule for a smooth density); the parts' own exponential moments
      are then exact only to ``O(h^2)``.
    * ``"cic"``: moment-preserving cloud in cell (module docstring); every part's mass and
      ``E[e^x]`` exact, for any kernel width, but adds ``~h^2/6`` to the variance of ``x``.
    * ``"auto"`` (default): ``"sampled"`` when the increment's standard deviation is at least
      ``SAMPLE_MIN_SIGMA`` lattice spacings, otherwise ``"cic"``.
    """
    b = float(beta)
    if not b > 0.0:
        raise ValueError(f"beta must be positive, got {beta!r}")
    if not h_ln > 0.0:
        raise ValueError(f"lattice spacing must be positive, got {h_ln!r}")
    if method not in ("auto", "cic", "sampled"):
        raise ValueError(f"method must be 'auto', 'cic' or 'sampled', got {method!r}")
    m_tail = float(special.betaincinv(b, b, tail_tol))  # lower quantile; upper is 1 - m_tail
    x_lo = math.log(2.0 * m_tail) if m_tail > 0.0 else -745.0
    x_hi = math.log(2.0 * (1.0 - m_tail))
    if method == "sampled" or (
        method == "auto" and increment_sigma(b) >= SAMPLE_MIN_SIGMA * h_ln
    ):
        sampled = _sampled_kernels(b, h_ln, delta, x_lo, x_hi)
        if sampled is not None:
            return sampled
        if method == "sampled":
            raise ValueError(f"beta={b} is too narrow for a sampled kernel at h={h_ln}")
    return _cic_kernels(b, h_ln, delta, x_lo, x_hi)


def _cic_kernels(
    b: float, h_ln: float, delta: float, x_lo: float, x_hi: float
) -> tuple[LatticeKernel, LatticeKernel]:
    """Cloud-in-cell kernels: per part, mass and ``E[e^x]`` integrated in closed form."""

    def lattice(lo: float, hi: float) -> tuple[int, int, np.ndarray, np.ndarray]:
        k_lo = math.floor(lo / h_ln + delta)
        k_hi = math.ceil(hi / h_ln + delta)
        k_hi = max(k_hi, k_lo + 1)
        x_lat = (np.arange(k_lo, k_hi + 1) - delta) * h_ln
        return k_lo, k_hi, x_lat, np.clip(x_lat, lo, hi)

    # Negative part, m in (0, 1/2): lower regularised incomplete beta functions.
    k_lo, k_hi, x_lat, x_cut = lattice(x_lo, 0.0)
    m = np.clip(0.5 * np.exp(x_cut), 0.0, 0.5)
    cdf = special.betainc(b, b, m)
    tcdf = special.betainc(b + 1.0, b, m)  # E[2m; m' <= m]
    cdf[x_cut >= 0.0] = 0.5  # exact value at m = 1/2 by symmetry
    neg = _cic_weights(k_lo, k_hi, x_lat, np.diff(cdf), np.diff(tcdf))
    negative = _trimmed(k_lo, neg)

    # Positive part, m in (1/2, 1]: complementary functions keep precision near m = 1.
    k_lo, k_hi, x_lat, x_cut = lattice(0.0, x_hi)
    m = np.clip(0.5 * np.exp(x_cut), 0.5, 1.0)
    ccdf = special.betaincc(b, b, m)
    tccdf = special.betaincc(b + 1.0, b, m)  # E[2m; m' > m]
    ccdf[x_cut <= 0.0] = 0.5
    pos = _cic_weights(k_lo, k_hi, x_lat, -np.diff(ccdf), -np.diff(tccdf))
    positive = _trimmed(k_lo, pos)
    return positive, negative


def _tilt_to_unit_exp_mean(x: np.ndarray, parts: list[np.ndarray]) -> list[np.ndarray] | None:
    """Tilt every part by the same ``e^(theta x)``, each renormalised to mass 1/2, so that the
    total ``E[e^x]`` is 1 (Newton's method; ``theta`` is tiny when the input is nearly exact)."""
    ex = np.exp(x)
    theta = 0.0
    best = (math.inf, 0.0)
    for _ in range(50):
        mean, slope = 0.0, 0.0
        for w in parts:
            wt = w * np.exp(theta * x)
            z = wt.sum()
            if not z > 0.0:
                return None
            mu = float((wt * ex).sum() / z)
            mean += 0.5 * mu
            # d/dtheta of E_theta[e^x] = Cov_theta(x, e^x)
            slope += 0.5 * float((wt * x * ex).sum() / z - mu * (wt * x).sum() / z)
        err = mean - 1.0
        if abs(err) < best[0]:
            best = (abs(err), theta)
        if abs(err) <= 2e-16 or not slope > 0.0:
            break
        theta -= err / slope
    if best[0] > 1e-14:
        return None
    theta = best[1]
    out = []
    for w in parts:
        wt = w * np.exp(theta * x)
        out.append(wt * (0.5 / wt.sum()))
    return out


def _sampled_kernels(
    b: float, h_ln: float, delta: float, x_lo: float, x_hi: float
) -> tuple[LatticeKernel, LatticeKernel] | None:
    """Trapezoidal (point-sampled) kernels; ``None`` if the lattice cannot hold them."""
    k_lo = math.floor(x_lo / h_ln + delta)
    k_hi = math.ceil(x_hi / h_ln + delta)
    k = np.arange(k_lo, k_hi + 1)
    x = (k - delta) * h_ln
    inside = (x > x_lo) & (x < x_hi)
    # log density of x = ln 2m: ln f(m) + ln m, m = e^x / 2 (dm/dx = m)
    log_norm = special.gammaln(2.0 * b) - 2.0 * special.gammaln(b)
    xi = x[inside]
    log_m = xi - math.log(2.0)
    log_1m = np.log1p(-0.5 * np.exp(xi))
    f = np.zeros(x.size)
    f[inside] = np.exp(log_norm + (b - 1.0) * (log_m + log_1m) + log_m) * h_ln
    if not f.sum() > 0.0:
        return None
    f /= f.sum()
    # Exact mass and E[e^x] for the whole increment, by a (tiny) exponential tilt.
    tilted = _tilt_to_unit_exp_mean(x, [0.5 * f, 0.5 * f])
    if tilted is None:
        return None
    f = tilted[0] + tilted[1]
    if delta == 0.0:
        # x = 0 is a lattice point shared by both parts: give the positive part what it needs there
        # for mass 1/2. The whole increment is unchanged.
        i0 = int(-k_lo)
        pos, neg = f.copy(), f.copy()
        pos[:i0] = 0.0
        neg[i0 + 1 :] = 0.0
        pos[i0] = 0.5 - pos[i0 + 1 :].sum()
        neg[i0] = f[i0] - pos[i0]
        if pos[i0] < 0.0 or neg[i0] < 0.0:
            return None
        # Renormalise away rounding (the sum of f is 1 to rounding).
        pos *= 0.5 / pos.sum()
        neg *= 0.5 / neg.sum()
    else:
        # No lattice point at 0: scale each side to mass 1/2 (an O(h^2) change) and re-tilt.
        pos = np.where(x > 0.0, f, 0.0)
        neg = np.where(x < 0.0, f, 0.0)
        if not (pos.sum() > 0.0 and neg.sum() > 0.0):
            return None
        parts = _tilt_to_unit_exp_mean(x, [pos, neg])
        if parts is None:
            return None
        pos, neg = parts
    return _trimmed(k_lo, pos), _trimmed(k_lo, neg)


def _trimmed(start: int, w: np.ndarray) -> LatticeKernel:
    """Drop exactly-zero leading and trailing weights."""
    nz = np.flatnonzero(w > 0.0)
    if nz.size == 0:
        return LatticeKernel(start, np.zeros(1))
    return LatticeKernel(start + int(nz[0]), np.ascontiguousarray(w[nz[0] : nz[-1] + 1]))


def _level_kernels(
    St_L: float,
    parent_level: int,
    h_ln: float,
    delta: float,
    method: str,
    params: ModelParameters,
) -> tuple[LatticeKernel, LatticeKernel, LatticeKernel, LatticeKernel]:
    """``(f+, f-, g+, g-)`` for the split of level ``parent_level`` (MODEL.md §3.4), with the
    multiplier widths and scales of ``params``."""
    bc, bs = split_betas(St_L, parent_level, params)
    fp, fm = increment_kernels(float(bc), h_ln, delta, method=method)
    gp, gm = increment_kernels(float(bs), h_ln, delta, method=method)
    return fp, fm, gp, gm


# ---------------------------------------------------------------------------------------------
# Hot kernels (numba; compiled lazily on first use, cached on disk)


@njit(cache=True, fastmath={"contract"})
def _conv_rows_into(p, n1, k, out1, s1, out2, s2, row_offset):  # type: ignore[no-untyped-def]
    """``out1[row_offset + i + t, :n1] += s1 k[t] p[i, :n1]``, and the same into ``out2`` with
    ``s2``: direct convolution along axis 0 (C), both outputs from one pass over ``p``.

    Each output row is accumulated in a buffer, four taps per sweep (fewer loads and stores per
    multiply-add); ``contract`` only lets LLVM fuse multiply-adds (no reassociation).
    """
    n0 = p.shape[0]
    nk = k.size
    acc = np.empty(n1)
    for io in range(n0 + nk - 1):
        t_lo = max(0, io - n0 + 1)
        t_hi = min(nk, io + 1)
        acc[:] = 0.0
        t = t_lo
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
        for j in range(n1):
            o1[j] += s1 * acc[j]
            o2[j] += s2 * acc[j]


@njit(cache=True, fastmath={"contract"})
def _conv_cols_into(p, n1, k, out, col_offset):  # type: ignore[no-untyped-def]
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


@njit(cache=True)
def _add_clean_rows(a, length, rel, out1, s1, out2, s2, row_offset):  # type: ignore[no-untyped-def]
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
def _add_clean_cols(a, length, rel, out, col_offset):  # type: ignore[no-untyped-def]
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
def _prune_bbox(p, tol):  # type: ignore[no-untyped-def]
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
    pk = sfft.rfft(p, n=nfft, axis=axis, workers=1)
    kk = sfft.rfft(k, n=nfft, workers=1)
    pk *= kk[:, None] if axis == 0 else kk[None, :]
    return sfft.irfft(pk, n=nfft, axis=axis, workers=1, overwrite_x=True)


# ---------------------------------------------------------------------------------------------
# The solver


@dataclass
class _State:
    p: np.ndarray  # working array on the extended lattice (C-contiguous)
    r0: int  # lattice row index (C bin index) of p[0]
    c0: int  # lattice column index (S bin index) of p[:, 0]
    absorbed: np.ndarray  # (2, 2) cumulative probability absorbed at the hard limits
    truncated: float  # cumulative probability removed


def _split_far(k: LatticeKernel, near_taps: int) -> tuple[LatticeKernel, LatticeKernel | None]:
    """Split a negative-part kernel into its ``near_taps`` taps next to 0 (direct) and the far
    tail (FFT), or return it whole if it is short."""
    if k.weights.size <= near_taps:
        return k, None
    cut = k.weights.size - near_taps
    near = LatticeKernel(k.start + cut, k.weights[cut:])
    far = LatticeKernel(k.start, np.ascontiguousarray(k.weights[:cut]))
    return near, far


def _step(
    st: _State,
    kernels: tuple[LatticeKernel, LatticeKernel, LatticeKernel, LatticeKernel],
    gamma: float,
    fft_min_taps: int,
) -> None:
    """Advance the working array by one split (MODEL.md §5; module docstring).

    The negative parts ``f-``, ``g-`` longer than ``fft_min_taps`` are split: their
    ``fft_min_taps`` taps next to 0, which carry almost all of the mass, are applied directly
    (exact to rounding in every cell), only the far tail by FFT. FFT round-off is absolute, of
    order 1e-16 of the largest value of a transformed line, so it is then 1e-16 of the (small)
    far-tail contribution; its values below ``FFT_NOISE_REL`` of their line maximum are dropped.
    This keeps the sparse upper tails, which carry E[S] with weights up to 1e10, clean.
    """
    fp, fm, gp, gm = kernels
    fm_near, fm_far = _split_far(fm, fft_min_taps)
    gm_near, gm_far = _split_far(gm, fft_min_taps)
    p = st.p
    n0, n1 = p.shape
    same, cross = 2.0 * gamma, 2.0 * (1.0 - gamma)

    # Along C: B1 = same f+ * P + cross f- * P, B2 = cross f+ * P + same f- * P.
    u_lo = min(fp.start, fm.start)
    u_hi = max(fp.stop, fm.stop) - 1 + n0
    nu = u_hi - u_lo
    b1 = np.zeros((nu, n1))
    # B2 is allocated with the padded FFT length along S so that its transform needs no copy.
    if gm_far is not None:
        nfft_s = sfft.next_fast_len(n1 + gm_far.weights.size - 1, real=True)
    else:
        nfft_s = n1
    b2 = np.zeros((nu, nfft_s))
    _conv_rows_into(p, n1, fp.weights, b1, same, b2, cross, fp.start - u_lo)
    _conv_rows_into(p, n1, fm_near.weights, b1, cross, b2, same, fm_near.start - u_lo)
    if fm_far is not None:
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
    if gm_far is not None:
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
    grid_p = np.zeros((bins, bins))
    if g_r[1] > g_r[0] and g_c[1] > g_c[0]:
        grid_p[st.r0 + g_r[0] : st.r0 + g_r[1], st.c0 + g_c[0] : st.c0 + g_c[1]] = p[
            g_r[0] : g_r[1], g_c[0] : g_c[1]
        ]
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
    """Stream the exact solution level by level, ``N = 1..levels`` (MODEL.md §5).

    Each yielded :class:`ExactLevel` owns a fresh ``(bins, bins)`` array, so a caller can write it
    and drop it (peak memory: a few working arrays of about the support size). ``params`` are
    the model parameters: the anticorrelation ``params.gamma`` (MODEL.md §3.3) and the multiplier
    widths and scales (§3.1–3.2) come from it. ``fft_min_taps`` how many taps next to 0 of a
    negative part are applied directly (the rest of a longer tail goes by FFT), ``margin_bins``
    the extension of the lattice beyond each grid edge (default
    :data:`DEFAULT_MARGIN_DECADES` decades), ``kernel_method`` the increment discretisation
    (:func:`increment_kernels`).
    """
    _check_args(levels, params)
    bins = grid.bins
    if margin_bins is None:
        margin_bins = math.ceil(DEFAULT_MARGIN_DECADES / grid.width)
    lo, hi = -int(margin_bins), bins + int(margin_bins)
    h_ln = grid.width * _LN10
    i0, delta = origin_position(grid)
    if not lo <= i0 < hi:
        raise ValueError("log10 = 0 (level 0) must lie within the grid plus its margin")
    st = _State(np.ones((1, 1)), i0, i0, np.zeros((2, 2)), 0.0)
    for N in range(1, int(levels) + 1):
        # The first split maps the level-0 delta (at fractional position i0 + delta) onto centres.
        kernels = _level_kernels(
            St_L, N - 1, h_ln, delta if N == 1 else 0.0, kernel_method, params
        )
        _step(st, kernels, params.gamma, fft_min_taps)
        _cleanup(st, lo, hi)
        yield _report(st, N, grid)


def exact_level_probabilities(
    St_L: float,
    levels: int,
    grid: BinGrid,
    *,
    params: ModelParameters = DEFAULT_PARAMETERS,
) -> Iterator[tuple[int, np.ndarray]]:
    """Yield ``(N, P_N)`` for ``N = 1..levels``: ``P_N`` float64 ``(bins, bins)`` [i_C, j_S], the
    probability per bin of ``(log10 C, log10 S)`` at level ``N`` (MODEL.md §5). Streaming: each
    array is fresh and can be written and dropped by the caller."""
    for lev in exact_levels(St_L, levels, grid, params=params):
        yield lev.N, lev.probability


def exact_distribution(
    St_L: float,
    levels: int,
    grid: BinGrid,
    *,
    params: ModelParameters = DEFAULT_PARAMETERS,
    fft_min_taps: int = DEFAULT_FFT_MIN_TAPS,
    margin_bins: int | None = None,
    kernel_method: str = "auto",
) -> ExactResult:
    """All levels of the exact solution in memory (``levels * bins^2 * 8`` bytes; MODEL.md §5)."""
    _check_args(levels, params)
    prob = np.empty((int(levels), grid.bins, grid.bins))
    lost = np.empty((int(levels), 2, 2))
    off = np.empty(int(levels))
    trunc = np.empty(int(levels))
    mean = np.empty((int(levels), 2))
    for lev in exact_levels(
        St_L,
        levels,
        grid,
        params=params,
        fft_min_taps=fft_min_taps,
        margin_bins=margin_bins,
        kernel_method=kernel_method,
    ):
        k = lev.N - 1
        prob[k] = lev.probability
        lost[k] = lev.lost
        off[k] = lev.off_grid
        trunc[k] = lev.truncated
        mean[k] = lev.mean
    return ExactResult(float(St_L), grid, params, prob, lost, off, trunc, mean)


# ---------------------------------------------------------------------------------------------
# Slow reference


def _dense_kernel_2d(
    kernels: tuple[LatticeKernel, LatticeKernel, LatticeKernel, LatticeKernel], gamma: float
) -> tuple[int, int, np.ndarray]:
    """The full 2-D lattice kernel ``K[a, b]`` (MODEL.md §5) from its four separable terms."""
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
    h_ln = grid.width * _LN10
    i0, delta = origin_position(grid)
    p = np.zeros((n, n))
    p[i0 + m, i0 + m] = 1.0
    for N in range(1, int(levels) + 1):
        kernels = _level_kernels(
            St_L, N - 1, h_ln, delta if N == 1 else 0.0, kernel_method, params
        )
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
