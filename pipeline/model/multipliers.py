"""Cascade levels, scales and the beta-distributed multipliers (docs/model.md#levels to
#multipliers, HC20 §2.1.1–2.1.2).

A level-``N`` cell has size ``l_N = 2^(-N/3) L``. A split hands fractions ``m`` and ``1 - m`` of a
cell's content to its two children, with ``m`` drawn from the symmetric beta distribution of
parameter ``beta``; ``beta_C`` (particle concentration) depends on the local Stokes number and the
scale, ``beta_S`` (enstrophy) on the scale only.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy import special

from pipeline.model.parameters import DEFAULT_PARAMETERS, ModelParameters

# HC20 §2.1.1, beta_C's Stokes-number factor (docs/model.md#beta-c). The widths and scales of
# HC20 §2.1.1–2.1.2 (beta_1, beta_2, beta_S1, l_1, l_2) are model parameters
# (pipeline.model.parameters), passed to every function here.
A1, A2, B1, B2 = 0.15, 0.45, -1.2, 1.55
ST_L_MIN = 1e-12
"""Smallest St_L accepted (spec, CLI). There ``beta_C`` ~ 4e14: the multipliers are 1/2 to ~1e-7
and the cascade no longer clusters; far below, ``(St/A1)^B1`` overflows float64 (HC20 §2.1.1)."""


def scale_ratio(N: ArrayLike) -> np.ndarray:
    """Cell size relative to the largest eddy, ``l_N / L = 2^(-N/3)`` (docs/model.md#levels) [-]."""
    return np.power(2.0, -np.asarray(N, dtype=np.float64) / 3.0)


def level_from_scale_ratio(l_over_L: ArrayLike) -> np.ndarray:
    """Nearest cascade level for a scale ``l / L``: ``N = round(3 log2(L / l))``
    (docs/model.md#concentration)."""
    r = np.asarray(l_over_L, dtype=np.float64)
    return np.rint(3.0 * np.log2(1.0 / r)).astype(np.int64)


def local_stokes_number(St_L: ArrayLike, N: ArrayLike) -> np.ndarray:
    """Stokes number at the scale of level ``N``, ``St_l = St_L 2^(2N/9)`` (docs/model.md#beta-c)
    [-]."""
    return np.asarray(St_L, dtype=np.float64) * np.power(
        2.0, 2.0 * np.asarray(N, dtype=np.float64) / 9.0
    )


def _piecewise_power_law(
    l_over_L: ArrayLike, beta_1: float, beta_2: float, ell_1: float, ell_2: float
) -> np.ndarray:
    """``beta_1 (l/l_1)^(log(beta_2/beta_1)/log(l_2/l_1))`` for ``l >= l_2``, else ``beta_2``.

    ``ell_1 = l_1/L`` and ``ell_2 = l_2/L`` (docs/model.md#beta-c: ``L/2`` and ``L/16``).
    """
    r = np.asarray(l_over_L, dtype=np.float64)
    exponent = np.log(beta_2 / beta_1) / np.log(ell_2 / ell_1)
    power_law = beta_1 * np.power(r / ell_1, exponent)
    # A tiny tolerance so that l_12 = L/16, computed as 2^(-12/3), takes the power-law branch
    # (where both branches agree anyway).
    return np.where(r >= ell_2 * (1.0 - 1e-12), power_law, beta_2)


def beta_min(N: ArrayLike, params: ModelParameters = DEFAULT_PARAMETERS) -> np.ndarray:
    """``beta_min(l_N)`` of the concentration multiplier (HC20 §2.1.1; docs/model.md#beta-c) [-].

    ``params.beta_1`` at ``l_1 = params.ell_1 L``, ``params.beta_2`` at ``l_2`` and below.
    """
    return _piecewise_power_law(
        scale_ratio(N), params.beta_1, params.beta_2, params.ell_1, params.ell_2
    )


def beta_C(
    St_L: ArrayLike, N: ArrayLike, params: ModelParameters = DEFAULT_PARAMETERS
) -> np.ndarray:
    """Beta parameter of the concentration multiplier at level ``N``, HC20 §2.1.1, beta_C [-].

    ``beta_C = [(St_l/a1)^b1 + (St_l/a2)^b2] beta_min(l_N)`` with ``St_l = St_L 2^(2N/9)``.
    """
    st = local_stokes_number(St_L, N)
    return (np.power(st / A1, B1) + np.power(st / A2, B2)) * beta_min(N, params)


def beta_S(N: ArrayLike, params: ModelParameters = DEFAULT_PARAMETERS) -> np.ndarray:
    """Beta parameter of the enstrophy multiplier at level ``N``, HC20 §2.1.2, beta_S [-].

    ``params.beta_S1`` at ``l_1``, ``params.beta_2`` at ``l_2`` and below.
    """
    return _piecewise_power_law(
        scale_ratio(N), params.beta_S1, params.beta_2, params.ell_1, params.ell_2
    )


def split_betas(
    St_L: ArrayLike, parent_level: ArrayLike, params: ModelParameters = DEFAULT_PARAMETERS
) -> tuple[np.ndarray, np.ndarray]:
    """``(beta_C, beta_S)`` used when a level-``N`` cell splits into two level-``N+1`` cells.

    **Decision (docs/model.md#parent-scale)**: the multipliers are evaluated at the *parent's* scale
    ``l_N``. This is the only place that convention is made; the Monte-Carlo kernel and the exact
    solver both call it (with the run's model parameters).
    """
    return beta_C(St_L, parent_level, params), beta_S(parent_level, params)


def beta_pdf(m: ArrayLike, beta: ArrayLike) -> np.ndarray:
    """Normalised symmetric beta density ``Gamma(2b)/Gamma(b)^2 (m(1-m))^(b-1)`` on [0, 1].

    docs/model.md#multipliers (HC20 §2.1.1's density, its normalisation typo corrected). Evaluated
    in log space so that ``beta`` up to 1e6 and beyond stays finite.
    """
    m = np.asarray(m, dtype=np.float64)
    b = np.asarray(beta, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        log_norm = special.gammaln(2.0 * b) - 2.0 * special.gammaln(b)
        # xlogy/xlog1py give 0 * log 0 = 0, so beta = 1 is the uniform density on all of [0, 1]
        log_pdf = log_norm + special.xlogy(b - 1.0, m) + special.xlog1py(b - 1.0, -m)
        pdf = np.exp(log_pdf)
    inside = (m >= 0.0) & (m <= 1.0)
    return np.where(inside, np.nan_to_num(pdf, nan=0.0, posinf=np.inf), 0.0)


def beta_cdf(m: ArrayLike, beta: ArrayLike) -> np.ndarray:
    """Cumulative distribution of the symmetric beta distribution (regularised incomplete beta)."""
    m = np.clip(np.asarray(m, dtype=np.float64), 0.0, 1.0)
    b = np.asarray(beta, dtype=np.float64)
    return special.betainc(b, b, m)


def beta_quantile(q: ArrayLike, beta: ArrayLike) -> np.ndarray:
    """Quantile (inverse cdf) of the symmetric beta distribution; exact for ``beta`` to 1e6+."""
    q = np.asarray(q, dtype=np.float64)
    b = np.asarray(beta, dtype=np.float64)
    return special.betaincinv(b, b, q)


def log_multiplier_cdf(x: ArrayLike, beta: ArrayLike) -> np.ndarray:
    """CDF of the log increment ``x = ln(2m)``, ``m ~ Beta(beta, beta)``: ``P(ln 2m <= x)``.

    Used by the exact solver (docs/model.md#exact-solver); puts probability 1/2 on either sign of
    ``x``.
    """
    x = np.asarray(x, dtype=np.float64)
    return beta_cdf(0.5 * np.exp(np.minimum(x, np.log(2.0))), beta)
