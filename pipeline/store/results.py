"""The results dataset: IMFs, peaks and production rates of every nebula combination.

Group ``imf`` of a run store (DESIGN.md store layout). Dimensions ``St_L, alpha, F_rho, A_ratio,
F_beta, threshold`` (and ``N`` for per-level variables); one chunk per ``St_L``, written whole by
the evaluate task of that ``St_L``, which records each variable's checksum in the integrity
manifest (:mod:`pipeline.store.integrity`). Combinations outside the mass budget (or excluded by the
sweep's restrictions) hold NaN / -1 / False and ``in_budget = False``: masked and flagged, not
absent.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import dask.array as da
import numpy as np
import xarray as xr

from pipeline.model.combinations import COMBINATION_DIMS, CombinationGrid
from pipeline.store import integrity, zarr_io

if TYPE_CHECKING:  # (evaluation loads numba: only the evaluate task needs it)
    from pipeline.model.evaluation import StokesEvaluation

GROUP = "imf"

#: name -> (has level axis, dtype, units, long_name)
VARIABLES: dict[str, tuple[bool, str, str, str]] = {
    "I_P": (True, "float64", "1", "probability that a clump of size l_N forms a planetesimal"),
    "Phibar": (True, "float64", "1", "mean mass loading of the planetesimal-forming clumps"),
    "M_g": (True, "float64", "g", "planetesimal mass"),
    "D_km": (True, "float64", "km", "planetesimal diameter"),
    "D_peak_km": (False, "float64", "km", "diameter at the IMF peak"),
    "N_peak": (False, "int64", "1", "cascade level of the IMF peak (-1: none)"),
    "I_P_peak": (False, "float64", "1", "I_P at the IMF peak"),
    "Phibar_peak": (False, "float64", "1", "Phibar at the IMF peak"),
    "M_peak_g": (False, "float64", "g", "planetesimal mass at the IMF peak"),
    "Mdot_pa": (
        False,
        "float64",
        "g s-1",
        "planetesimal production rate in the annulus (HC20 Eq. 11)",
    ),
    "Mdot_ratio": (False, "float64", "1", "Mdot_pa / Mdot_goal"),
    "r_p_cm": (False, "float64", "cm", "particle radius of this St_L"),
    "over_mass_limit": (
        False,
        "bool",
        "1",
        "peak has Phibar above the mass-loading limit (questionable)",
    ),
    "forms_planetesimals": (False, "bool", "1", "some level has I_P > 0"),
    "in_budget": (False, "bool", "1", "combination inside the solids-mass budget and evaluated"),
}

#: Monte-Carlo error estimate (docs/model.md#monte-carlo): present only in Monte-Carlo runs with
#: at least two shard groups, absent (not zero) otherwise. Same layout as VARIABLES.
ERROR_VARIABLES: dict[str, tuple[bool, str, str, str]] = {
    "I_P_stderr": (True, "float64", "1", "standard error of I_P (jackknife over shard groups)"),
    "Phibar_stderr": (
        True,
        "float64",
        "1",
        "standard error of Phibar (jackknife over shard groups)",
    ),
    "D_peak_km_stderr": (
        False,
        "float64",
        "km",
        "standard error of D_peak_km (jackknife over shard groups, peak found per replicate)",
    ),
    "Mdot_ratio_stderr": (
        False,
        "float64",
        "1",
        "standard error of Mdot_ratio (jackknife over shard groups, peak found per replicate)",
    ),
    "region_samples": (
        True,
        "int64",
        "1",
        "Monte-Carlo samples inside the planetesimal-forming region R_N (-1: masked)",
    ),
    "n_region_samples": (
        False,
        "int64",
        "1",
        "Monte-Carlo samples inside the forming region at the IMF peak level (-1: masked)",
    ),
}


def create_results(
    store: Path,
    St_L: Sequence[float],
    levels: Sequence[int],
    combinations: CombinationGrid,
    error_groups: int = 0,
) -> None:
    """Write the ``imf`` template: dimensions, coordinates and attributes from ``combinations``.

    With ``error_groups >= 2`` the template also holds :data:`ERROR_VARIABLES`, each with an
    ``error_groups`` attribute (the ``G`` of the jackknife).
    """
    comb_shape = combinations.shape
    n_st, n_lev = len(St_L), len(levels)
    data_vars = {}
    variables = dict(VARIABLES)
    if error_groups >= 2:
        variables.update(ERROR_VARIABLES)
    for name, (per_level, dtype, units, long_name) in variables.items():
        dims = ("St_L", *COMBINATION_DIMS) + (("N",) if per_level else ())
        shape = (n_st, *comb_shape) + ((n_lev,) if per_level else ())
        chunks = (1, *shape[1:])
        data_vars[name] = (
            dims,
            da.zeros(shape, dtype=dtype, chunks=chunks),
            {"units": units, "long_name": long_name}
            | ({"error_groups": int(error_groups)} if name in ERROR_VARIABLES else {}),
        )
    data_vars["complete"] = zarr_io.completion_variable(n_st, "combinations")
    coords = {
        "St_L": zarr_io.st_l_coordinate(St_L),
        "N": zarr_io.level_coordinate(levels),
        **combinations.coords(),
    }
    ds = xr.Dataset(data_vars, coords=coords)
    ds.attrs.update(combinations.attrs())
    zarr_io.write_template(ds, store, GROUP)


def write_evaluation(store: Path, st_index: int, ev: StokesEvaluation) -> None:
    """Write one ``St_L``'s evaluation into its own region (whole chunks)."""
    checksums = {}
    for name in VARIABLES:
        arr = zarr_io.open_array(store, f"{GROUP}/{name}")
        values = np.asarray(getattr(ev, name), dtype=arr.dtype)
        arr[st_index] = values
        checksums[name] = integrity.content_checksum(values)
    for name in ERROR_VARIABLES:
        value = getattr(ev, name)
        if value is not None:
            arr = zarr_io.open_array(store, f"{GROUP}/{name}")
            values = np.asarray(value, dtype=arr.dtype)
            arr[st_index] = values
            checksums[name] = integrity.content_checksum(values)
    if integrity.has_manifest(store):
        integrity.record_imf_checksums(store, st_index, checksums)


def with_unknown_errors(ev: StokesEvaluation) -> StokesEvaluation:
    """``ev`` with every error variable unknown: NaN (standard errors), -1 (sample counts)."""
    import dataclasses

    fill: dict[str, Any] = {}
    for name, (per_level, _dtype, _u, _l) in ERROR_VARIABLES.items():
        shape = ev.I_P.shape if per_level else ev.D_peak_km.shape
        integer = name.endswith("samples")
        fill[name] = np.full(shape, -1 if integer else np.nan, dtype=np.int64 if integer else float)
    return dataclasses.replace(ev, **fill)


def has_error_variables(store: Path) -> bool:
    """Whether the store's ``imf`` template holds the Monte-Carlo error variables."""
    root = zarr_io.open_root(Path(store), mode="r")
    return f"{GROUP}/I_P_stderr" in root


def summarize(store: Path) -> dict:
    """A short summary of a finished run's results (with the error bars of a Monte-Carlo run)."""
    ds = xr.open_zarr(str(store), group=GROUP, chunks=None)
    in_budget = np.asarray(ds["in_budget"].values, dtype=bool)
    forms = np.asarray(ds["forms_planetesimals"].values, dtype=bool)
    d = np.asarray(ds["D_peak_km"].values)[forms]
    out = {
        "combinations_evaluated": int(in_budget.sum()),
        "combinations_total": int(in_budget.size),
        "forming_planetesimals": int(forms.sum()),
        "D_peak_km_min": float(np.nanmin(d)) if d.size else None,
        "D_peak_km_max": float(np.nanmax(d)) if d.size else None,
    }
    if "D_peak_km_stderr" in ds:
        out.update(_error_summary(ds, forms))
    return out


def _error_summary(ds: xr.Dataset, forms: np.ndarray) -> dict:
    """Relative standard errors of D_peak and Mdot_ratio over the forming combinations."""

    def relative(name: str) -> np.ndarray:
        value = np.asarray(ds[name].values, dtype=np.float64)[forms]
        se = np.asarray(ds[f"{name}_stderr"].values, dtype=np.float64)[forms]
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.asarray(se / np.abs(value))

    def quantiles(x: np.ndarray) -> dict:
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
