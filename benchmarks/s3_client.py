"""Which S3 client the store uses: zarr's ``ObjectStore`` (obstore) against its ``FsspecStore``
(s3fs), writing and reading the cube's real planes on a real S3 server on loopback.

Starts the tests' SeaweedFS server (tests/s3_server.py: ``weed`` from the test extra, on free
127.0.0.1 ports), solves one ``St_L`` of paper-inner's exact cube (2000 x 2000 bins, every
``--every``-th of its 61 levels), encodes the planes as the cube stores them, then for each client
(and a local directory, for scale), best of ``--repeat`` passes:

* ``write_s`` / ``read_s``: the planes written through zarr into the cube's layout (one shard
  object a plane, as a region task writes them) and read back whole; ``write_MBps`` /
  ``read_MBps`` count the stored (compressed) bytes;
* ``small_open_s``: opening ``--small`` small arrays (metadata only) concurrently, as every
  ``open_run`` and resume check does for the integrity records (zarr_io.open_arrays);
* ``small_write_s``: creating those small arrays (the template's many small objects).

Prints ONE JSON object (with the load average before and after); ``--out FILE`` writes it too.

s3fs is not in the lock (its botocore would pin ``python-dateutil`` below 3 for every install):
for the comparison install it into the environment first, ``uv pip install s3fs``; without it
only obstore and the local directory are measured.

Run: ``.venv/bin/python benchmarks/s3_client.py [--every 4] [--repeat 3] [--out FILE]``.
"""

from __future__ import annotations

import argparse
import asyncio
import importlib.util
import json
import os
import platform
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import zarr

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.model.exact import exact_levels  # noqa: E402
from pipeline.model.grid import BinGrid  # noqa: E402
from pipeline.store import cube, quantize  # noqa: E402
from tests.s3_server import start_s3_server  # noqa: E402


def _obstore(server: Any, bucket: str, prefix: str) -> zarr.abc.store.Store:
    from obstore.store import S3Store
    from zarr.storage import ObjectStore

    return ObjectStore(
        S3Store(
            bucket,
            prefix=prefix,
            endpoint=server.endpoint,
            access_key_id=server.access_key,
            secret_access_key=server.secret_key,
            region="us-east-1",
            client_options={"allow_http": True},
        )
    )


def _fsspec(server: Any, bucket: str, prefix: str) -> zarr.abc.store.Store:
    from zarr.storage import FsspecStore

    return FsspecStore.from_url(
        f"s3://{bucket}/{prefix}",
        storage_options={
            "key": server.access_key,
            "secret": server.secret_key,
            "endpoint_url": server.endpoint,
        },
        read_only=False,
    )


def _best(repeat: int, run: Callable[[int], None]) -> float:
    best = np.inf
    for k in range(repeat):
        t0 = time.perf_counter()
        run(k)
        best = min(best, time.perf_counter() - t0)
    return float(best)


def _measure(
    make: Callable[[str], Any], planes: list[np.ndarray], bins: int, repeat: int, small: int
) -> dict[str, float]:
    enc = cube.plane_encoding(bins, cube.PROBABILITY_DTYPE)
    arrays: dict[int, zarr.Array[Any]] = {}

    def write(k: int) -> None:
        arr = zarr.create_array(
            make(f"pass{k}"),
            name="cube/probability",
            shape=(1, len(planes), bins, bins),
            dtype=cube.PROBABILITY_DTYPE,
            chunks=enc["chunks"],
            shards=enc["shards"],
            compressors=enc["compressors"],
            fill_value=0,
            overwrite=True,
        )
        for i, plane in enumerate(planes):
            arr[0, i] = plane  # one shard (object) a plane
        arrays[k] = arr

    write_s = _best(repeat, write)
    arr = arrays[0]

    def read(_: int) -> None:
        for i, plane in enumerate(planes):
            if not np.array_equal(arr[0, i], plane):
                raise AssertionError(f"plane {i} read back differs")

    read_s = _best(repeat, read)
    stored = sum(
        len(b)
        for b in zarr.core.sync.sync(_all_bytes(arr.store, "cube/probability/c/"))  # type: ignore[attr-defined]
    )

    def small_write(k: int) -> None:
        root = zarr.open_group(make(f"small{k}"), mode="w")
        for i in range(small):
            root.create_array(f"a{i}", shape=(4,), dtype="f8", fill_value=0.0)

    small_write_s = _best(repeat, small_write)

    def small_open(k: int) -> None:
        import zarr.api.asynchronous as zarr_async
        from zarr.core.sync import sync

        store = make(f"small{k}")

        async def all_open() -> list[Any]:
            return await asyncio.gather(
                *(zarr_async.open_array(store=store, path=f"a{i}", mode="r") for i in range(small))
            )

        sync(all_open())

    small_open_s = _best(repeat, small_open)
    mb = stored / 1e6
    return {
        "write_s": write_s,
        "read_s": read_s,
        "stored_MB": mb,
        "write_MBps": mb / write_s,
        "read_MBps": mb / read_s,
        "small_write_s": small_write_s,
        "small_open_s": small_open_s,
    }


async def _all_bytes(store: Any, prefix: str) -> list[bytes]:
    from zarr.core.buffer import default_buffer_prototype

    keys = [k async for k in store.list_prefix(prefix)]
    got = await asyncio.gather(*(store.get(k, default_buffer_prototype()) for k in keys))
    return [g.to_bytes() for g in got if g is not None]


def main() -> None:
    p = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    p.add_argument("--st-l", type=float, default=0.02)
    p.add_argument("--every", type=int, default=4)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--small", type=int, default=40)
    p.add_argument("--out", type=Path, default=None)
    a = p.parse_args()
    load_before = os.getloadavg()
    grid = BinGrid(2000, -10.0, 10.0)  # paper-inner's grid
    planes = [
        quantize.quantize_plane(lev.probability)
        for lev in list(exact_levels(a.st_l, 60, grid))[:: a.every]
    ]
    server = start_s3_server()
    results: dict[str, dict[str, float]] = {}
    try:
        server.make_bucket("bench")
        with tempfile.TemporaryDirectory() as tmp:
            clients: dict[str, Callable[[str], Any]] = {
                "local": lambda name: zarr.storage.LocalStore(f"{tmp}/{name}"),
                "obstore": lambda name: _obstore(server, "bench", f"obstore/{name}"),
            }
            if importlib.util.find_spec("s3fs") is not None:
                clients["s3fs"] = lambda name: _fsspec(server, "bench", f"s3fs/{name}")
            for how, make in clients.items():
                results[how] = _measure(make, planes, grid.bins, a.repeat, a.small)
    finally:
        server.stop()
    import obstore

    versions = {"zarr": zarr.__version__, "obstore": obstore.__version__}
    if "s3fs" in results:
        import s3fs

        versions["s3fs"] = s3fs.__version__
    out = {
        "benchmark": "s3_client",
        "server": "SeaweedFS weed server on 127.0.0.1 (tests/s3_server.py)",
        "St_L": a.st_l,
        "planes": len(planes),
        "bins": grid.bins,
        "repeat": a.repeat,
        "small_arrays": a.small,
        "results": results,
        "obstore_over_s3fs": {
            k: results["s3fs"][k] / results["obstore"][k]
            for k in ("write_s", "read_s", "small_write_s", "small_open_s")
        }
        if "s3fs" in results
        else None,
        "versions": versions,
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
    }
    text = json.dumps(out, indent=1)
    print(text)
    if a.out:
        a.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
