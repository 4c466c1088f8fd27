"""Finished Monte-Carlo shards on disk, so a run resumes without recomputing them.

Each shard is one ``.npz`` file in the run's work directory ``DIR/<name>.shards/``, written to a
temporary name and renamed into place: a file that exists is complete (the rename is atomic).
Per-level counts are stored as the kernel's crop boxes, not as dense grids.
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from pipeline.model.grid import BinGrid
from pipeline.model.montecarlo import LevelCounts, ShardResult, sum_shards
from pipeline.model.uncertainty import SampleGroup


def shard_path(work_dir: Path, key_name: str) -> Path:
    return Path(work_dir) / f"{key_name}.npz"


def write_shard(path: Path, result: ShardResult, spec_hash: str) -> None:
    """Atomically write ``result`` to ``path`` (tmp file + rename)."""
    path = Path(path)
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
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        for name, value in arrays.items():
            with zf.open(f"{name}.npy", "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asanyarray(value), allow_pickle=False)
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _narrowest_uint(values: np.ndarray) -> type:
    top = int(values.max()) if values.size else 0
    for dtype in (np.uint8, np.uint16, np.uint32):
        if top <= np.iinfo(dtype).max:
            return dtype
    return np.uint64


def read_shard(path: Path, spec_hash: str | None = None) -> ShardResult:
    """Read a shard file; with ``spec_hash``, refuse a file written by another spec."""
    with np.load(path, allow_pickle=False) as z:
        found = str(z["spec_hash"])
        if spec_hash is not None and found != spec_hash:
            raise ValueError(f"{path}: shard belongs to spec {found[:12]}, not {spec_hash[:12]}")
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
        )


def finished_shards(work_dir: Path, key_names: Sequence[str], spec_hash: str) -> set[str]:
    """The key names among ``key_names`` whose shard file exists and belongs to ``spec_hash``.

    A file of another spec is never reused nor overwritten: it raises ValueError naming it.
    """
    found = set()
    for k in key_names:
        path = shard_path(work_dir, k)
        if not path.exists():
            continue
        with np.load(path, allow_pickle=False) as z:
            owner = str(z["spec_hash"])
        if owner != spec_hash:
            raise ValueError(
                f"{path} was written by another spec (hash {owner[:12]}, this spec "
                f"{spec_hash[:12]}); move {Path(work_dir)} aside or rename the sweep"
            )
        found.add(k)
    return found


def sum_shard_files(paths: Sequence[Path], spec_hash: str) -> ShardResult:
    """Exact integer sum of shard files (one :class:`ShardSum`, reading one file at a time)."""
    if not paths:
        raise ValueError("no shard files to reduce")
    return sum_shards(read_shard(p, spec_hash) for p in paths)


def read_sample_group(paths: Sequence[Path], spec_hash: str) -> SampleGroup:
    """The summed counts of one jackknife group of shard files (docs/model.md#monte-carlo).

    A group of one shard is that shard's own boxes; a larger group is summed exactly in
    integers (:func:`sum_shard_files`). Either way only this group is in memory.
    """
    r = read_shard(paths[0], spec_hash) if len(paths) == 1 else sum_shard_files(paths, spec_hash)
    boxes = [(lc.row0, lc.col0, lc.counts) for lc in r.level_counts]
    return SampleGroup(np.asarray(r.n_samples), boxes)


def sample_groups(
    work_dir: Path, groups: Sequence[Sequence[str]], spec_hash: str
) -> Iterator[SampleGroup]:
    """Yield the :class:`SampleGroup` of each group of shard key names, reading lazily."""
    for names in groups:
        yield read_sample_group([shard_path(work_dir, k) for k in names], spec_hash)
