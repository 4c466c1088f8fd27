"""Figure ``settling``: settling factor ``H/h_d`` against particle radius (HC20 Fig. 11).

``H/h_d = sqrt(1 + St_L/alpha)`` (docs/model.md#nebula) with ``St_L = t_s Omega`` and the
stopping time ``t_s(r)`` of the run's drag law (docs/model.md#drag) at the region's distance.
No run is needed. Optionally the radii of given Stokes numbers (a run's ``St_L``) are marked.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from pipeline.figures._common import (
    FONT_LEGEND,
    FONT_SMALL,
    FONT_TITLE,
    OKABE_ITO,
    figure_and_axes,
    fmt,
    style_axes,
)
from pipeline.model import drag, nebula
from pipeline.model.constants import RHO_PARTICLE

#: Default radii [cm]: 1 micron to 10 m.
DEFAULT_RADII_CM = np.logspace(-4.0, 3.0, 281)


def stokes_number(
    r_cm: np.ndarray,
    region: nebula.Region,
    F_rho: float = 1.0,
    rho_m: float = RHO_PARTICLE,
    law: str = "epstein-stokes",
) -> np.ndarray:
    """``St_L = t_s(r) Omega`` at the region's distance (docs/model.md#drag) [-]."""
    a = region.a_cm
    return np.asarray(
        drag.stokes_number_of_radius(r_cm, a, F_rho, rho_m, law, nebula_law=region.law),
        dtype=np.float64,
    )


def settling_factor(
    r_cm: np.ndarray,
    alpha: float,
    region: nebula.Region,
    F_rho: float = 1.0,
    rho_m: float = RHO_PARTICLE,
    law: str = "epstein-stokes",
) -> np.ndarray:
    """``H / h_d`` for particles of radius ``r_cm`` (docs/model.md#nebula) [-]."""
    St = stokes_number(r_cm, region, F_rho, rho_m, law)
    a, nl = region.a_cm, region.law
    return np.asarray(
        nebula.scale_height(a, law=nl) / nebula.particle_layer_thickness(a, St, alpha, law=nl),
        dtype=np.float64,
    )


def settling_figure(
    alpha: Sequence[float],
    region: nebula.Region,
    *,
    F_rho: float = 1.0,
    rho_m: float = RHO_PARTICLE,
    law: str = "epstein-stokes",
    r_cm: np.ndarray | None = None,
    mark_St_L: Sequence[float] = (),
    ax: Axes | None = None,
) -> Figure:
    """``H/h_d`` against particle radius, one line per ``alpha`` (HC20 Fig. 11).

    Parameters
    ----------
    alpha : turbulence parameters, one line each.
    region : where the nebula is evaluated (docs/model.md#nebula).
    F_rho, rho_m, law : gas density factor, particle material density [g cm^-3], drag law.
    r_cm : radii [cm] (default 1 micron to 10 m).
    mark_St_L : Stokes numbers whose radii are marked with vertical lines.
    """
    r = DEFAULT_RADII_CM if r_cm is None else np.asarray(r_cm, dtype=np.float64)
    fig, ax = figure_and_axes(ax, 6.4, 4.6)
    for i, a in enumerate(alpha):
        ax.plot(
            r,
            settling_factor(r, float(a), region, F_rho, rho_m, law),
            lw=1.8,
            color=OKABE_ITO[i % len(OKABE_ITO)],
            ls=("-", "--", "-.", ":")[i % 4],
            gid=f"settling-alpha={fmt(float(a))}",
            label=f"alpha = {fmt(float(a))}",
        )
    a_cm = region.a_cm
    marked = sorted({float(st) for st in mark_St_L})
    radii = [
        float(
            drag.particle_radius_from_stokes(
                st, a_cm, F_rho, rho_m=rho_m, law=law, nebula_law=region.law
            )
        )
        for st in marked
    ]
    for st, r_st in zip(marked, radii, strict=True):
        ax.axvline(r_st, color="0.6", ls=":", lw=1, gid=f"St_L={fmt(st)}")
    ax.set_xscale("log")
    if marked:  # the run's St_L on a top axis: horizontal labels, clear of the frame
        top = ax.secondary_xaxis("top")
        top.set_xticks(radii, labels=[fmt(st) for st in marked], fontsize=FONT_SMALL - 1)
        top.tick_params(axis="x", which="minor", top=False)
        for label in top.get_xticklabels():
            label.set_rotation(45)
            label.set_horizontalalignment("left")
        top.set_xlabel("St_L of the run (dotted lines)", fontsize=FONT_SMALL)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("particle radius r [cm]")
    ax.set_ylabel(r"settling factor $H/h_d = \sqrt{1 + St_L/\alpha}$ [-]")
    style_axes(ax)
    fig.suptitle(
        f"{region.name} region, {fmt(region.a_au)} AU, F_rho = {fmt(F_rho)}, "
        f"rho_m = {fmt(rho_m)} g/cm$^3$, {law} drag",
        fontsize=FONT_TITLE - 1,
    )
    ax.legend(fontsize=FONT_LEGEND)
    return fig
