"""The six figure kinds by name, their selectors, and sensible defaults (docs/model.md#figures).

:func:`make_figure` turns a kind, an optional run and the user's selectors into a figure, and
says which defaults it chose. Selectors are checked against the run's coordinates: a value that
is not there raises :class:`SelectionError` naming the option and the values that are.
``cascade plot`` and ``cascade report`` both go through here, so a report shows exactly what
``cascade plot KIND RUN`` draws.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from pipeline.figures._common import fmt
from pipeline.figures.concentration import concentration_figure
from pipeline.figures.diameter import clump_sizes_cm, diameter_scale_figure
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
from pipeline.figures.peaks import PANEL_DIMS, peak_scatter_figure
from pipeline.figures.settling import settling_figure
from pipeline.model import nebula
from pipeline.model.constants import KM, RHO_PARTICLE
from pipeline.model.grid import BinGrid
from pipeline.store.reader import SELECTOR_DIMS, Combination, RunReader, nearest_label

# Defaults when no run gives them (HC20 Figs. 9 and 10 ranges; docs/model.md#nebula grids).
DEFAULT_ST_L = (0.04, 0.01, 0.0025)
DEFAULT_ALPHA_PAIR = (1e-4, 1e-3)
DEFAULT_ALPHAS = (1e-4, 3e-4, 1e-3, 3e-3)
DEFAULT_ELL_KM = (10.0, 100.0, 1000.0)
DEFAULT_REGION = "inner"
#: The diameter figure contours at most this many levels (each is one plane read).
MAX_CONTOUR_LEVELS = 24
#: The concentration figure shows at most this many of a run's St_L by default.
MAX_DEFAULT_ST_L = 4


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
        known = ", ".join(f"{n} ({i + 1})" for i, n in enumerate(KINDS))
        raise SelectionError(f"unknown figure kind {kind!r} (known: {known})")
    return k


def _values_text(values: Sequence) -> str:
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
    if dim == "threshold":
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
    """The combination to draw: the user's labels, completed by a sensible default.

    Among the combinations that form planetesimals and match the given labels, the one whose
    production rate is closest to the goal (``|log10 Mdot_pa/Mdot_goal|`` smallest), preferring
    peaks under the mass-loading limit. If none forms, the first evaluated one that matches.
    Returns the combination, the labels chosen by default, and why.
    """
    given = _matched(reader, selectors)
    forming = reader.forming_combinations(**given)
    if len(forming):
        score = np.abs(np.log10(forming["Mdot_ratio"].to_numpy()))
        key = np.lexsort((score, forming["over_mass_limit"].to_numpy()))
        row = forming.iloc[int(key[0])]
        labels = {d: (str(row[d]) if d == "threshold" else float(row[d])) for d in SELECTOR_DIMS}
        why = "the forming combination with Mdot_pa/Mdot_goal closest to 1"
    else:
        flat = reader.evaluated_combinations(**given)
        if not len(flat):
            shown = " ".join(f"{OPTIONS[d]} {_show(v)}" for d, v in given.items())
            raise SelectionError(
                f"{shown or 'this run'}: no evaluated combination matches (the rest are outside "
                "the mass budget or excluded by the spec's restrict rules)"
            )
        row = flat.iloc[0]
        labels = {d: (str(row[d]) if d == "threshold" else float(row[d])) for d in SELECTOR_DIMS}
        why = "no matching combination forms planetesimals; the first evaluated one"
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
    assert reader is not None
    combination, chosen, why = choose_combination(reader, selectors)
    notes = [f"combination: {why}"] if chosen else []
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
        marginals = reader.c_marginals(combination.St_L, picked)
        if stride > 1:
            notes.append(f"contours from one level in {stride} ({len(picked)} planes read)")
        peak = None
        if bool(curve["forms"]):
            N_peak = float(curve["N_peak"])
            l_peak = float(clump_sizes_cm(combination, np.array([N_peak]))[0]) / KM
            peak = (l_peak, float(curve["D_peak_km"]))
        fig = diameter_scale_figure(
            marginals, combination, params=reader.model_parameters, peak=peak
        )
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
    fig = joint_pdf_figure(plane, combination)
    return Drawn(fig, kind, chosen, notes)


def _peaks(reader: RunReader, selectors: Mapping[str, Any]) -> Drawn:
    panels = str(_single(selectors.get("panels", "alpha")))
    chosen: dict[str, Any] = {}
    notes: list[str] = []
    if panels not in PANEL_DIMS:
        raise SelectionError(f"--panels {panels}: choose one of {', '.join(PANEL_DIMS)}")
    if "panels" not in selectors:
        chosen["panels"] = panels
    given = _matched(reader, selectors)
    if panels in given:
        raise SelectionError(
            f"--panels {panels} draws one panel per {panels}; omit {OPTIONS[panels]}"
        )
    if panels != "threshold" and "threshold" not in given:
        # Pooling two threshold variants would show every combination twice.
        given["threshold"] = reader.axes["threshold"][0]
        chosen["threshold"] = given["threshold"]
    pooled = [d for d in SELECTOR_DIMS if d not in given and d != panels]
    if pooled:
        notes.append("pooled in each panel: " + ", ".join(pooled))
    peaks = reader.peaks(**given)
    fixed = ", ".join(f"{d}={_show(v)}" for d, v in given.items())
    title = f"run {reader.name}: D_peak vs production rate" + (f" ({fixed})" if fixed else "")
    fig = peak_scatter_figure(peaks, panels=panels, title=title)
    return Drawn(fig, "peaks", chosen, notes)


def _concentration(reader: RunReader | None, selectors: Mapping[str, Any]) -> Drawn:
    chosen: dict[str, Any] = {}
    region = _region(reader, selectors)
    # The exact 1-D marginal is cheap: always on the fine default grid, whatever the run's.
    grid = BinGrid()
    if reader is not None:
        st_all, alpha_all = reader.axes["St_L"], reader.axes["alpha"]
        St_L = [_match(reader, "St_L", v) for v in selectors.get("St_L", ())]
        if not St_L:  # a spread of the run's St_L, largest first
            ordered = sorted(st_all, reverse=True)
            pick = np.unique(np.linspace(0, len(ordered) - 1, MAX_DEFAULT_ST_L).round())
            St_L = [ordered[int(i)] for i in pick]
        alpha = [_match(reader, "alpha", v) for v in selectors.get("alpha", ())]
        if not alpha:
            alpha = sorted({min(alpha_all), max(alpha_all)})
    else:
        St_L = _positive_list("St_L", selectors.get("St_L", DEFAULT_ST_L))
        alpha = _positive_list("alpha", selectors.get("alpha", DEFAULT_ALPHA_PAIR))
    if "St_L" not in selectors:
        chosen["St_L"] = St_L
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
    chosen: dict[str, Any] = {}
    region = _region(reader, selectors)
    marks: Sequence[float] = ()
    rho_m, law = RHO_PARTICLE, "epstein-stokes"
    if reader is not None:
        alpha = [_match(reader, "alpha", v) for v in selectors.get("alpha", ())] or list(
            reader.axes["alpha"]
        )
        if "F_rho" in selectors:
            F_rho = _match(reader, "F_rho", _single(selectors["F_rho"]))
        else:
            F_rho = nearest_label(reader.axes["F_rho"], 1.0) or reader.axes["F_rho"][0]
            chosen["F_rho"] = F_rho
        marks = reader.St_L
        rho_m, law = reader.rho_m, reader.drag_law
    else:
        alpha = _positive_list("alpha", selectors.get("alpha", DEFAULT_ALPHAS))
        F_rho = _positive_list("F_rho", [_single(selectors.get("F_rho", 1.0))])[0]
        if "F_rho" not in selectors:
            chosen["F_rho"] = F_rho
    if "alpha" not in selectors:
        chosen["alpha"] = alpha
    fig = settling_figure(alpha, region, F_rho=F_rho, rho_m=rho_m, law=law, mark_St_L=marks)
    return Drawn(fig, "settling", chosen, [])
