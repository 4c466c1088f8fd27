"""``cascade explore``: one interactive, self-contained HTML page per run (Bokeh).

Every combination that forms planetesimals is one point of ``D_peak`` [km] (horizontal, log)
against ``Mdot_pa / Mdot_goal`` (vertical, log), with the conventions of ``cascade plot peaks``:
colour ``F_rho``, marker ``A/A_o``, fill ``F_beta`` (the largest filled, the smallest faded to
white), size by particle radius, the plausible band shaded. Peaks taken above the mass-loading
limit (``over_mass_limit``, docs/variables.md#over-mass-limit) are drawn apart (faint, dotted
outline) and can be hidden. Check boxes filter the points by every swept parameter and the
threshold variant; a slider moves the plausible band. Hovering shows a point's parameters and
peak; selecting it draws its IMF (``I_P`` against ``D`` over levels, HC20 Fig. 2b) and the joint
PDF of its ``St_L`` at its peak level with its three thresholds (HC20 Fig. 2a).

The page is one file: Bokeh's scripts and styles are inlined (``bokeh.resources.INLINE``) and
the data are embedded as binary arrays, so it opens from disk with no server and no network.
What the page holds, per forming combination: its peak and parameters, its IMF over the levels
where ``I_P > 0``, and the thresholds at its peak level; per distinct ``(St_L, N_peak)``: the
probability plane block-summed to at most :data:`PLANE_BINS` bins per axis and stored as the
log10 density per decade squared in :data:`PLANE_DECADES` decades below its maximum, quantised
to one byte (steps of ``PLANE_DECADES / 254`` decades).

Model names a browser test (or a user's console) can query through
``Bokeh.documents[0].get_model_by_name(NAME)``: :data:`MODEL_NAMES`.
"""

from __future__ import annotations

import html
import importlib
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.model import nebula, thresholds
from pipeline.model.constants import KM
from pipeline.model.multipliers import scale_ratio
from pipeline.store.reader import SELECTOR_DIMS, RunReader

log = logging.getLogger(__name__)

#: Rates ``Mdot_pa / Mdot_goal`` the paper calls plausible, shaded; the same band as
#: ``pipeline.figures.peaks.PLAUSIBLE_BAND`` (a test keeps them equal; not imported from there,
#: which would import matplotlib for nothing: this page draws with Bokeh).
PLAUSIBLE_BAND = (1e-2, 1e2)
#: At most this many bins per axis of each embedded probability plane.
PLANE_BINS = 100
#: Decades below each plane's maximum density that are kept (the rest is transparent).
PLANE_DECADES = 12.0
#: Largest quantised value of a plane bin (0 marks "below the floor").
_Q_MAX = 255

#: Bokeh model names, so tests and users can find the page's state.
MODEL_NAMES = {
    "combinations": "explore-combinations",  # every forming combination (not drawn)
    "points": "explore-points",  # the points shown after filtering
    "levels": "explore-levels",  # per-level IMF values of every forming combination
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
MARKERS = ("circle", "square", "triangle", "diamond", "inverted_triangle", "hex", "star")
VIRIDIS_STOPS = ("#440154", "#3b528b", "#21918c", "#5ec962", "#fde725")


@dataclass
class ExplorerData:
    """What the page embeds, as plain arrays (one row per forming combination in ``points``)."""

    points: dict[str, Any]
    levels: dict[str, np.ndarray]
    planes: dict[str, Any]
    axes: dict[str, tuple]
    provenance: dict[str, Any]
    phi_limit: float
    has_errors: bool
    plane_bins: tuple[int, int]
    extent: dict[str, float] = field(default_factory=dict)


def default_explorer_path(reader: RunReader) -> Path:
    """``DIR/<name>-explore.html`` beside the run's ``DIR/<name>.zarr`` store."""
    return reader.store.with_name(f"{reader.store.stem}-explore.html")


def explorer_link_html(reader: RunReader) -> str:
    """A paragraph linking the explorer beside the store, or ``""`` when it does not exist."""
    path = default_explorer_path(reader)
    if not path.exists():
        return ""
    name = html.escape(path.name, quote=True)
    return (
        f'<p>Interactive explorer (every combination, its IMF and thresholds): <a href="{name}">'
        f"{name}</a>, beside the store; rewrite it with <code>cascade explore RUN</code>.</p>"
    )


# ------------------------------------------------------------------ data


def _hex(rgb: np.ndarray) -> str:
    r, g, b = (round(255 * float(np.clip(v, 0.0, 1.0))) for v in rgb)
    return f"#{r:02x}{g:02x}{b:02x}"


def fmt(value: float) -> str:
    """A compact number for labels, as the figures write them: ``0.0001`` -> ``1e-04``."""
    return f"{value:g}"


def _palette(n: int) -> list[np.ndarray]:
    """``n`` colours along viridis (0 .. 0.9 of the map, like ``cascade plot peaks``), as RGB in
    [0, 1]; Bokeh's Viridis256 is the same 256-colour table as matplotlib's viridis."""
    from bokeh.palettes import Viridis256

    out = []
    for i in range(n):
        code = Viridis256[min(int(0.9 * i / max(n - 1, 1) * 256), 255)]
        out.append(np.array([int(code[k : k + 2], 16) / 255.0 for k in (1, 3, 5)]))
    return out


def _divisor_factor(n: int, max_bins: int) -> int:
    """The smallest block size that divides ``n`` and leaves at most ``max_bins`` blocks."""
    for f in range(max(1, -(-n // max_bins)), n + 1):
        if n % f == 0:
            return f
    return n


def _se_text(value: float, se: float | None, digits: int = 4) -> str:
    if not np.isfinite(value):
        return "–"
    text = f"{value:.{digits}g}"
    if se is not None:
        text += f" ± {se:.2g}" if np.isfinite(se) else " ± unknown"
    return text


def _plane_bytes(reader: RunReader, St_L: float, N: int, factor: int) -> tuple[np.ndarray, float]:
    """The ``(St_L, N)`` plane block-summed by ``factor``, as quantised log10 density per
    decade squared (uint8, rows log10 C, columns log10 S), and its maximum log10 density."""
    plane = reader.probability_plane(St_L, N).transpose("log10_C", "log10_S")
    P = np.asarray(plane.values, dtype=np.float64)
    nc, ns = P.shape
    P = P.reshape(nc // factor, factor, ns // factor, factor).sum(axis=(1, 3))
    width = (reader.grid.log10_max - reader.grid.log10_min) / reader.grid.bins * factor
    with np.errstate(divide="ignore", invalid="ignore"):
        density = np.log10(P / width**2)
    finite = np.isfinite(density)
    if not finite.any():
        return np.zeros(P.shape, dtype=np.uint8), float("nan")
    top = float(density[finite].max())
    floor = top - PLANE_DECADES
    q = np.zeros(P.shape, dtype=np.uint8)
    keep = finite & (density >= floor)
    scaled = 1.0 + np.round((density[keep] - floor) / PLANE_DECADES * (_Q_MAX - 1))
    q[keep] = np.clip(scaled, 1, _Q_MAX).astype(np.uint8)
    return q, top


def explorer_data(reader: RunReader) -> ExplorerData:
    """Everything the page embeds, read from a complete run (only the planes it needs)."""
    reader.require_complete()
    t0 = time.perf_counter()
    axes = reader.axes
    peaks = reader.peaks().transpose(*SELECTOR_DIMS)
    shape = tuple(len(axes[d]) for d in SELECTOR_DIMS)
    index = np.meshgrid(*[np.arange(n) for n in shape], indexing="ij")
    forms = np.asarray(peaks["forms"].values, dtype=bool).reshape(-1)
    D_peak = np.asarray(peaks["D_peak_km"].values, dtype=np.float64).reshape(-1)
    ratio = np.asarray(peaks["Mdot_ratio"].values, dtype=np.float64).reshape(-1)
    # the points that can be drawn on log axes: the same rule as `cascade plot peaks`
    keep = forms & np.isfinite(D_peak) & np.isfinite(ratio) & (ratio > 0)
    rows = np.flatnonzero(keep)

    def flat(name: str, dtype: Any = np.float64) -> np.ndarray:
        return np.asarray(peaks[name].values, dtype=dtype).reshape(-1)[rows]

    idx = {d: index[k].reshape(-1)[rows] for k, d in enumerate(SELECTOR_DIMS)}
    value = {
        d: np.asarray(axes[d], dtype=object if d == "threshold" else np.float64)[idx[d]]
        for d in SELECTOR_DIMS
    }
    N_peak = flat("N_peak").astype(np.int64)
    over = flat("over_mass_limit", bool)
    r_p = flat("r_p_cm")
    M_peak = flat("M_peak_g")
    results = reader.results()
    has_errors = "D_peak_km_stderr" in results and "Mdot_ratio_stderr" in results
    if has_errors:
        errs = results[["D_peak_km_stderr", "Mdot_ratio_stderr", "n_region_samples"]].load()
        errs = errs.transpose(*SELECTOR_DIMS)
        D_se = np.asarray(errs["D_peak_km_stderr"].values, dtype=np.float64).reshape(-1)[rows]
        M_se = np.asarray(errs["Mdot_ratio_stderr"].values, dtype=np.float64).reshape(-1)[rows]
        n_region = np.asarray(errs["n_region_samples"].values).reshape(-1)[rows]
    a_cm = reader.region.a_cm
    clump_km = nebula.largest_eddy_scale(a_cm, value["alpha"]) * scale_ratio(N_peak) / KM
    factors = reader.threshold_factors
    f_1 = np.array([factors[str(t)][0] for t in value["threshold"]], dtype=np.float64)
    f_2 = np.array([factors[str(t)][1] for t in value["threshold"]], dtype=np.float64)
    params = reader.model_parameters
    # The thresholds at each point's peak level (docs/model.md#thresholds), as in the joint-PDF
    # figure: Phi_1 = (Phi_1/S) S, Phi_2, S_min, and <Phi> that maps C to Phi = C <Phi>.
    phi1_over_S = thresholds.rotation_threshold_coefficient(
        N_peak, value["F_rho"], a_cm, f_1, params=params
    )
    phi2 = thresholds.ram_pressure_threshold(
        N_peak, value["alpha"], value["F_rho"], value["F_beta"], a_cm, f_2, params=params
    )
    s_min = thresholds.minimum_enstrophy(N_peak)
    mean_phi = nebula.mean_mass_loading(value["St_L"], value["alpha"], value["A_ratio"])

    # encodings of `cascade plot peaks`
    colours = _palette(len(axes["F_rho"]))
    n_beta = len(axes["F_beta"])
    order_beta = np.argsort(np.argsort(np.asarray(axes["F_beta"], dtype=np.float64)))
    fade = (1.0 - order_beta / max(n_beta - 1, 1)) if n_beta > 1 else np.zeros(1)
    order_A = np.argsort(np.argsort(np.asarray(axes["A_ratio"], dtype=np.float64)))
    order_F = np.argsort(np.argsort(np.asarray(axes["F_rho"], dtype=np.float64)))
    line_colour = [_hex(colours[order_F[i]]) for i in idx["F_rho"]]
    fill_colour = [
        _hex(colours[order_F[i]] + (1.0 - colours[order_F[i]]) * 0.85 * fade[j])
        for i, j in zip(idx["F_rho"], idx["F_beta"], strict=True)
    ]
    marker = [MARKERS[order_A[i] % len(MARKERS)] for i in idx["A_ratio"]]
    if r_p.size:
        lo, hi = np.log10(r_p.min()), np.log10(r_p.max())
        size = 8.0 + 14.0 * (np.log10(r_p) - lo) / max(hi - lo, 1e-12)
    else:
        size = np.zeros(0)

    # per-level IMF of the forming combinations: the levels an IMF figure draws
    lev_vars = ["I_P", "D_km", "Phibar"] + (["I_P_stderr"] if has_errors else [])
    lev = results[lev_vars].load().transpose(*SELECTOR_DIMS, "N")
    N_axis = np.asarray(lev["N"].values, dtype=np.int64)
    nN = N_axis.size
    I_P = np.asarray(lev["I_P"].values, dtype=np.float64).reshape(-1, nN)[rows]
    D_km = np.asarray(lev["D_km"].values, dtype=np.float64).reshape(-1, nN)[rows]
    Phibar = np.asarray(lev["Phibar"].values, dtype=np.float64).reshape(-1, nN)[rows]
    drawn = np.isfinite(D_km) & np.isfinite(I_P) & (I_P > 0)
    counts = drawn.sum(axis=1)
    starts = np.concatenate(([0], np.cumsum(counts)[:-1])) if counts.size else counts
    _, which_level = np.nonzero(drawn)  # row-major: combination by combination
    levels = {
        "N": N_axis[which_level].astype(np.int32),
        "D_km": D_km[drawn].astype(np.float32),
        "I_P": I_P[drawn].astype(np.float32),
        "Phibar": Phibar[drawn].astype(np.float32),
    }
    if has_errors:
        se = np.asarray(lev["I_P_stderr"].values, dtype=np.float64).reshape(-1, nN)[rows]
        levels["I_P_stderr"] = se[drawn].astype(np.float32)

    # the probability planes at every distinct (St_L, N_peak)
    factor = _divisor_factor(reader.grid.bins, PLANE_BINS)
    pairs = sorted({(float(s), int(n)) for s, n in zip(value["St_L"], N_peak, strict=True)})
    plane_of = {p: k for k, p in enumerate(pairs)}
    q_list, tops = [], []
    for St_L, N in pairs:
        q, top = _plane_bytes(reader, St_L, N, factor)
        q_list.append(q)
        tops.append(top)
    planes = {
        "q": q_list,
        "top": np.asarray(tops, dtype=np.float64),
        "St_L": np.asarray([p[0] for p in pairs], dtype=np.float64),
        "N": np.asarray([p[1] for p in pairs], dtype=np.int32),
    }
    plane_index = np.asarray(
        [plane_of[(float(s), int(n))] for s, n in zip(value["St_L"], N_peak, strict=True)],
        dtype=np.int32,
    )
    nb = reader.grid.bins // factor

    band_lo, band_hi = PLAUSIBLE_BAND
    points: dict[str, Any] = {
        "combo": np.arange(rows.size, dtype=np.int32),
        "D_peak_km": D_peak[rows],
        "Mdot_ratio": ratio[rows],
        "r_p_cm": r_p,
        "N_peak": N_peak.astype(np.int32),
        "I_P_peak": flat("I_P_peak"),
        "Phibar_peak": flat("Phibar_peak"),
        "M_peak_g": M_peak,
        "clump_km": clump_km,
        "over": ["yes" if o else "no" for o in over],
        "marker": marker,
        "line_color": line_colour,
        "fill_color": fill_colour,
        "size": size,
        "imf_start": starts.astype(np.int32),
        "imf_count": counts.astype(np.int32),
        "plane": plane_index,
        "log10_mean_phi": np.log10(mean_phi),
        "log10_phi1_over_S": np.log10(phi1_over_S),
        "log10_phi2": np.log10(phi2),
        "log10_s_min": np.log10(s_min),
        "threshold": [str(t) for t in value["threshold"]],
    }
    for d in SELECTOR_DIMS:
        points[f"i_{d}"] = idx[d].astype(np.int32)
        if d != "threshold":
            points[d] = value[d]
            points[f"{d}_text"] = [fmt(float(v)) for v in value[d]]
    points["r_p_text"] = [f"{v:.3g} cm" for v in r_p]
    D_ses = D_se if has_errors else [None] * rows.size
    M_ses = M_se if has_errors else [None] * rows.size
    points["D_text"] = [
        _se_text(v, s) + " km" for v, s in zip(points["D_peak_km"], D_ses, strict=True)
    ]
    points["M_text"] = [_se_text(v, s) for v, s in zip(points["Mdot_ratio"], M_ses, strict=True)]
    points["D_stderr"] = np.asarray(D_se if has_errors else np.full(rows.size, np.nan))
    points["M_stderr"] = np.asarray(M_se if has_errors else np.full(rows.size, np.nan))
    points["clump_text"] = [
        f"l_N = {c:.3g} km, M = {m:.3g} g" for c, m in zip(clump_km, M_peak, strict=True)
    ]
    flags = []
    for k in range(rows.size):
        words = ["peak above the mass-loading limit" if over[k] else "peak within the limit"]
        r = points["Mdot_ratio"][k]
        inside = band_lo <= r <= band_hi
        words.append(f"rate {'inside' if inside else 'outside'} {fmt(band_lo)}..{fmt(band_hi)}")
        if has_errors:
            words.append(f"{int(n_region[k])} samples in the region")
        flags.append("; ".join(words))
    points["flags"] = flags
    points["label"] = [
        f"St_L={fmt(s)} alpha={fmt(a)} F_rho={fmt(f)} A/A_o={fmt(r)} F_beta={fmt(b)} {t}"
        for s, a, f, r, b, t in zip(
            value["St_L"],
            value["alpha"],
            value["F_rho"],
            value["A_ratio"],
            value["F_beta"],
            value["threshold"],
            strict=True,
        )
    ]
    log.info(
        "explorer data: %d forming combinations, %d levels, %d planes of %d^2 in %.2f s",
        rows.size,
        levels["N"].size,
        len(pairs),
        nb,
        time.perf_counter() - t0,
    )
    g = reader.grid
    return ExplorerData(
        points=points,
        levels=levels,
        planes=planes,
        axes=axes,
        provenance=reader.provenance(),
        phi_limit=float(reader.phi_limit),
        has_errors=has_errors,
        plane_bins=(nb, nb),
        extent={"lo": float(g.log10_min), "hi": float(g.log10_max)},
    )


# ------------------------------------------------------------------ page

# The CustomJS callbacks below are small: filtering copies the kept rows of the combinations
# table into the points' source; selecting a point slices its IMF levels and its plane out of
# the embedded arrays.
_FILTER_JS = """
const d = combos.data;
const n = d.combo.length;
const lo = Math.pow(10, band.value[0]);
const hi = Math.pow(10, band.value[1]);
box.bottom = lo;
box.top = hi;
const show_over = options.active.includes(0);
const only_band = options.active.includes(1);
const keep = [];
let in_band = 0, n_over = 0;
for (let i = 0; i < n; i++) {
  let ok = true;
  for (const [dim, group] of Object.entries(groups)) {
    if (!group.active.includes(d['i_' + dim][i])) { ok = false; break; }
  }
  if (ok && !show_over && d.over[i] === 'yes') ok = false;
  const inside = d.Mdot_ratio[i] >= lo && d.Mdot_ratio[i] <= hi;
  if (ok && only_band && !inside) ok = false;
  if (ok) {
    keep.push(i);
    if (inside) in_band++;
    if (d.over[i] === 'yes') n_over++;
  }
}
const out = {};
for (const key of Object.keys(d)) {
  const col = d[key];
  out[key] = keep.map((i) => col[i]);
}
points.selected.indices = [];
points.data = out;
count.text = '<b data-shown="' + keep.length + '">' + keep.length + '</b> of ' + n +
  ' forming combinations shown; ' + in_band + ' with a rate inside ' +
  lo.toPrecision(3) + '..' + hi.toPrecision(3) + '; ' + n_over +
  ' above the mass-loading limit.';
"""

_SELECT_JS = """
const idx = points.selected.indices;
const empty = {D: [], I: [], N: [], Phibar: [], lower: [], upper: []};
if (idx.length === 0) {
  imf.data = empty; within.data = {D: [], I: []}; above.data = {D: [], I: []};
  peak.data = {D: [], I: []}; whisker.data = {D: [], lower: [], upper: []};
  image.data = {image: [], x: [], y: [], dw: [], dh: []};
  phi1.data = {x: [], y: []}; region.data = {x: [], y: []};
  s_min.visible = false; phi2.visible = false;
  selected.text = 'Select a point (click it) to see its IMF and thresholds.';
  return;
}
if (idx.length > 1) {  // a click on overlapping points: keep the first (this runs again)
  points.selected.indices = [idx[0]];
  return;
}
const c = points.data.combo[idx[0]];
const a = combos.data;
const L = levels.data;
const start = a.imf_start[c], count = a.imf_count[c];
const D = [], I = [], N = [], Ph = [], lower = [], upper = [];
const wD = [], wI = [], oD = [], oI = [];
for (let j = start; j < start + count; j++) {
  D.push(L.D_km[j]); I.push(L.I_P[j]); N.push(L.N[j]); Ph.push(L.Phibar[j]);
  if (L.Phibar[j] <= phi_limit) { wD.push(L.D_km[j]); wI.push(L.I_P[j]); }
  else { oD.push(L.D_km[j]); oI.push(L.I_P[j]); }
  if (L.I_P_stderr !== undefined) {
    const se = L.I_P_stderr[j];
    lower.push(Math.max(L.I_P[j] - se, L.I_P[j] * 1e-3));
    upper.push(L.I_P[j] + se);
  }
}
imf.data = {D: D, I: I, N: N, Phibar: Ph};
if (D.length) {
  const lg = (v) => Math.log10(v);
  const dl = Math.min(...D.map(lg)), dh = Math.max(...D.map(lg));
  const il = Math.min(...(lower.length ? lower : I).map(lg));
  const ih = Math.max(...(upper.length ? upper : I).map(lg));
  ix.start = Math.pow(10, dl - 0.2); ix.end = Math.pow(10, dh + 0.2);
  iy.start = Math.pow(10, il - 0.3); iy.end = Math.pow(10, ih + 0.3);
}
within.data = {D: wD, I: wI};
above.data = {D: oD, I: oI};
whisker.data = lower.length ? {D: D, lower: lower, upper: upper} : {D: [], lower: [], upper: []};
peak.data = {D: [a.D_peak_km[c]], I: [a.I_P_peak[c]]};
// the plane of (St_L, N_peak): quantised log10 density per decade^2
const k = a.plane[c];
const q = planes.data.q[k];
const [nc, ns] = q.shape;
const top = planes.data.top[k];
const step = decades / 254.0;
const floor = top - decades;
const values = new Float32Array(nc * ns);
let r0 = nc, r1 = -1, c0 = ns, c1 = -1;
for (let i = 0; i < nc; i++) {
  for (let j = 0; j < ns; j++) {
    const v = q[i * ns + j];
    if (v === 0) { values[i * ns + j] = NaN; continue; }
    values[i * ns + j] = floor + (v - 1) * step;
    if (i < r0) r0 = i; if (i > r1) r1 = i; if (j < c0) c0 = j; if (j > c1) c1 = j;
  }
}
const img = Bokeh.require('core/util/ndarray').ndarray(values, {dtype: 'float32', shape: [nc, ns]});
const m = a.log10_mean_phi[c];
const width = (grid_hi - grid_lo) / ns;
image.data = {image: [img], x: [grid_lo], y: [grid_lo + m], dw: [grid_hi - grid_lo],
              dh: [grid_hi - grid_lo]};
mapper.low = floor; mapper.high = top;
const ls = a.log10_s_min[c], lp2 = a.log10_phi2[c], lc1 = a.log10_phi1_over_S[c];
let x0 = grid_lo, x1 = grid_hi, y0 = grid_lo + m, y1 = grid_hi + m;
if (r1 >= 0) {
  x0 = grid_lo + c0 * width; x1 = grid_lo + (c1 + 1) * width;
  y0 = grid_lo + m + r0 * width; y1 = grid_lo + m + (r1 + 1) * width;
}
// widen the view to the thresholds near the probability (within 4 decades)
const near = (v, lo, hi) => v >= lo - 4 && v <= hi + 4;
if (near(ls, x0, x1)) { x0 = Math.min(x0, ls); x1 = Math.max(x1, ls); }
if (near(lp2, y0, y1)) { y0 = Math.min(y0, lp2); y1 = Math.max(y1, lp2); }
// and leave room above Phi_2 and right of S_min, where the forming region lies
x1 = Math.max(x1, ls + 1.5); y1 = Math.max(y1, lp2 + 1.5);
x0 -= 0.5; x1 += 0.5; y0 -= 0.5; y1 += 0.5;
jx.start = x0; jx.end = x1; jy.start = y0; jy.end = y1;
phi1.data = {x: [x0, x1], y: [lc1 + x0, lc1 + x1]};
s_min.location = ls; s_min.visible = true;
phi2.location = lp2; phi2.visible = true;
// forming region: S >= S_min and Phi >= max(Phi_1(S), Phi_2), in log10 units
const xs = [ls], ys = [Math.max(lc1 + ls, lp2)];
const knee = lp2 - lc1;
if (knee > ls && knee < x1) { xs.push(knee); ys.push(lp2); }
xs.push(x1); ys.push(Math.max(lc1 + x1, lp2));
xs.push(x1); ys.push(Math.max(y1, ys[ys.length - 1])); xs.push(ls); ys.push(Math.max(y1, ys[0]));
region.data = ls < x1 ? {x: xs, y: ys} : {x: [], y: []};
selected.text = '<b data-combo="' + c + '">' + a.label[c] + '</b>: D_peak ' + a.D_text[c] +
  ', Mdot_pa/Mdot_goal ' + a.M_text[c] + ', peak level N = ' + a.N_peak[c] + ' (' +
  a.clump_text[c] + '); ' + a.flags[c] + '. IMF: ' + count + ' levels with I_P > 0.';
"""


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
        "(largest filled, smallest nearly white), size particle radius; faint dotted points "
        "are peaks above the mass-loading limit (extrapolations). Hover a point for its "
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
    band_lo, band_hi = PLAUSIBLE_BAND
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
        title="IMF peak of every forming combination",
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
    colours = _palette(len(axes["F_rho"]))
    # one NaN point each: nothing is drawn in the plot, but the legend shows the glyph
    empty = ColumnDataSource({"x": [np.nan], "y": [np.nan]})
    for i, f in enumerate(sorted(axes["F_rho"])):
        r = p.scatter("x", "y", source=empty, marker="circle", size=9, color=_hex(colours[i]))
        legend_items.append(LegendItem(label=f"F_rho = {fmt(f)}", renderers=[r]))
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
            fill_color=_hex(grey + (1.0 - grey) * 0.85 * t),
        )  # fmt: skip
        legend_items.append(LegendItem(label=f"F_beta = {fmt(b)}", renderers=[r]))
    r = p.scatter(
        "x", "y", source=empty, marker="circle", size=9, line_color="#444444",
        line_dash="dotted", fill_alpha=0.2,
    )  # fmt: skip
    legend_items.append(LegendItem(label="above the mass-loading limit", renderers=[r]))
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
        code=_SELECT_JS,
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
        code=_FILTER_JS,
    )  # fmt: skip
    for g in groups.values():
        g.js_on_change("active", filter_cb)
    band.js_on_change("value", filter_cb)
    options.js_on_change("active", filter_cb)
    n = len(pts["combo"])
    n_over = sum(1 for o in pts["over"] if o == "yes")
    in_band = int(np.sum((pts["Mdot_ratio"] >= band_lo) & (pts["Mdot_ratio"] <= band_hi)))
    count.text = (
        f'<b data-shown="{n}">{n}</b> of {n} forming combinations shown; {in_band} with a rate '
        f"inside {band_lo:.3g}..{band_hi:.3g}; {n_over} above the mass-loading limit."
    )
    controls = column(count, band, options, *widgets, width=320)
    header = Div(text=_provenance_html(data), width=1120)
    return column(header, row(controls, p), selected, row(q, j))


def render_explorer(reader: RunReader) -> str:
    """The explorer page of a complete run as one HTML document (a string)."""
    from bokeh.embed import file_html
    from bokeh.resources import INLINE

    data = explorer_data(reader)
    t0 = time.perf_counter()
    text = file_html(build_layout(data), INLINE, title=f"cascade explore {reader.name}")
    log.info(
        "explorer page rendered in %.2f s (%.1f MB)", time.perf_counter() - t0, len(text) / 1e6
    )
    return text


def write_explorer(reader: RunReader, path: str | os.PathLike) -> Path:
    """Render the explorer and write it to ``path`` atomically; returns the path."""
    text = render_explorer(reader)
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


__all__ = [
    "MODEL_NAMES",
    "ExplorerData",
    "build_layout",
    "default_explorer_path",
    "explorer_data",
    "explorer_link_html",
    "render_explorer",
    "write_explorer",
]
