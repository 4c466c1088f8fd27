"""The shared-storage check: before any work is submitted every worker must see the store
directory; the client writes a marker file there and each worker reads it back, and a worker that
joins later checks it before it takes a task (:class:`StorageCheck`)."""

from __future__ import annotations

import contextlib
import logging
import secrets
import socket
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from distributed.diagnostics.plugin import WorkerPlugin

from pipeline.store.location import as_path
from pipeline.sweep.cluster_settings import ClusterError

if TYPE_CHECKING:
    from distributed import Client

log = logging.getLogger(__name__)


def _sees_marker(path: str, token: str) -> tuple[str, bool]:
    """On a worker: ``(hostname, whether the marker at path holds token)``."""
    try:
        ok = as_path(path).read_text() == token
    except OSError:
        ok = False
    return socket.gethostname(), ok


class StorageCheck(WorkerPlugin):
    """A worker plugin: a worker joining later (a SLURM job starting late, adaptive scaling)
    that does not see the store closes itself before it takes a task."""

    name = "cascade-storage-check"
    idempotent = False

    def __init__(self, marker: str, token: str, store_dir: str) -> None:
        self.marker = marker
        self.token = token
        self.store_dir = store_dir

    def setup(self, worker: Any) -> None:
        import asyncio

        host, ok = _sees_marker(self.marker, self.token)
        if not ok:
            message = f"worker {worker.address} on host {host} cannot see {self.store_dir}"
            worker.log_event("cascade-storage", {"message": message})
            log.error("%s; closing it", message)
            self.closing = asyncio.ensure_future(worker.close(reason="store not visible"))


@contextmanager
def shared_storage(client: Client, store_dir: Path) -> Iterator[None]:
    """Every worker must see ``store_dir``: check those connected now (one-line error naming the
    path and the first blind worker's host) and keep checking those that join later.

    A ``store_dir`` created here is removed again when the check fails, so nothing is left.
    """
    made = []
    for d in (store_dir, *store_dir.parents):
        if d.exists():
            break
        made.append(d)
    store_dir.mkdir(parents=True, exist_ok=True)
    token = secrets.token_hex(16)
    marker = store_dir / f".cascade-storage-check-{token[:12]}"
    marker.write_text(token)
    try:
        seen = client.run(_sees_marker, str(marker), token)
        blind = [(addr, host) for addr, (host, ok) in sorted(seen.items()) if not ok]
        if blind:
            addr, host = blind[0]
            more = f" (and {len(blind) - 1} more)" if len(blind) > 1 else ""
            raise ClusterError(
                f"store directory {store_dir} is not visible from worker {addr} on host {host}"
                f"{more}; the store must be on a filesystem every worker mounts (--store DIR)"
            )
        client.register_plugin(
            StorageCheck(str(marker), token, str(store_dir)), name=StorageCheck.name
        )
    except BaseException:
        marker.unlink(missing_ok=True)
        for d in made:
            try:
                d.rmdir()
            except OSError:
                break
        raise
    try:
        yield
    finally:
        # A worker restarted after this run (by its nanny) must not find a stale check.
        with contextlib.suppress(Exception):
            client.unregister_worker_plugin(StorageCheck.name)
        marker.unlink(missing_ok=True)
