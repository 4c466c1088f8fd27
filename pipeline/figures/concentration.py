"""Figure ``concentration``: mass-weighted concentration statistics ``F_p(>C)`` (HC20 Fig. 10).

For each ``St_L`` (one panel each), each spatial scale ``l`` (colour) and each ``alpha`` (line
style), the fraction of particles in regions denser than ``C``,
``F_p(>C) = sum_{C_i > C} C_i P_i / sum_i C_i P_i`` (docs/model.md#concentration), on the exact
1-D C-marginal of the level nearest to ``l`` (``N = round(3 log2(L/l))``, ``L = H alpha^(1/2)``).
No run is needed: the marginal is computed directly (docs/model.md#exact-solver).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from matplotlib.figure import Figure

from pipeline.figures._common import (
    FONT_LEGEND,
    FONT_TITLE,
    OKABE_ITO,
    fmt,
    new_figure,
    style_axes,
)
from pipeline.model import concentration, concentration_query, drag, nebula
from pipeline.model.constants import KM
from pipeline.model.grid import BinGrid

LINESTYLES = ("-", "--", ":", "-.")
#: Smallest F_p drawn (the y axis is logarithmic).
F_FLOOR = 1e-6


@dataclass(frozen=True)
class ExceedanceCurve:
    """``F_p(>C)`` at the bin centres of one level (docs/model.md#concentration)."""

    St_L: float
    alpha: float
    ell_km: float
    level: int
    log10_C: np.ndarray
    F_p: np.ndarray


def exceedance_curve(
    St_L: float, alpha: float, ell_km: float, region: nebula.Region, grid: BinGrid
) -> ExceedanceCurve:
    """The curve of one ``(St_L, alpha, l)`` at the region's distance.

    Raises ValueError when ``l`` is larger than the largest eddy ``L`` or maps to level 0 (where
    ``C = 1`` everywhere and there is no curve to draw).
    """
    L = float(nebula.largest_eddy_scale(region.a_cm, alpha, law=region.law))
    if ell_km * KM > L:
        raise ValueError(
            f"scale {ell_km:g} km exceeds the largest eddy L = {L / KM:.4g} km (alpha={alpha:g})"
        )
    level = int(concentration.level_for_scale(ell_km * KM, L))
    if level < 1:
        raise ValueError(f"scale {ell_km:g} km maps to level 0 (alpha={alpha:g}): C = 1 there")
    P_C = concentration_query.exact_c_marginal(St_L, level, grid)
    F = concentration.mass_weighted_exceedance(grid, P_C)
    return ExceedanceCurve(St_L, alpha, ell_km, level, grid.centers, F)


#: HC20 §3.5 gives its particle radii for ten times the MMSN gas at the region's distance.
PANEL_RADIUS_F_RHO = 10.0


def concentration_figure(
    St_L: Sequence[float],
    alpha: Sequence[float],
    ell_km: Sequence[float],
    region: nebula.Region,
    grid: BinGrid | None = None,
    F_rho: float = PANEL_RADIUS_F_RHO,
) -> Figure:
    """``F_p(>C)`` against ``C``: one panel per ``St_L``, colour by scale, style by ``alpha``.

    Parameters
    ----------
    St_L : Stokes numbers (one panel each).
    alpha : turbulence parameters (HC20 Fig. 10 shows two), one line style each.
    ell_km : spatial scales [km], one colour each.
    region : where ``L = H alpha^(1/2)`` is evaluated (docs/model.md#nebula).
    grid : the log10 C grid of the marginal (default 2000 bins over [-10, 10]).
    F_rho : the gas of the particle radius in each panel's title (HC20 Fig. 10 gives it; §3.5
        evaluates at ten times the MMSN), with the default drag law (docs/model.md#drag).
    """
    grid = grid or BinGrid()
    if len(alpha) > len(LINESTYLES):
        raise ValueError(f"at most {len(LINESTYLES)} alpha values, got {len(alpha)}")
    n = len(St_L)
    ncols = min(n, 4)
    nrows = math.ceil(n / ncols)
    fig = new_figure(2.9 * ncols + 0.4, 2.5 * nrows + 1.1)
    axes = fig.subplots(nrows, ncols, squeeze=False, sharex=True, sharey=True).ravel()
    for extra in axes[n:]:
        extra.set_visible(False)
    colours = [OKABE_ITO[i % len(OKABE_ITO)] for i in range(len(ell_km))]
    c_max = 1.0
    for i, (ax, st) in enumerate(zip(axes, St_L, strict=False)):
        for k, a in enumerate(alpha):
            for colour, ell in zip(colours, ell_km, strict=True):
                curve = exceedance_curve(float(st), float(a), float(ell), region, grid)
                show = np.isfinite(curve.F_p) & (curve.F_p >= F_FLOOR)
                C = 10.0 ** curve.log10_C[show]
                # The level depends on alpha and l only (not St_L): said once, in the legend.
                ax.plot(
                    C,
                    curve.F_p[show],
                    color=colour,
                    ls=LINESTYLES[k],
                    lw=1.4,
                    gid=f"Fp-St_L={fmt(float(st))}-alpha={fmt(float(a))}-ell={fmt(float(ell))}",
                    label=f"l = {fmt(float(ell))} km, alpha = {fmt(float(a))} (N = {curve.level})",
                )
                if C.size:
                    c_max = max(c_max, float(C.max()))
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_ylim(F_FLOOR, 1.5)
        r_p = float(drag.particle_radius_from_stokes(st, region.a_cm, F_rho, nebula_law=region.law))
        ax.set_title(f"St_L = {fmt(float(st))}, r_p = {r_p:.2g} cm", fontsize=FONT_TITLE - 1)
        if i >= n - ncols:
            ax.set_xlabel("concentration factor C [-]")
        if i % ncols == 0:
            ax.set_ylabel(r"$F_p(>C)$ [-]")
        style_axes(ax)
    for ax in axes[:n]:
        ax.set_xlim(0.1, min(c_max * 1.5, 1e4))
    # One legend for all panels (the same scales and alpha everywhere).
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(
        handles, labels, loc="outside lower center", ncols=min(len(alpha), 4) if len(labels) > 4
        else len(labels), fontsize=FONT_LEGEND, frameon=False,
    )  # fmt: skip
    fig.suptitle(
        f"F_p(>C): fraction of particles in regions denser than C, {fmt(region.a_au)} AU "
        f"({region.name} region)",
        fontsize=FONT_TITLE,
    )
    return fig
