"""The cascade cube: per-(St_L, N) joint histograms of log10 C and log10 S
(docs/variables.md#layout).

Group ``cascade`` of a run store holds either ``counts`` (uint64, Monte-Carlo) or ``probability``
(float32, exact solver) over ``(St_L, N, log10_C, log10_S)``, plus ``n_samples``, ``underflow``
``overflow`` and ``off_grid`` (Monte-Carlo; values off the grid on either axis, a value can be
off on both, so ``sum(counts) + off_grid == n_samples`` per plane) or ``off_grid_probability``
and ``stored_mass`` (exact). Each writer checks that identity (exact: ``stored_mass +
off_grid_probability == 1`` within ``integrity.exact_mass_tolerance`` of the stored dtype) and
records a checksum per plane in the store's integrity manifest (:mod:`pipeline.store.integrity`).
The Monte-Carlo probability ``counts / n_samples`` is not stored (it would add 8 bytes per bin to
the exact integer counts): :func:`probability` derives it, and ``pipeline.open_run`` adds it as
``probability``, so readers see one name whatever the method. ``St_L`` is stored ascending;
every writer and reader here finds a ``St_L`` by its label (the integrity manifest is indexed by
store position). Completion of each ``St_L`` is the group attribute ``complete_St_L``
(:mod:`pipeline.store.zarr_io`), written only by the run's client after the task that filled
that ``St_L`` has returned.

Encoding (only codecs built into zarr v3, so plain xarray/zarr read it)
-----------------------------------------------------------------------
* One *shard* (one file) per ``(St_L, N)`` plane, made of ``PLANE_CHUNK x PLANE_CHUNK`` inner
  chunks. The fill value is 0 and zarr does not write chunks equal to it, so the empty parts of
  the lattice (most of it at shallow levels) cost only their entry in the shard index. Reading
  one plane reads that plane's shard only.
* Chunks are compressed by blosc (zstd, level ``BLOSC_LEVEL``, byte shuffle, the whole chunk
  as one block): the shuffle groups the
  exponent bytes of neighbouring bins, which are nearly equal, so they compress well; the low
  mantissa bytes are noise and do not (``benchmarks/store_encoding.py`` compares encodings).
* A plane is written as its whole shard by :func:`pipeline.store.shard_write.write_plane`, in
  the calling thread: the same bytes zarr writes, at well under half of zarr's CPU time
  (``benchmarks/store_write.py``).
* Exact probabilities are stored as float32 with only the precision the model's sums need
  (:mod:`pipeline.store.quantize`, docs/variables.md#probability-precision): every column tail
  sum ``sum_{i >= t} P[i, j]`` (the planetesimal-forming region is one such tail per S column),
  and every such sum weighted by ``C``, is within ``quantize.SUFFIX_TOLERANCE`` (2.5e-7) of the
  float64 solver's, relative; each non-zero value is within ``2^-quantize.CELL_BITS`` (1.5e-5)
  of the solver's, relative; low-C runs holding less than 1.25e-7 of the column mass above them
  are stored as 0. The ``imf`` results computed from the stored cube (as the pipeline computes
  them) are therefore within 2.5e-7 (``I_P``) and 5e-7 (``Phibar``) of the float64 ones.
  Because such a plane cannot sum to 1 within 1e-9, ``stored_mass`` (float64, per
  ``(St_L, N)``) records the float64 sum of exactly the values stored: the stored plane, summed
  in float64, reproduces it to ~1e-12, and ``stored_mass + off_grid_probability`` equals the
  solver's on-grid-plus-off-grid total (1 up to its truncation, ``pipeline.model.exact``) within
  ``SUFFIX_TOLERANCE`` (``integrity.exact_mass_tolerance``).
* Monte-Carlo counts stay uint64: integers summed exactly, whatever their size.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import zarr
from zarr.codecs import BloscCodec

from pipeline.model.grid import BinGrid
from pipeline.store import integrity, quantize, shard_write, zarr_io
from pipeline.store.location import as_path
from pipeline.store.vocabulary import (
    CASCADE_GROUP,
    CUBE_AXES,
    LEVEL_DIM,
    LOG10_C_DIM,
    LOG10_S_DIM,
    N_SAMPLES,
    ST_L_DIM,
)

if TYPE_CHECKING:
    import xarray as xr

GROUP = CASCADE_GROUP
AXES = CUBE_AXES
SYMBOLS = {LOG10_C_DIM: "C", LOG10_S_DIM: "S"}
MEANING = {
    LOG10_C_DIM: "C = Phi/<Phi>, the particle concentration factor",
    LOG10_S_DIM: "S = omega^2/<omega^2>, the local enstrophy factor",
}
#: edge of the inner chunks of a plane [bins]: small enough that the empty parts of a plane are
#: not written, large enough for the compressor (at 2000 x 2000 bins 250 gave a slightly smaller
#: paper-inner cube than 500; see ``benchmarks/store_encoding.py --chunk``)
PLANE_CHUNK = 250
PROBABILITY_DTYPE = np.float32  # what quantize.quantize_plane returns
#: blosc's zstd level, each inner chunk compressed as one block: on the exact cube's encoding
#: level 2 made 20 paper-inner planes 0.7% larger than level 3 in 0.82x the time, level 1 5.9%
#: larger than level 3 (``benchmarks/store_precision.py``, 2026-12-13); blosc's default block
#: (a quarter chunk) was ~10% larger at level 3
BLOSC_LEVEL = 2
#: dask chunks for lazy readers (``xr.open_zarr(..., chunks=DASK_CHUNKS)``): one dask chunk per
#: ``(St_L, N)`` plane, i.e. per zarr shard. The default (``chunks={}``) would make one dask task
#: per 250 x 250 inner chunk, 64 per plane and ~31,000 for paper-inner's cube, and building and
#: running those graphs costs more than reading the plane (benchmarks/lazy_read.py).
DASK_CHUNKS: dict[str, int] = {LOG10_C_DIM: -1, LOG10_S_DIM: -1}  # other dimensions: as stored


def _attrs(long_name: str, description: str, units: str | None = "1") -> dict[str, str]:
    """Short ``long_name`` (an axis label), the detail in ``description``."""
    out = {"long_name": long_name, "description": description}
    return out if units is None else {"units": units, **out}


def plane_encoding(bins: int, dtype: np.dtype | type) -> dict[str, Any]:
    """Zarr encoding of a ``(St_L, N, bins, bins)`` variable of ``dtype``: one shard per plane
    (see above)."""
    edge = bins if bins <= PLANE_CHUNK else PLANE_CHUNK
    shard = -(-bins // edge) * edge  # whole inner chunks; the last ones may hang over the grid
    return {
        "chunks": (1, 1, edge, edge),
        "shards": (1, 1, shard, shard),
        "compressors": (
            BloscCodec(
                cname="zstd",
                clevel=BLOSC_LEVEL,
                shuffle="shuffle",
                blocksize=edge * edge * np.dtype(dtype).itemsize,
            ),
        ),
        "fill_value": 0,
    }


def create_cube(
    store: Path, method: str, St_L: Sequence[float], levels: Sequence[int], grid: BinGrid
) -> None:
    """Write the cube's template (metadata, coordinates, no data) into ``store``."""
    # (imported here: a worker's tasks need neither, and they take ~0.5 s to import)
    import dask.array as da
    import xarray as xr

    n_st, n_lev, b = len(St_L), len(levels), grid.bins
    dims4 = (ST_L_DIM, LEVEL_DIM, LOG10_C_DIM, LOG10_S_DIM)
    chunks4 = (1, 1, b, b)
    data_vars: dict[str, tuple[Any, ...]] = {}
    plane_var = "counts" if method == "montecarlo" else "probability"
    if method == "montecarlo":
        data_vars["counts"] = (
            dims4,
            da.zeros((n_st, n_lev, b, b), dtype=np.uint64, chunks=chunks4),
            _attrs(
                "samples per bin",
                "Monte-Carlo values of level N in each (log10 C, log10 S) bin; "
                "probability = counts / n_samples (docs/model.md#monte-carlo)",
            ),
        )
        data_vars[N_SAMPLES] = (
            (ST_L_DIM, LEVEL_DIM),
            da.zeros((n_st, n_lev), dtype=np.uint64, chunks=(1, n_lev)),
            _attrs("samples per level", "values generated at level N, binned or off the grid"),
        )
        for name, what in (("underflow", "below"), ("overflow", "at or above")):
            data_vars[name] = (
                (ST_L_DIM, LEVEL_DIM, "axis"),
                da.zeros((n_st, n_lev, 2), dtype=np.uint64, chunks=(1, n_lev, 2)),
                _attrs(f"samples {what} the grid", f"values {what} the grid on each axis"),
            )
        data_vars["off_grid"] = (
            (ST_L_DIM, LEVEL_DIM),
            da.zeros((n_st, n_lev), dtype=np.uint64, chunks=(1, n_lev)),
            _attrs(
                "samples off the grid",
                "values off the grid on either axis; sum(counts) + off_grid == n_samples at "
                "every (St_L, N)",
            ),
        )
    elif method == "exact":
        data_vars["probability"] = (
            dims4,
            da.zeros((n_st, n_lev, b, b), dtype=PROBABILITY_DTYPE, chunks=chunks4),
            _attrs(
                "probability per bin",
                "probability of each (log10 C, log10 S) bin at level N, exact solver "
                "(docs/model.md#exact-solver) in float32: every high-C tail sum of a log10_S "
                "column within 2.5e-7 of the float64 solver's, each value within 1.5e-5 "
                "(docs/variables.md#probability-precision)",
            ),
        )
        data_vars["off_grid_probability"] = (
            (ST_L_DIM, LEVEL_DIM),
            da.zeros((n_st, n_lev), dtype=np.float64, chunks=(1, n_lev)),
            _attrs("off-grid probability", "probability outside the grid on either axis"),
        )
        data_vars["stored_mass"] = (
            (ST_L_DIM, LEVEL_DIM),
            da.zeros((n_st, n_lev), dtype=np.float64, chunks=(1, n_lev)),
            _attrs(
                "stored mass",
                "float64 sum of the stored (float32) probability plane; stored_mass + "
                "off_grid_probability = 1 within 2.5e-7",
            ),
        )
    else:
        raise ValueError(f"unknown cascade method {method!r}")
    centers = grid.centers
    coords: dict[str, tuple[Any, ...]] = {
        ST_L_DIM: zarr_io.st_l_coordinate(St_L),
        LEVEL_DIM: zarr_io.level_coordinate(levels),
        "axis": (
            "axis",
            np.array(list(AXES), dtype=object),
            _attrs("histogram axis", "axis of underflow and overflow", units=None),
        ),
    }
    for ax in AXES:
        coords[ax] = (
            ax,
            centers,
            {
                **_attrs(
                    f"log10 {SYMBOLS[ax]}",
                    f"bin centre of log10 of {MEANING[ax]}; bins are left-closed "
                    "(docs/model.md#binning)",
                ),
                "bounds": f"{ax}_bounds",
            },
        )
        coords[f"{ax}_bounds"] = (
            (ax, "nv"),
            zarr_io.bounds(grid.edges),
            _attrs(f"log10 {SYMBOLS[ax]} bin edges", f"bin edges of {ax}, [lower, upper)"),
        )
    ds = xr.Dataset(data_vars, coords=coords)
    ds[plane_var].encoding.update(plane_encoding(b, ds[plane_var].dtype))
    ds.attrs.update(
        bins=int(grid.bins),
        log10_min=float(grid.log10_min),
        log10_max=float(grid.log10_max),
        method=method,
        **{zarr_io.COMPLETE_ATTR: []},
    )
    zarr_io.write_template(ds, store, GROUP)


def plane_label(store: Path, st_index: int, N_index: int) -> str:
    """How errors name one plane of a cascade region."""
    return f"{store}: cascade region (St_L index {st_index}, N index {N_index})"


def write_counts(
    store: Path,
    St_L: float,
    level_count_arrays: Iterator[tuple[int, np.ndarray]],
    n_samples: np.ndarray,
    underflow: np.ndarray,
    overflow: np.ndarray,
    off_grid: np.ndarray | None = None,
) -> None:
    """Write all levels of the ``St_L`` label (its own region: whole chunks only).

    Each plane's mass identity is checked before it is written (IntegrityError, naming the
    region, if it fails) and its checksum recorded in the manifest after all are written.
    """
    st_index = zarr_io.st_l_position(store, GROUP, St_L)  # the store's (ascending) position
    counts = zarr_io.open_array(store, f"{GROUP}/counts")
    # the dtypes stored, so that the checksums match what a reader decodes
    n_samples = np.asarray(n_samples, dtype=np.uint64)
    underflow = np.asarray(underflow, dtype=np.uint64)
    overflow = np.asarray(overflow, dtype=np.uint64)
    off_grid = None if off_grid is None else np.asarray(off_grid, dtype=np.uint64)
    n_lev = len(n_samples)
    checksums = np.zeros(n_lev, dtype=np.uint64)
    for N_index, dense in level_count_arrays:
        k = N_index
        problem = integrity.montecarlo_plane_problem(
            int(dense.sum(dtype=np.uint64)),
            int(n_samples[k]),
            None if off_grid is None else int(off_grid[k]),
            underflow[k],
            overflow[k],
        )
        if problem:
            raise integrity.IntegrityError(f"{plane_label(store, st_index, k)}: {problem}")
        shard_write.write_plane(counts, (st_index, k), dense)
        per_level = [n_samples[k], underflow[k], overflow[k]]
        if off_grid is not None:
            per_level.append(off_grid[k])
        checksums[k] = integrity.plane_checksum(dense, *per_level)
    zarr_io.open_array(store, f"{GROUP}/n_samples")[st_index] = n_samples
    zarr_io.open_array(store, f"{GROUP}/underflow")[st_index] = underflow
    zarr_io.open_array(store, f"{GROUP}/overflow")[st_index] = overflow
    if off_grid is not None:
        zarr_io.open_array(store, f"{GROUP}/off_grid")[st_index] = off_grid
    if integrity.has_manifest(store):
        integrity.record_cascade_checksums(store, st_index, checksums)
    integrity.record_written_region(store, st_index)  # the bytes just written, as stored


def stored_probability(probability: np.ndarray) -> np.ndarray:
    """The values the cube stores for a float64 probability plane (see the module docstring)."""
    return quantize.quantize_plane(probability)


def write_probability_level(
    store: Path, St_L: float, N_index: int, probability: np.ndarray
) -> float:
    """Write one exact-solver level of the ``St_L`` label (one whole shard); return its
    ``stored_mass``.

    The returned value is the float64 sum of exactly the float32 values written; the caller
    records it per level with :func:`write_stored_mass`.
    """
    i = zarr_io.st_l_position(store, GROUP, St_L)
    stored = stored_probability(probability)
    shard_write.write_plane(zarr_io.open_array(store, f"{GROUP}/probability"), (i, N_index), stored)
    return float(stored.sum(dtype=np.float64))


def write_exact_levels(
    store: Path, St_L: float, levels: Iterator[tuple[int, np.ndarray, float]], n_levels: int
) -> Iterator[tuple[int, np.ndarray]]:
    """Write the ``St_L`` label of the exact cube from ``(N_index, probability, off_grid)``
    levels, yielding ``(N_index, stored)`` after each level is written: ``stored`` is exactly
    the float32 plane written (what a reader decodes), so a caller can evaluate it without
    reading it back.

    Each level's mass is checked before it is written; the per-level arrays and checksums are
    recorded when ``levels`` is exhausted (the region is not complete before that).
    """
    st_index = zarr_io.st_l_position(store, GROUP, St_L)  # the store's (ascending) position
    prob = zarr_io.open_array(store, f"{GROUP}/probability")
    off = np.zeros(n_levels, dtype=np.float64)
    stored_mass = np.zeros(n_levels, dtype=np.float64)
    checksums = np.zeros(n_levels, dtype=np.uint64)
    for k, probability, off_grid in levels:
        stored = stored_probability(probability)
        mass = float(stored.sum(dtype=np.float64))
        # the tolerance follows the stored dtype (integrity.exact_mass_tolerance)
        problem = integrity.exact_plane_problem(mass, off_grid, stored.dtype)
        if problem:
            raise integrity.IntegrityError(f"{plane_label(store, st_index, k)}: {problem}")
        shard_write.write_plane(prob, (st_index, k), stored)
        off[k] = off_grid
        stored_mass[k] = mass
        checksums[k] = integrity.plane_checksum(stored, off[k])
        yield k, stored
    record_exact_region(store, st_index, off, stored_mass, checksums)


def write_exact_region(
    store: Path, St_L: float, levels: Iterator[tuple[int, np.ndarray, float]], n_levels: int
) -> None:
    """:func:`write_exact_levels` without looking at the stored planes."""
    for _ in write_exact_levels(store, St_L, levels, n_levels):
        pass


def record_exact_region(
    store: Path,
    st_index: int,
    off: np.ndarray,
    stored_mass: np.ndarray,
    checksums: np.ndarray,
    plane_fingerprints: np.ndarray | None = None,
) -> None:
    """The per-level arrays of one written exact ``St_L`` region and its manifest checksums;
    ``plane_fingerprints``: those of the plane files as just read back (else read here)."""
    zarr_io.open_array(store, f"{GROUP}/off_grid_probability")[st_index] = off
    zarr_io.open_array(store, f"{GROUP}/stored_mass")[st_index] = stored_mass
    if integrity.has_manifest(store):
        integrity.record_cascade_checksums(store, st_index, checksums)
    # the bytes just written, as stored
    integrity.record_written_region(store, st_index, plane_fingerprints)


def _read_plane(arr: zarr.Array[Any], path: Path, leading: tuple[int, int]) -> np.ndarray:
    """Plane ``leading`` of ``arr``, whose shard file is ``path``: decoded directly when the
    array has the cube's layout (:func:`pipeline.store.integrity.decode_plane`, the values zarr
    reads at a fraction of its time), by zarr otherwise."""
    layout = integrity.plane_layout(arr)
    if layout is None:
        return np.asarray(arr[leading])
    return integrity.decode_plane(shard_file_bytes(path), layout)[0]


def shard_file_bytes(path: Path) -> bytes | None:
    """The bytes of ``path``; None when it does not exist (a shard all at the fill value)."""
    try:
        return path.read_bytes()
    except FileNotFoundError:
        return None


def write_off_grid(store: Path, St_L: float, off_grid: np.ndarray) -> None:
    i = zarr_io.st_l_position(store, GROUP, St_L)
    zarr_io.open_array(store, f"{GROUP}/off_grid_probability")[i] = off_grid


def write_stored_mass(store: Path, St_L: float, stored_mass: np.ndarray) -> None:
    """Record the float64 sums of one ``St_L``'s stored planes (see the module docstring)."""
    i = zarr_io.st_l_position(store, GROUP, St_L)
    zarr_io.open_array(store, f"{GROUP}/stored_mass")[i] = stored_mass


def level_probabilities(store: Path, St_L: float) -> Iterator[tuple[int, np.ndarray]]:
    """Yield ``(N, P_N)`` for the ``St_L`` label, one level at a time (float64 per bin).

    Monte-Carlo counts are divided by the samples generated at that level
    (docs/model.md#monte-carlo).
    """
    root = zarr_io.open_root(store, mode="r")
    i = zarr_io.st_l_position(store, GROUP, St_L)
    levels = np.asarray(zarr_io.member_array(root, f"{GROUP}/N")[:])
    method = root[GROUP].attrs["method"]
    if method == "montecarlo":
        counts = zarr_io.member_array(root, f"{GROUP}/counts")
        n = np.asarray(zarr_io.member_array(root, f"{GROUP}/n_samples")[i], dtype=np.float64)
        for k, N in enumerate(levels):
            dense = _read_plane(counts, _shard_file(store, counts, (i, k)), (i, k))
            dense = dense.astype(np.float64)
            yield int(N), dense / n[k] if n[k] > 0 else dense
    else:
        prob = zarr_io.member_array(root, f"{GROUP}/probability")
        for k, N in enumerate(levels):
            plane = _read_plane(prob, _shard_file(store, prob, (i, k)), (i, k))
            yield int(N), plane.astype(np.float64)


def _shard_file(store: Path, arr: zarr.Array[Any], leading: tuple[int, int]) -> Path:
    return as_path(store) / arr.path / arr.metadata.encode_chunk_key((*leading, 0, 0))


PROBABILITY_ATTRS = _attrs(
    "probability per bin",
    "probability of each (log10 C, log10 S) bin at level N; Monte-Carlo: counts / n_samples, "
    "derived on reading, not stored (docs/variables.md#probability)",
)


def probability(cube: xr.Dataset) -> xr.DataArray:
    """The per-bin probability of a ``cascade`` dataset, whatever its method (lazy if ``cube``
    is). Exact: the stored ``probability``. Monte-Carlo: ``counts / n_samples`` in float64 (the
    same division the evaluation uses), NaN where a level holds no samples (not yet written)."""
    if "probability" in cube.data_vars:
        return cube["probability"]
    n = cube[N_SAMPLES].astype(np.float64)
    p = cube["counts"].astype(np.float64) / n.where(n > 0)
    p.attrs = dict(PROBABILITY_ATTRS)
    return p.rename("probability")
