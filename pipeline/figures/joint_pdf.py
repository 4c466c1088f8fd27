"""Figure ``joint-pdf``: joint PDF of mass loading and enstrophy with the thresholds (HC20 Fig. 2a).

``P(Phi, S)`` at one ``(St_L, N)`` for one nebula combination, ``Phi = C <Phi>``
(docs/model.md#nebula), drawn as filled contours of the probability per decade squared; the
three thresholds of docs/model.md#thresholds as lines (``Phi_1 = (Phi_1/S) S`` sloping, ``Phi_2``
horizontal, ``S_min`` vertical) and the planetesimal-forming region (all three satisfied) shaded.
"""

from __future__ import annotations

import numpy as np
import xarray as xr
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from pipeline.figures._common import (
    FONT_LEGEND,
    FONT_TITLE,
    coarsen,
    figure_and_axes,
    log10_or_nan,
    style_axes,
)
from pipeline.model import nebula, thresholds
from pipeline.model.constants import KM
from pipeline.model.parameters import ModelParameters
from pipeline.store.reader import Combination
from pipeline.store.vocabulary import LEVEL_DIM, LOG10_C_DIM, LOG10_S_DIM, ST_L_DIM

#: Probability decades below the maximum that are contoured.
DECADES = 12
#: At most this many (block-summed) bins per axis are contoured.
MAX_BINS = 300
#: gids of the artists, so tests and users can find them.
GID_PHI_1, GID_PHI_2, GID_S_MIN = "threshold-Phi_1", "threshold-Phi_2", "threshold-S_min"
GID_REGION = "forming-region"


def threshold_values(
    combination: Combination, N: int, *, params: ModelParameters
) -> dict[str, float]:
    """``<Phi>``, ``Phi_1/S``, ``Phi_2`` and ``S_min`` of one combination at level ``N``
    (docs/model.md#nebula, #thresholds), evaluated at the region's distance with the run's model
    parameters ``params`` (We*, phi1_factor, threshold_location:
    :attr:`pipeline.store.reader.RunReader.model_parameters`). Required: a default would draw
    another run's thresholds for a run with a ``[model]`` table."""
    c = combination
    a = c.region.a_cm
    law = c.region.law
    phi1_over_S = thresholds.rotation_threshold_coefficient(
        N, c.F_rho, a, c.f_1, params=params, law=law
    )
    phi2 = thresholds.ram_pressure_threshold(
        N, c.alpha, c.F_rho, c.F_beta, a, c.f_2, params=params, law=law
    )
    return {
        "mean_phi": float(nebula.mean_mass_loading(c.St_L, c.alpha, c.A_ratio)),
        "phi1_over_S": float(phi1_over_S),
        "phi2": float(phi2),
        "s_min": float(thresholds.minimum_enstrophy(N)),
    }


def _view(
    lo: float, hi: float, marks: list[float], grid_lo: float, grid_hi: float
) -> tuple[float, float]:
    """log10 limits covering ``[lo, hi]`` and the threshold marks near it, inside the grid."""
    near = [m for m in marks if np.isfinite(m) and lo - 4.0 <= m <= hi + 4.0]
    a, b = min([lo, *near]) - 0.5, max([hi, *near]) + 0.5
    return max(a, grid_lo), min(b, grid_hi)


def joint_pdf_figure(
    plane: xr.DataArray,
    combination: Combination,
    *,
    params: ModelParameters,
    ax: Axes | None = None,
    decades: int = DECADES,
) -> Figure:
    """Contours of ``P(Phi, S)`` with the thresholds and the forming region (HC20 Fig. 2a).

    Parameters
    ----------
    plane : probability per bin over ``(log10_C, log10_S)`` with scalar coordinates ``St_L``
        and ``N`` (:meth:`pipeline.store.reader.RunReader.probability_plane`).
    combination : the nebula combination whose ``<Phi>`` and thresholds are drawn.
    params : the run's model parameters (:attr:`pipeline.store.reader.RunReader.model_parameters`),
        which the thresholds depend on (``threshold_values``).
    ax : draw into this axes instead of a new figure.
    decades : how many decades below the maximum density are contoured.
    """
    N = int(plane[LEVEL_DIM])
    St_L = float(plane[ST_L_DIM])
    if not np.isclose(St_L, combination.St_L, rtol=1e-12):
        raise ValueError(f"plane is at St_L={St_L:g}, combination at {combination.St_L:g}")
    fig, ax = figure_and_axes(ax, 6.8, 5.6)
    P_da = plane.transpose(LOG10_C_DIM, LOG10_S_DIM)
    c = np.asarray(P_da[LOG10_C_DIM].values, dtype=np.float64)
    s = np.asarray(P_da[LOG10_S_DIM].values, dtype=np.float64)
    width_c = float(np.mean(np.diff(c))) if c.size > 1 else 1.0
    width_s = float(np.mean(np.diff(s))) if s.size > 1 else 1.0
    P = np.asarray(P_da.values, dtype=np.float64)
    # Contour at most MAX_BINS per axis: block sums keep the density per decade^2 exact.
    P, c_coarse = coarsen(P, 0, c, MAX_BINS)
    P, s_coarse = coarsen(P, 1, s, MAX_BINS)
    area = (width_c * P_da.sizes[LOG10_C_DIM] / c_coarse.size) * (
        width_s * P_da.sizes[LOG10_S_DIM] / s_coarse.size
    )
    grid_c = (c[0] - width_c / 2, c[-1] + width_c / 2)
    grid_s = (s[0] - width_s / 2, s[-1] + width_s / 2)
    c, s = c_coarse, s_coarse
    th = threshold_values(combination, N, params=params)
    log_phi = np.log10(th["mean_phi"]) + c  # log10 Phi of each C row
    density = log10_or_nan(P / area)  # per decade^2
    top = np.nanmax(density) if np.isfinite(density).any() else np.nan
    if np.isfinite(top):
        floor = top - decades
        shown = np.where(density >= floor, density, np.nan)
        rows = np.where(np.isfinite(shown).any(axis=1))[0]
        cols = np.where(np.isfinite(shown).any(axis=0))[0]
        levels = np.arange(np.floor(floor), np.ceil(top) + 1.0)
        if levels.size < 2:
            levels = np.array([np.floor(top) - 1.0, np.floor(top) + 1.0])
        cs = ax.contourf(10.0**s, 10.0**log_phi, shown, levels=levels, cmap="viridis")
        fig.colorbar(cs, ax=ax, label="log10 probability per decade$^2$ of C and S")
        y_lo, y_hi = log_phi[rows[0]], log_phi[rows[-1]]
        x_lo, x_hi = s[cols[0]], s[cols[-1]]
    else:
        ax.text(0.5, 0.5, "no probability on the grid", transform=ax.transAxes, ha="center")
        y_lo, y_hi, x_lo, x_hi = log_phi[0], log_phi[-1], s[0], s[-1]
    log_s_min, log_phi2 = np.log10(th["s_min"]), np.log10(th["phi2"])
    x0, x1 = _view(x_lo, x_hi, [log_s_min], *grid_s)
    log_mean = np.log10(th["mean_phi"])
    # The view holds the forming region's corner (S_min, max(Phi_1, Phi_2)) with a decade and a
    # half of room above it, so the shaded region is never cut off at Phi_2.
    corner = max(log_phi2, np.log10(th["phi1_over_S"]) + log_s_min)
    y0, y1 = _view(
        y_lo,
        max(y_hi, corner + 1.5),
        [log_phi2, corner],
        grid_c[0] + log_mean,
        grid_c[1] + log_mean,
    )
    S_line = np.logspace(x0, x1, 256)
    ax.plot(
        S_line,
        th["phi1_over_S"] * S_line,
        color="#D55E00",
        lw=1.8,
        gid=GID_PHI_1,
        label=rf"$\Phi_1$ (rotation) = {th['phi1_over_S']:.3g} S",
    )
    ax.axhline(
        th["phi2"],
        color="#E69F00",
        lw=1.8,
        ls="-.",
        gid=GID_PHI_2,
        label=rf"$\Phi_2$ (ram pressure) = {th['phi2']:.3g}",
    )
    ax.axvline(
        th["s_min"],
        color="#56B4E9",
        lw=1.8,
        ls="--",
        gid=GID_S_MIN,
        label=rf"$S_{{min}}$ (shear) = {th['s_min']:.3g}",
    )
    # Forming region: S >= S_min and Phi >= max(Phi_1(S), Phi_2) (docs/model.md#thresholds).
    S_region = np.concatenate(([th["s_min"]], S_line[S_line > th["s_min"]]))
    lower = np.maximum(th["phi1_over_S"] * S_region, th["phi2"])
    upper = np.full_like(S_region, 10.0**y1)
    if S_region.size > 1 and (lower < upper).any():
        ax.fill_between(
            S_region,
            lower,
            upper,
            where=lower < upper,
            color="#D55E00",
            alpha=0.18,
            gid=GID_REGION,
            label="forms planetesimals",
            lw=0,
        )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(10.0**x0, 10.0**x1)
    ax.set_ylim(10.0**y0, 10.0**y1)
    ax.set_xlabel("normalised enstrophy S [-]")
    ax.set_ylabel(r"mass loading $\Phi = C\,\langle\Phi\rangle$ [-]")
    style_axes(ax)
    l_km = float(clump_size_km(combination, N))
    ax.set_title(
        f"P(Φ, S) at level N = {N} (clump size l = {l_km:.3g} km)\n{combination.label()}",
        fontsize=FONT_TITLE - 1,
    )
    # Outside the axes: a legend inside would sit on the contours.
    fig.legend(loc="outside lower center", ncols=2, fontsize=FONT_LEGEND, frameon=False)
    return fig


def clump_size_km(combination: Combination, N: int) -> float:
    """``l_N = 2^(-N/3) H alpha^(1/2)`` at the region's distance [km] (docs/model.md#levels)."""
    region = combination.region
    L = float(nebula.largest_eddy_scale(region.a_cm, combination.alpha, law=region.law))
    return L * 2.0 ** (-N / 3.0) / KM
