"""The checksum manifest (the ``integrity`` group) and the check of completed regions through
zarr: mass identity and checksum of every cube plane, checksum of every imf region."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple, TypeVar

import numpy as np
import zarr

from pipeline.store import zarr_io
from pipeline.store.integrity.checksums import (
    CASCADE_CHECKSUM,
    GROUP,
    IMF_CHECKSUM,
    Damage,
    DamagedRunError,
    _content_problem,
    _error,
    _read,
    content_checksum,
    exact_plane_problem,
    montecarlo_plane_problem,
    plane_checksum,
)
from pipeline.store.location import as_path
from pipeline.store.vocabulary import CASCADE_GROUP, IMF_GROUP, LEVEL_DIM, ST_L_DIM

log = logging.getLogger(__name__)
_T = TypeVar("_T")

# ---------------------------------------------------------------- the manifest group


def create_manifest(
    store: Path, St_L: Sequence[float], levels: Sequence[int], imf_variables: Sequence[str]
) -> None:
    """Write the ``integrity`` group's template (no checksum recorded yet)."""
    import dask.array as da
    import xarray as xr

    n_st, n_lev, n_var = len(St_L), len(levels), len(imf_variables)
    ds = xr.Dataset(
        {
            CASCADE_CHECKSUM: (
                (ST_L_DIM, LEVEL_DIM),
                da.zeros((n_st, n_lev), dtype=np.uint64, chunks=(1, n_lev)),
                {"long_name": "CRC-32C (+2^32) of each cube plane and its per-level values"},
            ),
            IMF_CHECKSUM: (
                (ST_L_DIM, "imf_variable"),
                da.zeros((n_st, n_var), dtype=np.uint64, chunks=(1, n_var)),
                {"long_name": "CRC-32C (+2^32) of each imf variable's St_L region"},
            ),
        },
        coords={
            # ascending, as in the cube and imf groups: one position per St_L label in all three
            ST_L_DIM: (ST_L_DIM, np.sort(np.asarray(St_L, dtype=np.float64)), {"units": "1"}),
            "N": ("N", np.asarray(levels, dtype=np.int64), {"units": "1"}),
            "imf_variable": (
                "imf_variable",
                np.array(list(imf_variables), dtype=object),
                {"long_name": "variable of the imf group"},
            ),
        },
    )
    ds.attrs["description"] = (
        "written by the task that writes each region; `cascade verify` compares them"
    )
    zarr_io.write_template(ds, store, GROUP)


def replace_imf_manifest(store: Path, imf_variables: Sequence[str]) -> None:
    """Replace the ``imf`` part of the manifest (variable names, no checksum recorded) for a
    re-evaluated ``imf`` group of another variable set
    (:func:`pipeline.sweep.reuse.reevaluate_store`); the cube's checksums are kept."""

    root = zarr_io.open_root(as_path(store), mode="r+")
    group = root[GROUP]
    assert isinstance(group, zarr.Group)
    cascade_sums = group[CASCADE_CHECKSUM]
    assert isinstance(cascade_sums, zarr.Array)
    n_st = int(cascade_sums.shape[0])
    for name in (IMF_CHECKSUM, "imf_variable"):
        if name in group:
            del group[name]
    names = group.create_array(
        "imf_variable", shape=(len(imf_variables),), dtype=str, dimension_names=("imf_variable",)
    )
    names[:] = np.array(list(imf_variables), dtype=str)
    names.attrs["long_name"] = "variable of the imf group"
    checksum = group.create_array(
        IMF_CHECKSUM,
        shape=(n_st, len(imf_variables)),
        chunks=(1, len(imf_variables)),
        dtype=np.uint64,
        fill_value=0,
        dimension_names=(ST_L_DIM, "imf_variable"),
    )
    checksum.attrs["long_name"] = "CRC-32C (+2^32) of each imf variable's St_L region"


def has_manifest(store: Path) -> bool:
    return (as_path(store) / GROUP / CASCADE_CHECKSUM / "zarr.json").exists()


def record_cascade_checksums(store: Path, st_index: int, checksums: np.ndarray) -> None:
    """Record the plane checksums of one ``St_L`` (its own chunk of the manifest)."""
    arr = zarr_io.open_array(store, f"{GROUP}/{CASCADE_CHECKSUM}")
    arr[st_index] = np.asarray(checksums, dtype=np.uint64)


def record_imf_checksums(store: Path, st_index: int, checksums: dict[str, np.uint64]) -> None:
    """Record the checksum of each imf variable's region of one ``St_L``."""
    names = [str(v) for v in np.asarray(_read(store, f"{GROUP}/imf_variable")[:]).ravel()]
    arr = zarr_io.open_array(store, f"{GROUP}/{IMF_CHECKSUM}")
    arr[st_index] = np.array([checksums[n] for n in names], dtype=np.uint64)


class PerLevelArrays(NamedTuple):
    """A cube region's per-level arrays, as its mass identities and checksums use them."""

    n_samples: np.ndarray  # Monte Carlo: samples, under- and overflow per level (else empty)
    under: np.ndarray
    over: np.ndarray
    off: np.ndarray  # Monte Carlo: off-grid counts; exact: off-grid probability
    has_off: bool  # False for Monte-Carlo stores written before off_grid was counted
    arrays: list[np.ndarray]  # the ones entering the plane checksum, in its order


def read_per_level_arrays(store: Path, st_index: int, method: str) -> PerLevelArrays:
    """The per-level arrays of region ``st_index`` (raises if one cannot be read)."""
    empty = np.zeros(0)
    if method == "montecarlo":
        n_samples = np.asarray(_read(store, "cascade/n_samples")[st_index])
        under = np.asarray(_read(store, "cascade/underflow")[st_index])
        over = np.asarray(_read(store, "cascade/overflow")[st_index])
        # stores written before off_grid was counted: only its bounds can be checked
        has_off = (store / CASCADE_GROUP / "off_grid" / "zarr.json").exists()
        off = np.asarray(_read(store, "cascade/off_grid")[st_index]) if has_off else empty
        arrays = [n_samples, under, over] + ([off] if has_off else [])
        return PerLevelArrays(n_samples, under, over, off, has_off, arrays)
    off = np.asarray(_read(store, "cascade/off_grid_probability")[st_index])
    return PerLevelArrays(empty, empty, empty, off, True, [off])


def verify_cascade_region(
    store: Path, st_index: int, positions: Sequence[int] | None = None
) -> list[Damage]:
    """Mass identity and checksum of every plane of one ``St_L`` of the cube (of the planes at
    the level positions ``positions`` only, when given: what a reader is about to read)."""
    store = as_path(store)
    St_L = float(np.asarray(_read(store, "cascade/St_L")[st_index]))
    levels = np.asarray(_read(store, "cascade/N")[:])
    method = str(zarr_io.open_root(store, mode="r")[CASCADE_GROUP].attrs["method"])
    manifest = has_manifest(store)
    out: list[Damage] = []

    def damage(k: int | None, what: str) -> None:
        out.append(
            Damage(CASCADE_GROUP, st_index, St_L, None if k is None else int(levels[k]), what)
        )

    recorded = None
    name = "cascade/counts" if method == "montecarlo" else "cascade/probability"
    try:
        if manifest:
            recorded = np.asarray(_read(store, f"{GROUP}/{CASCADE_CHECKSUM}")[st_index])
        n_samples, under, over, off, has_off, per_level = read_per_level_arrays(
            store, st_index, method
        )
        data = _read(store, name)
    except Exception as err:  # an undecodable per-St_L array: the whole region is damaged
        damage(None, f"cannot read the region's per-level arrays ({type(err).__name__}: {err})")
        return out
    for k in range(levels.size) if positions is None else positions:
        try:
            plane = np.asarray(data[st_index, k])
        except Exception as err:
            damage(k, f"{name}: chunk cannot be decoded ({type(err).__name__}: {err})")
            continue
        if method == "montecarlo":
            problem = montecarlo_plane_problem(
                int(plane.sum(dtype=np.uint64)),
                int(n_samples[k]),
                int(off[k]) if has_off else None,
                under[k],
                over[k],
            )
        else:
            problem = exact_plane_problem(
                float(plane.sum(dtype=np.float64)), float(off[k]), plane.dtype
            )
        if problem:
            damage(k, problem)
        if recorded is not None:
            if recorded[k] == 0:
                damage(k, f"no checksum recorded in {GROUP}/{CASCADE_CHECKSUM}")
            elif plane_checksum(plane, *(p[k] for p in per_level)) != recorded[k]:
                damage(k, _content_problem(store, name, data, (st_index, k, 0, 0)))
    return out


def verify_imf_region(store: Path, st_index: int) -> list[Damage]:
    """Checksum of every imf variable's region of one ``St_L``."""
    return _verify_imf_regions(as_path(store), [int(st_index)])


def _verify_imf_regions(store: Path, st_indices: Sequence[int]) -> list[Damage]:
    """Checksums of the imf regions ``st_indices``: each array is opened once and read in one
    call for all of them (``open_run`` verifies every region; opening and reading per region
    cost several times the checksums), per region only where that read fails."""
    if not has_manifest(store) or not len(st_indices):
        return []
    # (every array opened, then read, in one trip to zarr's event loop: one trip per array cost
    # most of an open_run)
    index_paths = ["imf/St_L", f"{GROUP}/imf_variable", f"{GROUP}/{IMF_CHECKSUM}"]
    index_arrays = [_raise_error(a) for a in zarr_io.open_arrays(store, index_paths)]
    St_L, names_values, recorded = (_raise_error(v) for v in zarr_io.read_arrays(index_arrays))
    names = [str(v) for v in np.asarray(names_values).ravel()]
    paths = [f"imf/{name}" for name in names]
    opened = zarr_io.open_arrays(store, paths)
    readable = [a for a in opened if not isinstance(a, Exception)]
    read = iter(zarr_io.read_arrays(readable))
    out = []
    for j, (path, arr) in enumerate(zip(paths, opened, strict=True)):
        if isinstance(arr, Exception):  # its metadata is unreadable: every region is damaged
            what = f"{path}: cannot be opened ({_error(arr)})"
            out += [Damage(IMF_GROUP, i, float(St_L[i]), None, what) for i in st_indices]
            continue
        values_read = next(read)
        # some chunk is undecodable: find which, region by region
        whole = None if isinstance(values_read, Exception) else values_read
        for i in st_indices:
            want = recorded[i, j]
            if want == 0:
                out.append(
                    Damage(IMF_GROUP, i, float(St_L[i]), None, f"{path}: no checksum recorded")
                )
                continue
            try:
                values = whole[i] if whole is not None else np.asarray(arr[i])
            except Exception as err:
                what = f"{path}: chunk cannot be decoded ({type(err).__name__}: {err})"
                out.append(Damage(IMF_GROUP, i, float(St_L[i]), None, what))
                continue
            if content_checksum(values) != want:
                coords = (i,) + (0,) * (arr.ndim - 1)
                what = _content_problem(store, path, arr, coords)
                out.append(Damage(IMF_GROUP, i, float(St_L[i]), None, what))
    # in region order, as verifying them one by one reports them
    return sorted(out, key=lambda d: d.st_index)


def _raise_error(result: _T | Exception) -> _T:
    if isinstance(result, Exception):
        raise result
    return result


def raise_if_imf_damaged(store: Path) -> None:
    """Raise DamagedRunError naming every damaged completed region of the ``imf`` group."""
    store = as_path(store)
    if not has_manifest(store):
        return
    done = zarr_io.completed_flags(store, IMF_GROUP)
    damage = _verify_imf_regions(store, [int(i) for i in np.flatnonzero(done)])
    if damage:
        raise DamagedRunError(
            f"{store}: damaged: "
            + "; ".join(d.describe() for d in damage)
            + ". `cascade run` of its spec recomputes them (or open with verify=False)"
        )


def verify_store(store: Path) -> tuple[list[Damage], dict[str, np.ndarray]]:
    """Check every completed region of a run; return ``(damage, completion flags per group)``."""
    store = as_path(store)
    done = {g: zarr_io.completed_flags(store, g) for g in (CASCADE_GROUP, IMF_GROUP)}
    damage: list[Damage] = []
    for i in np.flatnonzero(done[CASCADE_GROUP]):
        damage += verify_cascade_region(store, int(i))
    damage += _verify_imf_regions(store, [int(i) for i in np.flatnonzero(done[IMF_GROUP])])
    return damage, done
