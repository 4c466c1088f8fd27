"""What ``cascade explore`` embeds (docs/explore.md), read from a complete run as plain arrays.

One row of :attr:`ExplorerData.points` per combination with an IMF peak: its peak (for a
combination whose every forming level is over the mass-loading limit, the *unrestricted* peak of
``pipeline.store.reader.UNRESTRICTED_VARIABLES``, flagged ``over``), its parameters and the
encodings of ``cascade plot peaks``; its IMF over the levels where ``I_P > 0``; the thresholds at
its peak level. Per distinct ``(St_L, N_peak)``: the probability plane block-summed to at most
:data:`PLANE_BINS` bins per axis and stored as the log10 density per decade squared in
:data:`PLANE_DECADES` decades below its maximum, quantised to one byte (steps of
``PLANE_DECADES / 254`` decades).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import xarray as xr

from pipeline.figures.encoding import PX_PER_PT, f_rho_colours, hex_rgb, st_l_sizes
from pipeline.figures.explore_radial import RadialExplorerData, radial_explorer_data
from pipeline.model import nebula, thresholds
from pipeline.model.constants import KM
from pipeline.model.multipliers import scale_ratio
from pipeline.store.reader import SELECTOR_DIMS, RunReader
from pipeline.store.vocabulary import ST_L_DIM

log = logging.getLogger(__name__)

#: ``pipeline.figures.peaks.PLAUSIBLE_BAND``, the default rate band (a test keeps them equal; not
#: imported from there, which would import matplotlib for nothing: this page draws with Bokeh).
#: A page shows its run's own band, :attr:`ExplorerData.rate_band`.
PLAUSIBLE_BAND = (1e-2, 1e2)
#: At most this many bins per axis of each embedded probability plane.
PLANE_BINS = 100
#: Decades below each plane's maximum density that are kept (the rest is transparent).
PLANE_DECADES = 12.0
#: Largest quantised value of a plane bin (0 marks "below the floor").
_Q_MAX = 255

MARKERS = ("circle", "square", "triangle", "diamond", "inverted_triangle", "hex", "star")


@dataclass
class ExplorerData:
    """What the page embeds, as plain arrays (one row per combination with an IMF peak, trusted
    or unrestricted, in ``points``)."""

    points: dict[str, Any]
    levels: dict[str, np.ndarray]
    planes: dict[str, Any]
    axes: dict[str, tuple[Any, ...]]
    provenance: dict[str, Any]
    phi_limit: float
    has_errors: bool
    plane_bins: tuple[int, int]
    extent: dict[str, float] = field(default_factory=dict)
    #: the run's plausible band of ``Mdot_pa / Mdot_goal`` (``[model]`` rate_band_min/max):
    #: a trusted peak inside it is forming (docs/thresholds.md#forming)
    rate_band: tuple[float, float] = PLAUSIBLE_BAND
    #: a radial run's panel (distance and particle selectors, docs/regions.md#radial); None for
    #: a one-region run, whose page is then unchanged
    radial: RadialExplorerData | None = None


def hex_colour(rgb: np.ndarray) -> str:
    """An RGB triple in [0, 1] as ``#rrggbb``."""
    r, g, b = (round(255 * float(np.clip(v, 0.0, 1.0))) for v in rgb)
    return f"#{r:02x}{g:02x}{b:02x}"


def fmt(value: float) -> str:
    """A compact number for labels, as the figures write them: ``0.0001`` -> ``1e-04``."""
    return f"{value:g}"


def palette(F_rho: Sequence[float]) -> list[np.ndarray]:
    """The colour of each of the run's ``F_rho`` values, in ascending order, as RGB in [0, 1]:
    :func:`pipeline.figures.encoding.f_rho_colours`, the colours ``cascade plot peaks`` and
    the report draw."""
    colours = f_rho_colours(F_rho)
    return [np.array(hex_rgb(colours[f])) for f in sorted(colours)]


def marker_sizes_px(St_L: Sequence[float]) -> dict[float, float]:
    """The marker size [screen px] of each ``St_L``: :func:`pipeline.figures.encoding.st_l_sizes`
    (the figures' sizes in points) at 96 px per inch."""
    return {s: size * PX_PER_PT for s, size in st_l_sizes(St_L).items()}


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


#: The stored peak variables of evaluation version 1, which there hold the unrestricted peak of a
#: combination flagged ``over_mass_limit`` (that version kept the global peak and flagged it).
_VERSION_1_PEAK = {
    "D_peak_unrestricted_km": "D_peak_km",
    "Mdot_ratio_unrestricted": "Mdot_ratio",
    "N_peak_unrestricted": "N_peak",
    "Phibar_peak_unrestricted": "Phibar_peak",
}


def _peak_values(peaks: xr.Dataset, results: xr.Dataset, over: np.ndarray) -> dict[str, np.ndarray]:
    """Flat arrays (in ``SELECTOR_DIMS`` order) of the peak each point is drawn at: the trusted
    peak, or where ``over`` (every forming level over the mass-loading limit, so no trusted peak)
    the unrestricted one (docs/thresholds.md#peak-rule). ``I_P_peak`` and ``M_peak_g`` of the
    latter are NaN here (taken from the levels later); ``r_p_cm`` is the stored radius, which
    depends on the combination, not on its peak."""
    out = {
        name: np.asarray(peaks[name].values, dtype=np.float64).reshape(-1)
        for name in ("D_peak_km", "Mdot_ratio", "N_peak", "Phibar_peak", "I_P_peak", "M_peak_g")
    }
    stored_r_p = results["r_p_cm"].load().transpose(*SELECTOR_DIMS)
    out["r_p_cm"] = np.asarray(stored_r_p.values, dtype=np.float64).reshape(-1)
    if not over.any():
        return out
    # evaluation version 2 stores the unrestricted peak; version 1 kept it as the stored peak
    version_2 = all(name in peaks for name in _VERSION_1_PEAK)
    for unrestricted, peak in _VERSION_1_PEAK.items():
        stored = peaks[unrestricted] if version_2 else results[peak].load()
        values = np.asarray(stored.transpose(*SELECTOR_DIMS).values, dtype=np.float64)
        out[peak] = np.where(over, values.reshape(-1), out[peak])
    return out


def explorer_data(reader: RunReader) -> ExplorerData:
    """Everything the page embeds, read from a complete run (only the planes it needs)."""
    reader.require_complete()
    t0 = time.perf_counter()
    axes = reader.axes
    peaks = reader.peaks().transpose(*SELECTOR_DIMS)
    shape = tuple(len(axes[d]) for d in SELECTOR_DIMS)
    index = np.meshgrid(*[np.arange(n) for n in shape], indexing="ij")
    results = reader.results()
    # a trusted peak, or (over_mass_limit) only the unrestricted one: drawn apart, hideable
    over_all = np.asarray(peaks["over_mass_limit"].values, dtype=bool).reshape(-1)
    peak_of = _peak_values(peaks, results, over_all)
    forms = np.asarray(peaks["forms"].values, dtype=bool).reshape(-1)
    D_peak, ratio = peak_of["D_peak_km"], peak_of["Mdot_ratio"]
    # the points that can be drawn on log axes: the same rule as `cascade plot peaks`
    keep = (forms | over_all) & np.isfinite(D_peak) & np.isfinite(ratio) & (ratio > 0)
    rows = np.flatnonzero(keep)

    def flat(name: str, dtype: Any = np.float64) -> np.ndarray:
        return np.asarray(peak_of[name], dtype=dtype)[rows]

    idx = {d: index[k].reshape(-1)[rows] for k, d in enumerate(SELECTOR_DIMS)}
    value = {
        d: np.asarray(axes[d], dtype=object if d == "threshold" else np.float64)[idx[d]]
        for d in SELECTOR_DIMS
    }
    N_peak = flat("N_peak").astype(np.int64)
    over = over_all[rows]
    r_p = flat("r_p_cm")
    has_errors = "D_peak_km_stderr" in results and "Mdot_ratio_stderr" in results
    if has_errors:
        errs = results[["D_peak_km_stderr", "Mdot_ratio_stderr", "n_region_samples"]].load()
        errs = errs.transpose(*SELECTOR_DIMS)
        D_se = np.asarray(errs["D_peak_km_stderr"].values, dtype=np.float64).reshape(-1)[rows]
        M_se = np.asarray(errs["Mdot_ratio_stderr"].values, dtype=np.float64).reshape(-1)[rows]
        n_region = np.asarray(errs["n_region_samples"].values).reshape(-1)[rows]
    a_cm, law = reader.region.a_cm, reader.region.law
    clump_km = nebula.largest_eddy_scale(a_cm, value["alpha"], law=law) * scale_ratio(N_peak) / KM
    factors = reader.threshold_factors
    f_1 = np.array([factors[str(t)][0] for t in value["threshold"]], dtype=np.float64)
    f_2 = np.array([factors[str(t)][1] for t in value["threshold"]], dtype=np.float64)
    params = reader.model_parameters
    # The thresholds at each point's peak level (docs/model.md#thresholds), as in the joint-PDF
    # figure: Phi_1 = (Phi_1/S) S, Phi_2, S_min, and <Phi> that maps C to Phi = C <Phi>.
    phi1_over_S = thresholds.rotation_threshold_coefficient(
        N_peak, value["F_rho"], a_cm, f_1, params=params, law=law
    )
    phi2 = thresholds.ram_pressure_threshold(
        N_peak, value["alpha"], value["F_rho"], value["F_beta"], a_cm, f_2, params=params, law=law
    )
    s_min = thresholds.minimum_enstrophy(N_peak)
    mean_phi = nebula.mean_mass_loading(value[ST_L_DIM], value["alpha"], value["A_ratio"])

    # encodings of `cascade plot peaks`
    colours = palette(axes["F_rho"])
    n_beta = len(axes["F_beta"])
    order_beta = np.argsort(np.argsort(np.asarray(axes["F_beta"], dtype=np.float64)))
    fade = (1.0 - order_beta / max(n_beta - 1, 1)) if n_beta > 1 else np.zeros(1)
    order_A = np.argsort(np.argsort(np.asarray(axes["A_ratio"], dtype=np.float64)))
    order_F = np.argsort(np.argsort(np.asarray(axes["F_rho"], dtype=np.float64)))
    line_colour = [hex_colour(colours[order_F[i]]) for i in idx["F_rho"]]
    fill_colour = [
        hex_colour(colours[order_F[i]] + (1.0 - colours[order_F[i]]) * 0.85 * fade[j])
        for i, j in zip(idx["F_rho"], idx["F_beta"], strict=True)
    ]
    marker = [MARKERS[order_A[i] % len(MARKERS)] for i in idx["A_ratio"]]
    # size is St_L, as in `cascade plot peaks` (pipeline.figures.encoding)
    sizes = marker_sizes_px(axes[ST_L_DIM])
    size = np.array([sizes[float(st)] for st in value[ST_L_DIM]], dtype=np.float64)

    # per-level IMF of the drawn combinations: the levels an IMF figure draws
    lev_vars = ["I_P", "D_km", "Phibar", "M_g"] + (["I_P_stderr"] if has_errors else [])
    lev = results[lev_vars].load().transpose(*SELECTOR_DIMS, "N")
    N_axis = np.asarray(lev["N"].values, dtype=np.int64)
    nN = N_axis.size
    I_P = np.asarray(lev["I_P"].values, dtype=np.float64).reshape(-1, nN)[rows]
    D_km = np.asarray(lev["D_km"].values, dtype=np.float64).reshape(-1, nN)[rows]
    Phibar = np.asarray(lev["Phibar"].values, dtype=np.float64).reshape(-1, nN)[rows]
    I_P_peak, M_peak = flat("I_P_peak"), flat("M_peak_g")
    if over.any():  # the unrestricted peak's probability and mass, from its level
        unrestricted = np.flatnonzero(over)
        at = np.searchsorted(N_axis, N_peak[unrestricted])
        I_P_peak[unrestricted] = I_P[unrestricted, at]
        M_g = np.asarray(lev["M_g"].values, dtype=np.float64).reshape(-1, nN)[rows]
        M_peak[unrestricted] = M_g[unrestricted, at]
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
    pairs = sorted({(float(s), int(n)) for s, n in zip(value[ST_L_DIM], N_peak, strict=True)})
    plane_of = {p: k for k, p in enumerate(pairs)}
    q_list, tops = [], []
    for St_L, N in pairs:
        q, top = _plane_bytes(reader, St_L, N, factor)
        q_list.append(q)
        tops.append(top)
    planes = {
        "q": q_list,
        "top": np.asarray(tops, dtype=np.float64),
        ST_L_DIM: np.asarray([p[0] for p in pairs], dtype=np.float64),
        "N": np.asarray([p[1] for p in pairs], dtype=np.int32),
    }
    plane_index = np.asarray(
        [plane_of[(float(s), int(n))] for s, n in zip(value[ST_L_DIM], N_peak, strict=True)],
        dtype=np.int32,
    )
    nb = reader.grid.bins // factor

    band_lo, band_hi = reader.model_parameters.rate_band
    points: dict[str, Any] = {
        "combo": np.arange(rows.size, dtype=np.int32),
        "D_peak_km": D_peak[rows],
        "Mdot_ratio": ratio[rows],
        "r_p_cm": r_p,
        "N_peak": N_peak.astype(np.int32),
        "I_P_peak": I_P_peak,
        "Phibar_peak": flat("Phibar_peak"),
        "M_peak_g": M_peak,
        "clump_km": clump_km,
        "over": ["yes" if o else "no" for o in over],
        "peak_kind": [
            "unrestricted (every forming level over the mass-loading limit)" if o else "trusted"
            for o in over
        ],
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
    # the jackknife errors are those of the trusted peak: an unrestricted one has none
    D_ses = [None if o or not has_errors else D_se[k] for k, o in enumerate(over)]
    M_ses = [None if o or not has_errors else M_se[k] for k, o in enumerate(over)]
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
        words = [
            "unrestricted peak above the mass-loading limit (no trusted peak: an extrapolation)"
            if over[k]
            else "peak within the limit"
        ]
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
            value[ST_L_DIM],
            value["alpha"],
            value["F_rho"],
            value["A_ratio"],
            value["F_beta"],
            value["threshold"],
            strict=True,
        )
    ]
    log.info(
        "explorer data: %d combinations with a peak, %d levels, %d planes of %d^2 in %.2f s",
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
        rate_band=(float(band_lo), float(band_hi)),
        radial=radial_explorer_data(reader),
    )
