"""Canonical digests of a run store, to prove a refactor left every stored value bit-identical.

A digest is one sha256 per variable and per coordinate of the ``cascade`` and ``imf`` groups,
computed on canonicalised arrays: every dimension coordinate sorted ascending (labels, not
positions, decide alignment), dimensions in name order, variables by name, NaN written as one
bit pattern. Renaming nothing and reordering anything (axes, variables, coordinate values) leaves
the digest unchanged; changing any value changes it.

Regenerate the golden file from a reference store (recorded on main before a refactor):

    .venv/bin/python -m tests.golden REF.zarr tests/data/quickstart_golden.json [--adjust-I_P_peak]

``--adjust-I_P_peak`` applies the one intended behaviour change of the architecture refactor to
the reference: ``I_P_peak`` is NaN (not 0.0) for combinations that form no planetesimals.
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import numpy as np
import xarray as xr

GROUPS = ("cascade", "imf")


def _canonical_bytes(da: xr.DataArray) -> bytes:
    values = np.asarray(da.values)
    if values.dtype.kind == "f":
        values = np.where(np.isnan(values), np.nan, values)  # one NaN bit pattern
    if values.dtype.kind in "OUT":
        return json.dumps([str(v) for v in values.ravel()]).encode()
    return np.ascontiguousarray(values).tobytes()


def _sha(da: xr.DataArray) -> str:
    h = hashlib.sha256()
    values = np.asarray(da.values)
    kind = "str" if values.dtype.kind in "OUT" else values.dtype.str
    h.update(json.dumps({"dims": list(da.dims), "shape": list(da.shape), "dtype": kind}).encode())
    h.update(_canonical_bytes(da))
    return h.hexdigest()


def canonical_dataset(ds: xr.Dataset) -> xr.Dataset:
    """``ds`` with every indexed dimension sorted ascending and dimensions in name order."""
    for dim in sorted(ds.indexes):
        labels = np.asarray(ds[dim].values)
        if labels.dtype.kind in "OUT":  # strings (object or StringDType): sort as text
            order = np.array(sorted(range(labels.size), key=lambda k: str(labels[k])))
        else:
            order = np.argsort(labels, kind="stable")
        ds = ds.isel({dim: order})
    return ds.transpose(*sorted(ds.dims))


def store_digest(store: str | Path, groups: tuple[str, ...] = GROUPS) -> dict[str, dict[str, str]]:
    """``{group: {name: sha256}}`` for every data variable and coordinate of ``groups``."""
    return {
        group: dataset_digest(xr.open_zarr(str(store), group=group, chunks=None))
        for group in groups
    }


def dataset_digest(ds: xr.Dataset) -> dict[str, str]:
    """``{name: sha256}`` for every data variable and coordinate of ``ds``, canonicalised."""
    ds = canonical_dataset(ds)
    names = sorted([*ds.data_vars, *ds.coords], key=str)
    return {str(name): _sha(ds[name]) for name in names}


def adjust_I_P_peak(ds: xr.Dataset) -> xr.Dataset:
    """The refactor's one intended change: ``I_P_peak`` NaN where nothing forms."""
    ds = ds.copy()
    ds["I_P_peak"] = ds["I_P_peak"].where(ds["forms_planetesimals"])
    return ds


def reference_digest(
    store: str | Path, adjust: bool, groups: tuple[str, ...] = GROUPS
) -> dict[str, dict[str, str]]:
    """:func:`store_digest` of a reference store, with the intended change applied if asked."""
    digest = store_digest(store, groups)
    if adjust and "imf" in groups:
        imf = canonical_dataset(
            adjust_I_P_peak(xr.open_zarr(str(store), group="imf", chunks=None))
        )
        digest["imf"]["I_P_peak"] = _sha(imf["I_P_peak"])
    return digest


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("store")
    parser.add_argument("output")
    parser.add_argument("--adjust-I_P_peak", dest="adjust", action="store_true")
    args = parser.parse_args()
    digest = reference_digest(args.store, args.adjust)
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    Path(args.output).write_text(json.dumps(digest, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()
