"""Figure ``imf``: the planetesimal IMF, ``I_P`` against ``D`` over levels (HC20 Fig. 2b).

Each level ``N`` gives one point ``(D(N), I_P(N))`` (docs/model.md#imf). Levels whose clumps
exceed the mass-loading limit (``Phibar > Phi_limit``) are drawn hollow on a dashed line: the
paper calls those results questionable, so they are shown but set apart. The peak (the level
with the largest ``I_P`` under the limit, or flagged above it) is marked with a star. ``hc20=True``
draws it as HC20's Fig. 2b does: the peak ringed by a circle and the levels above the limit red.
"""

from __future__ import annotations

import numpy as np
import xarray as xr
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from pipeline.figures._common import (
    FONT_LEGEND,
    FONT_SMALL,
    FONT_TITLE,
    figure_and_axes,
    legible_log_ticks,
    style_axes,
)
from pipeline.store.vocabulary import LEVEL_DIM

GID_PEAK = "imf-peak"
GID_WITHIN, GID_ABOVE = "imf-within-limit", "imf-above-limit"
GID_ZERO_NOTE = "imf-zero-levels"
#: HC20 Fig. 2b's colour of the levels above the mass-loading limit (Okabe-Ito vermillion).
ABOVE_LIMIT_RED = "#D55E00"
#: Axis margin around the drawn levels: a factor on the log axes, or this fraction of the axis'
#: decades if more (a 1.15 margin on 14 decades put the star on the frame).
MARGIN, MARGIN_FRACTION = 1.15, 0.05


def imf_figure(
    curve: xr.Dataset,
    *,
    ax: Axes | None = None,
    label: str | None = None,
    color: str = "#0072B2",
    title: str | None = None,
    hc20: bool = False,
) -> Figure:
    """``I_P`` against ``D`` for one combination (HC20 Fig. 2b).

    Parameters
    ----------
    curve : ``I_P``, ``Phibar``, ``D_km`` over ``N`` and the scalars ``D_peak_km``, ``I_P_peak``,
        ``forms``, ``over_mass_limit``, attribute ``phi_limit``
        (:meth:`pipeline.store.reader.RunReader.imf_curve`).
    ax : draw into this axes instead of a new figure (several curves can share one).
    label : legend label of the curve.
    hc20 : HC20's composition: the peak a circle, the levels above the limit red (filled).
    """
    fig, ax = figure_and_axes(ax, 6.4, 4.6)
    phi_limit = float(curve.attrs.get("phi_limit", 100.0))
    D = np.asarray(curve["D_km"].values, dtype=np.float64)
    I_P = np.asarray(curve["I_P"].values, dtype=np.float64)
    Phibar = np.asarray(curve["Phibar"].values, dtype=np.float64)
    N = np.asarray(curve[LEVEL_DIM].values)
    order = np.argsort(N)
    D, I_P, Phibar, N = D[order], I_P[order], Phibar[order], N[order]
    drawn = np.isfinite(D) & (I_P > 0)
    within = drawn & (Phibar <= phi_limit)
    above = drawn & (Phibar > phi_limit)
    ax.plot(D[drawn], I_P[drawn], color=color, lw=0.8, alpha=0.5)
    ax.plot(
        D[within],
        I_P[within],
        "o",
        color=color,
        ms=5,
        gid=GID_WITHIN,
        label=(label + ": " if label else "") + rf"$\bar\Phi \leq {phi_limit:g}$",
    )
    ax.plot(
        D[above],
        I_P[above],
        "o",
        mfc=ABOVE_LIMIT_RED if hc20 else "none",
        mec=ABOVE_LIMIT_RED if hc20 else color,
        ms=5,
        ls="none",
        gid=GID_ABOVE,
        label=(label + ": " if label else "")
        + rf"$\bar\Phi > {phi_limit:g}$ (above the mass-loading limit)",
    )
    if bool(curve["forms"]):
        d_peak, ip_peak = float(curve["D_peak_km"]), float(curve["I_P_peak"])
        flagged = bool(curve["over_mass_limit"])
        ax.plot(
            [d_peak],
            [ip_peak],
            "o" if hc20 else "*",
            color="#D55E00",
            ms=14,
            mec="k",
            mfc="none" if hc20 else "#D55E00",
            mew=1.5 if hc20 else 1.0,
            gid=GID_PEAK,
            label=f"peak D = {d_peak:.3g} km" + (" (above the limit)" if flagged else ""),
        )
    else:
        ax.text(0.5, 0.5, "no level forms planetesimals", transform=ax.transAxes, ha="center")
    zero = np.isfinite(D) & ~(I_P > 0)
    if zero.any():  # said on the figure: a log axis cannot show them
        ax.text(
            0.01, 0.01, f"{int(zero.sum())} of {N.size} levels with I_P = 0 not drawn "
            f"(N = {_ranges(N[zero])})", transform=ax.transAxes, fontsize=FONT_SMALL - 1,
            color="0.3", gid=GID_ZERO_NOTE,
        )  # fmt: skip
    if drawn.any():
        ax.set_xscale("log")
        ax.set_yscale("log")
        # The limits are set here, not left to autoscaling, so the ticks are chosen for the
        # range shown (a narrow IMF otherwise had one or two labelled ticks).
        x_lo, x_hi = _with_margin(D[drawn])
        y_lo, y_hi = _with_margin(I_P[drawn])
        ax.set_xlim(x_lo, x_hi)
        ax.set_ylim(y_lo, y_hi)
        legible_log_ticks(ax.xaxis, x_lo, x_hi)
        legible_log_ticks(ax.yaxis, y_lo, y_hi)
        # Label a few levels so the reader can tell the scale of each point.
        step = max(1, int(drawn.sum()) // 8)
        for n, d, p in list(zip(N[drawn], D[drawn], I_P[drawn], strict=True))[::step]:
            ax.annotate(
                f"N={int(n)}",
                (d, p),
                textcoords="offset points",
                xytext=(4, 4),
                fontsize=FONT_SMALL - 1,
            )
    ax.set_xlabel("planetesimal diameter D [km]")
    ax.set_ylabel(r"$I_P$: probability a clump of size $l_N$ forms one [-]")
    style_axes(ax)
    if title:
        ax.set_title(title, fontsize=FONT_TITLE - 1)
    ax.legend(fontsize=FONT_LEGEND, loc="best")
    return fig


def _with_margin(values: np.ndarray) -> tuple[float, float]:
    """``[min, max]`` of positive ``values`` with :data:`MARGIN` (or :data:`MARGIN_FRACTION`)."""
    lo, hi = float(values.min()), float(values.max())
    margin = max(MARGIN, (hi / lo) ** MARGIN_FRACTION)
    return lo / margin, hi * margin


def _ranges(levels: np.ndarray) -> str:
    """``1-3, 7, 9-12`` for sorted integer levels."""
    out: list[str] = []
    values = [int(v) for v in np.sort(levels)]
    start = prev = values[0]
    for v in [*values[1:], None]:
        if v is not None and v == prev + 1:
            prev = v
            continue
        out.append(str(start) if start == prev else f"{start}-{prev}")
        if v is not None:
            start = prev = v
    return ", ".join(out)
