"""Figure ``radial``: the IMF peak and the formation time against distance, per particle
(docs/regions.md#radial).

One column per particle (radius, or ``St_L`` for a radial sweep given by ``St_L``), two rows:
the IMF peak diameter ``D_peak`` and the formation time ``M_solids / Mdot_pa`` (the ring's
solids over the production rate, defined with or without a goal rule) against the distance
``a``. Per ``F_rho`` (its colour of :mod:`pipeline.figures.encoding`, as in every figure of a
run) the median over the other nebula parameters (``alpha``, ``A/A_o``, ``F_beta``) of the
combinations with an admissible peak is a line and their 10-90 % range a band; a filled marker
says that some of them form planetesimals at that distance
(:func:`pipeline.model.forming.is_forming`: a rate in the run's plausible band), a hollow one
that none does (or, without a goal rule, that "forming" is undefined: the legend says so).
HC20's two regions (2-4 AU, 16-30 AU) are shaded.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import xarray as xr
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from pipeline.figures._common import (
    FONT_LEGEND,
    FONT_SMALL,
    FONT_TITLE,
    fmt,
    new_figure,
    style_axes,
)
from pipeline.figures.encoding import f_rho_colours
from pipeline.model import nebula
from pipeline.model.constants import T_NEB, YEAR
from pipeline.model.forming import is_forming
from pipeline.model.parameters import DEFAULT_PARAMETERS

#: The quantiles of the band, and the line's.
BAND_QUANTILES = (0.1, 0.9)
#: HC20's regions as shaded spans ``(label, a_in, a_out)`` [AU], from the presets.
HC20_SPANS = tuple((name, r.a1_au, r.a2_au) for name, r in nebula.REGIONS.items())
#: gids of the artists a test looks for.
GID_BAND = "radial-band"
GID_MEDIAN = "radial-median"
GID_REGION = "radial-hc20-region"
MYR = 1e6 * YEAR


def quantile_profile(
    values: np.ndarray, keep: np.ndarray, quantiles: tuple[float, ...]
) -> np.ndarray:
    """Per leading index (a distance), the ``quantiles`` of ``values[i][keep[i]]`` (finite ones
    only); NaN where none. Shape ``(len(values), len(quantiles))``."""
    out = np.full((values.shape[0], len(quantiles)), np.nan)
    for i in range(values.shape[0]):
        v = values[i][keep[i] & np.isfinite(values[i])]
        if v.size:
            out[i] = np.quantile(v, quantiles)
    return out


def radial_figure(ds: xr.Dataset, threshold: str, title: str = "") -> Figure:
    """The figure of a ``radial`` results group (docs/variables.md#radial-group) for one
    threshold variant."""
    p_dim = str(ds.attrs.get("particles", "St_L"))
    particles = [float(p) for p in np.asarray(ds[p_dim].values)]
    a = np.asarray(ds["a_au"].values, dtype=np.float64)
    F = [float(f) for f in np.asarray(ds["F_rho"].values)]
    colours = f_rho_colours(F)
    rate_band = (
        float(ds.attrs.get("model_rate_band_min", DEFAULT_PARAMETERS.rate_band[0])),
        float(ds.attrs.get("model_rate_band_max", DEFAULT_PARAMETERS.rate_band[1])),
    )
    goal_defined = not str(ds.attrs.get("goal", "")).startswith("undefined")
    sel = ds.sel(threshold=threshold)
    n = len(particles)
    fig = new_figure(min(3.0 * n + 1.2, 16.0), 6.0)
    axes = fig.subplots(2, n, sharex=True, squeeze=False)
    rows: list[tuple[str, str, Any]] = [
        ("D_peak_km", "IMF peak diameter [km]", 1.0),
        ("formation_time_s", "formation time M_solids/Mdot_pa [Myr]", 1.0 / MYR),
    ]
    other = ("alpha", "A_ratio", "F_beta")
    for j, p in enumerate(particles):
        at = sel.sel({p_dim: p})
        for i, (name, label, scale) in enumerate(rows):
            ax = axes[i, j]
            for lo_name, lo, hi in HC20_SPANS:
                ax.axvspan(lo, hi, color="#999999", alpha=0.15, lw=0, gid=GID_REGION)
                if i == 0:  # named inside the panel, at its foot (the title is above)
                    ax.text(
                        np.sqrt(lo * hi), 0.02, lo_name, transform=ax.get_xaxis_transform(),
                        ha="center", va="bottom", fontsize=FONT_SMALL - 1, color="#555555",
                    )  # fmt: skip
            if name == "formation_time_s":
                ax.axhline(T_NEB / MYR, color="#555555", lw=0.8, ls="--")
            for f in F:
                cell = at.sel(F_rho=f)
                values = cell[name].transpose("a_au", *other).values.reshape(a.size, -1) * scale
                peak = cell["has_admissible_peak"].transpose("a_au", *other).values
                peak = peak.reshape(a.size, -1).astype(bool)
                ratio = cell["Mdot_ratio"].transpose("a_au", *other).values.reshape(a.size, -1)
                forms = is_forming(peak, ratio, rate_band)
                q = quantile_profile(values, peak, (*BAND_QUANTILES, 0.5))
                c = colours[f]
                ax.fill_between(a, q[:, 0], q[:, 1], color=c, alpha=0.18, lw=0, gid=GID_BAND)
                ax.plot(a, q[:, 2], color=c, lw=1.3, gid=GID_MEDIAN)
                has = np.isfinite(q[:, 2])
                filled = has & forms.any(axis=1)
                ax.plot(a[filled], q[filled, 2], "o", color=c, ms=4.5, ls="none")
                ax.plot(a[has & ~filled], q[has & ~filled, 2], "o", mfc="white", mec=c, ms=4.5,
                        ls="none")  # fmt: skip
            ax.set_xscale("log")
            ax.set_yscale("log")
            style_axes(ax)
            if i == 0:
                unit = " cm" if p_dim == "r_p_cm" else ""
                name_p = "r_p" if p_dim == "r_p_cm" else "St_L"
                ax.set_title(f"{name_p} = {fmt(p)}{unit}", fontsize=FONT_TITLE)
            if i == 1:
                ax.set_xlabel("distance a [AU]")
            if j == 0:
                ax.set_ylabel(label)
    handles: list[Any] = [
        Line2D([], [], color=colours[f], lw=1.3, label=f"F_rho = {fmt(f)}") for f in F
    ]
    lo, hi = (int(100 * x) for x in BAND_QUANTILES)
    handles.append(
        Patch(color="#777777", alpha=0.3, label=f"{lo}-{hi} % over alpha, A/A_o, F_beta")
    )
    handles.append(Line2D([], [], marker="o", color="#333333", ls="none", label="some forming"))
    forming = "none forming" if goal_defined else "forming undefined (no goal rule)"
    handles.append(Line2D([], [], marker="o", mfc="white", mec="#333333", ls="none", label=forming))
    handles.append(Patch(color="#999999", alpha=0.3, label="HC20's regions"))
    handles.append(Line2D([], [], color="#555555", ls="--", lw=0.8, label="T_neb = 2 Myr"))
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 5),
               fontsize=FONT_LEGEND, frameon=False)  # fmt: skip
    fig.suptitle(title or f"IMF peak and formation time against distance ({threshold} thresholds)",
                 fontsize=FONT_TITLE)  # fmt: skip
    return fig
