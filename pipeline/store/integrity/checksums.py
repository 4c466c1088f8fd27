"""Checksums of values and the mass identity of a cube plane: what every check compares.

Also the vocabulary the other integrity modules share: the manifest group's names, the
errors, :class:`Damage` and the helpers that name a chunk file.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import google_crc32c
import numpy as np
import zarr

from pipeline.store import zarr_io
from pipeline.store.location import as_path

log = logging.getLogger(__name__)

GROUP = "integrity"
CASCADE_CHECKSUM = "cascade_checksum"
IMF_CHECKSUM = "imf_checksum"
_RECORDED = np.uint64(1 << 32)  # set in every recorded checksum: 0 means "none recorded"


class IntegrityError(RuntimeError):
    """A region failed its integrity check while being written (a bug, not bad input)."""


class DamagedRunError(RuntimeError):
    """A finished run's data does not match its checksums (see ``cascade verify``)."""


class UnreadableFileError(PermissionError):
    """A file of the store the checks may not read (its permissions): not damage, which a
    re-run would recompute, but the environment's problem, named with what the file holds."""

    #: (read by the CLI: the fix is to make the file readable, not the store writable)
    reading = True

    def __init__(self, path: Path, holds: str = "") -> None:
        import errno

        self.path = as_path(path)
        self.holds = holds
        what = f"{holds}: " if holds else ""
        super().__init__(errno.EACCES, f"{what}cannot be read (permission denied)", str(path))

    def naming(self, holds: str) -> UnreadableFileError:
        """The same error, naming the region or array the file holds."""
        return UnreadableFileError(self.path, holds)


# ---------------------------------------------------------------- checksums


def _canonical_bytes(values: np.ndarray) -> memoryview:
    a = np.ascontiguousarray(values)
    if a.dtype.kind == "f":
        a = np.where(np.isnan(a), np.array(np.nan, dtype=a.dtype), a + a.dtype.type(0))
    elif a.dtype.kind in "OT":  # objects, numpy's variable-width strings: as fixed-width text
        a = np.array([str(x) for x in a.ravel()], dtype=str).reshape(a.shape)
    return np.ascontiguousarray(a).data.cast("B")


def _extend(crc: int, a: np.ndarray, canonical: bool) -> int:
    crc = google_crc32c.extend(crc, f"{a.dtype.str}{a.shape}".encode())
    if a.size == 0:  # (a memoryview of an empty array cannot be cast to bytes)
        return crc
    if canonical:
        return google_crc32c.extend(crc, _canonical_bytes(a))
    return google_crc32c.extend(crc, np.ascontiguousarray(a).data.cast("B"))


def content_checksum(*arrays: np.ndarray) -> np.uint64:
    """CRC-32C of the arrays' values (dtype, shape and canonical bytes), marked as recorded."""
    crc = 0
    for a in arrays:
        crc = _extend(crc, np.asarray(a), canonical=True)
    return _RECORDED | np.uint64(crc)


def plane_checksum(plane: np.ndarray, *per_level: np.ndarray) -> np.uint64:
    """Checksum of one cube plane and its per-level values.

    A plane without any non-zero value hashes as empty: zarr skips writing it and reads it back
    as fill (zero), and ``-0.0`` must not differ from the ``0.0`` read back. A plane with a
    non-zero value is written as it is, so its raw bytes are hashed (no canonical copy: a plane
    is up to 32 MB, hashed at several GB/s).
    """
    plane = np.asarray(plane)
    crc = _extend(0, plane if plane.any() else plane[:0, :0], canonical=False)
    for a in per_level:
        crc = _extend(crc, np.asarray(a), canonical=True)
    return _RECORDED | np.uint64(crc)


# ---------------------------------------------------------------- mass identities


def exact_mass_tolerance(dtype: np.dtype | type) -> float:
    """Allowed ``|sum(probability) + off_grid - 1|`` of an exact plane stored as ``dtype``.

    float64: 1e-9 (the solver's bookkeeping holds to ~1e-15; its truncated tail is < 1e-18 per
    level). float32: the cube's encoding keeps the column sums, hence the plane's sum, within
    ``quantize.SUFFIX_TOLERANCE`` of the solver's (:mod:`pipeline.store.quantize`); twice that
    leaves headroom for the summation. (Stores written before that encoding rounded each value
    to nearest, which moves the sum by at most ``finfo(float32).eps / 2``, inside the same
    bound.) Another float: ``finfo(dtype).eps``, for rounding to nearest.
    """
    dt = np.dtype(dtype)
    if dt == np.float64:
        return 1e-9
    if dt.kind != "f":
        raise ValueError(f"exact planes are stored as floats, not {dt}")
    if dt == np.float32:
        # (here, not at the top: quantize loads numba, which `cascade verify --quick` never needs)
        from pipeline.store import quantize

        return 2.0 * quantize.SUFFIX_TOLERANCE
    return max(1e-9, float(np.finfo(dt).eps))


def montecarlo_plane_problem(
    counts_sum: int,
    n_samples: int,
    off_grid: int | None,
    underflow: Sequence[int] | np.ndarray,
    overflow: Sequence[int] | np.ndarray,
) -> str | None:
    """Why a Monte-Carlo plane's numbers are inconsistent, or None when they are consistent.

    ``underflow``/``overflow`` are per axis (log10 C, log10 S). With ``off_grid`` (values off
    the grid on either axis) the identity is exact; without it (stores written before it was
    recorded) only its bounds can be checked.
    """
    counts_sum, n_samples = int(counts_sum), int(n_samples)
    per_axis = [int(underflow[a]) + int(overflow[a]) for a in range(2)]
    low, high = max(per_axis), sum(per_axis)
    if off_grid is None:
        if not n_samples - high <= counts_sum <= n_samples - low:
            return (
                f"sum(counts) = {counts_sum} is outside [n_samples - off-grid bounds] = "
                f"[{n_samples - high}, {n_samples - low}]"
            )
        return None
    off_grid = int(off_grid)
    if counts_sum + off_grid != n_samples:
        return (
            f"sum(counts) + off_grid = {counts_sum} + {off_grid} = {counts_sum + off_grid} "
            f"!= n_samples = {n_samples}"
        )
    if not low <= off_grid <= high:
        return f"off_grid = {off_grid} outside the per-axis bounds [{low}, {high}]"
    return None


def exact_plane_problem(
    probability_sum: float, off_grid: float, dtype: np.dtype | type
) -> str | None:
    """Why an exact plane's mass is wrong, or None."""
    total = float(probability_sum) + float(off_grid)
    tol = exact_mass_tolerance(dtype)
    if not abs(total - 1.0) <= tol:
        return f"sum(probability) + off_grid_probability = {total!r}, not 1 within {tol:g}"
    return None


@dataclass(frozen=True)
class Damage:
    """One damaged region: ``group`` (``cascade`` or ``imf``), its St_L and what is wrong."""

    group: str
    st_index: int
    St_L: float
    N: int | None
    what: str

    def describe(self) -> str:
        where = f"{self.group} St_L[{self.st_index}] = {self.St_L:g}"
        if self.N is not None:
            where += f", N = {self.N}"
        return f"{where}: {self.what}"


def _read(store: Path, path: str) -> zarr.Array[Any]:
    return zarr_io.open_array(store, path, mode="r")


def _chunk_file(
    store: Path, array_path: str, arr: zarr.Array[Any], coords: tuple[int, ...]
) -> Path:
    return as_path(store) / array_path / arr.metadata.encode_chunk_key(coords)


def _content_problem(
    store: Path, array_path: str, arr: zarr.Array[Any], coords: tuple[int, ...]
) -> str:
    if not _chunk_file(store, array_path, arr, coords).exists():
        key = arr.metadata.encode_chunk_key(coords)
        return f"{array_path}: chunk {key} is missing (reads as fill values)"
    return f"{array_path}: content differs from the checksum recorded when it was written"


def _error(err: BaseException) -> str:
    return f"{type(err).__name__}: {' '.join(str(err).split())[:200]}"
