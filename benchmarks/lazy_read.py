"""Lazy reads: open a run and read one (St_L, N) plane of its cube (issue 14, goal 3).

Prints ONE JSON object on stdout:

* ``open_and_read_s``: wall time of ``pipeline.open_run(STORE)`` plus reading one plane of the
  cube (``cascade/probability`` or ``cascade/counts`` at ``--st-index``, ``--n-index``) into
  numpy, after the imports (xarray, zarr, dask: a one-off ~1-10 s per interpreter, not a
  property of the store) and one untimed open; the median of ``--repeats`` (``_all`` lists
  them); goal <= 0.3 s;
* ``bytes_read``: bytes the same open-and-read returned from the store, counted by a zarr
  ``LocalStore`` subclass (every ``get``, including partial reads of a shard and metadata);
  ``plane_shard_bytes`` is the size of that plane's shard file and ``metadata_bytes`` the bytes
  read from ``zarr.json``/consolidated metadata; ``bytes_read_other`` is what was read besides
  those two (the coordinates and small variables xarray loads eagerly when opening: bin centres,
  bounds, ``St_L``, ``N``), so ``bytes_read <= plane_shard_bytes + metadata_bytes + other``
  shows that no other plane was read;
* ``store_bytes``: size of the whole store, for scale.

Run: ``.venv/bin/python benchmarks/lazy_read.py STORE.zarr``. ``benchmarks/sweep_e2e.py
paper-inner`` runs it on the store it has just written.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _counting_store(root: Path):  # type: ignore[no-untyped-def]
    """A read-only ``LocalStore`` that records the bytes each key returns."""
    from zarr.storage import LocalStore

    class CountingStore(LocalStore):
        reads: dict[str, int]

        async def get(self, key, prototype, byte_range=None):  # type: ignore[no-untyped-def]
            buf = await super().get(key, prototype, byte_range)
            if buf is not None:
                self.reads[key] = self.reads.get(key, 0) + len(buf)
            return buf

        async def get_partial_values(self, prototype, key_ranges):  # type: ignore[no-untyped-def]
            key_ranges = list(key_ranges)
            out = await super().get_partial_values(prototype, key_ranges)
            for (key, _), buf in zip(key_ranges, out, strict=True):
                if buf is not None:
                    self.reads[key] = self.reads.get(key, 0) + len(buf)
            return out

    store = CountingStore(str(root), read_only=True)
    store.reads = {}
    return store


def _plane_variable(tree) -> str:  # type: ignore[no-untyped-def]
    return "probability" if "probability" in tree["cascade"].data_vars else "counts"


def measure(store: Path, st_index: int = 0, n_index: int = -1, repeats: int = 5) -> dict:
    """Time ``open_run`` + one plane, and count the bytes that reads (see the module doc)."""
    import xarray as xr

    from pipeline.store.catalog import open_run

    open_run(str(store)).close()  # imports and first-use setup, not timed
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        tree = open_run(str(store))
        var = _plane_variable(tree)
        plane = tree["cascade"][var].isel(St_L=st_index, N=n_index).values
        times.append(time.perf_counter() - t)
        tree.close()
    counting = _counting_store(store)
    tree = xr.open_datatree(counting, engine="zarr", chunks={}, consolidated=None)
    var = _plane_variable(tree)
    n_levels = tree["cascade"].sizes["N"]
    plane = tree["cascade"][var].isel(St_L=st_index, N=n_index).values
    tree.close()
    k = n_index % n_levels
    shard_key = f"cascade/{var}/c/{st_index}/{k}/0/0"
    shard_file = store / shard_key
    reads = counting.reads
    metadata = sum(v for key, v in reads.items() if key.endswith(("zarr.json", ".zmetadata")))
    plane_bytes = sum(v for key, v in reads.items() if key.startswith(f"cascade/{var}/c/"))
    other_planes = [
        key for key in reads if key.startswith(f"cascade/{var}/c/") and key != shard_key
    ]
    return {
        "store": str(store),
        "variable": var,
        "st_index": st_index,
        "n_index": k,
        "plane_shape": list(plane.shape),
        "plane_dtype": str(plane.dtype),
        "open_and_read_s": statistics.median(times),
        "open_and_read_s_all": times,
        "bytes_read": sum(reads.values()),
        "bytes_read_plane": plane_bytes,
        "plane_shard_bytes": shard_file.stat().st_size if shard_file.exists() else 0,
        "metadata_bytes": metadata,
        "bytes_read_other": sum(reads.values()) - plane_bytes - metadata,
        "other_planes_read": len(other_planes),
        "store_bytes": sum(p.stat().st_size for p in store.rglob("*") if p.is_file()),
        "goal_s": 0.3,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("store", type=Path)
    p.add_argument("--st-index", type=int, default=3)
    p.add_argument("--n-index", type=int, default=-1)
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args()
    print(
        json.dumps({"benchmark": "lazy-read", **measure(a.store, a.st_index, a.n_index, a.repeats)})
    )


if __name__ == "__main__":
    main()
