"""The question scientists ask of the cascade: which concentration do a fraction of the particles
exceed at a given scale? (docs/model.md#concentration, HC20 §3.5, Fig. 10)

For ``St_L``, ``alpha`` and a location, a spatial scale in km maps to the nearest cascade level,
``N = round(3 log2(L/l))`` with ``L = H alpha^(1/2)``; the exact C-marginal of that level (the
infinite-sample limit of docs/model.md#exact-solver) is then inverted for the mass-weighted
exceedance fraction ``F_p(>C)`` (docs/model.md#concentration).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from pipeline.model import concentration, nebula
from pipeline.model.constants import AU, KM
from pipeline.model.exact.lattice import (
    LN10,
    default_margin_bins,
    increment_kernels,
    origin_position,
)
from pipeline.model.grid import BinGrid
from pipeline.model.multipliers import ST_L_MIN, scale_ratio, split_betas


def exact_c_marginal(St_L: float, level: int, grid: BinGrid) -> np.ndarray:
    """Exact marginal distribution of log10 C at ``level`` on ``grid`` (per-bin probability).

    The C-marginal of the cascade is a 1-D random walk: the increments of ``ln C`` are
    independent of ``S`` and of the anticorrelation rule (docs/model.md#anticorrelation,
    #exact-solver), so the marginal is the repeated 1-D convolution with the density of ``ln(2
    m_C)``, discretised exactly like the 2-D solver (:func:`pipeline.model.exact.increment_kernels`:
    mass and ``E[C]`` preserved). Probability beyond the extended lattice is absorbed at its ends
    (it never returns).
    """
    if level < 1:
        raise ValueError(f"level must be >= 1, got {level}")
    h_ln = grid.width * LN10
    margin = default_margin_bins(grid)  # the 2-D solver's margin
    n = grid.bins + 2 * margin
    i0, delta = origin_position(grid)
    p = np.zeros(n)
    for parent in range(level):
        beta_c, _ = split_betas(St_L, parent)
        # The first split maps the level-0 delta (on a bin edge) onto centres: offset kernels.
        pos, neg = increment_kernels(float(beta_c), h_ln, delta if parent == 0 else 0.0)
        lo = min(pos.start, neg.start)
        hi = max(pos.stop, neg.stop)
        kernel = np.zeros(hi - lo)
        kernel[pos.start - lo : pos.stop - lo] += pos.weights
        kernel[neg.start - lo : neg.stop - lo] += neg.weights
        if parent == 0:
            q = np.zeros(n)
            idx = margin + i0 + np.arange(lo, hi)
            keep = (idx >= 0) & (idx < n)
            q[idx[keep]] = kernel[keep]
            p = q
            continue
        full = np.convolve(p, kernel)  # full[i + t] += p[i] * kernel[t]; offset lo
        q = np.zeros(n)
        # index in full of lattice point j: j - lo; fold what leaves the lattice onto its ends
        start = -lo
        q[:] = full[start : start + n] if start >= 0 else 0.0
        if start > 0:
            q[0] += full[:start].sum()
        tail = full[start + n :]
        if tail.size:
            q[-1] += tail.sum()
        p = q
    return p[margin : margin + grid.bins].copy()


def concentration_at_scale(
    St_L: float,
    alpha: float,
    region: str,
    ell_km: float,
    fractions: Sequence[float],
    a_au: float | None = None,
    bins: int = 2000,
    log10_range: tuple[float, float] = (-10.0, 10.0),
) -> dict[str, Any]:
    """Concentration ``C`` exceeded by each fraction ``F`` of the particles at scale ``ell_km``.

    Returns a JSON-ready dict: ``St_L``, ``alpha``, ``region``, ``a_au``, ``level`` (nearest
    ``N``), ``ell_km`` (that level's scale ``l_N``), ``requested_ell_km``, ``L_km``,
    ``fractions``, ``C`` (one per fraction), ``settling_factor`` ``H/h_d``
    (docs/model.md#concentration; the total enhancement over cosmic abundance is ``C * H/h_d *
    A/A_o``). Raises ValueError for non-physical arguments or a scale larger than ``L``.
    """
    if not ST_L_MIN <= St_L <= 10.0:
        raise ValueError(f"--St-L must lie in [{ST_L_MIN:g}, 10], got {St_L:g}")
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"--alpha must lie in (0, 1), got {alpha:g}")
    if not ell_km > 0.0 or not math.isfinite(ell_km):
        raise ValueError(f"--ell-km must be a positive length, got {ell_km:g}")
    f = [float(x) for x in fractions]
    if not f or any(not 0.0 < x < 1.0 for x in f):
        raise ValueError(f"--fractions must each lie in (0, 1), got {f}")
    reg = nebula.region(region)
    a = float(reg.a_au if a_au is None else a_au)
    if not a > 0.0:
        raise ValueError(f"--a-au must be positive, got {a:g}")
    a_cm = a * AU
    L = float(nebula.largest_eddy_scale(a_cm, alpha))
    if ell_km * KM > L:
        raise ValueError(
            f"--ell-km {ell_km:g} km is larger than the largest eddy L = {L / KM:.4g} km "
            f"(alpha = {alpha:g}, a = {a:g} AU)"
        )
    level = int(concentration.level_for_scale(ell_km * KM, L))
    grid = BinGrid(int(bins), float(log10_range[0]), float(log10_range[1]))
    if level == 0:
        C = [1.0] * len(f)  # level 0 is the unclustered largest eddy: C = 1 everywhere
    else:
        P_C = exact_c_marginal(St_L, level, grid)
        C = [float(c) for c in concentration.concentration_exceeded_by(grid, P_C, f)]
    H = float(nebula.scale_height(a_cm))
    h_d = float(nebula.particle_layer_thickness(a_cm, St_L, alpha))
    return {
        "St_L": float(St_L),
        "alpha": float(alpha),
        "region": reg.name,
        "a_au": a,
        "level": level,
        "ell_km": float(L * scale_ratio(level) / KM),
        "requested_ell_km": float(ell_km),
        "L_km": L / KM,
        "fractions": f,
        "C": C,
        "settling_factor": H / h_d,
    }
