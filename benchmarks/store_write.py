"""What writing one exact-cube plane costs: zarr's own write against the cube's direct shard
writer (``pipeline.store.shard_write``), both in the cube's layout, on the solver's planes.

Solves one ``St_L`` of paper-inner's grid (every ``--every``-th level kept), encodes the planes
as the cube stores them (``quantize_plane``), then writes them ``REPEAT`` times each way into a
fresh store and prints ONE JSON object:

* ``cpu_s_per_plane`` / ``wall_s_per_plane`` ``{"zarr", "direct"}``: best of ``REPEAT`` passes;
  CPU time is the process's (zarr compresses in a thread pool, so its wall time hides CPU that
  a busy worker does not have);
* ``ratio_cpu`` = direct / zarr, the number to compare across machines;
* ``identical_files``: every shard file the direct writer made equals zarr's byte for byte;
* ``quantize_s_per_plane``: making the float32 values, for scale.

Run: ``.venv/bin/python benchmarks/store_write.py [--st-l 0.02] [--every 6] [--tmp DIR]``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import zarr

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.model.exact import exact_levels  # noqa: E402
from pipeline.model.grid import BinGrid  # noqa: E402
from pipeline.store import cube, quantize, shard_write  # noqa: E402

REPEAT = 3


def _array(path: Path, n_planes: int, bins: int) -> zarr.Array:
    enc = cube.plane_encoding(bins, cube.PROBABILITY_DTYPE)
    return zarr.create_array(
        str(path),
        shape=(1, n_planes, bins, bins),
        dtype=cube.PROBABILITY_DTYPE,
        chunks=enc["chunks"],
        shards=enc["shards"],
        compressors=enc["compressors"],
        fill_value=0,
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--st-l", type=float, default=0.02)
    p.add_argument("--every", type=int, default=6)
    p.add_argument("--tmp", type=Path, default=None)
    a = p.parse_args()
    grid = BinGrid(2000, -10.0, 10.0)  # paper-inner's grid
    planes = [lev.probability for lev in exact_levels(a.st_l, 60, grid)][:: a.every]
    quantize.quantize_plane(np.ones((2, 2)))  # compile (or load) before timing
    t = time.perf_counter()
    stored = [quantize.quantize_plane(P) for P in planes]
    quantize_s = (time.perf_counter() - t) / len(planes)
    with tempfile.TemporaryDirectory(dir=a.tmp) as tmp:
        arrays = {
            how: _array(Path(tmp) / f"{how}.zarr", len(stored), grid.bins)
            for how in ("zarr", "direct")
        }
        cpu: dict[str, float] = {}
        wall: dict[str, float] = {}
        for how, arr in arrays.items():
            best_cpu = best_wall = np.inf
            for _ in range(REPEAT):  # best of REPEAT: the machine is shared
                c0, w0 = time.process_time(), time.perf_counter()
                for k, plane in enumerate(stored):
                    if how == "zarr":
                        arr[0, k] = plane
                    else:
                        shard_write.write_plane(arr, (0, k), plane)
                best_cpu = min(best_cpu, time.process_time() - c0)
                best_wall = min(best_wall, time.perf_counter() - w0)
            cpu[how], wall[how] = best_cpu / len(stored), best_wall / len(stored)
        identical = True
        for k in range(len(stored)):
            key = arrays["zarr"].metadata.encode_chunk_key((0, k, 0, 0))
            files = [Path(tmp) / f"{how}.zarr" / key for how in ("zarr", "direct")]
            if files[0].exists() != files[1].exists() or (
                files[0].exists() and files[0].read_bytes() != files[1].read_bytes()
            ):
                identical = False
        store_bytes = {
            how: sum(
                f.stat().st_size for f in (Path(tmp) / f"{how}.zarr").rglob("*") if f.is_file()
            )
            for how in arrays
        }
    out = {
        "benchmark": "store_write",
        "St_L": a.st_l,
        "planes": len(stored),
        "blosc_level": cube.BLOSC_LEVEL,
        "cpu_s_per_plane": cpu,
        "wall_s_per_plane": wall,
        "ratio_cpu": cpu["direct"] / cpu["zarr"],
        "identical_files": identical,
        "store_bytes": store_bytes,
        "quantize_s_per_plane": quantize_s,
        "load_average": os.getloadavg(),
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
