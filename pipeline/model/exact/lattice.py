"""Lattice kernels of one split's increment ``x = ln(2m)`` (docs/model.md#exact-solver; module
docstring of
:mod:`pipeline.model.exact` for the discretisation decisions)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import special

from pipeline.model.grid import BinGrid
from pipeline.model.multipliers import split_betas
from pipeline.model.parameters import ModelParameters

KERNEL_TAIL_TOL = 1e-18  # probability of an increment tail left out of the lattice kernel [-]
DEFAULT_MARGIN_DECADES = 4.0  # extended lattice beyond each grid edge [decades]
SAMPLE_MIN_SIGMA = 0.75  # sampled kernels when std(ln 2m) >= this many lattice spacings
LN10 = math.log(10.0)


def default_margin_bins(grid: BinGrid) -> int:
    """Bins of lattice beyond each grid edge: :data:`DEFAULT_MARGIN_DECADES` on ``grid``."""
    return math.ceil(DEFAULT_MARGIN_DECADES / grid.width)


@dataclass(frozen=True)
class TailDensity:
    """Closed form of a sampled negative part: ``weights[t]`` is proportional to
    ``exp(rate x) (1 - e^x / 2)^power`` at ``x = (start + t - delta) h_ln``.

    That is the beta density of ``x = ln(2m)`` (``rate = beta``, ``power = beta - 1``) times the
    exponential tilt that makes the moments exact (``rate = beta + theta``). The solver expands it
    into a sum of geometric sequences to apply a long tail by recursion (:func:`tail_series`).
    """

    delta: float
    h_ln: float
    rate: float
    power: float


@dataclass(frozen=True, eq=False)
class LatticeKernel:
    """Lattice weights of one part of an increment: ``weights[t]`` goes to lattice offset
    ``start + t`` from the parent (probability, dimensionless); ``density`` their closed form,
    where there is one."""

    start: int
    weights: np.ndarray
    density: TailDensity | None = None

    @property
    def stop(self) -> int:
        """One past the last lattice offset."""
        return self.start + self.weights.size


SERIES_MAX_TERMS = 32  # a tail whose expansion needs this many terms (or more) is not expanded
# The expansion must reproduce every weight to this relative error [-]. Its own error is
# ~1e-14; at the far end of a tail of u taps, ratio^u adds ~u 2^-53 (1e-13 at 1700 taps),
# where the weights are ~1e-18 of those at the near end.
SERIES_REL_TOL = 1e-12


@dataclass(frozen=True, eq=False)
class TailSeries:
    """``weights[t] = sum_q amplitude[q] ratio[q]^(size - 1 - t)`` for ``t < size``: a kernel as a
    sum of geometric sequences that decay away from its last tap."""

    amplitude: np.ndarray
    ratio: np.ndarray
    size: int

    @property
    def beyond(self) -> np.ndarray:
        """``amplitude ratio^size``: each sequence's continuation past the first tap, which a
        recursion over an unbounded sequence must take off again."""
        return self.amplitude * self.ratio**self.size


def tail_series(k: LatticeKernel) -> TailSeries | None:
    """``k`` (the far part of a negative part with a :class:`TailDensity`) as a sum of geometric
    sequences, or None if it has no closed form or the expansion misses a weight by more than
    :data:`SERIES_REL_TOL`.

    With ``x_n`` the last tap's position and ``u = size - 1 - t``, ``x = x_n - u h``, the binomial
    series ``(1 - e^x/2)^power = sum_q C(power, q) (-e^x/2)^q`` (convergent: ``e^x/2 < 1/2``) turns
    ``exp(rate x) (1 - e^x/2)^power`` into ``sum_q c_q exp((rate + q) x_n) e^(-(rate + q) h u)``;
    its terms fall off as ``(e^x_n / 2)^q`` (a polynomial when ``power`` is a whole number).
    """
    d = k.density
    if d is None or k.weights.size < 2 or not np.all(k.weights > 0.0):
        return None
    x = (k.start + np.arange(k.weights.size) - d.delta) * d.h_ln
    x_n = float(x[-1])
    if not x_n < 0.0:
        return None
    shape_n = math.exp(d.rate * x_n) * (1.0 - 0.5 * math.exp(x_n)) ** d.power
    scale = float(k.weights[-1]) / shape_n
    q = np.arange(SERIES_MAX_TERMS)
    coef = special.binom(d.power, q) * (-0.5 * math.exp(x_n)) ** q
    keep = np.flatnonzero(np.abs(coef) > 1e-18 * abs(coef[0]))
    terms = int(keep[-1]) + 1
    if terms == SERIES_MAX_TERMS:
        return None  # not converged within the cap
    q = q[:terms]
    amplitude = scale * coef[:terms] * math.exp(d.rate * x_n)
    ratio = np.exp(-(d.rate + q) * d.h_ln)
    u = (k.weights.size - 1 - np.arange(k.weights.size))[:, None]
    model = (amplitude[None, :] * ratio[None, :] ** u).sum(axis=1)
    # The rounding of each ratio repeats at every tap, a bias of ~1e-15 of the tail's mass that
    # would add up over the levels; one common factor gives the series the tail's mass exactly.
    to_mass = float(k.weights.sum()) / float(model.sum())
    amplitude *= to_mass
    model *= to_mass
    if not np.max(np.abs(model / k.weights - 1.0)) <= SERIES_REL_TOL:
        return None
    return TailSeries(amplitude, ratio, int(k.weights.size))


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
    """Lattice kernels ``(positive, negative)`` of the increment ``x = ln(2m)``
    (docs/model.md#exact-solver).

    ``m ~ Beta(beta, beta)`` (docs/model.md#multipliers); the positive part is ``x in (0, ln 2]``
    (``m > 1/2``), the negative part ``x < 0``; each has mass exactly 1/2 and together they have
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
    if method == "sampled" or (method == "auto" and increment_sigma(b) >= SAMPLE_MIN_SIGMA * h_ln):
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


def _tilt_to_unit_exp_mean(
    x: np.ndarray, parts: list[np.ndarray]
) -> tuple[list[np.ndarray], float] | None:
    """Tilt every part by the same ``e^(theta x)``, each renormalised to mass 1/2, so that the
    total ``E[e^x]`` is 1 (Newton's method; ``theta`` is tiny when the input is nearly exact).
    Returns the tilted parts and ``theta``."""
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
    return out, theta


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
    (f_pos, f_neg), theta = tilted
    f = f_pos + f_neg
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
        (pos, neg), theta_2 = parts
        theta += theta_2
    # The negative part is the density times both tilts (its x = 0 weight, if any, excepted).
    density = TailDensity(float(delta), float(h_ln), b + theta, b - 1.0)
    return _trimmed(k_lo, pos), _trimmed(k_lo, neg, density)


def _trimmed(start: int, w: np.ndarray, density: TailDensity | None = None) -> LatticeKernel:
    """Drop exactly-zero leading and trailing weights."""
    nz = np.flatnonzero(w > 0.0)
    if nz.size == 0:
        return LatticeKernel(start, np.zeros(1))
    trimmed = np.ascontiguousarray(w[nz[0] : nz[-1] + 1])
    return LatticeKernel(start + int(nz[0]), trimmed, density)


def _level_kernels(
    St_L: float,
    parent_level: int,
    h_ln: float,
    delta: float,
    method: str,
    params: ModelParameters,
) -> tuple[LatticeKernel, LatticeKernel, LatticeKernel, LatticeKernel]:
    """``(f+, f-, g+, g-)`` for the split of level ``parent_level`` (docs/model.md#parent-scale),
    with the
    multiplier widths and scales of ``params``."""
    bc, bs = split_betas(St_L, parent_level, params)
    fp, fm = increment_kernels(float(bc), h_ln, delta, method=method)
    gp, gm = increment_kernels(float(bs), h_ln, delta, method=method)
    return fp, fm, gp, gm
