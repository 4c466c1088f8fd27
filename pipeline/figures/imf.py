"""Figure kind 2: the planetesimal IMF, ``I_P`` against ``D`` over levels (HC20 Fig. 2b).

Each level ``N`` gives one point ``(D(N), I_P(N))`` (docs/model.md#imf). Levels whose clumps
exceed the mass-loading limit (``Phibar > Phi_limit``) are drawn hollow on a dashed line: the
paper calls those results questionable, so they are shown but set apart. The peak (the level
with the largest ``I_P`` under the limit, or flagged above it) is marked with a star.
"""

from __future__ import annotations

import numpy as np
import xarray as xr
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from pipeline.figures._common import figure_and_axes

GID_PEAK = "imf-peak"
GID_WITHIN, GID_ABOVE = "imf-within-limit", "imf-above-limit"


def imf_figure(
    curve: xr.Dataset,
    *,
    ax: Axes | None = None,
    label: str | None = None,
    color: str = "tab:blue",
    title: str | None = None,
) -> Figure:
    """``I_P`` against ``D`` for one combination (HC20 Fig. 2b).

    Parameters
    ----------
    curve : ``I_P``, ``Phibar``, ``D_km`` over ``N`` and the scalars ``D_peak_km``, ``I_P_peak``,
        ``forms``, ``over_mass_limit``, attribute ``phi_limit``
        (:meth:`pipeline.store.reader.RunReader.imf_curve`).
    ax : draw into this axes instead of a new figure (several curves can share one).
    label : legend label of the curve.
    """
    fig, ax = figure_and_axes(ax, 6.4, 4.6)
    phi_limit = float(curve.attrs.get("phi_limit", 100.0))
    D = np.asarray(curve["D_km"].values, dtype=np.float64)
    I_P = np.asarray(curve["I_P"].values, dtype=np.float64)
    Phibar = np.asarray(curve["Phibar"].values, dtype=np.float64)
    N = np.asarray(curve["N"].values)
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
        mfc="none",
        mec=color,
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
            "*",
            color="tab:red",
            ms=14,
            mec="k",
            gid=GID_PEAK,
            label=f"peak D = {d_peak:.3g} km" + (" (above the limit)" if flagged else ""),
        )
    else:
        ax.text(0.5, 0.5, "no level forms planetesimals", transform=ax.transAxes, ha="center")
    if drawn.any():
        ax.set_xscale("log")
        ax.set_yscale("log")
        # Label a few levels so the reader can tell the scale of each point.
        step = max(1, int(drawn.sum()) // 8)
        for n, d, p in list(zip(N[drawn], D[drawn], I_P[drawn], strict=True))[::step]:
            ax.annotate(
                f"N={int(n)}", (d, p), textcoords="offset points", xytext=(4, 4), fontsize=6
            )
    ax.set_xlabel("planetesimal diameter D [km]")
    ax.set_ylabel(r"$I_P$: probability a clump of size $l_N$ forms one [-]")
    if title:
        ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="best")
    return fig
