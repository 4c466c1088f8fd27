"""Figure kind 3: IMF peak diameter against production rate for a whole sweep (HC20 Figs. 3-8).

One point per combination that forms planetesimals: ``D_peak`` against
``Mdot_pa / Mdot_goal`` (docs/model.md#imf). Panels by ``alpha``, by threshold variant or by
``St_L``; colour by ``F_rho``, marker by ``A/A_o``, fill by ``F_beta`` (the largest filled, the
smallest hollow), marker size by particle radius. The band ``1e-2 .. 1e2`` of ratios the paper
calls plausible is shaded. Combinations that are masked (outside the mass budget, excluded by the
spec) or form nothing carry NaN and are absent.
"""

from __future__ import annotations

import math

import numpy as np
import xarray as xr
from matplotlib import colormaps
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from pipeline.figures._common import fmt, new_figure

PANEL_DIMS = ("alpha", "threshold", "St_L")
PLAUSIBLE_BAND = (1e-2, 1e2)
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "<", ">", "h")
GID_POINTS = "peaks"
GID_BAND = "plausible-band"
PANEL_TITLES = {"alpha": "alpha", "threshold": "thresholds", "St_L": "St_L"}


def _values(ds: xr.Dataset, dim: str) -> list:
    """Values of ``dim`` in ``ds`` (a dimension or a scalar coordinate), in stored order."""
    if dim not in ds.coords:
        return [None]
    v = ds[dim].values
    return [x.item() if hasattr(x, "item") else x for x in np.atleast_1d(v)]


def _blend(rgb: np.ndarray, t: float) -> np.ndarray:
    """``rgb`` faded toward white by ``t`` in [0, 1] (0: full colour, 1: white)."""
    return rgb + (1.0 - rgb) * t


def peak_points(ds: xr.Dataset) -> dict[str, np.ndarray]:
    """Flatten a peaks dataset to the points that are drawn: finite ``D_peak_km`` and a
    positive ``Mdot_ratio`` where the combination forms planetesimals."""
    dims = [d for d in ("St_L", "alpha", "F_rho", "A_ratio", "F_beta", "threshold") if d in ds.dims]
    flat = ds.stack(point=dims) if dims else ds.expand_dims("point")
    forms = np.asarray(flat["forms"].values, dtype=bool)
    D = np.asarray(flat["D_peak_km"].values, dtype=np.float64)
    M = np.asarray(flat["Mdot_ratio"].values, dtype=np.float64)
    keep = forms & np.isfinite(D) & np.isfinite(M) & (M > 0)
    out = {"D_peak_km": D[keep], "Mdot_ratio": M[keep]}
    out["r_p_cm"] = np.asarray(flat["r_p_cm"].values, dtype=np.float64)[keep]
    for d in ("F_rho", "A_ratio", "F_beta"):
        out[d] = np.broadcast_to(np.asarray(flat[d].values), forms.shape)[keep]
    return out


def peak_scatter_figure(
    peaks: xr.Dataset,
    *,
    panels: str = "alpha",
    band: tuple[float, float] = PLAUSIBLE_BAND,
    title: str | None = None,
) -> Figure:
    """``D_peak`` against ``Mdot_pa / Mdot_goal``, one panel per value of ``panels``.

    Parameters
    ----------
    peaks : ``forms``, ``D_peak_km``, ``Mdot_ratio``, ``r_p_cm`` over (a subset of) ``St_L,
        alpha, F_rho, A_ratio, F_beta, threshold``
        (:meth:`pipeline.store.reader.RunReader.peaks`); every dimension other than the panel
        one is pooled into each panel.
    panels : ``"alpha"``, ``"threshold"`` or ``"St_L"``.
    band : the plausible range of ``Mdot_pa / Mdot_goal``, shaded.
    """
    if panels not in PANEL_DIMS:
        raise ValueError(f"panels must be one of {', '.join(PANEL_DIMS)}, got {panels!r}")
    panel_values = _values(peaks, panels)
    n = len(panel_values)
    ncols = min(n, 2)
    nrows = math.ceil(n / ncols)
    fig = new_figure(4.2 * ncols + 2.2, 3.6 * nrows + 0.4)
    axes = fig.subplots(nrows, ncols, squeeze=False, sharex=True, sharey=True).ravel()
    for extra in axes[n:]:
        extra.set_visible(False)

    F_rho_all = sorted(float(v) for v in _values(peaks, "F_rho"))
    A_all = sorted(float(v) for v in _values(peaks, "A_ratio"))
    F_beta_all = sorted(float(v) for v in _values(peaks, "F_beta"))
    cmap = colormaps["viridis"]
    colours = {
        f: np.asarray(cmap(0.9 * i / max(len(F_rho_all) - 1, 1))[:3])
        for i, f in enumerate(F_rho_all)
    }
    markers = {a: MARKERS[i % len(MARKERS)] for i, a in enumerate(A_all)}
    fade = {b: 1.0 - i / max(len(F_beta_all) - 1, 1) for i, b in enumerate(F_beta_all)}
    if len(F_beta_all) == 1:
        fade = {F_beta_all[0]: 0.0}
    all_points = peak_points(peaks)
    r = all_points["r_p_cm"]
    r_lo = float(np.log10(r.min())) if r.size else 0.0
    r_hi = float(np.log10(r.max())) if r.size else 1.0

    def size(radius: np.ndarray) -> np.ndarray:
        span = max(r_hi - r_lo, 1e-12)
        return 15.0 + 110.0 * (np.log10(radius) - r_lo) / span

    for ax, value in zip(axes, panel_values, strict=False):
        sub = peaks.sel({panels: value}) if value is not None and panels in peaks.dims else peaks
        pts = peak_points(sub)
        ax.axvspan(*band, color="0.92", zorder=0, gid=GID_BAND, lw=0)
        for f in F_rho_all:
            for a in A_all:
                pick = (pts["F_rho"] == f) & (pts["A_ratio"] == a)
                if not pick.any():
                    continue
                edge = colours[f]
                faces = np.array([_blend(edge, fade[float(b)]) for b in pts["F_beta"][pick]])
                ax.scatter(
                    pts["Mdot_ratio"][pick],
                    pts["D_peak_km"][pick],
                    s=size(pts["r_p_cm"][pick]),
                    marker=markers[a],
                    facecolors=faces,
                    edgecolors=[edge],
                    linewidths=1.0,
                    gid=GID_POINTS,
                    zorder=3,
                )
        ax.set_xscale("log")
        ax.set_yscale("log")
        name = PANEL_TITLES[panels]
        shown = value if value is not None else _values(peaks, panels)[0]
        label = str(shown) if panels == "threshold" else f"{name} = {fmt(float(shown))}"
        ax.set_title(f"{label}  ({pts['D_peak_km'].size} forming)", fontsize=9)
        if pts["D_peak_km"].size == 0:
            ax.text(0.5, 0.5, "nothing forms", transform=ax.transAxes, ha="center")
    for ax in axes[:n]:
        ax.set_xlabel(r"$\dot M_{pa} / \dot M_{goal}$ [-]")
        ax.set_ylabel(r"$D_{peak}$ [km]")
    if all_points["D_peak_km"].size == 0:
        for ax in axes[:n]:
            ax.set_xlim(band[0] / 10, band[1] * 10)
            ax.set_ylim(1.0, 1e3)

    handles = [
        Line2D([], [], ls="none", marker="o", color=tuple(colours[f]), label=f"F_rho = {fmt(f)}")
        for f in F_rho_all
    ]
    handles += [
        Line2D(
            [], [], ls="none", marker=markers[a], color="0.3", mfc="none", label=f"A/A_o = {fmt(a)}"
        )
        for a in A_all
    ]
    handles += [
        Line2D(
            [],
            [],
            ls="none",
            marker="o",
            mec="0.3",
            mfc=tuple(_blend(np.array([0.3, 0.3, 0.3]), fade[b])),
            label=f"F_beta = {fmt(b)}",
        )
        for b in F_beta_all
    ]
    if r.size:
        for radius in sorted({float(10.0**r_lo), float(10.0**r_hi)}):
            handles.append(
                Line2D(
                    [],
                    [],
                    ls="none",
                    marker="o",
                    color="0.6",
                    ms=math.sqrt(float(size(np.array([radius]))[0])),
                    label=f"r_p = {radius:.3g} cm",
                )
            )
    handles.append(
        Line2D([], [], color="0.85", lw=6, label=f"plausible {fmt(band[0])}..{fmt(band[1])}")
    )
    fig.legend(handles=handles, loc="outside right center", fontsize=7, frameon=False)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig
