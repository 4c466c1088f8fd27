"""Compressed size of an exact cube under candidate zarr v3 encodings (issue 14, goal 1).

Reads every ``(St_L, N)`` plane of ``cascade/probability`` from an existing store (e.g. one
written with the old float64 encoding) and encodes it in memory, one shard per plane of
``--chunk``-sized inner chunks with fill value 0, under each candidate:

* ``float32_blosc_zstd5_shuffle`` -- the encoding ``pipeline/store/cube.py`` uses;
* ``float32_blosc_zstd3_shuffle`` -- a lower compression level;
* ``float32_zstd3`` -- zstd without the byte shuffle;
* ``float32_keep20_blosc_zstd5_shuffle`` -- float32 with the lowest 3 of 23 mantissa bits
  rounded away (relative error up to 2^-21 ~ 4.8e-7 per bin instead of 6e-8): how much a
  coarser precision would save.

Prints ONE JSON object: ``bytes`` per candidate, the reference store's cube size on disk
(``reference_cube_bytes``), the number of non-zero bins and their count per decade of
probability (``nonzero_per_decade[k]``: values in ``[1e-(k+1), 1e-k)``), and the seconds spent
encoding per candidate.

Run: ``.venv/bin/python benchmarks/store_encoding.py STORE.zarr`` (``--every K`` encodes every
K-th level only).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import zarr
from zarr.codecs import BloscCodec, ZstdCodec
from zarr.storage import MemoryStore


def keep_mantissa_bits(x: np.ndarray, keep: int) -> np.ndarray:
    """float32 ``x`` rounded to ``keep`` explicit mantissa bits (round half away from zero)."""
    drop = 23 - keep
    u = x.view(np.uint32)
    half = np.uint32(1 << (drop - 1))
    mask = np.uint32((0xFFFFFFFF >> drop) << drop)
    return ((u + half) & mask).view(np.float32)


CANDIDATES = {
    "float32_blosc_zstd5_shuffle": (
        23,
        lambda: BloscCodec(cname="zstd", clevel=5, shuffle="shuffle"),
    ),
    "float32_blosc_zstd3_shuffle": (
        23,
        lambda: BloscCodec(cname="zstd", clevel=3, shuffle="shuffle"),
    ),
    "float32_zstd3": (23, lambda: ZstdCodec(level=3)),
    "float32_keep20_blosc_zstd5_shuffle": (
        20,
        lambda: BloscCodec(cname="zstd", clevel=5, shuffle="shuffle"),
    ),
}


def encoded_bytes(plane: np.ndarray, chunk: int, codec) -> int:  # type: ignore[no-untyped-def]
    store = MemoryStore()
    n = plane.shape[0]
    shard = -(-n // chunk) * chunk
    arr = zarr.create_array(
        store, shape=plane.shape, shards=(shard, shard), chunks=(chunk, chunk),
        dtype=plane.dtype, compressors=codec, fill_value=0,
    )  # fmt: skip
    arr[:] = plane
    return sum(len(v.to_bytes()) for k, v in store._store_dict.items() if k.startswith("c/"))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("store", type=Path)
    p.add_argument("--chunk", type=int, default=250)
    p.add_argument("--every", type=int, default=1)
    a = p.parse_args()
    prob = zarr.open_array(str(a.store), path="cascade/probability", mode="r")
    n_st, n_lev = prob.shape[:2]
    sizes = dict.fromkeys(CANDIDATES, 0)
    seconds = dict.fromkeys(CANDIDATES, 0.0)
    nonzero = 0
    per_decade = np.zeros(40, dtype=np.int64)
    planes = 0
    for i in range(n_st):
        for k in range(0, n_lev, a.every):
            p64 = np.asarray(prob[i, k], dtype=np.float64)
            nz = p64[p64 > 0]
            nonzero += nz.size
            per_decade += np.bincount(
                np.clip(np.floor(-np.log10(nz)).astype(int), 0, 39), minlength=40
            )
            p32 = p64.astype(np.float32)
            for name, (keep, codec) in CANDIDATES.items():
                t = time.perf_counter()
                plane = p32 if keep >= 23 else keep_mantissa_bits(p32, keep)
                sizes[name] += encoded_bytes(plane, a.chunk, codec())
                seconds[name] += time.perf_counter() - t
            planes += 1
    ref = sum(
        f.stat().st_size for f in (a.store / "cascade" / "probability").rglob("*") if f.is_file()
    )
    print(
        json.dumps(
            {
                "benchmark": "store_encoding",
                "store": str(a.store),
                "planes": planes,
                "every": a.every,
                "chunk": a.chunk,
                "bytes": sizes,
                "encode_s": seconds,
                "reference_cube_bytes": ref,
                "reference_dtype": str(prob.dtype),
                "nonzero_bins": int(nonzero),
                "nonzero_per_decade": per_decade.tolist(),
            }
        )
    )


if __name__ == "__main__":
    main()
