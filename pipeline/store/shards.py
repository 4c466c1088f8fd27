"""Finished Monte-Carlo shards on disk, so a run resumes without recomputing them.

Each shard is one ``.npz`` file in the run's work directory ``DIR/<name>.shards/``, written to a
temporary name and renamed into place (the rename is atomic). Per-level counts are stored as the
kernel's crop boxes, not as dense grids. Each file carries its key ``(st_index, shard_index)``,
the spec hash, the engine version and a checksum of its content, so that a file that is damaged,
swapped or left by other code is recognised and recomputed, never used
(:func:`pipeline.store.integrity.shard_file_problem`).
"""

from __future__ import annotations

import itertools
import logging
import zipfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TypeVar

import numpy as np

from pipeline.model.grid import BinGrid
from pipeline.model.montecarlo import LevelCounts, ShardResult, sum_shards
from pipeline.model.uncertainty import SampleGroup
from pipeline.store import atomic, integrity
from pipeline.store.location import as_path

log = logging.getLogger(__name__)

K = TypeVar("K")


def shard_path(work_dir: Path, key_name: str) -> Path:
    return as_path(work_dir) / f"{key_name}.npz"


def write_shard(
    path: Path,
    result: ShardResult,
    spec_hash: str,
    key: tuple[int, int] = (-1, -1),
    engine_version: str = "",
) -> None:
    """Atomically write ``result`` (shard ``key = (st_index, shard_index)``) to ``path``.

    Written to a temporary file, fsynced and renamed; a failed write (e.g. a full disk) removes
    the temporary file before re-raising.
    """
    path = as_path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    boxes = np.array(
        [(lc.row0, lc.col0, *lc.counts.shape) for lc in result.level_counts], dtype=np.int64
    ).reshape(-1, 4)
    flat = (
        np.concatenate([lc.counts.ravel() for lc in result.level_counts])
        if result.level_counts
        else np.zeros(0, dtype=np.uint64)
    ).astype(np.uint64)
    arrays = {
        "spec_hash": np.array(spec_hash),
        "st_index": np.int64(key[0]),
        "shard_index": np.int64(key[1]),
        "engine_version": np.array(engine_version),
        "St_L": np.float64(result.St_L),
        "levels": np.int64(result.levels),
        "prune_level": np.int64(result.prune_level),
        "cascades": np.int64(result.cascades),
        "grid": np.array([result.grid.bins, result.grid.log10_min, result.grid.log10_max]),
        "boxes": boxes,
        # Deep levels' boxes cover much of the grid with small counts: the narrowest dtype and
        # a fast deflate make the file several times smaller than raw uint64 (exact either way).
        "flat_counts": flat.astype(_narrowest_uint(flat)),
        "n_samples": np.asarray(result.n_samples, dtype=np.uint64),
        "underflow": np.asarray(result.underflow, dtype=np.uint64),
        "overflow": np.asarray(result.overflow, dtype=np.uint64),
    }
    if result.off_grid is not None:
        arrays["off_grid"] = np.asarray(result.off_grid, dtype=np.uint64)
    arrays["checksum"] = integrity.shard_checksum(arrays)

    def write_zip(tmp: Path) -> None:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
            for name, value in arrays.items():
                with zf.open(f"{name}.npy", "w", force_zip64=True) as fh:
                    np.lib.format.write_array(fh, np.asanyarray(value), allow_pickle=False)

    atomic.write_atomically(path, write_zip, fsync=True)


def _narrowest_uint(values: np.ndarray) -> type:
    top = int(values.max()) if values.size else 0
    for dtype in (np.uint8, np.uint16, np.uint32):
        if top <= np.iinfo(dtype).max:
            return dtype
    return np.uint64


def read_shard(
    path: Path,
    spec_hash: str | None = None,
    key: tuple[int, int] | None = None,
    engine_versions: Sequence[str] | None = None,
) -> ShardResult:
    """Read a shard file after checking it (:func:`pipeline.store.integrity.load_shard_arrays`):
    always its checksum; with ``spec_hash``, ``key = (st_index, shard_index)`` and
    ``engine_versions``, also that it carries them. A file that fails raises
    :class:`~pipeline.store.integrity.ShardFileError` (a ``ValueError``) naming it and why."""
    st_index, shard_index = key if key is not None else (None, None)
    z = integrity.load_shard_arrays(path, st_index, shard_index, spec_hash, engine_versions)
    bins, lo, hi = z["grid"]
    grid = BinGrid(int(bins), float(lo), float(hi))
    flat = z["flat_counts"].astype(np.uint64)
    level_counts: list[LevelCounts] = []
    offset = 0
    for row0, col0, nr, nc in z["boxes"]:
        size = int(nr) * int(nc)
        level_counts.append(
            LevelCounts(
                int(row0), int(col0), flat[offset : offset + size].reshape(int(nr), int(nc))
            )
        )
        offset += size
    return ShardResult(
        St_L=float(z["St_L"]),
        levels=int(z["levels"]),
        prune_level=int(z["prune_level"]),
        cascades=int(z["cascades"]),
        grid=grid,
        level_counts=tuple(level_counts),
        n_samples=z["n_samples"].copy(),
        underflow=z["underflow"].copy(),
        overflow=z["overflow"].copy(),
        off_grid=z["off_grid"].copy() if "off_grid" in z else None,
    )


def read_or_recompute(
    path: Path,
    key: tuple[int, int],
    spec_hash: str,
    engine_versions: Sequence[str],
    recompute: Callable[[], ShardResult],
    engine_version: str,
) -> ShardResult:
    """Shard ``key`` from its file when that file is intact; otherwise the file is moved aside
    (``.NAME.damaged``, logged with the reason), the shard recomputed by ``recompute()``
    (bit-identical: a shard's stream depends only on its seed and key) and written in its
    place. A missing file is recomputed the same way. A file of another spec is never used nor
    touched: it raises :class:`~pipeline.store.integrity.ShardFileError`.

    This is how every reader inside a run (the reduce step, the error estimate) gets a shard,
    so a file replaced, truncated or flipped while the run is going is never summed.
    """
    path = as_path(path)
    try:
        return read_shard(path, spec_hash, key, engine_versions)
    except integrity.ShardFileError as err:
        if err.foreign:
            raise
        if path.exists():
            moved = integrity.quarantine(path)
            log.warning(
                "%s: %s; moved to %s and recomputing this shard", path, err.problem, moved.name
            )
        else:
            log.warning("%s: missing; recomputing this shard", path)
    result = recompute()
    write_shard(path, result, spec_hash, key, engine_version)
    return result


def finished_shards(
    work_dir: Path,
    keys: Sequence[tuple[str, int, int]],
    spec_hash: str,
    engine_versions: Sequence[str],
) -> set[str]:
    """The names among ``keys = [(name, st_index, shard_index), ...]`` whose shard file exists
    and is intact: readable, matching its checksum, its key, ``spec_hash`` and one of
    ``engine_versions``.

    A damaged, swapped or foreign-engine file is logged with its name and moved aside
    (``.NAME.damaged``), so it is recomputed and never used. A file of another spec is never
    reused nor touched: it raises ValueError naming it.
    """
    found = set()
    for name, st_index, shard_index in keys:
        path = shard_path(work_dir, name)
        if not path.exists():
            continue
        problem = integrity.shard_file_problem(
            path, st_index, shard_index, spec_hash, engine_versions
        )
        if problem is None:
            found.add(name)
            continue
        if problem.startswith("spec "):
            raise ValueError(
                f"{path} was written by another spec ({problem}); move {as_path(work_dir)} aside "
                "or rename the sweep"
            )
        moved = integrity.quarantine(path)
        log.warning("%s: %s; moved to %s and recomputing this shard", path, problem, moved.name)
    return found


def sum_shard_files(paths: Sequence[Path], spec_hash: str) -> ShardResult:
    """Exact integer sum of shard files (one :class:`ShardSum`, reading one file at a time;
    each checked by :func:`read_shard`)."""
    if not paths:
        raise ValueError("no shard files to reduce")
    return sum_shards(read_shard(p, spec_hash) for p in paths)


def sample_group(results: Sequence[ShardResult] | Iterator[ShardResult]) -> SampleGroup:
    """The summed counts of one jackknife group of shards (docs/model.md#monte-carlo).

    A group of one shard is that shard's own boxes; a larger group is summed exactly in
    integers. Either way only this group is in memory.
    """
    items = iter(results)
    first = next(items)
    second = next(items, None)
    r = first if second is None else sum_shards(itertools.chain([first, second], items))
    boxes = [(lc.row0, lc.col0, lc.counts) for lc in r.level_counts]
    return SampleGroup(np.asarray(r.n_samples), boxes)


def read_sample_group(paths: Sequence[Path], spec_hash: str) -> SampleGroup:
    """The :class:`SampleGroup` of shard files ``paths`` (each checked by :func:`read_shard`)."""
    if not paths:
        raise ValueError("no shard files in the group")
    return sample_group(read_shard(p, spec_hash) for p in paths)


def sample_groups(
    groups: Sequence[Sequence[K]], read: Callable[[K], ShardResult]
) -> Iterator[SampleGroup]:
    """Yield the :class:`SampleGroup` of each group of shards, each shard got by ``read``
    (e.g. :func:`read_or_recompute`), lazily: one group in memory at a time."""
    for names in groups:
        yield sample_group(read(k) for k in names)
