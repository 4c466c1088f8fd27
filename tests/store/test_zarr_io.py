"""The zarr helpers every writer shares (pipeline.store.zarr_io): the St_L and N coordinates,
CF bounds, member lookup and the explicit completion record, on a tiny store of our own."""

from __future__ import annotations

from pathlib import Path

import dask.array as da
import numpy as np
import pytest
import xarray as xr
import zarr

from pipeline.store import zarr_io


def test_coordinates_are_stored_ascending_with_units_and_names() -> None:
    name, values, attrs = zarr_io.st_l_coordinate([0.04, 0.01, 0.16])
    assert name == "St_L"
    np.testing.assert_array_equal(values, [0.01, 0.04, 0.16])
    assert values.dtype == np.float64
    assert attrs["units"] == "1" and attrs["long_name"] == "St_L"
    name, values, attrs = zarr_io.level_coordinate([3, 1, 2])
    assert name == "N"
    np.testing.assert_array_equal(values, [1, 2, 3])
    assert values.dtype == np.int64
    assert attrs["units"] == "1" and "2^(-N/3)" in attrs["description"]


def test_bounds_pair_each_cell_with_its_edges() -> None:
    edges = np.array([-1.0, 0.0, 0.5, 2.0])
    np.testing.assert_array_equal(zarr_io.bounds(edges), [[-1.0, 0.0], [0.0, 0.5], [0.5, 2.0]])
    assert zarr_io.bounds(np.array([0.0, 1.0])).shape == (1, 2)


def tiny_store(tmp_path: Path, St_L: list[float]) -> Path:
    """A store whose group ``g`` has the St_L coordinate and one lazy variable over it."""
    name, values, attrs = zarr_io.st_l_coordinate(St_L)
    ds = xr.Dataset(
        {"x": ((name,), da.zeros(len(values), chunks=1))},
        coords={name: (name, values, attrs)},
    )
    store = tmp_path / "tiny.zarr"
    zarr_io.write_template(ds, store, "g")
    return store


def test_template_writes_coordinates_and_no_data_chunk(tmp_path: Path) -> None:
    store = tiny_store(tmp_path, [0.04, 0.01])
    assert not list((store / "g" / "x").glob("c/*"))  # no chunk of the lazy variable
    np.testing.assert_array_equal(zarr_io.open_array(store, "g/St_L", mode="r")[:], [0.01, 0.04])
    with pytest.raises(FileExistsError):
        zarr_io.write_template(xr.Dataset(), store, "g")  # mode w-: never over a group
    root = zarr_io.open_root(store, mode="r")
    assert isinstance(zarr_io.member_array(root, "g/x"), zarr.Array)
    with pytest.raises(TypeError, match="g is a group, not an array"):
        zarr_io.member_array(root, "g")


def test_st_l_position_is_by_label_not_spec_order(tmp_path: Path) -> None:
    store = tiny_store(tmp_path, [0.16, 0.01, 0.04])
    assert zarr_io.st_l_position(store, "g", 0.01) == 0
    assert zarr_io.st_l_position(store, "g", 0.16) == 2
    with pytest.raises(KeyError, match=r"no St_L = 0.02 in the store \(\[0.01, 0.04, 0.16\]\)"):
        zarr_io.st_l_position(store, "g", 0.02)


def test_completion_is_recorded_per_label_and_flags_follow_the_coordinate(tmp_path: Path) -> None:
    store = tiny_store(tmp_path, [0.04, 0.01, 0.16])
    assert zarr_io.completed(store, "g") == frozenset()
    np.testing.assert_array_equal(zarr_io.completed_flags(store, "g"), [False, False, False])
    zarr_io.mark_complete(store, "g", 0.16)
    zarr_io.mark_complete(store, "g", 0.01)
    zarr_io.mark_complete(store, "g", 0.01)  # idempotent
    assert zarr_io.completed(store, "g") == {0.01, 0.16}
    np.testing.assert_array_equal(zarr_io.completed_flags(store, "g"), [True, False, True])
    assert zarr_io.open_root(store, mode="r")["g"].attrs[zarr_io.COMPLETE_ATTR] == [0.01, 0.16]
    zarr_io.mark_incomplete(store, "g", 0.16)
    np.testing.assert_array_equal(zarr_io.completed_flags(store, "g"), [True, False, False])
    # plain xarray sees the record through the consolidated metadata kept current
    with xr.open_zarr(store, group="g") as ds:
        assert ds.attrs[zarr_io.COMPLETE_ATTR] == [0.01]


def test_older_stores_complete_array_still_counts_and_is_cleared(tmp_path: Path) -> None:
    store = tiny_store(tmp_path, [0.01, 0.04])
    group = zarr_io.open_root(store)["g"]
    assert isinstance(group, zarr.Group)
    group.create_array("complete", shape=(2,), dtype=bool)[:] = [False, True]
    assert zarr_io.completed(store, "g") == {0.04}
    np.testing.assert_array_equal(zarr_io.completed_flags(store, "g"), [False, True])
    zarr_io.mark_incomplete(store, "g", 0.04)
    assert zarr_io.completed(store, "g") == frozenset()
    np.testing.assert_array_equal(zarr_io.open_array(store, "g/complete")[:], [False, False])
