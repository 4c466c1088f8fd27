"""The radial panel of the ``cascade explore`` page (docs/regions.md#radial): for a run with a
``radial`` group, one distance and one particle (radius, or ``St_L`` for a sweep given by
``St_L``) chosen with two selectors, and that selection's combinations drawn as the one-region
page draws its points: IMF peak diameter ``D_peak`` against the production rate
``Mdot_pa / Mdot_goal``, or, for a sweep without a goal rule (where that ratio is NaN), against
the formation time ``M_solids / Mdot_pa``.

Colour is ``F_rho`` (:func:`pipeline.figures.encoding.f_rho_colours`, as in every figure of a
run); a forming combination (:func:`pipeline.model.forming.is_forming`: a trusted peak whose rate
lies in the run's plausible band) is filled, any other hollow. Only combinations with an
admissible peak and a finite positive value on both axes are embedded. The radial data are read
through :meth:`pipeline.store.reader.RunReader.radial_dataset` alone.

A run without a ``radial`` group gets no panel: :func:`radial_explorer_data` returns None and
the page is the one-region page, unchanged.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

import numpy as np
import xarray as xr

from pipeline.figures.encoding import f_rho_colours
from pipeline.model.constants import YEAR
from pipeline.model.forming import is_forming
from pipeline.model.parameters import DEFAULT_PARAMETERS
from pipeline.store.reader import RunReader
from pipeline.store.vocabulary import RADIAL_GROUP

#: Model names of the panel (``Bokeh.documents[0].get_model_by_name(NAME)``).
RADIAL_MODEL_NAMES = {
    "combinations": "explore-radial-combinations",  # every embedded radial combination
    "points": "explore-radial-points",  # the selected distance's and particle's
    "distance": "explore-radial-distance",  # the distance selector
    "particle": "explore-radial-particle",  # the particle selector
    "threshold": "explore-radial-threshold",  # the threshold-variant selector
    "count": "explore-radial-count",  # the Div stating how many points are shown
}
#: The combination dimensions of the radial group besides the distance and the particle.
OTHER_DIMS = ("alpha", "F_rho", "A_ratio", "F_beta", "threshold")
MYR = 1e6 * YEAR

RADIAL_FILTER_JS = """
const d = combos.data;
const ia = distance.options.indexOf(distance.value);
const ip = particle.options.indexOf(particle.value);
const t = threshold.value;
const keep = [];
let forming = 0;
for (let i = 0; i < d.i_a_au.length; i++) {
  if (d.i_a_au[i] === ia && d.i_particle[i] === ip && d.threshold[i] === t) {
    keep.push(i);
    if (d.forming[i] === 'yes') forming++;
  }
}
const out = {};
for (const key of Object.keys(d)) { out[key] = keep.map((i) => d[key][i]); }
points.data = out;
count.text = '<b data-shown="' + keep.length + '">' + keep.length +
  '</b> combinations with an IMF peak at this distance and particle; ' + forming + ' forming.';
"""


@dataclass
class RadialExplorerData:
    """The radial panel's embedded rows and its selectors' values."""

    points: dict[str, Any]
    a_au: list[float]
    particles: list[float]
    #: ``"r_p_cm"`` or ``"St_L"``: what the particle axis is
    particle_dim: str
    thresholds: list[str]
    #: ``"Mdot_ratio"`` with a goal rule, else ``"formation_time_Myr"``
    y_name: str
    rate_band: tuple[float, float]
    #: the run's ``F_rho`` values (the colours are :func:`f_rho_colours` of all of them)
    F_rho: list[float]


def has_radial_group(reader: RunReader) -> bool:
    """Whether the run's store has a ``radial`` group (as the report decides it)."""
    return (reader.store / RADIAL_GROUP).is_dir()


def particle_label(dim: str, value: float) -> str:
    """A particle selector's option: ``"r_p = 3 cm"`` or ``"St_L = 0.01"``."""
    return f"r_p = {value:g} cm" if dim == "r_p_cm" else f"St_L = {value:g}"


def radial_points(ds: xr.Dataset) -> RadialExplorerData:
    """The embedded rows of a ``radial`` dataset (docs/variables.md#radial-group): one per
    combination with an admissible peak and finite positive ``D_peak`` and y value."""
    p_dim = str(ds.attrs.get("particles", "St_L"))
    dims = ("a_au", p_dim, *OTHER_DIMS)
    rate_band = (
        float(ds.attrs.get("model_rate_band_min", DEFAULT_PARAMETERS.rate_band[0])),
        float(ds.attrs.get("model_rate_band_max", DEFAULT_PARAMETERS.rate_band[1])),
    )
    goal_defined = not str(ds.attrs.get("goal", "")).startswith("undefined")
    y_name = "Mdot_ratio" if goal_defined else "formation_time_Myr"

    def flat(name: str, dtype: Any = np.float64) -> np.ndarray:
        return np.asarray(ds[name].transpose(*dims).values, dtype=dtype).reshape(-1)

    D = flat("D_peak_km")
    ratio = flat("Mdot_ratio")
    y = ratio if goal_defined else flat("formation_time_s") / MYR
    peak = flat("has_admissible_peak", bool)
    forming = is_forming(peak, ratio, rate_band)
    with np.errstate(invalid="ignore"):
        keep = peak & np.isfinite(D) & (D > 0) & np.isfinite(y) & (y > 0)
    rows = np.flatnonzero(keep)
    shape = tuple(ds.sizes[d] for d in dims)
    index = np.unravel_index(rows, shape)
    coords = {d: np.asarray(ds[d].values) for d in dims}
    value = {d: coords[d][index[k]] for k, d in enumerate(dims)}
    colours = f_rho_colours([float(f) for f in coords["F_rho"]])
    line = [colours[float(f)] for f in value["F_rho"]]
    forms = forming[rows]
    points: dict[str, Any] = {
        "i_a_au": index[0].astype(np.int32),
        "i_particle": index[1].astype(np.int32),
        "a_au": value["a_au"].astype(np.float64),
        "particle": value[p_dim].astype(np.float64),
        "alpha": value["alpha"].astype(np.float64),
        "F_rho": value["F_rho"].astype(np.float64),
        "A_ratio": value["A_ratio"].astype(np.float64),
        "F_beta": value["F_beta"].astype(np.float64),
        "threshold": [str(t) for t in value["threshold"]],
        "D_peak_km": D[rows],
        "y": y[rows],
        "Mdot_ratio": ratio[rows],
        "formation_time_Myr": flat("formation_time_s")[rows] / MYR,
        "forming": ["yes" if f else "no" for f in forms],
        "line_color": line,
        "fill_color": [c if f else "#ffffff" for c, f in zip(line, forms, strict=True)],
    }
    return RadialExplorerData(
        points=points,
        a_au=[float(a) for a in coords["a_au"]],
        particles=[float(p) for p in coords[p_dim]],
        particle_dim=p_dim,
        thresholds=[str(t) for t in coords["threshold"]],
        y_name=y_name,
        rate_band=rate_band,
        F_rho=[float(f) for f in coords["F_rho"]],
    )


def radial_explorer_data(reader: RunReader) -> RadialExplorerData | None:
    """The radial panel's data of a run with a ``radial`` group, else None."""
    if not has_radial_group(reader):
        return None
    return radial_points(reader.radial_dataset())


def _log_span(values: Any, pad: float = 0.15) -> tuple[float, float]:
    """A log axis' range around the positive finite ``values`` (as the peaks plot's)."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v) & (v > 0)]
    if not v.size:
        return 1e-3, 1e3
    lo, hi = np.log10(v.min()), np.log10(v.max())
    extra = max(pad * (hi - lo), 0.3)
    return float(10.0 ** (lo - extra)), float(10.0 ** (hi + extra))


def build_radial_panel(data: RadialExplorerData) -> Any:
    """The panel: three selectors (distance, particle, threshold variant) beside the plot."""
    bk: Any = importlib.import_module("bokeh.models")
    layouts: Any = importlib.import_module("bokeh.layouts")
    plotting: Any = importlib.import_module("bokeh.plotting")
    pts = data.points
    combos = bk.ColumnDataSource(dict(pts), name=RADIAL_MODEL_NAMES["combinations"])
    first_t = "nominal" if "nominal" in data.thresholds else data.thresholds[0]
    chosen = [
        k
        for k in range(len(pts["a_au"]))
        if pts["i_a_au"][k] == 0 and pts["i_particle"][k] == 0 and pts["threshold"][k] == first_t
    ]
    shown = bk.ColumnDataSource(
        {key: [col[k] for k in chosen] for key, col in pts.items()},
        name=RADIAL_MODEL_NAMES["points"],
    )
    a_options = [f"a = {a:g} AU" for a in data.a_au]
    p_options = [particle_label(data.particle_dim, p) for p in data.particles]
    distance = bk.Select(
        title="distance", value=a_options[0], options=a_options,
        name=RADIAL_MODEL_NAMES["distance"], width=200,
    )  # fmt: skip
    particle = bk.Select(
        title="particle", value=p_options[0], options=p_options,
        name=RADIAL_MODEL_NAMES["particle"], width=200,
    )  # fmt: skip
    threshold = bk.Select(
        title="threshold variant", value=first_t, options=data.thresholds,
        name=RADIAL_MODEL_NAMES["threshold"], width=200,
    )  # fmt: skip
    n_forming = sum(1 for k in chosen if pts["forming"][k] == "yes")
    count = bk.Div(
        text=f'<b data-shown="{len(chosen)}">{len(chosen)}</b> combinations with an IMF peak '
        f"at this distance and particle; {n_forming} forming.",
        width=220,
        name=RADIAL_MODEL_NAMES["count"],
    )
    y_label = (
        "Mdot_pa / Mdot_goal"
        if data.y_name == "Mdot_ratio"
        else "formation time M_solids/Mdot_pa [Myr] (no goal rule)"
    )
    what = "radius" if data.particle_dim == "r_p_cm" else "St_L"
    lo, hi = data.rate_band
    # fixed axes over every selection (so that selections compare at a glance; a log axis of
    # Bokeh's data range warns on an empty selection)
    y_all = list(pts["y"]) + ([lo, hi] if data.y_name == "Mdot_ratio" else [])
    p = plotting.figure(
        x_range=bk.Range1d(*_log_span(pts["D_peak_km"])),
        y_range=bk.Range1d(*_log_span(y_all)),
        width=780,
        height=460,
        x_axis_type="log",
        y_axis_type="log",
        x_axis_label="D_peak [km] (IMF peak diameter)",
        y_axis_label=y_label,
        title=f"Radial sweep at one distance and {what} (colour F_rho; filled: forming, "
        f"a trusted peak with a rate in {lo:g}..{hi:g})",
        tools="pan,wheel_zoom,box_zoom,reset,save",
        name="explore-radial-figure",
    )
    if data.y_name == "Mdot_ratio":
        box = bk.BoxAnnotation(
            bottom=lo, top=hi, fill_color="#888888", fill_alpha=0.12, level="underlay"
        )
        p.add_layout(box)
    r = p.scatter(
        "D_peak_km",
        "y",
        source=shown,
        size=9,
        line_color="line_color",
        fill_color="fill_color",
        line_width=1.5,
    )
    tooltips = [
        ("a [AU]", "@a_au"),
        ("particle", "@particle"),
        ("alpha", "@alpha"),
        ("F_rho", "@F_rho"),
        ("A/A_o", "@A_ratio"),
        ("F_beta", "@F_beta"),
        ("threshold", "@threshold"),
        ("D_peak [km]", "@D_peak_km"),
        ("Mdot_pa/Mdot_goal", "@Mdot_ratio"),
        ("formation time [Myr]", "@formation_time_Myr"),
        ("forming", "@forming"),
    ]
    p.add_tools(bk.HoverTool(renderers=[r], tooltips=tooltips))
    # legend: glyphs without data (one NaN point each) show the encodings
    empty = bk.ColumnDataSource({"x": [np.nan], "y": [np.nan]})
    items = []
    for f, colour in sorted(f_rho_colours(data.F_rho).items()):
        g = p.scatter("x", "y", source=empty, size=9, line_color=colour, fill_color=colour)
        items.append(bk.LegendItem(label=f"F_rho = {f:g}", renderers=[g]))
    for label, fill in (("forming", "#444444"), ("not forming", "#ffffff")):
        g = p.scatter("x", "y", source=empty, size=9, line_color="#444444", fill_color=fill)
        items.append(bk.LegendItem(label=label, renderers=[g]))
    p.add_layout(bk.Legend(items=items, label_text_font_size="8pt"), "right")
    callback = bk.CustomJS(
        args=dict(
            combos=combos, points=shown, distance=distance, particle=particle,
            threshold=threshold, count=count,
        ),
        code=RADIAL_FILTER_JS,
    )  # fmt: skip
    for widget in (distance, particle, threshold):
        widget.js_on_change("value", callback)
    heading = bk.Div(
        text="<h3 style='margin:0.5em 0 0'>Radial sweep: choose a distance and a particle</h3>",
        width=1120,
    )
    controls = layouts.column(distance, particle, threshold, count, width=320)
    return layouts.column(heading, layouts.row(controls, p))
