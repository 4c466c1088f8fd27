"""Cube encoding: float32 planes with stored_mass, one shard per plane, empty chunks not written,
and a plane read touches that plane's shard only."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import dask
import numpy as np
import xarray as xr
import zarr

from pipeline.model.grid import BinGrid
from pipeline.store import cube, quantize

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

import lazy_read  # noqa: E402

GRID = BinGrid(500)  # 2 x 2 chunks of 250 per plane
ST_L = (0.01, 0.04)


def exact_store(tmp_path: Path) -> tuple[Path, np.ndarray]:
    store = tmp_path / "e.zarr"
    zarr.open_group(str(store), mode="w-", zarr_format=3)
    cube.create_cube(store, "exact", ST_L, [1, 2, 3], GRID)  # ascending: position = index
    rng = np.random.default_rng(5)
    planes = np.zeros((2, 3, 500, 500))
    planes[0, 0, 10:40, 20:60] = rng.random((30, 40))  # one chunk only
    planes[1, 2] = rng.random((500, 500)) * 10.0 ** rng.uniform(-30, 0, (500, 500))
    planes /= np.maximum(planes.sum(axis=(2, 3), keepdims=True), 1e-300)
    for i in range(2):
        mass = np.zeros(3)
        for k in range(3):
            mass[k] = cube.write_probability_level(store, ST_L[i], k, planes[i, k])
        cube.write_stored_mass(store, ST_L[i], mass)
        cube.write_off_grid(store, ST_L[i], np.zeros(3))
    return store, planes


def test_float32_values_and_stored_mass(tmp_path: Path) -> None:
    store, planes = exact_store(tmp_path)
    ds = xr.open_zarr(store, group="cascade", consolidated=False)
    assert ds.probability.dtype == np.float32
    got = ds.probability.values
    for i in range(2):
        for k in range(3):
            np.testing.assert_array_equal(got[i, k], quantize.quantize_plane(planes[i, k]))
            worst = quantize.worst_suffix_error(planes[i, k], got[i, k])
            assert worst <= quantize.SUFFIX_TOLERANCE
    kept = got > 0
    # every value kept is within 2^-CELL_BITS (down to 1e-30: no subnormals)
    assert np.abs(got[kept] / planes[kept] - 1.0).max() <= 2.0**-quantize.CELL_BITS
    mass = ds.stored_mass.values
    np.testing.assert_allclose(mass, got.astype(np.float64).sum(axis=(2, 3)), rtol=1e-12)
    written = planes.sum(axis=(2, 3)) > 0
    assert np.abs(mass[written] - 1.0).max() <= quantize.SUFFIX_TOLERANCE
    assert (mass[~written] == 0).all()
    # the float64 streaming reader gives the stored values back exactly
    levels = dict(cube.level_probabilities(store, ST_L[1]))
    assert levels[3].dtype == np.float64
    np.testing.assert_array_equal(levels[3], got[1, 2].astype(np.float64))


def test_one_shard_per_plane_and_empty_chunks_not_written(tmp_path: Path) -> None:
    store, _ = exact_store(tmp_path)
    meta = json.loads((store / "cascade" / "probability" / "zarr.json").read_text())
    codec = meta["codecs"][0]
    assert codec["name"] == "sharding_indexed"
    assert codec["configuration"]["chunk_shape"] == [1, 1, 250, 250]
    assert {c["name"] for c in codec["configuration"]["codecs"]} <= {"bytes", "blosc"}
    shards = sorted(
        str(p.relative_to(store / "cascade" / "probability" / "c"))
        for p in (store / "cascade" / "probability" / "c").rglob("*")
        if p.is_file()
    )
    assert shards == ["0/0/0/0", "1/2/0/0"]  # all-zero planes: no file at all
    sparse = (store / "cascade" / "probability" / "c" / "0" / "0" / "0" / "0").stat().st_size
    dense = (store / "cascade" / "probability" / "c" / "1" / "2" / "0" / "0").stat().st_size
    # one of four chunks written: far less than a dense plane's 500^2 float32
    assert sparse < 30 * 40 * 4 + 1000 < dense


def test_reading_one_plane_reads_only_its_shard(tmp_path: Path) -> None:
    store, _ = exact_store(tmp_path)
    counting = lazy_read._counting_store(store)
    tree = xr.open_datatree(counting, engine="zarr", chunks={}, consolidated=False)
    # read in this process: the session's embedded cluster, once started by another test, is
    # Dask's default, and its workers would read through copies of the counting store
    with dask.config.set(scheduler="synchronous"):
        plane = tree["cascade"]["probability"].isel(St_L=1, N=2).values
    assert plane.shape == (500, 500) and plane.any()
    chunk_keys = [k for k in counting.reads if k.startswith("cascade/probability/c/")]
    assert chunk_keys == ["cascade/probability/c/1/2/0/0"]
    shard_size = (store / chunk_keys[0]).stat().st_size
    # the whole shard at most, plus its 68-byte index, which zarr may read more than once
    assert counting.reads[chunk_keys[0]] <= shard_size + 4 * 68
