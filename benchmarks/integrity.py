"""Cost of the integrity checks on an exact-method cube region; prints one JSON object.

Writes one St_L of ``LEVELS`` planes at 2000 x 2000 float64 (a Gaussian blob of unit mass per
plane, like an exact solution's level) twice: with the checked writer
(``cube.write_exact_region``: mass check + CRC-32C per plane) and with plain zarr writes of the
same planes (baseline, same run). Then reads the region back plainly (baseline) and verifies it
(``integrity.verify_cascade_region``: read + mass identity + checksum). Ratios are what to
compare; absolute times depend on the (shared) machine.

    .venv/bin/python benchmarks/integrity.py [LEVELS]
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import zarr

from pipeline.model.grid import BinGrid
from pipeline.store import cube, integrity, zarr_io

BINS = 2000


def planes(levels: int) -> list[np.ndarray]:
    x = np.linspace(-1.0, 1.0, BINS)
    out = []
    for k in range(levels):
        w = 0.05 + 0.01 * k
        p = np.exp(-(x[:, None] ** 2 + x[None, :] ** 2) / (2 * w * w))
        p[p < 1e-300] = 0.0
        out.append(p / p.sum())
    return out


def make_store(root: Path, name: str, levels: int) -> Path:
    store = root / name
    zarr.open_group(str(store), mode="w-", zarr_format=3)
    cube.create_cube(store, "exact", [0.01], list(range(1, levels + 1)), BinGrid(BINS, -10, 10))
    integrity.create_manifest(store, [0.01], list(range(1, levels + 1)), ["D_peak_km"])
    return store


def best_of(n: int, fn) -> float:
    best = float("inf")
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(levels: int = 20) -> dict:
    data = planes(levels)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        checked = make_store(root, "checked.zarr", levels)
        plain = make_store(root, "plain.zarr", levels)

        def write_checked() -> None:
            stream = ((k, p, 0.0) for k, p in enumerate(data))
            cube.write_exact_region(checked, 0, stream, levels)

        def write_plain() -> None:
            arr = zarr_io.open_array(plain, "cascade/probability")
            for k, p in enumerate(data):
                arr[0, k] = p

        t_plain_write = best_of(3, write_plain)
        t_checked_write = best_of(3, write_checked)

        def read_plain() -> None:
            arr = zarr_io.open_array(checked, "cascade/probability", mode="r")
            for k in range(levels):
                np.asarray(arr[0, k]).sum()

        def verify() -> None:
            assert integrity.verify_cascade_region(checked, 0) == []

        t_read = best_of(3, read_plain)
        t_verify = best_of(3, verify)
        t_crc = best_of(3, lambda: [integrity.plane_checksum(p, 0.0) for p in data]) / levels
    return {
        "what": f"one St_L, {levels} levels of {BINS}x{BINS} float64",
        "write_plain_s": round(t_plain_write, 3),
        "write_checked_s": round(t_checked_write, 3),
        "write_overhead_ratio": round(t_checked_write / t_plain_write, 3),
        "read_and_sum_s": round(t_read, 3),
        "verify_s": round(t_verify, 3),
        "verify_over_read_ratio": round(t_verify / t_read, 3),
        "crc32c_ms_per_plane": round(1e3 * t_crc, 2),
    }


if __name__ == "__main__":
    print(json.dumps(main(int(sys.argv[1]) if len(sys.argv) > 1 else 20)))
