"""The Bokeh layout of the ``cascade explore`` page (docs/explore.md): the peaks plot with its
filters, the selected combination's IMF and its joint PDF with the thresholds, the provenance.

Bokeh is imported inside :func:`build_layout`, so importing this module is cheap. Model names a
browser test (or a user's console) can query through
``Bokeh.documents[0].get_model_by_name(NAME)``: :data:`MODEL_NAMES`.
"""

from __future__ import annotations

import html
import importlib
from typing import Any

import numpy as np

from pipeline.figures.explore_data import (
    MARKERS,
    PLANE_DECADES,
    ExplorerData,
    fmt,
    hex_colour,
    marker_sizes_px,
    palette,
)
from pipeline.figures.explore_js import FILTER_JS, SELECT_JS
from pipeline.store.reader import SELECTOR_DIMS

#: Bokeh model names, so tests and users can find the page's state.
MODEL_NAMES = {
    "combinations": "explore-combinations",  # every drawable combination (not drawn)
    "points": "explore-points",  # the points shown after filtering
    "levels": "explore-levels",  # per-level IMF values of every drawable combination
    "planes": "explore-planes",  # the quantised probability planes
    "imf": "explore-imf",  # the selected combination's IMF (all drawn levels)
    "count": "explore-count",  # the Div that states how many points are shown
    "selected": "explore-selected",  # the Div that describes the selected combination
    "band": "explore-band",  # the plausible-band slider (log10 of the ratio)
    "options": "explore-options",  # over-limit and in-band check boxes
    "joint_pdf": "explore-joint-pdf-image",
}
#: Check-box group of each swept dimension: ``explore-filter-<dim>``.
FILTER_PREFIX = "explore-filter-"

DIM_TITLES = {
    "St_L": "St_L",
    "alpha": "alpha",
    "F_rho": "F_rho",
    "A_ratio": "A/A_o",
    "F_beta": "F_beta",
    "threshold": "threshold variant",
}


def _provenance_html(data: ExplorerData) -> str:
    p = data.provenance
    e = html.escape
    nc, ns = data.plane_bins
    step = (data.extent["hi"] - data.extent["lo"]) / ns
    errors = (
        "jackknife standard errors shown with ±"
        if data.has_errors
        else "no Monte-Carlo error estimate in this run"
    )
    return (
        f"<h2 style='margin:0'>Cascade run <code>{e(str(p['name']))}</code> — explorer</h2>"
        f"<p style='margin:0.3em 0'>method <b>{e(str(p['method']))}</b>; status "
        f"{e(str(p['status']))}; spec hash <code>{e(str(p['spec_hash']))}</code>; "
        f"cascade-pipeline {e(str(p['package_version']))} (git {e(str(p['git_revision']))}); "
        f"created {e(str(p['created']))}, finished {e(str(p['finished']))}; {errors}.</p>"
        "<p style='margin:0.3em 0;color:#555;font-size:0.9em'>Hartlep &amp; Cuzzi 2020 cascade "
        "model. Each point is one combination that forms planetesimals: its IMF peak diameter "
        "against its production rate over the goal; colour F_rho, marker A/A_o, fill F_beta "
        "(largest filled, smallest nearly white), size St_L (as in the report's figures); "
        "faint dotted points are combinations whose every forming level is above the "
        "mass-loading limit, drawn at their unrestricted peak (extrapolations; hide them with "
        "the check box). Hover a point for its "
        "parameters, click it for its IMF and its joint PDF at the peak level with the "
        f"thresholds (plane block-summed to {nc} x {ns} bins of {step:.3g} decades, "
        f"{fmt(PLANE_DECADES)} decades below its maximum).</p>"
    )


def build_layout(data: ExplorerData) -> Any:
    """The Bokeh layout of the page (Bokeh is imported here: importing this module is cheap)."""
    # Bokeh's bundled type hints do not describe its dynamic models (mypy rejects most calls
    # that work): the modules are used untyped.
    bk: Any = importlib.import_module("bokeh.models")
    layouts: Any = importlib.import_module("bokeh.layouts")
    plotting: Any = importlib.import_module("bokeh.plotting")
    column, row, figure = layouts.column, layouts.row, plotting.figure
    Viridis256 = importlib.import_module("bokeh.palettes").Viridis256
    BoxAnnotation = bk.BoxAnnotation
    CDSView = bk.CDSView
    CheckboxGroup = bk.CheckboxGroup
    ColorBar = bk.ColorBar
    ColumnDataSource = bk.ColumnDataSource
    CustomJS = bk.CustomJS
    Div = bk.Div
    GroupFilter = bk.GroupFilter
    HoverTool = bk.HoverTool
    Legend = bk.Legend
    LegendItem = bk.LegendItem
    LinearColorMapper = bk.LinearColorMapper
    Range1d = bk.Range1d
    RangeSlider = bk.RangeSlider
    Span = bk.Span
    TapTool = bk.TapTool
    Whisker = bk.Whisker

    pts = data.points
    combos = ColumnDataSource(dict(pts), name=MODEL_NAMES["combinations"])
    shown = ColumnDataSource(dict(pts), name=MODEL_NAMES["points"])
    levels = ColumnDataSource(data.levels, name=MODEL_NAMES["levels"])
    planes = ColumnDataSource(data.planes, name=MODEL_NAMES["planes"])

    def span(values: np.ndarray, pad: float = 0.15) -> tuple[float, float]:
        v = np.asarray(values, dtype=np.float64)
        v = v[np.isfinite(v) & (v > 0)]
        if not v.size:
            return 1e-3, 1e3
        lo, hi = np.log10(v.min()), np.log10(v.max())
        extra = max(pad * (hi - lo), 0.3)
        return 10.0 ** (lo - extra), 10.0 ** (hi + extra)

    x_lo, x_hi = span(pts["D_peak_km"])
    band_lo, band_hi = data.rate_band  # the run's own: forming is a trusted peak inside it
    y_lo, y_hi = span(np.concatenate([pts["Mdot_ratio"], [band_lo, band_hi]]))
    p = figure(
        width=780,
        height=560,
        x_axis_type="log",
        y_axis_type="log",
        x_range=Range1d(x_lo, x_hi),
        y_range=Range1d(y_lo, y_hi),
        x_axis_label="D_peak [km] (IMF peak diameter)",
        y_axis_label="Mdot_pa / Mdot_goal",
        tools="pan,wheel_zoom,box_zoom,reset,save",
        title="IMF peak of every combination with one",
        name="explore-peaks-figure",
    )
    box = BoxAnnotation(
        bottom=band_lo, top=band_hi, fill_color="#888888", fill_alpha=0.12, level="underlay"
    )
    p.add_layout(box)
    common = dict(
        x="D_peak_km",
        y="Mdot_ratio",
        marker="marker",
        size="size",
        line_color="line_color",
        fill_color="fill_color",
        source=shown,
        nonselection_fill_alpha=0.3,
        nonselection_line_alpha=0.4,
        selection_line_color="black",
        selection_line_width=3,
        selection_fill_alpha=1.0,
    )
    within_r = p.scatter(
        **common,
        view=CDSView(filter=GroupFilter(column_name="over", group="no")),
        line_width=1.5,
        fill_alpha=0.9,
        name="explore-within-limit",
    )
    over_r = p.scatter(
        **common,
        view=CDSView(filter=GroupFilter(column_name="over", group="yes")),
        line_width=1.0,
        line_dash="dotted",
        fill_alpha=0.2,
        line_alpha=0.6,
        name="explore-over-limit",
    )
    tooltips = [
        ("combination", "@label"),
        ("St_L", "@St_L_text"),
        ("alpha", "@alpha_text"),
        ("F_rho", "@F_rho_text"),
        ("A/A_o", "@A_ratio_text"),
        ("F_beta", "@F_beta_text"),
        ("threshold", "@threshold"),
        ("particle radius", "@r_p_text"),
        ("peak", "@peak_kind"),
        ("D_peak", "@D_text"),
        ("Mdot_pa/Mdot_goal", "@M_text"),
        ("peak level N", "@N_peak"),
        ("clump", "@clump_text"),
        ("flags", "@flags"),
    ]
    p.add_tools(HoverTool(renderers=[within_r, over_r], tooltips=tooltips))
    tap = TapTool(renderers=[within_r, over_r])
    p.add_tools(tap)
    p.toolbar.active_tap = tap

    # legend entries: glyphs without data show the encodings
    legend_items = []
    axes = data.axes
    colours = palette(axes["F_rho"])
    # one NaN point each: nothing is drawn in the plot, but the legend shows the glyph
    empty = ColumnDataSource({"x": [np.nan], "y": [np.nan]})
    for i, f in enumerate(sorted(axes["F_rho"])):
        r = p.scatter("x", "y", source=empty, marker="circle", size=9, color=hex_colour(colours[i]))
        legend_items.append(LegendItem(label=f"F_rho = {fmt(f)}", renderers=[r]))
    sizes = marker_sizes_px(axes["St_L"])
    if len(sizes) > 1:  # size is St_L, as in the figures
        for st in sorted(sizes, reverse=True):
            r = p.scatter(
                "x", "y", source=empty, marker="circle", size=sizes[st], line_color="#444444",
                fill_color="#737373",
            )  # fmt: skip
            legend_items.append(LegendItem(label=f"St_L = {fmt(st)}", renderers=[r]))
    for i, a in enumerate(sorted(axes["A_ratio"])):
        r = p.scatter(
            "x", "y", source=empty, marker=MARKERS[i % len(MARKERS)], size=9,
            line_color="#444444", fill_color=None,
        )  # fmt: skip
        legend_items.append(LegendItem(label=f"A/A_o = {fmt(a)}", renderers=[r]))
    betas = sorted(axes["F_beta"])
    for i, b in enumerate(betas):
        t = 1.0 - i / max(len(betas) - 1, 1) if len(betas) > 1 else 0.0
        grey = np.array([0.3, 0.3, 0.3])
        r = p.scatter(
            "x", "y", source=empty, marker="circle", size=9, line_color="#4d4d4d",
            fill_color=hex_colour(grey + (1.0 - grey) * 0.85 * t),
        )  # fmt: skip
        legend_items.append(LegendItem(label=f"F_beta = {fmt(b)}", renderers=[r]))
    r = p.scatter(
        "x", "y", source=empty, marker="circle", size=9, line_color="#444444",
        line_dash="dotted", fill_alpha=0.2,
    )  # fmt: skip
    legend_items.append(
        LegendItem(label="unrestricted peak, above the mass-loading limit", renderers=[r])
    )
    p.add_layout(Legend(items=legend_items, label_text_font_size="8pt"), "right")

    # IMF of the selected combination
    imf_src = ColumnDataSource({"D": [], "I": [], "N": [], "Phibar": []}, name=MODEL_NAMES["imf"])
    within_src = ColumnDataSource({"D": [], "I": []}, name="explore-imf-within")
    above_src = ColumnDataSource({"D": [], "I": []}, name="explore-imf-above")
    peak_src = ColumnDataSource({"D": [], "I": []}, name="explore-imf-peak")
    whisker_src = ColumnDataSource({"D": [], "lower": [], "upper": []}, name="explore-imf-errors")
    ix, iy = Range1d(1.0, 1e3), Range1d(1e-8, 1.0)
    q = figure(
        width=520,
        height=400,
        x_axis_type="log",
        y_axis_type="log",
        x_range=ix,
        y_range=iy,
        x_axis_label="planetesimal diameter D [km]",
        y_axis_label="I_P (probability a clump of size l_N forms one)",
        title="IMF of the selected combination (hollow: above the mass-loading limit)",
        tools="pan,wheel_zoom,box_zoom,reset,save",
    )
    q.line("D", "I", source=imf_src, line_alpha=0.5)
    q.scatter("D", "I", source=within_src, size=7, legend_label="Phibar <= limit")
    q.scatter("D", "I", source=above_src, size=7, fill_color=None, legend_label="Phibar > limit")
    q.scatter(
        "D", "I", source=peak_src, marker="star", size=18, fill_color="red", line_color="black",
        legend_label="peak",
    )  # fmt: skip
    q.add_layout(Whisker(source=whisker_src, base="D", lower="lower", upper="upper"))
    q.legend.location = "bottom_left"
    q.legend.label_text_font_size = "8pt"
    q.add_tools(
        HoverTool(
            renderers=[q.renderers[0]],
            tooltips=[("N", "@N"), ("D", "@D km"), ("I_P", "@I"), ("Phibar", "@Phibar")],
            mode="vline",
        )
    )

    # joint PDF at the peak level with the thresholds
    mapper = LinearColorMapper(palette=Viridis256, low=-12, high=0, nan_color=(0, 0, 0, 0))
    image_src = ColumnDataSource(
        {"image": [], "x": [], "y": [], "dw": [], "dh": []}, name=MODEL_NAMES["joint_pdf"]
    )
    jx, jy = Range1d(-1, 1), Range1d(-1, 1)
    j = figure(
        width=520,
        height=400,
        x_range=jx,
        y_range=jy,
        x_axis_label="log10 S (normalised enstrophy)",
        y_axis_label="log10 Phi (mass loading, Phi = C <Phi>)",
        title="joint PDF P(Phi, S) at the peak level, with the thresholds",
        tools="pan,wheel_zoom,box_zoom,reset,save",
    )
    j.image(image="image", x="x", y="y", dw="dw", dh="dh", source=image_src, color_mapper=mapper)
    j.add_layout(ColorBar(color_mapper=mapper, title="log10 P per decade²", width=10), "right")
    region_src = ColumnDataSource({"x": [], "y": []}, name="explore-forming-region")
    j.patch("x", "y", source=region_src, fill_color="red", fill_alpha=0.15, line_alpha=0)
    phi1_src = ColumnDataSource({"x": [], "y": []}, name="explore-phi1")
    j.line(
        "x", "y", source=phi1_src, color="#d62728", line_width=2, legend_label="Phi_1 (rotation)"
    )
    phi2 = Span(dimension="width", location=0, line_color="#ff7f0e", line_width=2, visible=False)
    s_min = Span(
        dimension="height", location=0, line_color="#1f77b4", line_width=2, line_dash="dashed",
        visible=False,
    )  # fmt: skip
    j.add_layout(phi2)
    j.add_layout(s_min)
    # legend entries for the spans (spans have no legend of their own)
    nan = [np.nan, np.nan]
    j.line(nan, nan, color="#ff7f0e", line_width=2, legend_label="Phi_2 (ram pressure)")
    j.line(
        nan, nan, color="#1f77b4", line_width=2, line_dash="dashed", legend_label="S_min (shear)"
    )
    j.legend.location = "bottom_right"
    j.legend.label_text_font_size = "8pt"

    selected = Div(
        text="Select a point (click it) to see its IMF and thresholds.",
        width=1050,
        name=MODEL_NAMES["selected"],
    )
    select_cb = CustomJS(
        args=dict(
            points=shown, combos=combos, levels=levels, planes=planes, imf=imf_src,
            within=within_src, above=above_src, peak=peak_src, whisker=whisker_src,
            image=image_src, mapper=mapper, jx=jx, jy=jy, ix=ix, iy=iy, phi1=phi1_src, phi2=phi2,
            s_min=s_min, region=region_src, selected=selected, phi_limit=data.phi_limit,
            decades=PLANE_DECADES, grid_lo=data.extent["lo"], grid_hi=data.extent["hi"],
        ),
        code=SELECT_JS,
    )  # fmt: skip
    shown.selected.js_on_change("indices", select_cb)

    # filters
    groups = {}
    widgets = []
    for d in SELECTOR_DIMS:
        values = axes[d]
        labels = [str(v) if d == "threshold" else fmt(float(v)) for v in values]
        g = CheckboxGroup(
            labels=labels,
            active=list(range(len(labels))),
            inline=True,
            # many values (St_L) wrap onto a second line instead of running off the column
            stylesheets=[".bk-input-group.bk-inline { flex-wrap: wrap; row-gap: 2px; }"],
            name=f"{FILTER_PREFIX}{d}",
        )
        groups[d] = g
        widgets.append(Div(text=f"<b>{html.escape(DIM_TITLES[d])}</b>", margin=(6, 5, 0, 5)))
        widgets.append(g)
    band = RangeSlider(
        start=min(-6.0, float(np.floor(np.log10(y_lo)))),
        end=max(6.0, float(np.ceil(np.log10(y_hi)))),
        value=(float(np.log10(band_lo)), float(np.log10(band_hi))),
        step=0.25,
        title="plausible band, log10 Mdot_pa/Mdot_goal",
        name=MODEL_NAMES["band"],
        width=300,
    )
    options = CheckboxGroup(
        labels=["show peaks above the mass-loading limit", "only rates inside the band"],
        active=[0],
        name=MODEL_NAMES["options"],
    )
    count = Div(text="", width=300, name=MODEL_NAMES["count"])
    filter_cb = CustomJS(
        args=dict(
            combos=combos, points=shown, groups=groups, band=band, box=box, options=options,
            count=count,
        ),
        code=FILTER_JS,
    )  # fmt: skip
    for g in groups.values():
        g.js_on_change("active", filter_cb)
    band.js_on_change("value", filter_cb)
    options.js_on_change("active", filter_cb)
    n = len(pts["combo"])
    n_over = sum(1 for o in pts["over"] if o == "yes")
    # forming as everywhere (docs/thresholds.md#forming): a trusted peak with a rate in the band;
    # an unrestricted peak (over the mass-loading limit) inside the band does not form
    ratio = np.asarray(pts["Mdot_ratio"], dtype=np.float64)
    trusted = np.asarray([o != "yes" for o in pts["over"]], dtype=bool)
    forming = int(np.sum(trusted & (ratio >= band_lo) & (ratio <= band_hi)))
    count.text = (
        f'<b data-shown="{n}">{n}</b> of {n} combinations with an IMF peak shown; '
        f"{forming} forming (trusted peak, rate inside {band_lo:.3g}..{band_hi:.3g}); "
        f"{n_over} above the mass-loading limit."
    )
    controls = column(count, band, options, *widgets, width=320)
    header = Div(text=_provenance_html(data), width=1120)
    if data.radial is None:  # a one-region run: the page as it always was
        return column(header, row(controls, p), selected, row(q, j))
    from pipeline.figures.explore_radial import build_radial_panel

    return column(header, row(controls, p), selected, row(q, j), build_radial_panel(data.radial))
