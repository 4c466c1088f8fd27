"""Stored-bytes fingerprints: a CRC-32C of each cube file as stored, checked without decoding."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import google_crc32c
import numpy as np
import zarr

from pipeline.store import zarr_io
from pipeline.store.integrity.checksums import (
    _RECORDED,
    CASCADE_CHECKSUM,
    GROUP,
    UnreadableFileError,
    _chunk_file,
    _read,
)
from pipeline.store.location import as_path, zarr_store
from pipeline.store.vocabulary import CASCADE_GROUP, LEVEL_DIM, ST_L_DIM

log = logging.getLogger(__name__)

# ---------------------------------------------------------------- fast checks
# (docs/integrity-checks.md)
#
# Two additions that make the checks above cost what reading the store costs, not more:
#
# * Decoding in parallel (:func:`verify_run`): the cube's planes are read as whole shard files
#   and their inner chunks decoded by blosc directly (it releases the GIL), in a thread pool,
#   with the same mass identity and checksum per plane as :func:`verify_cascade_region`, which
#   decodes through zarr one inner chunk at a time. Only the written inner chunks are decoded
#   (the rest of a plane is the fill value); a layout other than the cube's goes through zarr.
# * Stored-bytes fingerprints: a CRC-32C of each plane's shard file as stored (no decoding),
#   and one of each region's per-level chunk files, recorded in the ``integrity`` group under
#   keys of their own (:data:`STORED_BYTES`, :data:`LEVEL_STORED_BYTES`) by the task that wrote
#   the region, right after writing it, or by a resume after it has decoded and checked a region
#   that had none. A region whose files still have the recorded fingerprints holds the bytes
#   that were checked; checking that reads the files once at disk speed. Anything else is
#   decoded and checked as above, so a fingerprint never hides damage, it only saves decoding.

STORED_BYTES = "cascade_stored_bytes"
LEVEL_STORED_BYTES = "cascade_level_stored_bytes"
_ABSENT_FILE = np.uint64(1 << 33)  # the fingerprint of "no file" (a plane all at fill)
_LEVEL_ARRAYS = {
    "montecarlo": ("n_samples", "underflow", "overflow", "off_grid"),
    "exact": ("off_grid_probability", "stored_mass"),
}


def file_fingerprint(data: bytes | None) -> np.uint64:
    """Fingerprint of a file's stored bytes (``None``: the file does not exist)."""
    if data is None:
        return _ABSENT_FILE
    return _RECORDED | np.uint64(google_crc32c.value(data))


def _read_file(path: Path) -> bytes | None:
    try:
        return path.read_bytes()
    except FileNotFoundError:
        return None
    except PermissionError:  # (the caller names the region: UnreadableFileError.naming)
        raise UnreadableFileError(path) from None


def has_fingerprints(store: Path) -> bool:
    """Whether the store has the stored-bytes fingerprint arrays (stores before them do not)."""
    g = as_path(store) / GROUP
    return (g / STORED_BYTES / "zarr.json").exists() and (
        g / LEVEL_STORED_BYTES / "zarr.json"
    ).exists()


def create_fingerprints(store: Path, n_St_L: int, n_levels: int) -> None:
    """Add the (empty) fingerprint arrays to the ``integrity`` group of ``store``.

    Separate from :func:`create_manifest` (its arrays are not touched): a store written before
    the fingerprints existed gets them when it is next resumed, a new one with its template.
    """
    group = zarr.open_group(zarr_store(store), path=GROUP, mode="r+", use_consolidated=False)
    group.create_array(
        STORED_BYTES,
        shape=(n_St_L, n_levels),
        chunks=(1, n_levels),
        dtype=np.uint64,
        fill_value=0,
        dimension_names=(ST_L_DIM, LEVEL_DIM),
        attributes={
            "long_name": "CRC-32C (+2^32) of each cube plane's shard file as stored; "
            "2^33: no file (the plane is all fill); 0: none recorded",
        },
        overwrite=True,
    )
    group.create_array(
        LEVEL_STORED_BYTES,
        shape=(n_St_L,),
        chunks=(1,),
        dtype=np.uint64,
        fill_value=0,
        dimension_names=(ST_L_DIM,),
        attributes={
            "long_name": "CRC-32C (+2^32) of each St_L's per-level cascade chunk files as "
            "stored; 0: none recorded",
        },
        overwrite=True,
    )


def _cascade_method(store: Path) -> str:
    return str(zarr_io.open_root(store, mode="r")[CASCADE_GROUP].attrs["method"])


def _plane_name(method: str) -> str:
    return "cascade/counts" if method == "montecarlo" else "cascade/probability"


@dataclass(frozen=True)
class _CubeFiles:
    """Where a cube region's files are (the arrays opened once for all regions)."""

    store: Path
    method: str
    name: str  # the plane variable's path
    plane: zarr.Array[Any]
    level_arrays: tuple[tuple[str, zarr.Array[Any]], ...]  # the per-level arrays the store has
    # the manifest's checksums of the region's planes: their chunk file is fingerprinted with
    # the per-level files, so that a resume (which trusts matching fingerprints without
    # decoding) sees a changed checksum as `cascade verify` does, and decodes the region
    manifest: zarr.Array[Any] | None = None

    @classmethod
    def of(cls, store: Path) -> _CubeFiles:
        store = as_path(store)
        method = _cascade_method(store)
        name = _plane_name(method)
        level_arrays = tuple(
            (n, _read(store, f"cascade/{n}"))
            for n in _LEVEL_ARRAYS[method]
            # (off_grid: not in stores written before it was counted)
            if (store / CASCADE_GROUP / n / "zarr.json").exists()
        )
        manifest = None
        if (store / GROUP / CASCADE_CHECKSUM / "zarr.json").exists():
            manifest = _read(store, f"{GROUP}/{CASCADE_CHECKSUM}")
        return cls(store, method, name, _read(store, name), level_arrays, manifest)

    def plane_paths(self, st_index: int) -> list[Path]:
        n_levels = self.plane.shape[1]
        return [
            _chunk_file(self.store, self.name, self.plane, (st_index, k, 0, 0))
            for k in range(n_levels)
        ]

    def level_fingerprint(self, st_index: int) -> tuple[np.uint64, int]:
        """Fingerprint of the region's per-level chunk files and of its chunk of the manifest's
        plane checksums, and the bytes read. (Fingerprints recorded before the manifest's chunk
        was included do not match: such a region is decoded once, as one without any.)"""
        crc, read = 0, 0
        files = [
            (f"cascade/{name}", arr, (st_index,) + (0,) * (arr.ndim - 1))
            for name, arr in self.level_arrays
        ]
        if self.manifest is not None:
            files.append((f"{GROUP}/{CASCADE_CHECKSUM}", self.manifest, (st_index, 0)))
        for path, arr, coords in files:
            data = _read_file(_chunk_file(self.store, path, arr, coords))
            name = path.removeprefix("cascade/")  # (the per-level files' names as before)
            crc = google_crc32c.extend(crc, f"{name}\0{data is not None}\0".encode())
            if data is not None:
                crc = google_crc32c.extend(crc, data)
                read += len(data)
        return _RECORDED | np.uint64(crc), read


def stored_fingerprints(store: Path, st_index: int) -> tuple[np.ndarray, np.uint64]:
    """The fingerprints of one cascade region's files as they are on disk now: one per plane,
    and one of its per-level chunk files."""
    files = _CubeFiles.of(store)
    paths = files.plane_paths(st_index)
    planes = np.array([file_fingerprint(_read_file(p)) for p in paths], dtype=np.uint64)
    return planes, files.level_fingerprint(st_index)[0]


def stored_level_fingerprint(store: Path, st_index: int) -> np.uint64:
    """The fingerprint of one cascade region's per-level chunk files as they are on disk now."""
    return _CubeFiles.of(as_path(store)).level_fingerprint(st_index)[0]


def recorded_fingerprints(store: Path, st_index: int) -> tuple[np.ndarray, np.uint64] | None:
    """The fingerprints recorded for cascade region ``st_index`` (per plane, and of its
    per-level files; 0 where none is recorded), or None when the store has no fingerprint
    arrays."""
    store = as_path(store)
    if not has_fingerprints(store):
        return None
    planes, levels = recorded_fingerprint_rows(store, [st_index])
    return planes[0], np.uint64(levels[0])


def recorded_fingerprint_rows(store: Path, st_indices: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """The recorded fingerprints of the regions ``st_indices`` (planes, per-level files), read
    in one call each; a region whose recorded fingerprints cannot be read (a changed chunk of
    the fingerprint arrays) reads as none recorded (0), so that it is decoded and checked
    instead, and a resume records them again."""
    planes_arr = _read(store, f"{GROUP}/{STORED_BYTES}")
    level_arr = _read(store, f"{GROUP}/{LEVEL_STORED_BYTES}")
    n_levels = int(planes_arr.shape[1])
    planes = np.zeros((len(st_indices), n_levels), dtype=np.uint64)
    levels = np.zeros(len(st_indices), dtype=np.uint64)
    try:
        all_planes, all_levels = np.asarray(planes_arr[:]), np.asarray(level_arr[:])
        return all_planes[st_indices].astype(np.uint64), all_levels[st_indices].astype(np.uint64)
    except Exception as err:  # some chunk is undecodable: find which, region by region
        log.info("%s: a chunk of the recorded fingerprints cannot be read: %s", store, err)
    for row, i in enumerate(st_indices):
        for arr, out in ((planes_arr, planes), (level_arr, levels)):
            try:
                out[row] = np.asarray(arr[i], dtype=np.uint64)
            except Exception as err:
                log.info("%s: the fingerprints of St_L[%d] cannot be read: %s", store, i, err)
                planes[row], levels[row] = 0, 0
    return planes, levels


def record_fingerprints(
    store: Path, st_index: int, fingerprints: tuple[np.ndarray, np.uint64] | None = None
) -> None:
    """Record the stored-bytes fingerprints of cascade region ``st_index`` (by default those of
    its files now). Only the writer of the region, or a client holding the store's lock after
    checking the region by decoding it, may call this: it declares those bytes checked."""
    store = as_path(store)
    planes, level = (
        fingerprints if fingerprints is not None else stored_fingerprints(store, st_index)
    )
    zarr_io.open_array(store, f"{GROUP}/{STORED_BYTES}")[st_index] = np.asarray(
        planes, dtype=np.uint64
    )
    zarr_io.open_array(store, f"{GROUP}/{LEVEL_STORED_BYTES}")[st_index] = np.uint64(level)


def record_written_region(
    store: Path, st_index: int, plane_fingerprints: np.ndarray | None = None
) -> None:
    """For the cube's writers, after a region is written: record its fingerprints when the store
    has the fingerprint arrays (a store of an older template is fingerprinted on resume).
    ``plane_fingerprints``: those of the plane files the writer has just read back (then only
    the per-level files are read here); by default every file is read."""
    if not has_fingerprints(store):
        return
    if plane_fingerprints is None:
        record_fingerprints(store, st_index)
    else:
        level = stored_level_fingerprint(store, st_index)
        record_fingerprints(store, st_index, (plane_fingerprints, level))
