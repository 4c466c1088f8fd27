"""The results dataset: IMFs, peaks and production rates of every nebula combination.

Group ``imf`` of a run store (docs/variables.md#layout). Dimensions ``St_L, alpha, F_rho, A_ratio,
F_beta, threshold`` (and ``N`` for per-level variables); one chunk per ``St_L``, written whole by
the evaluate task of that ``St_L``, which records each variable's checksum in the integrity
manifest (:mod:`pipeline.store.integrity`). Combinations outside the mass budget (or excluded by the
sweep's restrictions) hold NaN / -1 / False and ``in_budget = False``: masked and flagged, not
absent.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import dask.array as da
import numpy as np
import xarray as xr

from pipeline.model.combinations import COMBINATION_DIMS, CombinationGrid
from pipeline.model.parameters import DEFAULT_PARAMETERS, ModelParameters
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


MODEL_ATTR_PREFIX = "model_"


def model_attrs(params: ModelParameters) -> dict[str, float]:
    """The ``imf`` group's attributes recording the model parameters: ``model_<key>`` for every
    ``[model]`` key (``model_We_star``, ``model_gamma``, ...), and ``phi_limit`` (the peaks'
    mass-loading limit) under its own name as well."""
    out = {f"{MODEL_ATTR_PREFIX}{k}": v for k, v in params.as_dict().items()}
    return {"phi_limit": params.phi_limit, **out}


def create_results(
    store: Path,
    St_L: Sequence[float],
    levels: Sequence[int],
    combinations: CombinationGrid,
    model: ModelParameters = DEFAULT_PARAMETERS,
) -> None:
    """Write the ``imf`` template: dimensions, coordinates and attributes from ``combinations``,
    and the model parameters the run evaluates with (:func:`model_attrs`)."""
    comb_shape = combinations.shape
    n_st, n_lev = len(St_L), len(levels)
    data_vars = {}
    for name, (per_level, dtype, units, long_name) in VARIABLES.items():
        dims = ("St_L", *COMBINATION_DIMS) + (("N",) if per_level else ())
        shape = (n_st, *comb_shape) + ((n_lev,) if per_level else ())
        chunks = (1, *shape[1:])
        data_vars[name] = (
            dims,
            da.zeros(shape, dtype=dtype, chunks=chunks),
            {"units": units, "long_name": long_name},
        )
    data_vars["complete"] = zarr_io.completion_variable(n_st, "combinations")
    coords = {
        "St_L": zarr_io.st_l_coordinate(St_L),
        "N": zarr_io.level_coordinate(levels),
        **combinations.coords(),
    }
    ds = xr.Dataset(data_vars, coords=coords)
    ds.attrs.update(combinations.attrs())
    ds.attrs.update(model_attrs(model))
    zarr_io.write_template(ds, store, GROUP)


def write_evaluation(store: Path, st_index: int, ev: StokesEvaluation) -> None:
    """Write one ``St_L``'s evaluation into its own region (whole chunks)."""
    checksums = {}
    for name in VARIABLES:
        arr = zarr_io.open_array(store, f"{GROUP}/{name}")
        values = np.asarray(getattr(ev, name), dtype=arr.dtype)
        arr[st_index] = values
        checksums[name] = integrity.content_checksum(values)
    if integrity.has_manifest(store):
        integrity.record_imf_checksums(store, st_index, checksums)


def summarize(store: Path) -> dict:
    """A short summary of a finished run's results."""
    ds = xr.open_zarr(str(store), group=GROUP, chunks=None)
    in_budget = np.asarray(ds["in_budget"].values, dtype=bool)
    forms = np.asarray(ds["forms_planetesimals"].values, dtype=bool)
    d = np.asarray(ds["D_peak_km"].values)[forms]
    return {
        "combinations_evaluated": int(in_budget.sum()),
        "combinations_total": int(in_budget.size),
        "forming_planetesimals": int(forms.sum()),
        "D_peak_km_min": float(np.nanmin(d)) if d.size else None,
        "D_peak_km_max": float(np.nanmax(d)) if d.size else None,
    }
