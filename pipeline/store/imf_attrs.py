"""What an ``imf`` group says about how it was evaluated: its evaluation version, its model
parameters and the three facts of :mod:`pipeline.model.forming` (docs/thresholds.md#versions).

Light on imports (numpy, xarray, zarr): the reader, the catalog and ``verify`` use it without
loading dask or numba.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pipeline.model import forming
from pipeline.model.forming import EVALUATION_VERSION
from pipeline.model.parameters import CHOICE_PARAMETERS, PARAMETER_NAMES, ModelParameters
from pipeline.store import imf_names, zarr_io
from pipeline.store.location import as_path
from pipeline.store.vocabulary import (  # MODEL_ATTR_PREFIX re-exported
    IMF_GROUP,
    LEVEL_DIM,
    MODEL_ATTR_PREFIX,
)

if TYPE_CHECKING:  # (annotations only: `cascade verify` reads attributes without xarray)
    import xarray as xr

GROUP = IMF_GROUP

__all__ = [
    "EVALUATION_VERSION",
    "EVALUATION_VERSION_ATTR",
    "evaluation_version_of",
    "model_parameters_of",
    "outdated_message",
    "store_evaluation_version",
    "stored_forming_facts",
]


EVALUATION_VERSION_ATTR = "evaluation_version"


def evaluation_version_of(imf_attrs: dict[str, Any]) -> int:
    """The evaluation version an ``imf`` group's results were computed with (1 when the group
    predates the record; :data:`pipeline.model.evaluation.EVALUATION_VERSION`)."""
    return int(imf_attrs.get(EVALUATION_VERSION_ATTR, 1))


def store_evaluation_version(store: Path) -> int | None:
    """The evaluation version of ``store``'s ``imf`` group, or None without one."""
    root = zarr_io.open_root(as_path(store), mode="r")
    if GROUP not in root:
        return None
    return evaluation_version_of(dict(root[GROUP].attrs))


def stored_forming_facts(ds: xr.Dataset) -> forming.FormingFacts:
    """The three facts of :mod:`pipeline.model.forming` of an ``imf`` dataset (``St_L`` x the
    combination dimensions): stored since evaluation version 2 (under the names of
    :mod:`pipeline.store.imf_names`, which changed in version 3), derived for older stores from
    what they hold (their peak was the admissible one unless ``over_mass_limit``; the rate band
    is then the default). Arrays, in the dataset's dimension order."""
    names = imf_names.stored_fact_names(evaluation_version_of(dict(ds.attrs)))
    if names is not None and all(n in ds for n in names.values()):
        return forming.FormingFacts(
            *(np.asarray(ds[names[fact]].values, dtype=bool) for fact in forming.FORMING_FACTS)
        )
    in_budget = np.asarray(ds["in_budget"].values, dtype=bool)
    any_level = np.asarray((ds["I_P"] > 0).any(LEVEL_DIM).values, dtype=bool)
    # version 1: a peak existed wherever some level had I_P > 0; it was the admissible one
    # unless every such level was over the limit (then it was flagged over_mass_limit)
    old_peak = np.asarray(ds["forms_planetesimals"].values, dtype=bool)
    over = np.asarray(ds["over_mass_limit"].values, dtype=bool)
    band = model_parameters_of(dict(ds.attrs)).rate_band
    return forming.forming_facts(
        any_level & in_budget,
        old_peak & ~over & in_budget,
        np.asarray(ds["Mdot_ratio"].values, dtype=np.float64),
        band,
    )


def model_parameters_of(imf_attrs: dict[str, Any]) -> ModelParameters:
    """The model parameters an ``imf`` group records (``model_<key>`` attributes); keys it does
    not record take the value that version of the evaluation used (docs/thresholds.md)."""
    values: dict[str, Any] = {}
    for key in PARAMETER_NAMES:
        name = f"{MODEL_ATTR_PREFIX}{key}"
        if name in imf_attrs:
            raw = imf_attrs[name]
            values[key] = raw if key in CHOICE_PARAMETERS else float(raw)
    if "phi_limit" in imf_attrs and "phi_limit" not in values:
        values["phi_limit"] = float(imf_attrs["phi_limit"])
    if evaluation_version_of(imf_attrs) < 2:
        # before version 2 the thresholds were taken at a_o as printed; the peak rule of version
        # 1 is "levels" with a fallback to the flagged global peak (stored_forming_facts)
        values.setdefault("threshold_location", "reference")
        values.setdefault("peak_rule", "levels")
    return ModelParameters(**values)


def outdated_message(store: Path, version: int) -> str:
    """One line saying that ``store``'s results are of another evaluation version, and what to
    do (``cascade reevaluate`` re-evaluates them from the stored cube without solving)."""
    return (
        f"{store}: results of evaluation version {version}, this code evaluates with version "
        f"{EVALUATION_VERSION} (docs/thresholds.md#versions); re-evaluate them from the stored "
        f"cube with `cascade reevaluate {store}` (no solving)"
    )
