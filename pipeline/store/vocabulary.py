"""The store's vocabulary: every name a run's files and zarr groups are spelled with, once.

A run of spec ``NAME`` in directory ``DIR`` is ``DIR/NAME.zarr`` (a zarr v3 group), its finished
Monte-Carlo shard files ``DIR/NAME.shards`` and its lock file ``DIR/NAME.lock``
(docs/README.md#data-flow). Inside the store, the ``cascade`` group holds the cube over
``(St_L, N, log10_C, log10_S)`` and the ``imf`` group the results over ``St_L``, the combination
dimensions and ``N`` (docs/variables.md#layout). The root attributes hold the canonical spec
(:func:`stored_spec` is its one reader), its hash and the status; the ``imf`` group's attributes
hold each model parameter as ``model_<key>``.

Writers, readers, figures and the analysis take these names from here; the combination
dimensions are the model's (:data:`pipeline.model.combinations.COMBINATION_DIMS`), re-exported.
Imports nothing heavier than the model's combination axes (numpy; no zarr, xarray or dask).
:mod:`pipeline.figures.names` spells the selector names out instead, to keep ``cascade --help``
free of numpy; tests/store/test_vocabulary.py holds the two equal.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pipeline.model.combinations import COMBINATION_DIMS
from pipeline.store.location import as_path

__all__ = [
    "CASCADE_GROUP",
    "COMBINATION_DIMS",
    "COMPLETE_ATTR",
    "CUBE_AXES",
    "IMF_GROUP",
    "INTEGRITY_RECORDS_ATTR",
    "LEVEL_DIM",
    "LOCK_SUFFIX",
    "LOG10_C_DIM",
    "LOG10_S_DIM",
    "MODEL_ATTR_PREFIX",
    "N_SAMPLES",
    "SELECTOR_DIMS",
    "SHARDS_SUFFIX",
    "SPEC_ATTR",
    "SPEC_HASH_ATTR",
    "STATUS_ATTR",
    "STORE_SUFFIX",
    "ST_L_DIM",
    "THRESHOLD_DIM",
    "creating_path",
    "lock_path",
    "reevaluation_path",
    "run_name_of",
    "shard_dir",
    "store_path",
    "stored_spec",
    "stored_spec_text",
]

# ------------------------------------------------------------------ groups

#: The cube: the one-point distribution per ``(St_L, N)`` (docs/variables.md#cascade-group).
CASCADE_GROUP = "cascade"
#: The results: IMF and peaks per combination (docs/variables.md#imf-group).
IMF_GROUP = "imf"
#: A radial sweep's results per distance (docs/variables.md#radial-group).
RADIAL_GROUP = "radial"

# ------------------------------------------------------------------ dimensions

#: Stokes number at the largest eddy scale; both groups' first dimension.
ST_L_DIM = "St_L"
#: Cascade level.
LEVEL_DIM = "N"
#: The cube's bin axes: log10 of the concentration factor C = Phi/<Phi> and of the enstrophy
#: factor S.
LOG10_C_DIM = "log10_C"
LOG10_S_DIM = "log10_S"
CUBE_AXES = (LOG10_C_DIM, LOG10_S_DIM)
#: The threshold variant: the last of :data:`COMBINATION_DIMS`.
THRESHOLD_DIM = COMBINATION_DIMS[-1]
#: Every dimension that identifies one evaluated combination.
SELECTOR_DIMS = (ST_L_DIM, *COMBINATION_DIMS)

# ------------------------------------------------------------------ variables

#: Samples generated per ``(St_L, N)`` of a Monte-Carlo cube.
N_SAMPLES = "n_samples"

# ------------------------------------------------------------------ attributes

#: Root attributes: the canonical spec (TOML), its hash (the run's identity) and the status.
SPEC_ATTR = "spec"
SPEC_HASH_ATTR = "spec_hash"
STATUS_ATTR = "status"
#: Root attribute: the integrity records the code that created the store writes with its
#: template (JSON list; :func:`pipeline.store.integrity.records.required_records`).
INTEGRITY_RECORDS_ATTR = "integrity_records"
#: Group attribute: the ``St_L`` labels whose region of the group is fully written.
COMPLETE_ATTR = "complete_St_L"
#: ``imf`` group attributes ``model_<key>``: the model parameters the results were evaluated with.
MODEL_ATTR_PREFIX = "model_"

# ------------------------------------------------------------------ files beside a store

STORE_SUFFIX = ".zarr"
SHARDS_SUFFIX = ".shards"
LOCK_SUFFIX = ".lock"


def store_path(store_dir: str | Path, name: str) -> Path:
    """The store of run ``name`` in ``store_dir``: ``DIR/<name>.zarr``."""
    return as_path(store_dir) / f"{name}{STORE_SUFFIX}"


def run_name_of(store: str | Path) -> str:
    """The run's file name stem: ``<name>`` of ``DIR/<name>.zarr`` (the whole name otherwise)."""
    return as_path(store).name.removesuffix(STORE_SUFFIX)


def shard_dir(store: str | Path) -> Path:
    """The shard-file directory of a store ``DIR/<name>.zarr``: ``DIR/<name>.shards``."""
    store = as_path(store)
    return store.with_name(run_name_of(store) + SHARDS_SUFFIX)


def lock_path(store: str | Path) -> Path:
    """The lock file of a store ``DIR/<name>.zarr``: ``DIR/<name>.lock``."""
    store = as_path(store)
    return store.with_name(run_name_of(store) + LOCK_SUFFIX)


def reevaluation_path(store: str | Path) -> Path:
    """Where a re-evaluation writes a store's new results before swapping them in:
    ``DIR/.<name>.zarr.reevaluation`` (beside the store, on its filesystem, so the swap is a
    rename; outside it, so zarr never lists it as part of the run; pipeline.store.imf_swap)."""
    store = as_path(store)
    return store.with_name(f".{store.name}.reevaluation")


def creating_path(store: str | Path) -> Path:
    """Where a store's template is written before it is renamed into place:
    ``DIR/.<name>.zarr.creating`` (so a half-written template is never taken for a store)."""
    store = as_path(store)
    return store.with_name(f".{store.name}.creating")


# ------------------------------------------------------------------ the stored spec


def stored_spec_text(attrs: Mapping[str, Any]) -> str:
    """The canonical spec (TOML) a run's root attributes record (``KeyError`` if none)."""
    return str(attrs[SPEC_ATTR])


def stored_spec(attrs: Mapping[str, Any]) -> dict[str, Any]:
    """The canonical spec a run's root attributes record, parsed into plain dicts.

    Raises ``KeyError`` when the attributes hold no spec and ``tomllib.TOMLDecodeError`` (a
    ``ValueError``) when it is not TOML; callers name the store in their own message.
    """
    return tomllib.loads(stored_spec_text(attrs))
