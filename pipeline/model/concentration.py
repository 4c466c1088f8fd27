"""Mass-weighted particle concentration statistics of one cascade level
(docs/model.md#concentration, HC20 §3.5).

For the marginal distribution ``P_C`` of the concentration factor ``C`` at one level, the fraction
of particles in regions denser than ``C`` is mass-weighted,

    F_p(>C) = sum_{C_i > C} C_i P_i / sum_i C_i P_i,

with each bin represented by its centre ``C_i = 10**c_i`` (as everywhere downstream of the grid,
docs/model.md#monte-carlo). The inverse, the concentration exceeded by a fraction ``F`` of the
particles, is the question scientists ask ("where do 1% of chondrules sit?").
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from pipeline.model.grid import BinGrid
from pipeline.model.multipliers import level_from_scale_ratio

__all__ = [
    "c_marginal",
    "concentration_exceeded_by",
    "level_for_scale",
    "mass_weighted_exceedance",
]


def c_marginal(P: ArrayLike) -> np.ndarray:
    """Marginal distribution of log10 C: ``P`` summed over the S axis (the last axis) [-].

    ``P`` has layout ``[..., i_C, j_S]``; the result has shape ``[..., i_C]``.
    """
    P = np.asarray(P, dtype=np.float64)
    if P.ndim < 2:
        raise ValueError("P needs at least two axes [..., i_C, j_S]")
    return P.sum(axis=-1)


def _check_marginal(grid: BinGrid, P_C: ArrayLike) -> np.ndarray:
    P_C = np.asarray(P_C, dtype=np.float64)
    if P_C.ndim < 1 or P_C.shape[-1] != grid.bins:
        raise ValueError(f"P_C must have a last axis of {grid.bins} bins, got shape {P_C.shape}")
    if not np.isfinite(P_C).all() or (P_C < 0).any():
        raise ValueError("P_C must be finite and non-negative")
    return P_C


def _exclusive_suffix_fraction(grid: BinGrid, P_C: np.ndarray) -> np.ndarray:
    """``sum_{k > i} C_k P_k / sum_k C_k P_k`` along the last axis (NaN where the sum is 0)."""
    w = np.power(10.0, grid.centers) * P_C  # mass per bin, up to the common factor <Phi>
    # Suffix sums (reverse cumulative sums) of non-negative terms: the small-F tail, which is
    # what the inverse is asked about, keeps full relative precision (no 1 - cumsum).
    inclusive = np.cumsum(w[..., ::-1], axis=-1)[..., ::-1]
    exclusive = np.zeros_like(inclusive)
    exclusive[..., :-1] = inclusive[..., 1:]
    total = inclusive[..., :1]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total > 0.0, exclusive / np.where(total > 0.0, total, 1.0), np.nan)


def mass_weighted_exceedance(grid: BinGrid, P_C: ArrayLike) -> np.ndarray:
    """``F_p(>C_i)`` at every bin centre (docs/model.md#concentration, HC20 §3.5) [-].

    ``F_p(>C_i) = sum_{C_k > C_i} C_k P_k / sum_k C_k P_k`` (strictly greater: bin ``i``'s own
    mass is not counted). ``P_C`` has shape ``[..., bins]`` (need not be normalised; must be
    >= 0); the result has the same shape, is non-increasing along the last axis, ends at 0 in the
    top bin and is NaN where ``P_C`` carries no mass at all.
    """
    P_C = _check_marginal(grid, P_C)
    return _exclusive_suffix_fraction(grid, P_C)


def concentration_exceeded_by(grid: BinGrid, P_C: ArrayLike, fractions: ArrayLike) -> np.ndarray:
    """Concentration factor ``C`` with ``F_p(>C) = F`` for each ``F`` in ``fractions`` [-].

    docs/model.md#concentration (HC20 §3.5): the ``C`` exceeded by a mass fraction ``F`` of the
    particles.

    **Decision (interpolation)**: the nodes are ``(c_i, F_p(>C_i))`` at the bin centres, as
    returned by :func:`mass_weighted_exceedance`, plus ``(c_0 - width, 1)`` one bin below the
    grid; between consecutive nodes ``F`` is taken linear in log10 C. This is the cumulative mass
    curve obtained by spreading the mass of bin ``i`` uniformly in log10 C over
    ``(c_{i-1}, c_i]``; it passes exactly through the bin-centre values (so the inverse of an
    ``F_p(>C_i)`` returns ``C_i``), is continuous and monotone, and needs no logarithm of ``F``
    (which vanishes at the top of the grid). Its resolution is one bin width in log10 C. Where
    ``F_p`` is flat (empty bins), the largest ``C`` with that ``F`` is returned.

    Parameters
    ----------
    grid : the log10 C grid.
    P_C : (bins,) marginal probabilities of log10 C (:func:`c_marginal`), >= 0, some mass.
    fractions : mass fractions ``F``, each strictly inside (0, 1).

    Returns
    -------
    C (not log10) of the shape of ``fractions``.
    """
    P_C = _check_marginal(grid, P_C)
    if P_C.ndim != 1:
        raise ValueError("concentration_exceeded_by takes one marginal distribution (1-D P_C)")
    F = np.asarray(fractions, dtype=np.float64)
    if np.isnan(F).any() or (F <= 0.0).any() or (F >= 1.0).any():
        raise ValueError("fractions must lie strictly inside (0, 1)")
    F_nodes = _exclusive_suffix_fraction(grid, P_C)
    if np.isnan(F_nodes).any():
        raise ValueError("P_C carries no mass")
    x = np.concatenate(([grid.centers[0] - grid.width], grid.centers))  # log10 C nodes
    G = np.concatenate(([1.0], F_nodes))  # non-increasing, G[0] = 1, G[-1] = 0
    # m = the last node with G_m >= F (G non-increasing, so {m : G_m >= F} is a prefix);
    # G_{m+1} < F exists because G[-1] = 0 < F.
    m = np.searchsorted(-G, -F, side="right") - 1
    G_lo, G_hi = G[m], G[m + 1]
    t = (G_lo - F) / (G_lo - G_hi)  # in [0, 1): G_lo >= F > G_hi
    return np.power(10.0, x[m] + t * (x[m + 1] - x[m]))


def level_for_scale(ell_cm: ArrayLike, L_cm: ArrayLike) -> np.ndarray:
    """Nearest cascade level for a spatial scale: ``N = round(3 log2(L / l))``
    (docs/model.md#concentration).

    ``ell_cm`` [cm] the scale of interest, ``L_cm`` [cm] the largest eddy (``L = H alpha^(1/2)``,
    docs/model.md#nebula). Rounding is numpy's (half to even, via
    :func:`pipeline.model.multipliers.level_from_scale_ratio`, so the project has one rule).
    Raises ValueError when ``ell > L`` (that would be a level ``N < 0``) or ``ell <= 0``.
    Returns int64 (0-d for scalar input).
    """
    ell = np.asarray(ell_cm, dtype=np.float64)
    L = np.asarray(L_cm, dtype=np.float64)
    if np.isnan(ell).any() or np.isnan(L).any() or (ell <= 0).any() or (L <= 0).any():
        raise ValueError("ell_cm and L_cm must be positive")
    if (ell > L).any():
        raise ValueError("ell_cm must not exceed L_cm (the cascade starts at L, level N = 0)")
    return level_from_scale_ratio(ell / L)
