"""Figure ``peaks``: IMF peak diameter against production rate over a sweep (HC20 Figs. 3-8).

One symbol per combination with an IMF peak, placed as HC20 places them: ``D_peak`` on the
horizontal axis, ``Mdot_pa / Mdot_goal`` on the vertical one (HC20 §3.1: a smaller ``F_beta``
moves a symbol "up and left"). The encoding follows the paper's figures:

- colour: ``F_rho`` and size: ``St_L`` (when several are pooled in a panel, each value listed in
  the legend), both from :mod:`pipeline.figures.encoding`, which the explorer uses too; or, with
  ``sizes="radius"`` (``cascade paper``, as HC20 draws them), size: the particle radius in every
  panel, log-scaled, the smallest and largest forming radius in the legend;
- marker shape: ``A/A_o``;
- fill: ``F_beta`` (largest filled, smallest hollow, halves in between);
- the plausible band ``1e-2 .. 1e2`` of rates shaded; peaks above the mass-loading limit drawn
  faint with a cross (the paper does not trust them); Monte-Carlo standard errors as error bars.

Two frames (``frame=``): ``"data"`` (``cascade plot peaks``, the report) fits the run's symbols
and the plausible band (:func:`data_frame`), so a run's 2-40 km peaks are not lost in a
1-3000 km axis; ``"paper"`` (``cascade paper``) keeps HC20's fixed ranges (:data:`D_RANGE_KM`,
:data:`RATE_RANGE`) so panels and figures can be compared, and symbols outside are drawn as
arrow-heads on the frame and counted in the panel's title. In both, an error bar that would leave
the frame stops at it, with a hollow arrow-head there (a lower bar of a rate whose standard error
exceeds the rate has no lower end on a log axis at all). Legend entries whose value has no symbol
inside the plotted range are greyed out, as HC20 does.

As HC20 composes Figs. 5-8 (``cascade paper``), ``forming_panels=True`` draws only the panels
in which something forms and ``max_radius_cm`` leaves out the combinations of larger particles
(HC20 Figs. 6, 7: 5 cm); what was left out is said below the figure (:func:`left_out_note`).
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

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
    legible_log_ticks,
    new_figure,
    style_axes,
)
from pipeline.figures.encoding import (
    ONE_ST_L_SIZE_PT,
    ST_L_SIZE_RANGE_PT,
    f_rho_colours,
    st_l_sizes,
)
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
GID_CLIPPED = "peaks-errorbar-clipped"
GID_LEFT_OUT = "peaks-left-out"
#: ``frame=`` of :func:`peak_scatter_figure`: fit the run's data, or HC20's fixed ranges.
FRAMES = ("data", "paper")
#: What a symbol's size encodes: ``St_L`` (where several share a panel) or the particle radius.
SIZE_ENCODINGS = ("St_L", "radius")
Frame = Literal["data", "paper"]
#: Data frame: a margin around the outermost symbols of this factor, or of this fraction of the
#: axis' decades if more (half a 12 pt symbol is about 5% of a panel's height) ...
DATA_MARGIN = 1.3
DATA_MARGIN_FRACTION = 0.08
#: ... error bars widen it by at most this factor beyond their symbol (longer ones are clipped:
#: one bar as long as its value would otherwise stretch the axis over decades of nothing) ...
BAR_REACH = 2.0
#: ... and an axis spans at least this factor, so one symbol alone still has a readable scale.
MIN_SPAN = 3.0
#: Height [in] of one legend entry (9 pt text, 0.35 spacing, the largest marker).
LEGEND_ENTRY_IN = 0.19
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


def forming_points(pts: dict[str, np.ndarray], band: tuple[float, float]) -> np.ndarray:
    """Which symbols of ``pts`` form (docs/thresholds.md#forming): a trusted peak (not above
    the mass-loading limit) with a rate inside ``band``."""
    trusted = ~np.asarray(pts["over_mass_limit"], dtype=bool)
    return np.asarray(is_forming(trusted, pts["Mdot_ratio"], band), dtype=bool)


def without_large_particles(peaks: xr.Dataset, max_radius_cm: float) -> tuple[xr.Dataset, int]:
    """``peaks`` with the combinations whose particle radius exceeds ``max_radius_cm`` left out
    (their peak no longer drawn: ``forms`` false), and how many peaks that removed."""
    if "r_p_cm" not in peaks:
        raise ValueError("leaving out large particles needs the peaks' r_p_cm")
    large = peaks["r_p_cm"] > max_radius_cm
    drawn = peaks["forms"] & np.isfinite(peaks["D_peak_km"]) & (peaks["Mdot_ratio"] > 0)
    removed = int((drawn & large).sum())
    return peaks.assign(forms=peaks["forms"] & ~large), removed


def left_out_note(fig: Figure) -> str:
    """What the figure left out (panels where nothing forms, large particles), as said below
    it (on one line; the figure wraps it); empty if nothing."""
    label = getattr(fig, "_supxlabel", None)
    if label is not None and label.get_gid() == GID_LEFT_OUT:
        return " ".join(str(label.get_text()).split("\n"))
    return ""


@dataclass(frozen=True)
class Limits:
    """The plotted ranges of every panel of a figure (the panels share their axes)."""

    x: tuple[float, float]  # D_peak [km]
    y: tuple[float, float]  # Mdot_pa / Mdot_goal


PAPER_LIMITS = Limits(D_RANGE_KM, RATE_RANGE)


def _span(values: Sequence[np.ndarray]) -> tuple[float, float]:
    """``[lo, hi]`` of positive finite ``values`` with a margin (:data:`DATA_MARGIN`,
    :data:`DATA_MARGIN_FRACTION`) and at least :data:`MIN_SPAN` (widened evenly, log axes)."""
    v = np.concatenate([np.ravel(a) for a in values])
    v = v[np.isfinite(v) & (v > 0)]
    lo, hi = float(v.min()), float(v.max())
    margin = max(DATA_MARGIN, (hi / lo) ** DATA_MARGIN_FRACTION)
    lo, hi = lo / margin, hi * margin
    if hi / lo < MIN_SPAN:
        widen = math.sqrt(MIN_SPAN / (hi / lo))
        lo, hi = lo / widen, hi * widen
    return lo, hi


def _bar_ends(value: np.ndarray, stderr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The ends of the error bars ``value -+ stderr`` that may widen a data frame: at most
    :data:`BAR_REACH` from their symbol (NaN where there is no standard error)."""
    lo = np.maximum(value - stderr, value / BAR_REACH)
    hi = np.minimum(value + stderr, value * BAR_REACH)
    return lo, hi


def data_frame(peaks: xr.Dataset, band: tuple[float, float]) -> Limits:
    """The frame that fits ``peaks``: every symbol, its error bars (up to :data:`BAR_REACH`)
    and, vertically, the plausible ``band`` (the figure asks which symbols lie inside it), with
    a margin; HC20's fixed frame when nothing peaks (there is nothing to fit)."""
    pts = peak_points(peaks)
    D, M = pts["D_peak_km"], pts["Mdot_ratio"]
    if D.size == 0:
        return PAPER_LIMITS
    return Limits(
        _span([D, *_bar_ends(D, pts["D_peak_km_stderr"])]),
        _span([M, *_bar_ends(M, pts["Mdot_ratio_stderr"]), np.asarray(band, dtype=np.float64)]),
    )


def _inside(diameter: np.ndarray, rate: np.ndarray, limits: Limits) -> np.ndarray:
    (d_lo, d_hi), (m_lo, m_hi) = limits.x, limits.y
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


def radius_sizes(pts: dict[str, np.ndarray]) -> Callable[[float], float]:
    """Marker size [pt] of a particle radius: ``log r`` mapped linearly onto the size range of
    :data:`pipeline.figures.encoding.ST_L_SIZE_RANGE_PT` over the radii of ``pts`` (HC20 scales
    its symbols with the particle radius)."""
    r = pts["r_p_cm"][np.isfinite(pts["r_p_cm"]) & (pts["r_p_cm"] > 0)]
    lo, hi = ST_L_SIZE_RANGE_PT
    if not r.size or float(r.min()) == float(r.max()):
        return lambda _r: ONE_ST_L_SIZE_PT
    a, b = math.log(float(r.min())), math.log(float(r.max()))

    def size(radius: float) -> float:
        t = (math.log(radius) - a) / (b - a) if radius > 0 else 0.0
        return lo + (hi - lo) * min(max(t, 0.0), 1.0)

    return size


def _radius_legend(
    peaks: xr.Dataset, band: tuple[float, float], radius_size: Callable[[float], float]
) -> list[Line2D]:
    """The legend of radius-scaled symbols: the smallest and largest radius that forms (a
    trusted peak with a rate in ``band``), as HC20's legends give them; the drawn ones when
    nothing forms."""
    pts = peak_points(peaks)
    r = pts["r_p_cm"]
    ok = is_forming(~np.asarray(pts["over_mass_limit"], dtype=bool), pts["Mdot_ratio"], band)
    ok &= np.isfinite(r)
    which = "forming"
    if not ok.any():
        ok, which = np.isfinite(r), "drawn"
    if not ok.any():
        return []
    ends = (("smallest", float(r[ok].min())), ("largest", float(r[ok].max())))
    return [
        Line2D(
            [], [], ls="none", marker="o", color="0.45", ms=radius_size(v),
            label=f"r_p = {v:.3g} cm ({name} {which})",
        )
        for name, v in ends
    ]  # fmt: skip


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
    limits: Limits,
    radius_size: Callable[[float], float] | None = None,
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
        if radius_size is not None:  # one radius per group: St_L and F_rho fix it
            radii = pts["r_p_cm"][pick]
            radii = radii[np.isfinite(radii)]
            ms = radius_size(float(np.median(radii))) if radii.size else ONE_ST_L_SIZE_PT
        else:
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
    inside = _inside(pts["D_peak_km"], pts["Mdot_ratio"], limits)
    off = ~inside
    if off.any():  # an arrow-head on the frame where each off-scale symbol lies
        D = np.clip(pts["D_peak_km"][off], *limits.x)
        M = np.clip(pts["Mdot_ratio"][off], *limits.y)
        heads = np.where(
            pts["Mdot_ratio"][off] > limits.y[1], "^",
            np.where(pts["Mdot_ratio"][off] < limits.y[0], "v",
                     np.where(pts["D_peak_km"][off] > limits.x[1], ">", "<")),
        )  # fmt: skip
        for head in np.unique(heads):
            ax.plot(
                D[heads == head], M[heads == head], ls="none", marker=str(head), color="0.45",
                ms=4.5, clip_on=False, zorder=5, gid=GID_OFF_SCALE,
            )  # fmt: skip
    _error_bars(ax, pts, inside, limits)
    if annotate_alpha and "alpha" in pts:
        for d, m, al, shown in zip(
            pts["D_peak_km"], pts["Mdot_ratio"], pts["alpha"], inside, strict=True
        ):
            if shown:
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


def _error_bars(ax: Axes, pts: dict[str, np.ndarray], inside: np.ndarray, limits: Limits) -> None:
    """The standard errors as bars, each end stopped at the frame; a stopped end carries a
    hollow arrow-head on the frame (:data:`GID_CLIPPED`), pointing the way the bar goes on.

    matplotlib would draw a lower bar ``value - stderr <= 0`` on a log axis to wherever the axis
    ends (the frame's 1e-6 in HC20's frame), a length that means nothing; and an off-scale
    symbol's bar would run along the frame, so it has none (its arrow-head says where it is).
    """
    D, M = pts["D_peak_km"], pts["Mdot_ratio"]
    sx, sy = pts["D_peak_km_stderr"], pts["Mdot_ratio_stderr"]
    has = inside & (np.isfinite(sx) | np.isfinite(sy))
    if not has.any():
        return
    D, M, sx, sy = D[has], M[has], np.nan_to_num(sx[has]), np.nan_to_num(sy[has])
    (x0, x1), (y0, y1) = limits.x, limits.y
    x_lo, x_hi = np.maximum(D - sx, x0), np.minimum(D + sx, x1)
    y_lo, y_hi = np.maximum(M - sy, y0), np.minimum(M + sy, y1)
    ax.errorbar(
        D,
        M,
        xerr=np.vstack([D - x_lo, x_hi - D]),
        yerr=np.vstack([M - y_lo, y_hi - M]),
        ls="none",
        ecolor="0.35",
        elinewidth=0.7,
        capsize=1.5,
        zorder=2,
        label=f"_{GID_ERRORS}",  # the container has no gid; a private label
    )
    # (the arrow-head's white face hides the cap errorbar draws at the stopped end)
    for head, clipped, x, y in (
        ("<", D - sx < x0, x_lo, M),
        (">", D + sx > x1, x_hi, M),
        ("v", M - sy < y0, D, y_lo),
        ("^", M + sy > y1, D, y_hi),
    ):
        if clipped.any():
            ax.plot(
                x[clipped], y[clipped], ls="none", marker=head, mfc="white", mec="0.35",
                mew=0.8, ms=4.5, clip_on=False, zorder=5, gid=GID_CLIPPED,
            )  # fmt: skip


def clipped_bar_ends(ax: Axes) -> list[tuple[float, float]]:
    """``(x, y)`` of every error-bar end of ``ax`` drawn as stopped at the frame."""
    out: list[tuple[float, float]] = []
    for line in ax.lines:
        if line.get_gid() == GID_CLIPPED:
            x = np.asarray(line.get_xdata(), dtype=np.float64)
            y = np.asarray(line.get_ydata(), dtype=np.float64)
            out += [(float(a), float(b)) for a, b in zip(x, y, strict=True)]
    return out


#: Section headings of the legend (drawn bold, never greyed).
HEADERS = (
    "colour: F_rho", "shape: A/A_o", "fill: F_beta", "size: St_L", "size: particle radius",
    "also shown",
)  # fmt: skip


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
    frame: Frame = "data",
    sizes: str = "St_L",
    forming_panels: bool = False,
    max_radius_cm: float | None = None,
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
    frame : ``"data"``: ranges that fit the symbols and the band (``data_frame``), for a
        run's own figure; ``"paper"``: HC20's fixed ranges, for figures to compare with the
        paper's and with each other (``cascade paper``).
    sizes : ``"St_L"``: symbol size by ``St_L`` where several share a panel; ``"radius"``: by
        the particle radius ``r_p_cm`` in every panel (log-scaled over the radii drawn), the
        smallest and largest forming radius in the legend (HC20 Figs. 3-8).
    forming_panels : draw only the panels in which at least one symbol forms (HC20 Figs. 5, 7,
        8), naming the others below the figure; all panels when nothing forms anywhere.
    max_radius_cm : leave out the combinations whose particle radius ``r_p_cm`` exceeds this
        (HC20 Figs. 6, 7 omit particles larger than 5 cm), said below the figure.
    """
    if sizes not in SIZE_ENCODINGS:
        raise ValueError(f"sizes must be one of {', '.join(SIZE_ENCODINGS)}, got {sizes!r}")
    if panels not in PANEL_DIMS:
        raise ValueError(f"panels must be one of {', '.join(PANEL_DIMS)}, got {panels!r}")
    if frame not in FRAMES:
        raise ValueError(f"frame must be one of {', '.join(FRAMES)}, got {frame!r}")
    notes: list[str] = []
    if max_radius_cm is not None:
        peaks, removed = without_large_particles(peaks, max_radius_cm)
        notes.append(
            f"left out: particles larger than r_p = {fmt(max_radius_cm)} cm "
            f"({removed} IMF peak{'s' if removed != 1 else ''})"
        )
    limits = PAPER_LIMITS if frame == "paper" else data_frame(peaks, band)
    panel_values = _values(peaks, panels)
    if forming_panels and panels in peaks.dims:
        forming = [
            value
            for value in panel_values
            if forming_points(peak_points(peaks.sel({panels: value})), band).any()
        ]
        empty = [v for v in panel_values if v not in forming]
        if forming and empty:
            panel_values = forming
            names = ", ".join(_label(panels, v).partition(" = ")[2] or str(v) for v in empty)
            notes.append(
                f"panels left out, nothing forms there: {PANEL_TITLES.get(panels, panels)} = "
                f"{names}"
            )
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
    by_radius = sizes == "radius"
    St_sizes = marker_sizes(St_all) if pooled_St and not by_radius else None
    radius_size = radius_sizes(peak_points(peaks)) if by_radius else None

    seen: dict[str, set[Any]] = {"F_rho": set(), "A_ratio": set(), "F_beta": set(), ST_L_DIM: set()}
    n_off = n_clipped = 0
    for ax, value in zip(axes, panel_values, strict=False):
        sub = peaks.sel({panels: value}) if value is not None and panels in peaks.dims else peaks
        pts = peak_points(sub)
        ax.axhspan(*band, color="0.9", zorder=0, gid=GID_BAND, lw=0)
        _draw_panel(ax, pts, colours, markers, fills, St_sizes, annotate_alpha, limits, radius_size)
        inside = _inside(pts["D_peak_km"], pts["Mdot_ratio"], limits)
        n_clipped += len(clipped_bar_ends(ax))
        for d in seen:
            if d in pts:
                seen[d].update(fmt(float(v)) for v in pts[d][inside])
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlim(*limits.x)
        ax.set_ylim(*limits.y)
        legible_log_ticks(ax.xaxis, *limits.x)
        legible_log_ticks(ax.yaxis, *limits.y)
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
        n_off += off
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
    if St_sizes is not None:
        handles.append(_header("size: St_L"))
        handles += [
            Line2D(
                [], [], ls="none", marker="o", color="0.45", ms=St_sizes[s],
                label=f"St_L = {fmt(s)}",
            )
            for s in sorted(St_sizes, reverse=True)
        ]  # fmt: skip
    if radius_size is not None:
        handles.append(_header("size: particle radius"))
        handles += _radius_legend(peaks, band, radius_size)
    handles.append(_header("also shown"))
    handles.append(
        Line2D([], [], color="0.9", lw=7, label=f"plausible rate {fmt(band[0])}..{fmt(band[1])}")
    )
    handles.append(
        Line2D([], [], ls="none", marker="x", color="0.15", ms=6, label="above mass-loading limit")
    )
    # (said only when drawn: a run's own frame holds every symbol, so usually neither is)
    if n_off:
        handles.append(
            Line2D(
                [], [], ls="none", marker="^", color="0.45", ms=5, label="off scale (at the frame)"
            )
        )
    if n_clipped:
        handles.append(
            Line2D(
                [], [], ls="none", marker="v", mfc="white", mec="0.35", mew=0.8, ms=5,
                label="error bar beyond the frame",
            )
        )  # fmt: skip
    # A one-row figure is shorter than a long legend, which constrained layout does not shrink:
    # its last entries fell off the picture.
    width, height = fig.get_size_inches()
    fig.set_size_inches(width, max(float(height), LEGEND_ENTRY_IN * len(handles) + 0.5))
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
    if notes:  # (a supxlabel: constrained layout keeps room for it below the panels)
        # wrapped to the figure's width (about 14 characters per inch at the small font)
        width_chars = max(30, int(fig.get_size_inches()[0] * 14))
        text = textwrap.fill("; ".join(notes), width_chars, break_on_hyphens=False)
        fig.supxlabel(text, fontsize=FONT_SMALL, color="0.3", gid=GID_LEFT_OUT)
    return fig


def greyed_legend_labels(fig: Figure) -> list[str]:
    """Legend labels drawn greyed out (values with nothing inside the plotted range)."""
    out = []
    for legend in fig.legends:
        for text in legend.get_texts():
            if text.get_color() == GREYED:
                out.append(text.get_text())
    return out
