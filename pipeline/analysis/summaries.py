"""What the report page says about a run beside its figures: the smallest forming ``St_L``, a
table per ``(St_L, threshold)`` and the mass-budget bookkeeping (docs/thresholds.md#forming,
docs/model.md#mass-budget).

Each function takes an open :class:`~pipeline.store.reader.RunReader` and reads the masked
peaks it gives (:meth:`~pipeline.store.reader.RunReader.peaks`); nothing here writes.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import xarray as xr

from pipeline.model import forming, nebula
from pipeline.model.constants import M_EARTH
from pipeline.store.reader import RunReader
from pipeline.store.vocabulary import COMBINATION_DIMS, ST_L_DIM, THRESHOLD_DIM

__all__ = [
    "budget_summary",
    "smallest_forming",
    "smallest_forming_St_L",
    "summary_by_St_L_threshold",
]

#: The nebula dimensions: the combination dimensions without the threshold variant.
_NEBULA_DIMS = [d for d in COMBINATION_DIMS if d != THRESHOLD_DIM]


def smallest_forming(reader: RunReader) -> dict[str, forming.SmallestForming]:
    """Per threshold variant: the smallest forming ``St_L``, how many combinations form there
    and at which rates (:func:`pipeline.model.forming.smallest_forming`)."""
    peaks = reader.peaks()
    out: dict[str, forming.SmallestForming] = {}
    for t in reader.axes[THRESHOLD_DIM]:
        p = peaks.sel({THRESHOLD_DIM: t}).transpose(ST_L_DIM, *_NEBULA_DIMS)
        out[t] = forming.smallest_forming(
            p[ST_L_DIM].values, p["forming"].values, p["Mdot_ratio"].values
        )
    return out


def smallest_forming_St_L(reader: RunReader) -> dict[str, float | None]:
    """Per threshold variant: the smallest ``St_L`` at which any combination forms (a rate in
    the plausible band, docs/thresholds.md#forming); ``None`` where none forms."""
    return {t: s.St_L for t, s in smallest_forming(reader).items()}


def summary_by_St_L_threshold(reader: RunReader) -> list[dict[str, Any]]:
    """Per ``(St_L, threshold)``: combinations evaluated, with an admissible peak, forming
    (rate in the band) and ``over_mass_limit`` (clumps only beyond the mass-loading limit),
    and the ``D_peak`` and ``Mdot_pa / Mdot_goal`` ranges of the forming ones (None when none
    forms): what forms, in the one sense of docs/thresholds.md#forming, so a range never
    reaches outside the band its count is about."""
    peaks = reader.peaks()
    rows = []
    for st in reader.St_L:
        for t in reader.axes[THRESHOLD_DIM]:
            p = peaks.sel({ST_L_DIM: st, THRESHOLD_DIM: t})
            forms = p["has_admissible_peak"].values
            ok = p["forming"].values
            d = p["D_peak_km"].values[ok]
            m = p["Mdot_ratio"].values[ok]
            # forming probability only beyond the mass-loading limit (no admissible peak)
            over = p["over_mass_limit"].values
            rows.append(
                {
                    ST_L_DIM: st,
                    THRESHOLD_DIM: t,
                    "evaluated": int(p["in_budget"].sum(_NEBULA_DIMS)),
                    "admissible_peaks": int(forms.sum()),
                    "forming": int(ok.sum()),
                    "over_mass_limit": int(over.sum()),
                    "D_peak_km": (float(d.min()), float(d.max())) if d.size else None,
                    "Mdot_ratio": (float(m.min()), float(m.max())) if m.size else None,
                }
            )
    return rows


def budget_summary(reader: RunReader) -> dict[str, Any]:
    """How many combinations were evaluated, and why the others are masked.

    Per ``St_L`` and threshold variant the mask is the same; counts are over the nebula grid
    (``alpha x F_rho x A_ratio x F_beta``). ``outside_budget`` lists the ``(F_rho, A_ratio)``
    pairs whose annulus solids mass lies outside the region's budget
    (:func:`pipeline.model.nebula.in_mass_budget`, docs/model.md#mass-budget);
    ``excluded_by_restrict`` counts combinations inside the budget that the spec's
    ``restrict`` rules exclude.
    """
    region = reader.region
    in_budget = reader.peaks()["in_budget"].isel({ST_L_DIM: 0, THRESHOLD_DIM: 0}, drop=True)
    axes = reader.axes
    F_rho = in_budget["F_rho"]
    A_ratio = in_budget["A_ratio"]
    # the model's budget on the (F_rho, A_ratio) pairs of the grid
    mass_ok = xr.DataArray(
        np.asarray(
            nebula.in_mass_budget(region, F_rho.values[:, None], A_ratio.values[None, :]),
            dtype=bool,
        ),
        dims=("F_rho", "A_ratio"),
        coords={"F_rho": F_rho.values, "A_ratio": A_ratio.values},
    )
    mass_ok_full = mass_ok.broadcast_like(in_budget)
    outside = [
        (float(f), float(a))
        for f in axes["F_rho"]
        for a in axes["A_ratio"]
        if not bool(mass_ok.sel(F_rho=f, A_ratio=a))
    ]
    solids = {
        (f, a): float(
            nebula.solids_mass(region.a1_cm, region.a2_cm, f, a, law=region.law) / M_EARTH
        )
        for f, a in outside
    }
    return {
        "region": region.name,
        "budget_earth_masses": (region.solids_mass_min_earth, region.solids_mass_max_earth),
        "combinations": int(in_budget.size),
        "evaluated": int(in_budget.sum()),
        "outside_budget": int((~mass_ok_full).sum()),
        "excluded_by_restrict": int((mass_ok_full & ~in_budget).sum()),
        "outside_budget_pairs": [
            {"F_rho": f, "A_ratio": a, "solids_earth_masses": solids[(f, a)]} for f, a in outside
        ],
    }
