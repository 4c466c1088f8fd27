"""The results dataset: IMFs, peaks and production rates of every nebula combination.

Group ``imf`` of a run store (docs/variables.md#layout). Dimensions ``St_L, alpha, F_rho,
A_ratio, F_beta, threshold`` (and ``N`` for per-level variables); one chunk per ``St_L``, written
whole by the evaluate task of that ``St_L``, which records each variable's checksum in the
integrity manifest (:mod:`pipeline.store.integrity`). Numeric coordinates are ascending; the
evaluation works in the spec's order, and :func:`write_evaluation` places every value by its
labels. Combinations outside the mass budget (or excluded by the sweep's restrictions) hold
NaN / -1 / False and ``in_budget = False``: masked and flagged, not absent. ``peak_state`` says
in one code why a combination has a peak or not (:data:`PEAK_STATES`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pipeline.model.combinations import (
    COMBINATION_DIMS,
    THRESHOLD_AXIS,
    CombinationGrid,
)
from pipeline.model.forming import EVALUATION_VERSION
from pipeline.model.parameters import (
    DEFAULT_PARAMETERS,
    ModelParameters,
)
from pipeline.store import integrity, zarr_io
from pipeline.store.imf_attrs import (  # re-exported: the results' evaluation record
    EVALUATION_VERSION_ATTR,
    MODEL_ATTR_PREFIX,
)
from pipeline.store.imf_names import EVALUATION_FIELDS
from pipeline.store.location import as_path
from pipeline.store.vocabulary import IMF_GROUP, LEVEL_DIM, ST_L_DIM

if TYPE_CHECKING:  # (evaluation loads numba: only the evaluate task needs it)
    from pipeline.model.evaluation import StokesEvaluation

GROUP = IMF_GROUP

#: name -> (has level axis, dtype, units, long_name); long_name is short (an axis label), the
#: detail is in :data:`DESCRIPTIONS`.
VARIABLES: dict[str, tuple[bool, str, str, str]] = {
    "I_P": (True, "float64", "1", "I_P"),
    "Phibar": (True, "float64", "1", "Phibar"),
    "M_g": (True, "float64", "g", "planetesimal mass"),
    "D_km": (True, "float64", "km", "planetesimal diameter"),
    "D_peak_km": (False, "float64", "km", "peak diameter"),
    "N_peak": (False, "int64", "1", "peak level N"),
    "I_P_peak": (False, "float64", "1", "I_P at the peak"),
    "Phibar_peak": (False, "float64", "1", "Phibar at the peak"),
    "M_peak_g": (False, "float64", "g", "peak mass"),
    "Mdot_pa": (False, "float64", "g s-1", "production rate"),
    "Mdot_ratio": (False, "float64", "1", "Mdot_pa / Mdot_goal"),
    "r_p_cm": (False, "float64", "cm", "particle radius"),
    "over_mass_limit": (False, "bool", "1", "over the mass-loading limit"),
    "in_budget": (False, "bool", "1", "in the mass budget"),
    "has_forming_probability": (False, "bool", "1", "some level has I_P > 0"),
    "has_admissible_peak": (False, "bool", "1", "admissible IMF peak"),
    "forming": (False, "bool", "1", "forming: rate in the band"),
    "N_peak_unrestricted": (False, "int64", "1", "unrestricted peak level N"),
    "D_peak_unrestricted_km": (False, "float64", "km", "unrestricted peak diameter"),
    "Phibar_peak_unrestricted": (False, "float64", "1", "unrestricted peak Phibar"),
    "Mdot_ratio_unrestricted": (False, "float64", "1", "unrestricted peak Mdot ratio"),
}

DESCRIPTIONS: dict[str, str] = {
    "I_P": "probability that a clump of size l_N forms a planetesimal (docs/model.md#imf)",
    "Phibar": "mean mass loading of the planetesimal-forming clumps of level N (docs/model.md#imf)",
    "M_g": "planetesimal (clump) mass Phibar rho_g l_N^3 (docs/model.md#imf)",
    "D_km": "planetesimal diameter for a density of 2 g cm-3 (docs/model.md#imf)",
    "D_peak_km": "diameter at the IMF peak (docs/model.md#imf)",
    "N_peak": "cascade level of the IMF peak; -1 when there is none (why: peak_state)",
    "I_P_peak": "I_P at the IMF peak",
    "Phibar_peak": "Phibar at the IMF peak",
    "M_peak_g": "planetesimal mass at the IMF peak",
    "Mdot_pa": "planetesimal production rate in the annulus (HC20 §2.4, docs/model.md#imf)",
    "Mdot_ratio": "Mdot_pa / Mdot_goal (the group attribute Mdot_goal_g_per_s)",
    "r_p_cm": "particle radius of this St_L (docs/model.md#drag)",
    "over_mass_limit": "some level has I_P > 0 but the peak rule admits no peak with Phibar <= "
    "phi_limit: the combination forms clumps only beyond the mass-loading limit, an "
    "extrapolation; its *_unrestricted values show it (docs/thresholds.md#peak-rule)",
    "has_forming_probability": "some level has I_P > 0, whatever its mass loading "
    "(docs/thresholds.md#forming)",
    "has_admissible_peak": "the peak rule keeps an IMF peak with Phibar <= phi_limit "
    "(docs/thresholds.md#peak-rule)",
    "forming": "forms planetesimals: an admissible peak with rate_band_min <= Mdot_ratio <= "
    "rate_band_max (docs/thresholds.md#forming)",
    "N_peak_unrestricted": "level of the largest I_P > 0 over all levels, whatever its Phibar; "
    "-1 when no level has I_P > 0",
    "D_peak_unrestricted_km": "diameter at the unrestricted peak (an extrapolation where "
    "over_mass_limit)",
    "Phibar_peak_unrestricted": "Phibar at the unrestricted peak",
    "Mdot_ratio_unrestricted": "Mdot_pa / Mdot_goal at the unrestricted peak",
    "in_budget": "inside the solids-mass budget, allowed by the spec's restrict rules, and "
    "evaluated (docs/model.md#mass-budget)",
}

#: Monte-Carlo error estimate (docs/model.md#monte-carlo): present only in Monte-Carlo runs with
#: at least two shard groups, absent (not zero) otherwise. Same layout as VARIABLES.
ERROR_VARIABLES: dict[str, tuple[bool, str, str, str]] = {
    "I_P_stderr": (True, "float64", "1", "standard error of I_P"),
    "Phibar_stderr": (True, "float64", "1", "standard error of Phibar"),
    "D_peak_km_stderr": (False, "float64", "km", "standard error of the peak diameter"),
    "Mdot_ratio_stderr": (False, "float64", "1", "standard error of Mdot_pa / Mdot_goal"),
    "region_samples": (True, "int64", "1", "samples in the forming region"),
    "n_region_samples": (False, "int64", "1", "samples in the forming region at the peak"),
}

DESCRIPTIONS.update(
    {
        "I_P_stderr": "delete-one-group jackknife standard error of I_P over the run's shard "
        "groups (docs/model.md#monte-carlo); NaN where unknown",
        "Phibar_stderr": "jackknife standard error of Phibar (docs/model.md#monte-carlo); NaN "
        "where the forming region is empty or the error is unknown",
        "D_peak_km_stderr": "jackknife standard error of D_peak_km, each replicate finding its "
        "own peak (docs/model.md#monte-carlo)",
        "Mdot_ratio_stderr": "jackknife standard error of Mdot_ratio, each replicate finding its "
        "own peak (docs/model.md#monte-carlo)",
        "region_samples": "Monte-Carlo samples binned inside the planetesimal-forming region of "
        "level N; -1 where masked or unknown",
        "n_region_samples": "Monte-Carlo samples inside the forming region at the IMF peak level "
        "(0 without a peak, -1 where masked or unknown)",
    }
)

PEAK_STATE = "peak_state"
STORED_NAMES = (*VARIABLES, PEAK_STATE)  # every data variable of the group, in order
#: code -> meaning of ``peak_state`` (CF ``flag_values`` / ``flag_meanings``). 0 is the
#: template's fill value: a region not yet written reads "not_written", never a real state.
PEAK_STATES: dict[int, str] = {
    0: "not_written",
    1: "outside_budget_or_excluded",
    2: "no_peak",
    3: "peak",
    4: "peak_over_mass_limit",
}
"""Since evaluation version 2, 4 means: only an unrestricted peak, beyond the mass-loading limit
(no admissible one); 3: an admissible peak; 2: no level has ``I_P > 0``."""


def peak_state(
    in_budget: np.ndarray, has_forming_probability: np.ndarray, over_mass_limit: np.ndarray
) -> np.ndarray:
    """The ``peak_state`` code of each combination from its three flags (int8)."""
    ib, f, over = (
        np.asarray(x, dtype=bool) for x in (in_budget, has_forming_probability, over_mass_limit)
    )
    return np.select([~ib, ~f, over], [1, 2, 4], default=3).astype(np.int8)


def model_attrs(params: ModelParameters) -> dict[str, float | str]:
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
    error_groups: int = 0,
) -> None:
    """Write the ``imf`` template: dimensions, coordinates and attributes from ``combinations``,
    and the model parameters the run evaluates with (:func:`model_attrs`).

    With ``error_groups >= 2`` the template also holds :data:`ERROR_VARIABLES`, each with an
    ``error_groups`` attribute (the ``G`` of the jackknife).
    """
    # (imported here: a worker's tasks need neither, and they take ~0.5 s to import)
    import dask.array as da
    import xarray as xr

    comb_shape = combinations.shape
    n_st, n_lev = len(St_L), len(levels)
    data_vars: dict[str, tuple[Any, ...]] = {}
    variables = dict(VARIABLES)
    if error_groups >= 2:
        variables.update(ERROR_VARIABLES)
    for name, (per_level, dtype, units, long_name) in variables.items():
        dims = (ST_L_DIM, *COMBINATION_DIMS) + ((LEVEL_DIM,) if per_level else ())
        shape = (n_st, *comb_shape) + ((n_lev,) if per_level else ())
        chunks = (1, *shape[1:])
        data_vars[name] = (
            dims,
            da.zeros(shape, dtype=dtype, chunks=chunks),
            {"units": units, "long_name": long_name, "description": DESCRIPTIONS[name]}
            | ({"error_groups": int(error_groups)} if name in ERROR_VARIABLES else {}),
        )
    data_vars[PEAK_STATE] = (
        (ST_L_DIM, *COMBINATION_DIMS),
        da.zeros((n_st, *comb_shape), dtype=np.int8, chunks=(1, *comb_shape)),
        {
            "long_name": "peak state",
            "description": "why a combination has an IMF peak or not (docs/variables.md#masking)",
            "flag_values": list(PEAK_STATES),
            "flag_meanings": " ".join(PEAK_STATES.values()),
        },
    )
    coords = {
        ST_L_DIM: zarr_io.st_l_coordinate(St_L),
        LEVEL_DIM: zarr_io.level_coordinate(levels),
        **combinations.coords(),
    }
    ds = xr.Dataset(data_vars, coords=coords)
    ds.attrs.update(combinations.attrs())
    ds.attrs.update(model_attrs(model))
    ds.attrs[EVALUATION_VERSION_ATTR] = EVALUATION_VERSION
    ds.attrs[zarr_io.COMPLETE_ATTR] = []
    zarr_io.write_template(ds, store, GROUP)


def stored_values(ev: StokesEvaluation) -> dict[str, np.ndarray]:
    """Every ``imf`` data variable of one ``St_L`` from its evaluation (the spec's order); the
    error variables only when the evaluation estimated them."""
    # (a stored name that is not the evaluation's: the one names table, imf_names)
    out = {name: np.asarray(getattr(ev, EVALUATION_FIELDS.get(name, name))) for name in VARIABLES}
    out[PEAK_STATE] = peak_state(ev.in_budget, ev.has_forming_probability, ev.over_mass_limit)
    for name in ERROR_VARIABLES:
        value = getattr(ev, name)
        if value is not None:
            out[name] = np.asarray(value)
    return out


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
    root = zarr_io.open_root(as_path(store), mode="r")
    return f"{GROUP}/I_P_stderr" in root


def store_order(store: Path, combinations: CombinationGrid) -> list[np.ndarray]:
    """Per combination dimension, the evaluation's index of each stored coordinate label."""
    order = []
    for dim in COMBINATION_DIMS:
        evaluated = {v: k for k, v in enumerate(combinations.axis_values(dim))}
        stored = zarr_io.open_array(store, f"{GROUP}/{dim}", mode="r")[:]
        names = dim == THRESHOLD_AXIS.name  # variant names; the other dimensions are numbers
        labels = [str(v) if names else float(v) for v in np.asarray(stored).ravel()]
        order.append(np.asarray([evaluated[v] for v in labels], dtype=np.int64))
    return order


def write_evaluation(
    store: Path, St_L: float, ev: StokesEvaluation, combinations: CombinationGrid
) -> None:
    """Write one ``St_L``'s evaluation into its own region (whole chunks), every value placed by
    its labels (the evaluation is in the spec's order, the store ascending), and record each
    variable's checksum in the integrity manifest."""
    st_index = zarr_io.st_l_position(store, GROUP, St_L)  # the store's (ascending) position
    order = store_order(store, combinations)
    checksums = {}
    for name, values in stored_values(ev).items():
        for axis, index in enumerate(order):
            values = np.take(values, index, axis=axis)
        arr = zarr_io.open_array(store, f"{GROUP}/{name}")
        values = np.asarray(values, dtype=arr.dtype)
        arr[st_index] = values
        checksums[name] = integrity.content_checksum(values)
    if integrity.has_manifest(store):
        integrity.record_imf_checksums(store, st_index, checksums)
