"""The figure kinds by name (six after HC20's figures, and ``radial``), their selectors, and
sensible defaults (docs/model.md#figures).

:func:`make_figure` turns a kind, an optional run and the user's selectors into a figure, and
says which defaults it chose. Selectors are checked against the run's coordinates: a value that
is not there raises :class:`SelectionError` naming the option and the values that are.
``cascade plot`` and ``cascade report`` both go through here, so a report shows exactly what
``cascade plot KIND RUN`` draws.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from pipeline.analysis.default_case import (  # (re-exported: the figures' default rule)
    DEFAULT_THRESHOLD,
    UNDERSAMPLED,
    preferred_labels,
)
from pipeline.figures._common import FONT_SMALL, fmt
from pipeline.figures.concentration import concentration_figure
from pipeline.figures.diameter import (
    CONTOURS,
    clump_sizes_cm,
    curve_ranges,
    diameter_marginals,
    diameter_scale_figure,
)
from pipeline.figures.imf import imf_figure
from pipeline.figures.joint_pdf import joint_pdf_figure
from pipeline.figures.names import (
    KIND_NUMBERS,
    KINDS,
    MULTI_VALUED,
    NEEDS_RUN,
    OPTIONS,
    SELECTORS,
)
from pipeline.figures.peaks import FRAMES, PANEL_DIMS, SIZE_ENCODINGS, peak_scatter_figure
from pipeline.figures.settling import settling_figure
from pipeline.model import nebula
from pipeline.model.constants import KM, RHO_PARTICLE
from pipeline.model.grid import BinGrid
from pipeline.store.reader import (
    SELECTOR_DIMS,
    Combination,
    RunReader,
    RunReadError,
    nearest_label,
)
from pipeline.store.vocabulary import ST_L_DIM, THRESHOLD_DIM

if TYPE_CHECKING:
    pass

# One set of defaults for `cascade plot`, `cascade report` and `cascade paper`, with or without a
# run: HC20's own choices (Fig. 10: eight St_L panels, the two alpha of Table 3; Fig. 11: the
# four alpha of the sweeps at F_rho = 10, §3.5; Figs. 3-8: nominal thresholds first).
DEFAULT_ST_L = (0.16, 0.08, 0.04, 0.02, 0.01, 0.005, 0.0025, 0.0001)
DEFAULT_ALPHA_PAIR = (1e-4, 3e-3)
DEFAULT_ALPHAS = (1e-4, 3e-4, 1e-3, 3e-3)
DEFAULT_ELL_KM = (50.0, 100.0, 500.0, 1000.0)
DEFAULT_SETTLING_F_RHO = 10.0
DEFAULT_REGION = "inner"
GID_SAMPLING_WARNING = "sampling-warning"
#: The diameter figure contours at most this many levels (each is one plane read).
MAX_CONTOUR_LEVELS = 24


class SelectionError(ValueError):
    """A selector or kind the run cannot satisfy; the message is one line naming the option."""


@dataclass
class Drawn:
    """A figure and what was chosen for the selectors the user left out."""

    figure: Figure
    kind: str
    chosen: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def describe(self) -> str:
        """``--St-L 0.04 --alpha 0.001 ...`` for the chosen defaults (empty if none)."""
        return " ".join(f"{OPTIONS.get(k, k)} {_show(v)}" for k, v in self.chosen.items())


def _show(value: Any) -> str:
    if isinstance(value, (list, tuple)):
        return ",".join(_show(v) for v in value)
    if isinstance(value, float):
        return fmt(value)
    return str(value)


def kind_name(kind: str) -> str:
    """The canonical kind name for a name or number; SelectionError otherwise."""
    k = KIND_NUMBERS.get(str(kind), str(kind))
    if k not in KINDS:
        known = ", ".join(KINDS)
        raise SelectionError(f"unknown figure kind {kind!r} (known: {known})")
    return k


def _values_text(values: Sequence[Any]) -> str:
    return ", ".join(_show(v) for v in values)


def _check_applicable(kind: str, selectors: Mapping[str, Any]) -> None:
    for key, value in selectors.items():
        if value is None:
            continue
        if key not in SELECTORS[kind]:
            raise SelectionError(f"{OPTIONS.get(key, key)} does not apply to figure kind {kind!r}")
        several = isinstance(value, (list, tuple)) and len(value) != 1
        if several and key not in MULTI_VALUED.get(kind, ()):
            raise SelectionError(f"{OPTIONS[key]} takes one value for figure kind {kind!r}")


def _single(value: Any) -> Any:
    if isinstance(value, (list, tuple)):
        return value[0]
    return value


def _match(reader: RunReader, dim: str, value: Any) -> Any:
    """The run's own label for a user's value of ``dim`` (SelectionError if absent)."""
    values = reader.axes[dim]
    if dim == THRESHOLD_DIM:
        if str(value) in values:
            return str(value)
    else:
        found = nearest_label(values, float(value))
        if found is not None:
            return found
    raise SelectionError(
        f"{OPTIONS[dim]} {_show(value)}: not in run {reader.name!r} "
        f"(values: {_values_text(values)})"
    )


def _matched(reader: RunReader, selectors: Mapping[str, Any]) -> dict[str, Any]:
    return {
        d: _match(reader, d, _single(selectors[d]))
        for d in SELECTOR_DIMS
        if selectors.get(d) is not None
    }


def choose_combination(
    reader: RunReader, selectors: Mapping[str, Any]
) -> tuple[Combination, dict[str, Any], str]:
    """The combination to draw: the user's labels, completed by one shared default rule
    (:func:`pipeline.analysis.default_case.preferred_labels`, which the claims use too).

    Among the combinations with an IMF peak that match the given labels, in this order of
    preference: the :data:`DEFAULT_THRESHOLD` variant (the one ``peaks`` draws, so every figure of
    a report shows the same thresholds); for Monte-Carlo runs, at least
    :data:`MIN_REGION_SAMPLES` samples in the forming region at the peak (fewer is sampling
    noise); forming (the reader's ``forming``, docs/thresholds.md#forming);
    then the production rate closest to the goal. If none has a peak, the first evaluated one.
    Returns the combination, the labels chosen by default, and why (said on the figure's page).
    """
    given = _matched(reader, selectors)
    preferred = preferred_labels(reader, given)
    if preferred is None:
        shown = " ".join(f"{OPTIONS[d]} {_show(v)}" for d, v in given.items())
        raise SelectionError(
            f"{shown or 'this run'}: no evaluated combination matches (the rest are outside "
            "the mass budget or excluded by the spec's restrict rules)"
        )
    labels, why = preferred
    chosen = {d: labels[d] for d in SELECTOR_DIMS if d not in given}
    return reader.combination(**labels), chosen, why


def _need_run(kind: str, reader: RunReader | None) -> RunReader:
    if reader is None:
        raise SelectionError(f"figure kind {kind!r} needs a RUN (a store path or catalog name)")
    return reader


def _region(reader: RunReader | None, selectors: Mapping[str, Any]) -> nebula.Region:
    name = selectors.get("region")
    if reader is not None:
        if name is not None and name != reader.region.name:
            raise SelectionError(
                f"--region {name}: run {reader.name!r} is of the {reader.region.name} region"
            )
        return reader.region
    try:
        return nebula.region(name or DEFAULT_REGION)
    except ValueError as err:
        raise SelectionError(f"--region: {err}") from None


def _positive_list(key: str, values: Sequence[float]) -> list[float]:
    out = [float(v) for v in values]
    bad = [v for v in out if not (math.isfinite(v) and v > 0)]
    if bad:
        raise SelectionError(
            f"{OPTIONS[key]}: values must be positive numbers, got {_show(bad[0])}"
        )
    return out


def make_figure(kind: str, reader: RunReader | None, selectors: Mapping[str, Any]) -> Drawn:
    """Draw figure ``kind`` for ``reader``'s run (``None`` for kinds that need no run).

    ``selectors`` maps selector names (see :data:`SELECTORS`) to values (``None`` = omitted).
    Raises :class:`SelectionError` for a value that is not in the run or does not apply.
    """
    kind = kind_name(kind)
    selectors = {k: v for k, v in selectors.items() if v is not None}
    _check_applicable(kind, selectors)
    if kind in NEEDS_RUN:
        reader = _need_run(kind, reader)
    if kind == "peaks":
        return _peaks(_need_run(kind, reader), selectors)
    if kind == "concentration":
        return _concentration(reader, selectors)
    if kind == "settling":
        return _settling(reader, selectors)
    if kind == "radial":
        return _radial(_need_run(kind, reader), selectors)
    assert reader is not None
    combination, chosen, why = choose_combination(reader, selectors)
    notes = [f"combination: {why}"] if chosen else []
    drawn = _single_combination(kind, reader, selectors, combination, chosen, notes)
    if chosen and UNDERSAMPLED in why:  # said on the figure too, not only in the caption
        width = int(drawn.figure.get_size_inches()[0] * 13)  # characters per line at 9 pt
        warning = textwrap.fill(f"Warning: {why.split('; ')[1]}.", width)
        drawn.figure.suptitle(
            warning, fontsize=FONT_SMALL, color="#D55E00", gid=GID_SAMPLING_WARNING
        )
    return drawn


def _single_combination(
    kind: str,
    reader: RunReader,
    selectors: Mapping[str, Any],
    combination: Combination,
    chosen: dict[str, Any],
    notes: list[str],
) -> Drawn:
    """The figures of one combination: imf, diameter, joint-pdf."""
    if kind == "imf":
        curve = reader.imf_curve(**combination.selectors())
        fig = imf_figure(curve, title=f"IMF, {combination.label()}")
        return Drawn(fig, kind, chosen, notes)
    if kind == "diameter":
        curve = reader.imf_curve(**combination.selectors())
        # Reading a plane costs its whole chunk: contour at most MAX_CONTOUR_LEVELS levels.
        stride = max(1, math.ceil(len(reader.levels) / MAX_CONTOUR_LEVELS))
        levels = sorted(reader.levels)
        picked = sorted(set(levels[::-1][::stride]))  # always the deepest level
        contours = str(_single(selectors.get("contours", "all")))
        if contours not in CONTOURS:
            raise SelectionError(f"--contours {contours}: choose one of {', '.join(CONTOURS)}")
        if contours == "forming":  # HC20 Fig. 9: the forming probability, not every clump's
            _every, marginals = diameter_marginals(reader, combination, picked)
        else:
            marginals = reader.c_marginals(combination.St_L, picked)
        if stride > 1:
            notes.append(f"contours from one level in {stride} ({len(picked)} planes read)")
        ranges = None
        if selectors.get("ranges"):  # HC20 Fig. 9's bars: the curves over the run's parameters
            ranges = curve_ranges(reader, combination, np.asarray(picked, dtype=np.float64))
        peak = None
        if bool(curve["forms"]):
            N_peak = float(curve["N_peak"])
            l_peak = float(clump_sizes_cm(combination, np.array([N_peak]))[0]) / KM
            peak = (l_peak, float(curve["D_peak_km"]))
        fig = diameter_scale_figure(
            marginals, combination, params=reader.model_parameters, peak=peak,
            contours=contours, ranges=ranges,
        )  # fmt: skip
        return Drawn(fig, kind, chosen, notes)
    # joint-pdf
    level = selectors.get("level")
    if level is not None:
        level = int(_single(level))
        if level not in reader.levels:
            raise SelectionError(
                f"--level {level}: not in run {reader.name!r} (levels "
                f"{min(reader.levels)}..{max(reader.levels)})"
            )
    else:
        curve = reader.imf_curve(**combination.selectors())
        if bool(curve["forms"]):
            level = int(curve["N_peak"])
            notes.append("level: the IMF peak of this combination")
        else:
            level = reader.levels[len(reader.levels) // 2]
            notes.append("level: the middle level (this combination forms nothing)")
        chosen["level"] = level
    plane = reader.probability_plane(combination.St_L, level)
    fig = joint_pdf_figure(plane, combination, params=reader.model_parameters)
    return Drawn(fig, kind, chosen, notes)


def peaks_dataset(reader: RunReader, **given: Any) -> xr.Dataset:
    """:meth:`RunReader.peaks` at ``given`` labels, with the Monte-Carlo standard errors of
    ``D_peak`` and ``Mdot_pa/Mdot_goal`` where the run stores them (for the error bars)."""
    peaks = reader.peaks(**given)
    results = reader.results()
    for name in ("D_peak_km_stderr", "Mdot_ratio_stderr"):
        if name in results:
            peaks[name] = results[name].sel(given).load().where(peaks["forms"])
    return peaks


def _restriction_for_threshold_panels(reader: RunReader, given: dict[str, Any]) -> dict[str, Any]:
    """HC20 Fig. 4 shows one ``(F_rho, A/A_o)`` pair: the pair with the most combinations that
    form in HC20's sense (ties: the first in the run's order), unless the user gave one."""
    peaks = reader.peaks(**given)
    ok = peaks["forming"]
    counts = ok.sum([d for d in ok.dims if d not in ("F_rho", "A_ratio")])
    out: dict[str, Any] = {}
    if "F_rho" not in given and "F_rho" in counts.dims:
        best = counts.max("A_ratio") if "A_ratio" in counts.dims else counts
        out["F_rho"] = float(best["F_rho"].values[int(np.argmax(best.values))])
        counts = counts.sel(F_rho=out["F_rho"])
    if "A_ratio" not in given and "A_ratio" in counts.dims:
        out["A_ratio"] = float(counts["A_ratio"].values[int(np.argmax(counts.values))])
    return out


def _peaks(reader: RunReader, selectors: Mapping[str, Any]) -> Drawn:
    panels = str(_single(selectors.get("panels", "alpha")))
    chosen: dict[str, Any] = {}
    notes: list[str] = []
    if panels not in PANEL_DIMS:
        raise SelectionError(f"--panels {panels}: choose one of {', '.join(PANEL_DIMS)}")
    # A run's figure fits its data; `cascade paper` asks for HC20's frame (paper.py).
    frame = str(_single(selectors.get("frame", "data")))
    if frame not in FRAMES:
        raise SelectionError(f"--frame {frame}: choose one of {', '.join(FRAMES)}")
    sizes = str(_single(selectors.get("sizes", "St_L")))
    if sizes not in SIZE_ENCODINGS:
        raise SelectionError(f"--sizes {sizes}: choose one of {', '.join(SIZE_ENCODINGS)}")
    max_radius_cm = selectors.get("max_radius_cm")
    if max_radius_cm is not None:
        max_radius_cm = float(_single(max_radius_cm))
        if not (math.isfinite(max_radius_cm) and max_radius_cm > 0):
            raise SelectionError(f"--max-radius-cm {max_radius_cm}: give a positive radius [cm]")
    if "panels" not in selectors:
        chosen["panels"] = panels
    given = _matched(reader, selectors)
    if panels in given:
        raise SelectionError(
            f"--panels {panels} draws one panel per {panels}; omit {OPTIONS[panels]}"
        )
    if panels != THRESHOLD_DIM and THRESHOLD_DIM not in given:
        # Pooling two threshold variants would show every combination twice.
        variants = reader.axes[THRESHOLD_DIM]
        given[THRESHOLD_DIM] = DEFAULT_THRESHOLD if DEFAULT_THRESHOLD in variants else variants[0]
        chosen[THRESHOLD_DIM] = given[THRESHOLD_DIM]
    if panels == THRESHOLD_DIM:
        # All alpha in one panel, each symbol labelled: readable only for one (F_rho, A/A_o).
        restriction = _restriction_for_threshold_panels(reader, given)
        given.update(restriction)
        chosen.update(restriction)
        if restriction:
            notes.append("F_rho and A/A_o: the pair with the most forming combinations")
    pooled = [d for d in SELECTOR_DIMS if d not in given and d != panels]
    if pooled:
        notes.append("pooled in each panel: " + ", ".join(pooled))
    peaks = peaks_dataset(reader, **given)
    fixed = ", ".join(f"{d} = {_show(v)}" for d, v in given.items())
    title = f"{reader.name}: IMF peaks" + (f" ({fixed})" if fixed else "")
    band = reader.model_parameters.rate_band
    fig = peak_scatter_figure(
        peaks, panels=panels, band=band, title=title,
        frame="paper" if frame == "paper" else "data", sizes=sizes,
        annotate_alpha=True if selectors.get("alpha_labels") else None,
        forming_panels=bool(selectors.get("forming_panels")), max_radius_cm=max_radius_cm,
    )  # fmt: skip
    return Drawn(fig, "peaks", chosen, notes)


def _radial(reader: RunReader, selectors: Mapping[str, Any]) -> Drawn:
    """The radial figure of a run with a ``radial`` group (docs/regions.md#radial)."""
    from pipeline.figures.radial import radial_figure

    try:
        ds = reader.radial_dataset()
    except RunReadError as err:
        raise SelectionError(str(err)) from None
    variants = [str(t) for t in np.asarray(ds[THRESHOLD_DIM].values)]
    chosen: dict[str, Any] = {}
    threshold = selectors.get("threshold")
    if threshold is None:
        threshold = DEFAULT_THRESHOLD if DEFAULT_THRESHOLD in variants else variants[0]
        chosen["threshold"] = threshold
    threshold = str(_single(threshold))
    if threshold not in variants:
        raise SelectionError(
            f"--threshold {threshold}: not in the run (values: {', '.join(variants)})"
        )
    fig = radial_figure(
        ds,
        threshold,
        title=f"{reader.name}: IMF peak and formation time against distance "
        f"({threshold} thresholds)",
    )
    notes = []
    if str(ds.attrs.get("goal", "")).startswith("undefined"):
        notes.append("no goal rule: forming (a rate in the band) is undefined, hollow markers")
    return Drawn(fig, "radial", chosen, notes)


def _run_values(reader: RunReader | None, dim: str, default: Sequence[float]) -> list[float]:
    """The run's own values of ``dim`` (ascending), or ``default`` without a run: a figure of a
    run is drawn at the run's coordinates (issue 38), the paper's only without one."""
    if reader is None:
        return list(default)
    return sorted(float(v) for v in reader.axes[dim])


def _concentration(reader: RunReader | None, selectors: Mapping[str, Any]) -> Drawn:
    """HC20 Fig. 10: at a run's own St_L and alpha (and its region), else at the paper's
    defaults (the marginal is computed exactly on the fine default grid, whatever the run's
    grid)."""
    chosen: dict[str, Any] = {}
    region = _region(reader, selectors)
    grid = BinGrid()
    # (largest St_L first, as the paper's panels)
    run_St_L = sorted(_run_values(reader, ST_L_DIM, DEFAULT_ST_L), reverse=True)
    St_L = _positive_list(ST_L_DIM, selectors.get(ST_L_DIM, run_St_L))
    alpha = _positive_list(
        "alpha", selectors.get("alpha", _run_values(reader, "alpha", DEFAULT_ALPHA_PAIR))
    )
    if ST_L_DIM not in selectors:
        chosen[ST_L_DIM] = St_L
    if "alpha" not in selectors:
        chosen["alpha"] = alpha
    ell = _positive_list("ell_km", selectors.get("ell_km", DEFAULT_ELL_KM))
    if "ell_km" not in selectors:
        chosen["ell_km"] = ell
    try:
        fig = concentration_figure(St_L, alpha, ell, region, grid)
    except ValueError as err:
        raise SelectionError(f"--ell-km: {err}") from None
    return Drawn(fig, "concentration", chosen, [])


def _settling(reader: RunReader | None, selectors: Mapping[str, Any]) -> Drawn:
    """HC20 Fig. 11: a run gives its region, drag law, material density, the St_L whose radii
    are marked, its alpha and, of its F_rho, the one nearest the paper's 10 (on a log scale);
    without a run, the paper's four alpha at F_rho = 10."""
    chosen: dict[str, Any] = {}
    region = _region(reader, selectors)
    marks: Sequence[float] = ()
    rho_m, law = RHO_PARTICLE, "epstein-stokes"
    if reader is not None:
        marks = reader.St_L
        rho_m, law = reader.rho_m, reader.drag_law
    alpha = _positive_list(
        "alpha", selectors.get("alpha", _run_values(reader, "alpha", DEFAULT_ALPHAS))
    )
    F_rho_run = _run_values(reader, "F_rho", [DEFAULT_SETTLING_F_RHO])
    nearest = min(F_rho_run, key=lambda f: abs(math.log(f / DEFAULT_SETTLING_F_RHO)))
    F_rho = _positive_list("F_rho", [_single(selectors.get("F_rho", nearest))])[0]
    if "F_rho" not in selectors:
        chosen["F_rho"] = F_rho
    if "alpha" not in selectors:
        chosen["alpha"] = alpha
    fig = settling_figure(alpha, region, F_rho=F_rho, rho_m=rho_m, law=law, mark_St_L=marks)
    return Drawn(fig, "settling", chosen, [])
