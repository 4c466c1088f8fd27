"""The direct shard writer makes exactly the files zarr makes (pipeline/store/shard_write.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import zarr
from zarr.codecs import ZstdCodec

from pipeline.store import cube, shard_write


def _cube_like(path: Path, bins: int, dtype: type, n_planes: int = 4) -> zarr.Array:
    enc = cube.plane_encoding(bins, dtype)
    return zarr.create_array(
        str(path),
        shape=(2, n_planes, bins, bins),
        dtype=dtype,
        chunks=enc["chunks"],
        shards=enc["shards"],
        compressors=enc["compressors"],
        fill_value=0,
    )


def _planes(bins: int, dtype: type, rng: np.random.Generator) -> list[np.ndarray]:
    """Planes that exercise the writer: partly empty (whole inner chunks at the fill value),
    all empty, full, and with a -0.0 (not the fill value's bits, so zarr writes it)."""
    if np.dtype(dtype).kind == "f":
        full = rng.random((bins, bins)).astype(dtype)
    else:
        full = rng.integers(0, 1000, (bins, bins)).astype(dtype)
    partial = full.copy()
    partial[: bins // 2] = 0
    partial[:, : bins // 3] = 0
    planes = [partial, np.zeros((bins, bins), dtype), full]
    if np.dtype(dtype).kind == "f":
        negative_zero = np.zeros((bins, bins), dtype)
        negative_zero[-1, -1] = -0.0
        planes.append(negative_zero)
    return planes


def _shard_file(root: Path, array: zarr.Array, i: int, k: int) -> Path:
    return root / array.metadata.encode_chunk_key((i, k, 0, 0))


# 100: one chunk; 300: a shard of 2 x 2 chunks hanging over the grid; 1000: 4 x 4;
# 1500: 6 x 6 (a Morton order that is not a full square of a power of two)
@pytest.mark.parametrize("bins", [100, 300, 1000, 1500])
@pytest.mark.parametrize("dtype", [np.float32, np.uint64])
def test_same_files_as_zarr(tmp_path: Path, bins: int, dtype: type) -> None:
    rng = np.random.default_rng(bins)
    by_zarr = _cube_like(tmp_path / "zarr.zarr", bins, dtype)
    direct = _cube_like(tmp_path / "direct.zarr", bins, dtype)
    planes = _planes(bins, dtype, rng)
    for k, plane in enumerate(planes):
        by_zarr[1, k] = plane
        shard_write.write_plane(direct, (1, k), plane)
    for k in range(len(planes)):
        a = _shard_file(tmp_path / "zarr.zarr", by_zarr, 1, k)
        b = _shard_file(tmp_path / "direct.zarr", direct, 1, k)
        assert a.exists() == b.exists(), k
        if a.exists():
            assert a.read_bytes() == b.read_bytes(), k
    # the empty plane has no file at all, the others one each
    assert not _shard_file(tmp_path / "direct.zarr", direct, 1, 1).exists()
    back = zarr.open_array(str(tmp_path / "direct.zarr"), mode="r")
    for k, plane in enumerate(planes):
        np.testing.assert_array_equal(back[1, k], plane)
    assert not np.asarray(back[0]).any()  # nothing else was touched


def test_rewrite_replaces_and_removes(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    arr = _cube_like(tmp_path / "a.zarr", 300, np.float32)
    first = rng.random((300, 300)).astype(np.float32)
    second = np.zeros((300, 300), np.float32)
    second[:10, :10] = 1.0
    shard_write.write_plane(arr, (0, 0), first)
    shard_write.write_plane(arr, (0, 0), second)
    np.testing.assert_array_equal(arr[0, 0], second)  # the old chunks are gone too
    shard_write.write_plane(arr, (0, 0), np.zeros((300, 300), np.float32))
    path = _shard_file(tmp_path / "a.zarr", arr, 0, 0)
    assert not path.exists()
    assert not np.asarray(arr[0, 0]).any()
    assert not list((tmp_path / "a.zarr").rglob("*.tmp-*"))


def test_other_layouts_are_written_by_zarr(tmp_path: Path) -> None:
    """A compressor the writer does not encode itself, planes of several shards, and no
    sharding at all: still the values asked for (zarr writes them)."""
    rng = np.random.default_rng(1)
    plane = rng.random((500, 500)).astype(np.float32)

    def array(name: str, chunk: int, **layout: object) -> zarr.Array:
        return zarr.create_array(
            str(tmp_path / f"{name}.zarr"),
            shape=(1, 2, 500, 500),
            dtype=np.float32,
            chunks=(1, 1, chunk, chunk),
            fill_value=0,
            **layout,
        )

    arrays = {
        "zstd": array("zstd", 250, shards=(1, 1, 500, 500), compressors=(ZstdCodec(level=1),)),
        "several_shards": array(
            "several",
            125,
            shards=(1, 1, 250, 250),
            compressors=cube.plane_encoding(500, np.float32)["compressors"],
        ),
        "unsharded": array("plain", 250),
    }
    for name, arr in arrays.items():
        shard_write.write_plane(arr, (0, 1), plane)
        np.testing.assert_array_equal(arr[0, 1], plane, err_msg=name)
        assert not np.asarray(arr[0, 0]).any(), name


def test_write_shard_refuses_wrong_coordinates(tmp_path: Path) -> None:
    arr = _cube_like(tmp_path / "a.zarr", 100, np.float32)
    with pytest.raises(ValueError, match="shard coordinates"):
        shard_write.write_shard(arr, (0, 0), np.zeros((100, 100), np.float32))


def test_read_only_array_is_refused_by_zarr(tmp_path: Path) -> None:
    arr = _cube_like(tmp_path / "a.zarr", 100, np.float32)
    plane = np.ones((100, 100), np.float32)
    shard_write.write_plane(arr, (0, 0), plane)
    read_only = zarr.open_array(str(tmp_path / "a.zarr"), mode="r")
    with pytest.raises(ValueError):
        shard_write.write_plane(read_only, (0, 1), plane)
    assert not np.asarray(arr[0, 1]).any()
