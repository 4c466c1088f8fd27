"""Store layer bookkeeping: shard files, their reduction, cube templates and completion."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from pipeline.model.grid import BinGrid
from pipeline.model.montecarlo import run_shard, sum_shards
from pipeline.store import cube, shards, zarr_io

GRID = BinGrid(50, -5.0, 5.0)


@pytest.fixture(scope="module")
def results():
    return [
        run_shard(0.04, 9, 5, 30 + k, GRID, np.random.SeedSequence(11, spawn_key=(k,)))
        for k in range(4)
    ]


def test_shard_file_round_trip_is_exact(tmp_path, results) -> None:
    r = results[0]
    assert max(int(lc.counts.max(initial=0)) for lc in r.level_counts) > 255  # not just uint8
    path = shards.shard_path(tmp_path, "st000-shard0000")
    shards.write_shard(path, r, "abc")
    back = shards.read_shard(path, "abc")
    for N in range(1, r.levels + 1):
        np.testing.assert_array_equal(back.dense(N), r.dense(N))
        assert back.dense(N).dtype == np.uint64
    np.testing.assert_array_equal(back.n_samples, r.n_samples)
    np.testing.assert_array_equal(back.underflow, r.underflow)
    np.testing.assert_array_equal(back.overflow, r.overflow)
    assert (back.St_L, back.levels, back.cascades, back.grid) == (
        r.St_L,
        r.levels,
        r.cascades,
        r.grid,
    )
    with pytest.raises(ValueError, match="spec abc, not this spec another"):
        shards.read_shard(path, "another")
    assert not list(tmp_path.glob(".*tmp*"))  # no temporary file left behind


def test_sum_of_shard_files_equals_the_sum_in_memory(tmp_path, results) -> None:
    paths = []
    for k, r in enumerate(results):
        paths.append(shards.shard_path(tmp_path, f"s{k}"))
        shards.write_shard(paths[-1], r, "h", (0, k), "engine-1")
    expected = sum_shards(results)
    for order in (paths, paths[::-1]):
        total = shards.sum_shard_files(order, "h")
        assert total.grid == GRID and total.levels == expected.levels
        assert total.cascades == sum(r.cascades for r in results)
        for N in range(1, total.levels + 1):
            np.testing.assert_array_equal(total.dense(N), expected.dense(N))
            np.testing.assert_array_equal(total.dense(N), sum(r.dense(N) for r in results))
        np.testing.assert_array_equal(total.n_samples, expected.n_samples)
        np.testing.assert_array_equal(total.underflow, expected.underflow)
        np.testing.assert_array_equal(total.overflow, expected.overflow)
        np.testing.assert_array_equal(total.off_grid, expected.off_grid)
        np.testing.assert_array_equal(total.off_grid, sum(r.off_grid for r in results))
    keys = [("s0", 0, 0), ("s3", 0, 3), ("s9", 0, 9)]
    assert shards.finished_shards(tmp_path, keys, "h", ["engine-1"]) == {"s0", "s3"}
    with pytest.raises(ValueError, match="another spec"):
        shards.finished_shards(tmp_path, [("s0", 0, 0)], "other", ["engine-1"])


def test_cube_template_regions_and_completion(tmp_path, results) -> None:
    store = tmp_path / "c.zarr"
    import zarr

    zarr.open_group(str(store), mode="w-", zarr_format=3)
    cube.create_cube(store, "montecarlo", [0.04, 0.01], list(range(1, 10)), GRID)
    assert zarr_io.completed(store, cube.GROUP) == frozenset()
    r = sum_shards(results)
    cube.write_counts(
        store,
        0.01,
        ((k, r.dense(k + 1)) for k in range(9)),
        r.n_samples,
        r.underflow,
        r.overflow,
        r.off_grid,
    )
    zarr_io.mark_complete(store, cube.GROUP, 0.01)
    assert zarr_io.completed(store, cube.GROUP) == {0.01}
    ds = xr.open_zarr(store, group="cascade", consolidated=False)
    # St_L ascending in the store whatever the order given; written by label
    np.testing.assert_array_equal(ds.St_L.values, [0.01, 0.04])
    np.testing.assert_array_equal(ds.counts.isel(St_L=0, N=4).values, r.dense(5))
    np.testing.assert_array_equal(ds.counts.sel(St_L=0.01, N=5).values, r.dense(5))
    assert int(ds.counts.sel(St_L=0.04).sum()) == 0  # the other region was never written
    # bookkeeping is an attribute, not a data variable
    assert set(ds.data_vars) == {"counts", "n_samples", "underflow", "overflow", "off_grid"}
    assert ds.attrs["complete_St_L"] == [0.01]
    np.testing.assert_array_equal(ds.log10_C_bounds.values[:, 0], GRID.edges[:-1])
    # one name for the probability: counts / n_samples, NaN where nothing is written yet
    p = cube.probability(ds)
    np.testing.assert_array_equal(
        p.sel(St_L=0.01, N=3).values, r.dense(3) / float(r.n_samples[2])
    )
    assert bool(np.isnan(p.sel(St_L=0.04)).all())
    with pytest.raises(KeyError, match=r"no St_L = 0\.02"):
        cube.write_off_grid(store, 0.02, np.zeros(9))
    levels = list(cube.level_probabilities(store, 0.01))
    assert [N for N, _ in levels] == list(range(1, 10))
    np.testing.assert_array_equal(levels[2][1], r.dense(3) / float(r.n_samples[2]))
