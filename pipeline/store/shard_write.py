"""Write one whole zarr v3 shard in the calling thread.

Why this exists: zarr-python writes a shard through its asynchronous codec pipeline, which
hands every inner chunk to a thread pool and compares each chunk (and the whole shard) with
the fill value by a bytewise ``np.array_equal`` on a void view. On a 2000 x 2000 float32 plane
of the exact cube that costs 2.5 times the CPU time of writing the same bytes here (60 against
24 ms a plane, ``benchmarks/store_write.py``), and a cube worker has no spare core to hide it on.

:func:`write_shard` produces the same file zarr would (the test suite compares the bytes with
zarr's own write) for the layout the cube uses: a ``sharding_indexed`` codec whose inner
codecs are ``bytes`` (little endian) and ``blosc``, whose index codecs are ``bytes`` (little
endian) and ``crc32c``, index at the end, on a local file store. The format is plain zarr v3;
only the writing is done here, every reader still goes through zarr. Any other layout (or
store) is written by zarr itself, so this is an optimisation and never a second format.
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path
from typing import Any

import google_crc32c
import numcodecs
import numpy as np
import zarr
from zarr.codecs import BloscCodec, BytesCodec, Crc32cCodec, ShardingCodec
from zarr.codecs.sharding import ShardingCodecIndexLocation
from zarr.storage import LocalStore

from pipeline.store import atomic

__all__ = ["cube_sharding", "write_plane", "write_shard"]


_EMPTY = np.uint64(2**64 - 1)  # the index entry (offset and length) of a chunk not written
_SHUFFLE = {"noshuffle": 0, "shuffle": 1, "bitshuffle": 2}


def _is_little_bytes(codec: object) -> bool:
    if not isinstance(codec, BytesCodec):
        return False
    endian = codec.endian
    return endian is None or endian.value == "little"


def cube_sharding(array: zarr.Array[Any]) -> tuple[ShardingCodec, BloscCodec] | None:
    """The sharding codec of ``array`` and its blosc codec when ``array`` is stored in the
    layout this module writes and :func:`pipeline.store.integrity.decode_plane` reads: one zarr
    v3 ``sharding_indexed`` codec, its index at the end (little-endian ``bytes`` and
    ``crc32c``), inner chunks of little-endian ``bytes`` and ``blosc``, a numeric dtype with
    fill value 0. None for any other layout (zarr reads and writes it)."""
    if array.shards is None:
        return None
    meta = array.metadata
    if meta.zarr_format != 3 or len(meta.codecs) != 1:
        return None
    sharding = meta.codecs[0]
    if not isinstance(sharding, ShardingCodec):
        return None
    if sharding.index_location != ShardingCodecIndexLocation.end:
        return None
    index_codecs = sharding.index_codecs
    if not (
        len(index_codecs) == 2
        and _is_little_bytes(index_codecs[0])
        and isinstance(index_codecs[1], Crc32cCodec)
    ):
        return None
    inner = sharding.codecs
    if not (len(inner) == 2 and _is_little_bytes(inner[0]) and isinstance(inner[1], BloscCodec)):
        return None
    if np.dtype(array.dtype).kind not in "biuf" or array.fill_value != 0:
        return None
    return sharding, inner[1]


def _layout(array: zarr.Array[Any]) -> tuple[ShardingCodec, numcodecs.Blosc] | None:
    """The sharding codec and the blosc compressor of ``array`` if :func:`write_shard` can write
    it directly, else None (zarr writes it)."""
    store = array.store
    if sys.byteorder != "little" or not isinstance(store, LocalStore):
        return None
    if store.read_only:  # zarr refuses the write with its own error
        return None
    found = cube_sharding(array)
    if found is None:
        return None
    sharding, blosc = found
    if blosc.typesize is None or blosc.cname is None or blosc.clevel is None:
        return None
    compressor = numcodecs.Blosc(
        cname=blosc.cname.value,
        clevel=int(blosc.clevel),
        shuffle=_SHUFFLE[blosc.shuffle.value],
        blocksize=int(blosc.blocksize or 0),
        typesize=int(blosc.typesize),
    )
    return sharding, compressor


def _shard_shape(array: zarr.Array[Any]) -> tuple[int, ...]:
    """The shape of one shard of ``array`` (of one chunk if it is not sharded)."""
    return tuple(array.shards if array.shards is not None else array.chunks)


@functools.cache
def _morton_order(counts: tuple[int, ...]) -> list[tuple[int, ...]]:
    """Chunk coordinates of a shard in the order zarr lays them out: by Morton code, the bits
    of the coordinates interleaved lowest first, each dimension with as many bits as its
    largest coordinate needs."""
    bits = [(c - 1).bit_length() for c in counts]

    def code(coords: tuple[int, ...]) -> int:
        z, out_bit = 0, 0
        for b in range(max(bits, default=0)):
            for dim, c in enumerate(coords):
                if b < bits[dim]:
                    z |= ((c >> b) & 1) << out_bit
                    out_bit += 1
        return z

    coords = list(np.ndindex(*counts))
    return sorted(coords, key=code)


def _shard_bytes(
    data: np.ndarray, inner: tuple[int, ...], compressor: numcodecs.Blosc
) -> bytes | None:
    """The encoded shard of ``data`` (already padded to the shard shape), or None if every
    inner chunk equals the fill value 0 (zarr then writes no file)."""
    counts = tuple(s // c for s, c in zip(data.shape, inner, strict=True))
    index = np.full((*counts, 2), _EMPTY, dtype="<u8")
    bits = data.view(f"u{data.dtype.itemsize}")
    pieces: list[bytes] = []
    offset = 0
    for coords in _morton_order(counts):
        region = tuple(slice(c * n, (c + 1) * n) for c, n in zip(coords, inner, strict=True))
        # zarr skips a chunk whose bits are all those of the fill value 0 (so -0.0 is written)
        if not bits[region].any():
            continue
        encoded = compressor.encode(np.ascontiguousarray(data[region]))
        pieces.append(encoded)
        index[coords] = (offset, len(encoded))
        offset += len(encoded)
    if not pieces:
        return None
    index_bytes = index.tobytes()
    crc = np.uint32(google_crc32c.value(index_bytes)).astype("<u4").tobytes()
    return b"".join([*pieces, index_bytes, crc])


def write_shard(array: zarr.Array[Any], shard_coords: tuple[int, ...], data: np.ndarray) -> None:
    """Write ``data`` as the whole shard ``shard_coords`` of ``array`` (same result as
    ``array[region] = data`` for the shard's region, clipped to the array's shape).

    The file is replaced atomically (written beside it, then renamed), so a reader sees the
    old shard or the new one, never a part. An all-fill shard removes the file, as zarr does.
    """
    shard_shape = _shard_shape(array)
    if len(shard_coords) != len(shard_shape):
        raise ValueError(f"shard coordinates {shard_coords} do not match shape {shard_shape}")
    region = tuple(
        slice(c * s, min((c + 1) * s, n))
        for c, s, n in zip(shard_coords, shard_shape, array.shape, strict=True)
    )
    expected = tuple(r.stop - r.start for r in region)
    data = np.asarray(data)
    if data.shape != expected:
        data = data.reshape(expected)  # e.g. a 2-d plane for a (1, 1, n, n) shard
    layout = _layout(array)
    if layout is None:
        array[region] = data
        return
    sharding, compressor = layout
    data = np.asarray(data, dtype=array.dtype)
    if data.shape != shard_shape:  # a shard hanging over the array's edge: pad with fill
        padded = np.zeros(shard_shape, dtype=data.dtype)
        padded[tuple(slice(0, n) for n in expected)] = data
        data = padded
    encoded = _shard_bytes(data, tuple(sharding.chunk_shape), compressor)
    key = array.metadata.encode_chunk_key(tuple(shard_coords))
    store = array.store
    assert isinstance(store, LocalStore)  # (checked by _layout)
    path = Path(store.root) / array.path / key
    if encoded is None:
        path.unlink(missing_ok=True)
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic.write_atomically(path, encoded)


def write_plane(array: zarr.Array[Any], leading: tuple[int, ...], plane: np.ndarray) -> None:
    """``array[leading] = plane`` for the trailing plane of ``array`` at index ``leading``;
    through :func:`write_shard` when that plane is exactly one shard (the cube's layout), by
    zarr otherwise."""
    shard_shape = _shard_shape(array)
    k = len(leading)
    one_shard = all(s == 1 for s in shard_shape[:k]) and all(
        s >= n for s, n in zip(shard_shape[k:], array.shape[k:], strict=True)
    )
    if not one_shard:
        array[leading] = plane
        return
    # (write_shard itself leaves a layout it does not encode to zarr)
    write_shard(array, (*leading, *(0,) * (array.ndim - k)), plane)
