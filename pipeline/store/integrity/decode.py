"""Decoding the cube's shard files directly (blosc, no zarr machinery) and checking one plane."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import google_crc32c
import numpy as np
import zarr

from pipeline.store.integrity.checksums import (
    _RECORDED,
    CASCADE_CHECKSUM,
    GROUP,
    Damage,
    UnreadableFileError,
    _chunk_file,
    _content_problem,
    _extend,
    _read,
    exact_plane_problem,
    montecarlo_plane_problem,
)
from pipeline.store.integrity.fingerprints import (
    _cascade_method,
    _plane_name,
    _read_file,
    file_fingerprint,
)
from pipeline.store.integrity.regions import has_manifest, read_per_level_arrays
from pipeline.store.shard_write import cube_sharding
from pipeline.store.vocabulary import CASCADE_GROUP

log = logging.getLogger(__name__)

_EMPTY_INDEX = 2**64 - 1  # a shard index entry of an inner chunk that is not written


class ShardDecodeError(ValueError):
    """A shard file that cannot be decoded (its index or an inner chunk is damaged)."""


@dataclass(frozen=True)
class PlaneLayout:
    """How the cube stores a plane, when it can be decoded without zarr: one shard file per
    ``(St_L, N)`` plane (index at the end, protected by a CRC-32C), inner chunks of
    ``inner x inner`` values (little-endian bytes compressed by blosc)."""

    bins: tuple[int, int]  # the plane's shape
    shard: tuple[int, int]  # the shard's (whole inner chunks; may hang over the plane)
    inner: tuple[int, int]
    dtype: np.dtype

    @property
    def counts(self) -> tuple[int, int]:
        return (self.shard[0] // self.inner[0], self.shard[1] // self.inner[1])


def plane_layout(arr: zarr.Array[Any]) -> PlaneLayout | None:
    """The :class:`PlaneLayout` of a ``(St_L, N, bins, bins)`` array, or None when it is stored
    otherwise (then it is read through zarr)."""
    if arr.ndim != 4 or arr.shards is None or cube_sharding(arr) is None:
        return None
    dtype = np.dtype(arr.dtype)
    shards, chunks, shape = tuple(arr.shards), tuple(arr.chunks), tuple(arr.shape)
    if shards[:2] != (1, 1):
        return None
    if chunks[:2] != (1, 1) or any(s < n for s, n in zip(shards[2:], shape[2:], strict=True)):
        return None
    if any(s % c for s, c in zip(shards[2:], chunks[2:], strict=True)):
        return None
    return PlaneLayout(
        (int(shape[2]), int(shape[3])),
        (int(shards[2]), int(shards[3])),
        (int(chunks[2]), int(chunks[3])),
        dtype.newbyteorder("<"),
    )


def decode_plane(data: bytes | None, layout: PlaneLayout) -> tuple[np.ndarray, list[np.ndarray]]:
    """The plane stored in shard file bytes ``data`` (``None``: no file, all fill), and views of
    the parts of it that were written (every other value is the fill value 0).

    Reads what zarr reads (the same values), without zarr's per-chunk machinery. Raises
    :class:`ShardDecodeError` for a damaged index (its CRC-32C does not match, or an entry
    points outside the file) or an inner chunk blosc cannot decode to the chunk's size.
    """
    from numcodecs import blosc

    plane = np.zeros(layout.shard, dtype=layout.dtype)
    cropped = plane[: layout.bins[0], : layout.bins[1]]
    if data is None:
        return cropped, []
    (ni, nj), (ci, cj) = layout.counts, layout.inner
    index_nbytes = ni * nj * 16
    body = len(data) - index_nbytes - 4
    if body < 0:
        raise ShardDecodeError(f"{len(data)} bytes, shorter than the shard index")
    index_bytes = data[body : body + index_nbytes]
    if google_crc32c.value(index_bytes) != int.from_bytes(data[-4:], "little"):
        raise ShardDecodeError("the shard index does not match its CRC-32C")
    index = np.frombuffer(index_bytes, dtype="<u8").reshape(ni, nj, 2)
    chunk_nbytes = ci * cj * layout.dtype.itemsize
    written = []
    chunk = np.empty((ci, cj), dtype=layout.dtype)
    for i in range(ni):
        for j in range(nj):
            offset, nbytes = (int(v) for v in index[i, j])
            if offset == _EMPTY_INDEX and nbytes == _EMPTY_INDEX:
                continue
            if offset + nbytes > body or nbytes < 16:
                raise ShardDecodeError(f"inner chunk ({i}, {j}) lies outside the file")
            src = data[offset : offset + nbytes]
            # blosc header: decoded size at bytes 4..8, compressed size at 12..16
            if int.from_bytes(src[4:8], "little") != chunk_nbytes or int.from_bytes(
                src[12:16], "little"
            ) != len(src):
                raise ShardDecodeError(f"inner chunk ({i}, {j}): blosc header of another size")
            try:
                blosc.decompress(src, chunk)
            except RuntimeError as err:
                raise ShardDecodeError(f"inner chunk ({i}, {j}): {err}") from None
            target = plane[i * ci : (i + 1) * ci, j * cj : (j + 1) * cj]
            target[...] = chunk
            part = cropped[i * ci : (i + 1) * ci, j * cj : (j + 1) * cj]
            if part.size:
                written.append(part)
    return cropped, written


def _checksum_of_plane(
    plane: np.ndarray, nonzero: bool, per_level: Sequence[np.ndarray]
) -> np.uint64:
    """:func:`plane_checksum` when whether the plane has a non-zero value is already known."""
    crc = _extend(0, plane if nonzero else plane[:0, :0], canonical=False)
    for a in per_level:
        crc = _extend(crc, np.asarray(a), canonical=True)
    return _RECORDED | np.uint64(crc)


@dataclass(frozen=True)
class _Region:
    """What checking one cascade region's planes needs, read once by the calling thread."""

    st_index: int
    St_L: float
    levels: np.ndarray
    method: str
    name: str
    data: zarr.Array[Any]
    layout: PlaneLayout
    recorded: np.ndarray | None
    per_level: list[np.ndarray]
    n_samples: np.ndarray
    under: np.ndarray
    over: np.ndarray
    off: np.ndarray
    has_off: bool
    paths: list[Path]


@dataclass(frozen=True)
class _PlaneResult:
    k: int
    damage: tuple[str, ...]
    fingerprint: np.uint64
    stored_bytes: int
    decoded_bytes: int


def _region_context(store: Path, st_index: int) -> _Region | list[Damage] | None:
    """The region's per-level arrays and layout; Damage when they cannot be read; None when
    its planes are not stored in the :class:`PlaneLayout` (checked through zarr instead)."""
    St_L = float(np.asarray(_read(store, "cascade/St_L")[st_index]))
    levels = np.asarray(_read(store, "cascade/N")[:])
    method = _cascade_method(store)
    name = _plane_name(method)
    try:
        recorded = (
            np.asarray(_read(store, f"{GROUP}/{CASCADE_CHECKSUM}")[st_index])
            if has_manifest(store)
            else None
        )
        n_samples, under, over, off, has_off, per_level = read_per_level_arrays(
            store, st_index, method
        )
        data = _read(store, name)
    except Exception as err:  # as verify_cascade_region reports it
        what = f"cannot read the region's per-level arrays ({type(err).__name__}: {err})"
        return [Damage(CASCADE_GROUP, st_index, St_L, None, what)]
    layout = plane_layout(data)
    if layout is None:
        return None
    paths = [_chunk_file(store, name, data, (st_index, k, 0, 0)) for k in range(levels.size)]
    return _Region(
        st_index, St_L, levels, method, name, data, layout, recorded, per_level,
        n_samples, under, over, off, has_off, paths,
    )  # fmt: skip


def _check_plane(store: Path, r: _Region, k: int) -> _PlaneResult:
    """Mass identity and checksum of plane ``k`` of region ``r`` (run in a worker thread), with
    the messages :func:`verify_cascade_region` gives."""
    try:
        raw = _read_file(r.paths[k])
    except UnreadableFileError as err:
        where = f"{r.name} St_L[{r.st_index}] = {r.St_L:g}, N = {int(r.levels[k])}"
        raise err.naming(where) from None
    fingerprint = file_fingerprint(raw)
    stored = 0 if raw is None else len(raw)
    try:
        plane, written = decode_plane(raw, r.layout)
    except ShardDecodeError as err:
        what = f"{r.name}: chunk cannot be decoded ({type(err).__name__}: {err})"
        return _PlaneResult(k, (what,), fingerprint, stored, 0)
    out = []
    total: float | int
    if r.method == "montecarlo":
        total = sum(int(w.sum(dtype=np.uint64)) for w in written)
        problem = montecarlo_plane_problem(
            total,
            int(r.n_samples[k]),
            int(r.off[k]) if r.has_off else None,
            r.under[k],
            r.over[k],
        )
    else:
        total = float(sum(float(w.sum(dtype=np.float64)) for w in written))
        problem = exact_plane_problem(total, float(r.off[k]), plane.dtype)
    if problem:
        out.append(problem)
    if r.recorded is not None:
        if r.recorded[k] == 0:
            out.append(f"no checksum recorded in {GROUP}/{CASCADE_CHECKSUM}")
        else:
            # a non-zero sum has a non-zero value; only a zero sum needs the values looked at
            nonzero = total != 0 or any(bool(w.any()) for w in written)
            got = _checksum_of_plane(plane, nonzero, [p[k] for p in r.per_level])
            if got != r.recorded[k]:
                out.append(_content_problem(store, r.name, r.data, (r.st_index, k, 0, 0)))
    decoded = sum(w.nbytes for w in written)
    return _PlaneResult(k, tuple(out), fingerprint, stored, decoded)
