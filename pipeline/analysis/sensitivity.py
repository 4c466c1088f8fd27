"""Sensitivity across runs: stack runs that differ in one model parameter (``open_runs``).

HC20 bracket several model parameters (We* "somewhere between 1 and 10", Gamma, the multiplier
widths; :mod:`pipeline.model.parameters`). A run has one value of each, so a sensitivity study is
several runs of one spec that differ only in that ``[model]`` value (and in their names).
:func:`open_runs` checks exactly that, from the canonical spec each store records (its TOML
read key by key, the ``[model]`` table with its defaults filled in), and returns
their ``imf`` (or ``cascade``) groups as one lazy dataset with a new dimension along the
parameter. Runs that differ in anything else would make the new dimension lie about what
changed, so they are refused with the differing keys named.
"""

from __future__ import annotations

import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pipeline.model.parameters import (
    CHOICE_PARAMETERS,
    PARAMETER_DOCS,
    PARAMETER_NAMES,
    ModelParameters,
)
from pipeline.store import catalog, run_store, vocabulary
from pipeline.store.reader import RunReader, RunReadError

if TYPE_CHECKING:
    import os

    import xarray as xr

__all__ = ["RunsDifferError", "differing_keys", "open_runs", "spec_items"]

GROUPS = (vocabulary.IMF_GROUP, vocabulary.CASCADE_GROUP)


class RunsDifferError(ValueError):
    """Runs cannot be stacked: they differ in more than one model parameter, in something else
    than a model parameter, or in nothing at all; the message names the keys."""


def spec_items(canonical_toml: str) -> dict[str, Any]:
    """Every identity value of a canonical spec as ``{dotted key: value}``, model parameters
    included with their defaults (``model.We_star`` ...), lists as tuples; ``name`` left out.

    ``canonical_toml`` is ``SweepSpec.canonical_toml()``, as a store's ``spec`` attribute holds
    it. Raises ``ValueError`` if it is not TOML or its ``[model]`` table is invalid.
    """
    doc = tomllib.loads(canonical_toml)
    doc.pop("name", None)
    # [model] is written only when some value is not the default: fill in the defaults
    model = ModelParameters.from_mapping(doc.pop("model", {}))
    out: dict[str, Any] = {}

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, dict):
            for k, v in value.items():
                walk(f"{prefix}.{k}" if prefix else k, v)
        elif isinstance(value, list):
            out[prefix] = tuple(_freeze(v) for v in value)
        else:
            out[prefix] = value

    walk("", doc)
    for k, v in model.as_dict().items():
        out[f"model.{k}"] = v
    return out


def _freeze(value: Any) -> Any:
    if isinstance(value, dict):
        return tuple(sorted((k, _freeze(v)) for k, v in value.items()))
    if isinstance(value, list):
        return tuple(_freeze(v) for v in value)
    return value


def differing_keys(canonical_specs: Sequence[str]) -> list[str]:
    """Dotted keys whose values are not the same in every canonical spec (``name`` is not
    compared), sorted."""
    items = [spec_items(s) for s in canonical_specs]
    keys = sorted(set().union(*items))
    missing = object()
    return [k for k in keys if len({repr(i.get(k, missing)) for i in items}) > 1]


@dataclass(frozen=True)
class _Run:
    reader: RunReader
    name: str
    spec: str  # canonical TOML
    model: ModelParameters


def _read_run(reader: RunReader) -> _Run:
    """The run's name, canonical spec and model parameters, from the stored spec (the reader
    checked it is bound to the run's hash and its identity attributes to their checksums)."""
    try:
        spec = vocabulary.stored_spec_text(reader.attrs)
        doc = vocabulary.stored_spec(reader.attrs)
        model = ModelParameters.from_mapping(doc.get("model", {}))
        return _Run(reader, str(doc["name"]), spec, model)
    except (KeyError, ValueError, TypeError) as err:
        raise run_store.RunStoreError(
            f"{reader.store}: cannot read the stored spec: {err}"
        ) from None


def open_runs(
    runs: Sequence[str | os.PathLike[str]],
    dim: str | None = None,
    *,
    group: str = vocabulary.IMF_GROUP,
    catalog_dir: str | os.PathLike[str] | None = None,
) -> xr.Dataset:
    """Stack runs that differ in exactly one model parameter into one lazy dataset.

    ``runs`` are catalog names or paths to ``RUN.zarr`` stores (at least two, all complete).
    Their specs must agree in every key but ``name`` and one ``[model]`` parameter; that
    parameter becomes the new dimension, named ``dim`` (default: the parameter's own key, e.g.
    ``"We_star"``; ``dim`` may also be a name of the user's), with the runs sorted by its value.
    The arrays stay dask-backed (nothing is loaded). The result's attributes name the parameter
    (``sensitivity_parameter``) and the runs (``runs``); attributes that differ between the runs
    (the run's ``model_<key>``) are dropped. Raises :class:`RunsDifferError` naming the keys
    when the runs differ otherwise, ``ValueError`` for bad arguments; a damaged run raises
    :class:`~pipeline.store.integrity.DamagedRunError` (each run is checked as
    :func:`pipeline.open_run` checks it).
    """
    if group not in GROUPS:
        raise ValueError(f"group must be one of {', '.join(map(repr, GROUPS))}, got {group!r}")
    if isinstance(runs, str | bytes) or len(runs) < 2:
        raise ValueError("open_runs needs a sequence of at least two runs")
    stores = [catalog.resolve_store(str(r), catalog_dir) for r in runs]
    read: list[_Run] = []
    try:
        for store in stores:
            read.append(_open(store))
        return _stack(read, dim, group)
    except BaseException:
        for run in read:
            run.reader.close()
        raise


def _open(store: Path) -> _Run:
    """One run through the one door (its records and ``imf`` regions checked), complete."""
    try:
        reader = RunReader(store)
    except RunReadError as err:
        raise run_store.RunStoreError(str(err)) from None
    try:
        run = _read_run(reader)
        if reader.status != "complete":
            raise RunsDifferError(
                f"run {run.name!r} ({store}) is not complete (status {reader.status!r})"
            )
    except BaseException:
        reader.close()
        raise
    return run


def _stack(read: list[_Run], dim: str | None, group: str) -> xr.Dataset:
    """:func:`open_runs` once every run is open and complete; the readers (and the stores'
    shared locks) are held until the stacked dataset is closed or collected."""
    import weakref

    import numpy as np
    import xarray as xr

    names = [r.name for r in read]
    if len(set(names)) != len(names):
        raise RunsDifferError(f"the same run is given twice: {', '.join(names)}")
    diff = differing_keys([r.spec for r in read])
    if not diff:
        raise RunsDifferError(
            f"runs {', '.join(names)} do not differ in any model parameter; nothing to stack"
        )
    if len(diff) > 1 or not diff[0].startswith("model."):
        raise RunsDifferError(
            f"runs {', '.join(names)} must differ in exactly one model parameter "
            f"(one of {', '.join('model.' + k for k in PARAMETER_NAMES)}) and in nothing else "
            f"but name; they differ in {', '.join(diff)}"
        )
    key = diff[0].removeprefix("model.")
    if dim is None:
        dim = key
    elif dim in PARAMETER_NAMES and dim != key:
        raise RunsDifferError(
            f"dim {dim!r} is a model parameter the runs share; they differ in model.{key}"
        )
    values = [getattr(r.model, key) for r in read]
    order = sorted(range(len(read)), key=lambda k: values[k])
    datasets = [read[k].reader.group_dataset(group) for k in order]
    if dim in datasets[0].variables or dim in datasets[0].dims:
        raise ValueError(f"dim {dim!r} is already a name in the {group!r} group; choose another")
    units, long_name = PARAMETER_DOCS[key]
    coord = xr.DataArray(
        # (threshold_location and peak_rule are names: a string coordinate)
        np.array([values[k] for k in order], dtype=str if key in CHOICE_PARAMETERS else np.float64),
        dims=(dim,),
        name=dim,
        attrs={"units": units, "long_name": long_name, "model_parameter": key},
    )
    stacked = xr.concat(
        datasets, dim=coord, data_vars="all", coords="minimal", combine_attrs="drop_conflicts"
    )
    stacked[dim].attrs.update(coord.attrs)
    stacked.attrs["sensitivity_parameter"] = key
    stacked.attrs["runs"] = [names[k] for k in order]
    readers = [r.reader for r in read]

    def close() -> None:
        for reader in readers:
            reader.close()

    weakref.finalize(stacked, close)
    stacked.set_close(close)
    return stacked
