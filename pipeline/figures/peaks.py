"""Figure ``peaks``: IMF peak diameter against production rate over a sweep (HC20 Figs. 3-8).

One symbol per combination with an IMF peak, placed as HC20 places them: ``D_peak`` on the
horizontal axis, ``Mdot_pa / Mdot_goal`` on the vertical one (HC20 §3.1: a smaller ``F_beta``
moves a symbol "up and left"). The encoding follows the paper's figures:

- colour: ``F_rho`` and size: ``St_L`` (when several are pooled in a panel, each value listed in
  the legend), both from :mod:`pipeline.figures.encoding`, which the explorer uses too;
- marker shape: ``A/A_o``;
- fill: ``F_beta`` (largest filled, smallest hollow, halves in between);
- the plausible band ``1e-2 .. 1e2`` of rates shaded; peaks above the mass-loading limit drawn
  faint with a cross (the paper does not trust them); Monte-Carlo standard errors as error bars.

The axes have fixed ranges (:data:`D_RANGE_KM`, :data:`RATE_RANGE`) so panels and figures can be
compared; symbols outside are counted in the panel's title. Legend entries whose value has no
symbol inside the plotted range are greyed out, as HC20 does.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import xarray as xr
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from pipeline.figures._common import (
    FONT_LEGEND,
    FONT_SMALL,
    FONT_TITLE,
    fmt,
    new_figure,
    style_axes,
)
from pipeline.figures.encoding import ONE_ST_L_SIZE_PT, f_rho_colours, st_l_sizes
from pipeline.model.forming import is_forming
from pipeline.model.parameters import DEFAULT_PARAMETERS
from pipeline.store.vocabulary import SELECTOR_DIMS, ST_L_DIM, THRESHOLD_DIM

#: The default plausible band of ``Mdot_pa / Mdot_goal`` (HC20 §3.1, the ``[model]`` keys
#: ``rate_band_min``, ``rate_band_max``); a run's own is ``reader.model_parameters.rate_band``.
PLAUSIBLE_BAND: tuple[float, float] = DEFAULT_PARAMETERS.rate_band

PANEL_DIMS = ("alpha", THRESHOLD_DIM, ST_L_DIM)
#: Horizontal range [km]: HC20's planetesimals lie between about 1 and a few 100 km.
D_RANGE_KM = (0.3, 3000.0)
#: Vertical range of ``Mdot_pa / Mdot_goal``: the plausible band and four decades either side.
RATE_RANGE = (1e-6, 1e6)
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "h")
#: Fill styles from the largest ``F_beta`` (filled) to the smallest (hollow).
FILLS = ("full", "left", "bottom", "right", "top", "none")
GID_POINTS = "peaks"
GID_FLAGGED = "peaks-flagged"
GID_ERRORS = "peaks-errorbars"
GID_BAND = "plausible-band"
GID_ALPHA_LABEL = "peaks-alpha-label"
GID_OFF_SCALE = "peaks-off-scale"
#: Legend text colour of a value that drew nothing inside the plotted range.
GREYED = "0.62"
PANEL_TITLES = {"alpha": "alpha", THRESHOLD_DIM: "thresholds", ST_L_DIM: ST_L_DIM}
_DIMS = SELECTOR_DIMS


def _values(ds: xr.Dataset, dim: str) -> list[Any]:
    """Values of ``dim`` in ``ds`` (a dimension or a scalar coordinate), in stored order."""
    if dim not in ds.coords:
        return [None]
    v = ds[dim].values
    return [x.item() if hasattr(x, "item") else x for x in np.atleast_1d(v)]


def peak_points(ds: xr.Dataset) -> dict[str, np.ndarray]:
    """Flatten a peaks dataset to the symbols drawn: every combination with an IMF peak
    (finite ``D_peak_km``, positive ``Mdot_ratio``). Columns: the selector labels, the values,
    ``over_mass_limit`` and, where stored, the standard errors (NaN otherwise)."""
    dims = [d for d in _DIMS if d in ds.dims]
    flat = ds.stack(point=dims) if dims else ds.expand_dims("point")
    forms = np.asarray(flat["forms"].values, dtype=bool)
    D = np.asarray(flat["D_peak_km"].values, dtype=np.float64)
    M = np.asarray(flat["Mdot_ratio"].values, dtype=np.float64)
    keep = forms & np.isfinite(D) & np.isfinite(M) & (M > 0)
    out: dict[str, np.ndarray] = {"D_peak_km": D[keep], "Mdot_ratio": M[keep]}
    for name in ("r_p_cm", "D_peak_km_stderr", "Mdot_ratio_stderr"):
        if name in flat:
            out[name] = np.asarray(flat[name].values, dtype=np.float64)[keep]
        else:
            out[name] = np.full(int(keep.sum()), np.nan)
    over = flat["over_mass_limit"].values if "over_mass_limit" in flat else np.zeros(keep.shape)
    out["over_mass_limit"] = np.asarray(over, dtype=bool)[keep]
    for d in _DIMS:
        if d in flat.coords:
            out[d] = np.broadcast_to(np.asarray(flat[d].values), forms.shape)[keep]
    return out


def _inside(diameter: np.ndarray, rate: np.ndarray) -> np.ndarray:
    (d_lo, d_hi), (m_lo, m_hi) = D_RANGE_KM, RATE_RANGE
    return (d_lo <= diameter) & (diameter <= d_hi) & (m_lo <= rate) & (rate <= m_hi)


def fill_styles(F_beta: Sequence[float]) -> dict[float, Any]:
    """Fill style per ``F_beta``: the largest filled, the smallest hollow, halves between."""
    ordered = sorted((float(b) for b in F_beta), reverse=True)
    if len(ordered) == 1:
        return {ordered[0]: "full"}
    middle = FILLS[1:-1]
    out: dict[float, Any] = {ordered[0]: "full", ordered[-1]: "none"}
    for i, b in enumerate(ordered[1:-1]):
        out[b] = middle[i % len(middle)]
    return out


def marker_sizes(St_L: Sequence[float]) -> dict[float, float]:
    """Marker size [pt] per ``St_L``, growing with ``St_L`` (bigger particles, bigger symbol):
    :func:`pipeline.figures.encoding.st_l_sizes`."""
    return st_l_sizes(St_L)


def _label(dim: str, value: object) -> str:
    if dim == THRESHOLD_DIM:
        return str(value)
    return f"{PANEL_TITLES.get(dim, dim)} = {fmt(float(value))}"  # type: ignore[arg-type]


def _draw_panel(
    ax: Axes,
    pts: dict[str, np.ndarray],
    colours: dict[float, str],
    markers: dict[float, str],
    fills: dict[float, Any],
    sizes: dict[float, float] | None,
    annotate_alpha: bool,
) -> None:
    """The symbols of one panel: one Line2D per (F_rho, A/A_o, F_beta, St_L, flagged) group,
    so the legend encoding is exactly what each symbol carries."""
    n = pts["D_peak_km"].size
    St = pts.get(ST_L_DIM, np.full(n, np.nan))
    keys = sorted(
        {
            (float(f), float(a), float(b), float(s), bool(o))
            for f, a, b, s, o in zip(
                pts["F_rho"], pts["A_ratio"], pts["F_beta"], St, pts["over_mass_limit"],
                strict=True,
            )
        }
    )  # fmt: skip
    for f, a, b, s, flagged in keys:
        pick = (
            (pts["F_rho"] == f)
            & (pts["A_ratio"] == a)
            & (pts["F_beta"] == b)
            & ((St == s) | (np.isnan(St) & math.isnan(s)))
            & (pts["over_mass_limit"] == flagged)
        )
        ms = ONE_ST_L_SIZE_PT if sizes is None or math.isnan(s) else sizes[s]
        ax.plot(
            pts["D_peak_km"][pick],
            pts["Mdot_ratio"][pick],
            ls="none",
            marker=markers[a],
            fillstyle=fills[b],
            color=colours[f],
            markerfacecoloralt="white",
            mec=colours[f],
            mew=1.1,
            ms=ms,
            alpha=0.35 if flagged else 1.0,
            gid=GID_FLAGGED if flagged else GID_POINTS,
            zorder=3,
        )
        if flagged:  # a cross over the faint symbol: readable in greyscale too
            ax.plot(
                pts["D_peak_km"][pick],
                pts["Mdot_ratio"][pick],
                ls="none",
                marker="x",
                color="0.15",
                ms=max(ms * 0.6, 3.0),
                mew=0.9,
                zorder=4,
            )
    off = ~_inside(pts["D_peak_km"], pts["Mdot_ratio"])
    if off.any():  # an arrow-head on the frame where each off-scale symbol lies
        D = np.clip(pts["D_peak_km"][off], *D_RANGE_KM)
        M = np.clip(pts["Mdot_ratio"][off], *RATE_RANGE)
        heads = np.where(
            pts["Mdot_ratio"][off] > RATE_RANGE[1], "^",
            np.where(pts["Mdot_ratio"][off] < RATE_RANGE[0], "v",
                     np.where(pts["D_peak_km"][off] > D_RANGE_KM[1], ">", "<")),
        )  # fmt: skip
        for head in np.unique(heads):
            ax.plot(
                D[heads == head], M[heads == head], ls="none", marker=str(head), color="0.45",
                ms=4.5, clip_on=False, zorder=5, gid=GID_OFF_SCALE,
            )  # fmt: skip
    xerr, yerr = pts["D_peak_km_stderr"], pts["Mdot_ratio_stderr"]
    has_err = np.isfinite(xerr) | np.isfinite(yerr)
    if has_err.any():
        ax.errorbar(
            pts["D_peak_km"][has_err],
            pts["Mdot_ratio"][has_err],
            xerr=np.nan_to_num(xerr[has_err]),
            yerr=np.nan_to_num(yerr[has_err]),
            ls="none",
            ecolor="0.35",
            elinewidth=0.7,
            capsize=1.5,
            zorder=2,
            label=f"_{GID_ERRORS}",  # the container has no gid; a private label
        )
    if annotate_alpha and "alpha" in pts:
        for d, m, al in zip(pts["D_peak_km"], pts["Mdot_ratio"], pts["alpha"], strict=True):
            if _inside(np.array([d]), np.array([m]))[0]:
                ax.annotate(
                    f"{float(al):.0e}".replace("e-0", "e-"),
                    (d, m),
                    textcoords="offset points",
                    xytext=(0, 5),
                    ha="center",
                    fontsize=FONT_SMALL - 2,
                    color="0.25",
                    gid=GID_ALPHA_LABEL,
                )


#: Section headings of the legend (drawn bold, never greyed).
HEADERS = ("colour: F_rho", "shape: A/A_o", "fill: F_beta", "size: St_L", "also shown")


def _header(text: str) -> Line2D:
    assert text in HEADERS
    return Line2D([], [], ls="none", marker="none", label=text)


def peak_scatter_figure(
    peaks: xr.Dataset,
    *,
    panels: str = "alpha",
    band: tuple[float, float],
    title: str | None = None,
    annotate_alpha: bool | None = None,
    ncols: int | None = None,
) -> Figure:
    """``Mdot_pa / Mdot_goal`` against ``D_peak``, one panel per value of ``panels``.

    Parameters
    ----------
    peaks : ``forms``, ``D_peak_km``, ``Mdot_ratio``, ``over_mass_limit`` (and optionally
        ``r_p_cm``, ``D_peak_km_stderr``, ``Mdot_ratio_stderr``) over (a subset of) ``St_L,
        alpha, F_rho, A_ratio, F_beta, threshold``
        (:meth:`pipeline.store.reader.RunReader.peaks`); every dimension other than the panel
        one is pooled into each panel.
    panels : ``"alpha"`` (HC20 Figs. 3, 6), ``"threshold"`` (Fig. 4) or ``"St_L"`` (Figs. 5,
        7, 8).
    band : the run's plausible range of ``Mdot_pa / Mdot_goal``
        (``reader.model_parameters.rate_band``), shaded; a trusted peak inside it is forming
        (:func:`pipeline.model.forming.is_forming`).
    annotate_alpha : print each symbol's alpha beside it (default: when alpha is pooled and the
        panels are threshold variants, as in HC20 Fig. 4).
    ncols : panel columns (default: up to 4 for St_L panels, else up to 2).
    """
    if panels not in PANEL_DIMS:
        raise ValueError(f"panels must be one of {', '.join(PANEL_DIMS)}, got {panels!r}")
    panel_values = _values(peaks, panels)
    n = len(panel_values)
    if ncols is None:
        ncols = min(n, 4 if panels == ST_L_DIM else 2)
    nrows = math.ceil(n / ncols)
    fig = new_figure(2.9 * ncols + 2.4, 2.6 * nrows + 0.6)
    axes = fig.subplots(nrows, ncols, squeeze=False, sharex=True, sharey=True).ravel()
    for extra in axes[n:]:
        extra.set_visible(False)
    if annotate_alpha is None:
        annotate_alpha = panels == THRESHOLD_DIM and len(_values(peaks, "alpha")) > 1

    F_rho_all = sorted(float(v) for v in _values(peaks, "F_rho"))
    A_all = sorted(float(v) for v in _values(peaks, "A_ratio"))
    F_beta_all = sorted((float(v) for v in _values(peaks, "F_beta")), reverse=True)
    St_all = [float(v) for v in _values(peaks, ST_L_DIM) if v is not None]
    colours = f_rho_colours(F_rho_all)
    markers = {a: MARKERS[i % len(MARKERS)] for i, a in enumerate(A_all)}
    fills = fill_styles(F_beta_all)
    pooled_St = panels != ST_L_DIM and len(St_all) > 1
    sizes = marker_sizes(St_all) if pooled_St else None

    seen: dict[str, set[Any]] = {"F_rho": set(), "A_ratio": set(), "F_beta": set(), ST_L_DIM: set()}
    for ax, value in zip(axes, panel_values, strict=False):
        sub = peaks.sel({panels: value}) if value is not None and panels in peaks.dims else peaks
        pts = peak_points(sub)
        ax.axhspan(*band, color="0.9", zorder=0, gid=GID_BAND, lw=0)
        _draw_panel(ax, pts, colours, markers, fills, sizes, annotate_alpha)
        inside = _inside(pts["D_peak_km"], pts["Mdot_ratio"])
        for d in seen:
            if d in pts:
                seen[d].update(fmt(float(v)) for v in pts[d][inside])
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlim(*D_RANGE_KM)
        ax.set_ylim(*RATE_RANGE)
        style_axes(ax)
        shown = value if value is not None else _values(peaks, panels)[0]
        # "plausible" is forming (docs/thresholds.md#forming): a trusted peak, rate in the band
        plausible = int(
            (
                inside
                & is_forming(
                    ~np.asarray(pts["over_mass_limit"], dtype=bool), pts["Mdot_ratio"], band
                )
            ).sum()
        )
        text = f"{_label(panels, shown)}\n{plausible} plausible"
        off = int((~inside).sum())
        if off:
            text += f", {off} off scale"
        ax.set_title(text, fontsize=FONT_TITLE - 1)
        if pts["D_peak_km"].size == 0:
            ax.text(
                0.5, 0.5, "no IMF peak", transform=ax.transAxes, ha="center",
                fontsize=FONT_SMALL, color="0.3",
            )  # fmt: skip
    for i, ax in enumerate(axes[:n]):
        if i >= n - ncols:
            ax.set_xlabel(r"IMF peak diameter $D_{peak}$ [km]")
        if i % ncols == 0:
            ax.set_ylabel(r"$\dot M_{pa} / \dot M_{goal}$ [-]")
        ax.tick_params(labelbottom=True)

    handles: list[Line2D] = [_header("colour: F_rho")]
    handles += [
        Line2D([], [], ls="none", marker="o", color=colours[f], ms=7, label=f"F_rho = {fmt(f)}")
        for f in F_rho_all
    ]
    handles.append(_header("shape: A/A_o"))
    handles += [
        Line2D([], [], ls="none", marker=markers[a], color="0.25", ms=7, label=f"A/A_o = {fmt(a)}")
        for a in A_all
    ]
    handles.append(_header("fill: F_beta"))
    handles += [
        Line2D(
            [], [], ls="none", marker="o", fillstyle=fills[b], color="0.25",
            markerfacecoloralt="white", ms=8, label=f"F_beta = {fmt(b)}",
        )
        for b in F_beta_all
    ]  # fmt: skip
    if sizes is not None:
        handles.append(_header("size: St_L"))
        handles += [
            Line2D(
                [], [], ls="none", marker="o", color="0.45", ms=sizes[s], label=f"St_L = {fmt(s)}"
            )
            for s in sorted(sizes, reverse=True)
        ]
    handles.append(_header("also shown"))
    handles.append(
        Line2D([], [], color="0.9", lw=7, label=f"plausible rate {fmt(band[0])}..{fmt(band[1])}")
    )
    handles.append(
        Line2D([], [], ls="none", marker="x", color="0.15", ms=6, label="above mass-loading limit")
    )
    handles.append(
        Line2D([], [], ls="none", marker="^", color="0.45", ms=5, label="off scale (at the frame)")
    )
    legend = fig.legend(
        handles=handles, loc="outside right upper", fontsize=FONT_LEGEND, frameon=False,
        handlelength=1.6, borderaxespad=0.2, labelspacing=0.35,
    )  # fmt: skip
    used = {"F_rho": seen["F_rho"], "A/A_o": seen["A_ratio"], "F_beta": seen["F_beta"]}
    used[ST_L_DIM] = seen[ST_L_DIM]
    for handle, entry in zip(legend.legend_handles, legend.get_texts(), strict=True):
        label = entry.get_text()
        if label in HEADERS:
            entry.set_fontweight("bold")
            continue
        name, _, value = label.partition(" = ")
        if name in used and value and value not in used[name]:
            entry.set_color(GREYED)  # no symbol of this value inside the plotted range
            if handle is not None:
                handle.set_alpha(0.3)
    if title:
        fig.suptitle(title, fontsize=FONT_TITLE)
    return fig


def greyed_legend_labels(fig: Figure) -> list[str]:
    """Legend labels drawn greyed out (values with nothing inside the plotted range)."""
    out = []
    for legend in fig.legends:
        for text in legend.get_texts():
            if text.get_color() == GREYED:
                out.append(text.get_text())
    return out
