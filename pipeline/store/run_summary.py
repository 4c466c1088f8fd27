"""The numbers of a run's summary (what forms, the mass budget, the Monte-Carlo error bars),
computed from its ``imf`` dataset as the reader opened it
(:meth:`pipeline.store.reader.RunReader.summary`; the store is opened by the reader only).

"Forming" is :func:`pipeline.model.forming.is_forming` (a rate in the plausible band,
docs/thresholds.md#forming); the counts of the two weaker facts say why the others do not form.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from pipeline.model import forming, nebula
from pipeline.model.combinations import THRESHOLD_AXIS, region_of_attrs
from pipeline.store.imf_attrs import (
    evaluation_version_of,
    model_parameters_of,
    stored_forming_facts,
)
from pipeline.store.vocabulary import ST_L_DIM

if TYPE_CHECKING:
    import xarray as xr


def summary_of(ds: xr.Dataset) -> dict[str, Any]:
    """A short summary of a finished run's ``imf`` dataset ``ds`` (with the error bars of a
    Monte-Carlo run).

    Combinations that are not evaluated are split into those outside the mass budget and those
    a ``restrict`` rule excludes. ``smallest_forming_St_L`` per threshold variant gives the
    ``St_L``, how many forming combinations it rests on and, for a handful, their rates.
    """
    import xarray as xr

    in_budget = np.asarray(ds["in_budget"].values, dtype=bool)
    facts = stored_forming_facts(ds)
    forms = facts.forming
    params = model_parameters_of(dict(ds.attrs))
    region = region_of_attrs(dict(ds.attrs))
    dims = ds["in_budget"].dims
    F_rho, A_ratio = xr.broadcast(ds["F_rho"], ds["A_ratio"], ds["in_budget"])[:2]
    mass_ok = np.asarray(
        nebula.in_mass_budget(
            region, F_rho.transpose(*dims).values, A_ratio.transpose(*dims).values
        ),
        dtype=bool,
    )
    d = np.asarray(ds["D_peak_km"].values)[forms]
    smallest = {}
    t_axis = list(dims).index(THRESHOLD_AXIS.name)
    st_axis = list(dims).index(ST_L_DIM)
    ratio = np.asarray(ds["Mdot_ratio"].values, dtype=np.float64)
    for k, t in enumerate(np.asarray(ds[THRESHOLD_AXIS.name].values)):
        f_t = np.moveaxis(np.take(forms, k, axis=t_axis), st_axis, 0)
        m_t = np.moveaxis(np.take(ratio, k, axis=t_axis), st_axis, 0)
        s = forming.smallest_forming(np.asarray(ds[ST_L_DIM].values), f_t, m_t)
        smallest[str(t)] = {
            ST_L_DIM: s.St_L,
            "count": s.count,
            "Mdot_ratio": list(s.Mdot_ratio) if s.handful else None,
        }
    out = {
        "evaluation_version": evaluation_version_of(dict(ds.attrs)),
        "threshold_location": params.threshold_location,
        "peak_rule": params.peak_rule,
        "rate_band": list(params.rate_band),
        "combinations_evaluated": int(in_budget.sum()),
        "combinations_total": int(in_budget.size),
        "outside_mass_budget": int((~mass_ok).sum()),
        "excluded_by_restrict": int((mass_ok & ~in_budget).sum()),
        "with_forming_probability": int(facts.has_forming_probability.sum()),
        "with_admissible_peak": int(facts.has_admissible_peak.sum()),
        "forming_planetesimals": int(forms.sum()),
        "smallest_forming_St_L": smallest,
        "D_peak_km_min": float(np.nanmin(d)) if d.size else None,
        "D_peak_km_max": float(np.nanmax(d)) if d.size else None,
    }
    if "D_peak_km_stderr" in ds:  # the precision of every admissible peak, in band or not
        out.update(_error_summary(ds, facts.has_admissible_peak))
    return out


def _error_summary(ds: xr.Dataset, forms: np.ndarray) -> dict[str, Any]:
    """Relative standard errors of D_peak and Mdot_ratio over the combinations ``forms`` (the
    admissible peaks)."""

    def relative(name: str) -> np.ndarray:
        value = np.asarray(ds[name].values, dtype=np.float64)[forms]
        se = np.asarray(ds[f"{name}_stderr"].values, dtype=np.float64)[forms]
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.asarray(se / np.abs(value))

    def quantiles(x: np.ndarray) -> dict[str, Any]:
        finite = x[np.isfinite(x)]
        if not finite.size:
            return {"median": None, "p90": None}
        return {"median": float(np.median(finite)), "p90": float(np.quantile(finite, 0.9))}

    rel_d, rel_m = relative("D_peak_km"), relative("Mdot_ratio")
    n_region = np.asarray(ds["n_region_samples"].values)[forms]
    return {
        "error_groups": int(ds["D_peak_km_stderr"].attrs.get("error_groups", 0)),
        "D_peak_rel_stderr": quantiles(rel_d),
        "Mdot_ratio_rel_stderr": quantiles(rel_m),
        "peaks_without_stderr": int((~np.isfinite(rel_d)).sum()),
        "peaks_below_10_samples": int((n_region < 10).sum()),
    }
