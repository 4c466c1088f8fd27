"""One writer per store: an exclusive OS file lock beside the store, ``DIR/<name>.lock``.

``cascade run`` takes the lock before it creates, deletes or writes anything of the run (store,
shard files, catalog entry) and holds it until it exits; the kernel releases it when the process
dies, however it dies (SIGKILL included). The lock file records who holds it (host, pid, start
time, command) so that a second run can say in one line whom it is waiting for.

The lock is also the truth about ``running``: a store or catalog entry that says ``running``
while nobody holds its lock belongs to a process that is gone (:func:`is_held`).

``fcntl.flock`` locks are per open file description and work across processes of one host; on
network filesystems they are only as good as the filesystem's lock support (NFSv4 and Lustre
support them; run every client of one store on a filesystem that does).
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import socket
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from pipeline.store import vocabulary
from pipeline.store.run_store import RunStoreError, utc_now

#: A second run that finds the lock held by a process that is not alive (a ``is_held`` probe or
#: a process being torn down by the kernel) retries for this long before giving up [s].
_STALE_HOLDER_RETRY_S = 2.0


class StoreLockedError(RunStoreError):
    """Another process holds the store's lock."""


def lock_path(store: Path) -> Path:
    """The lock file of a store ``DIR/<name>.zarr``: ``DIR/<name>.lock``."""
    return vocabulary.lock_path(store)


@dataclass(frozen=True)
class Holder:
    """Who holds (or last held) a lock, as recorded in the lock file."""

    host: str
    pid: int
    since: str
    command: str

    def describe(self) -> str:
        return f"pid {self.pid} on host {self.host} since {self.since} ({self.command})"


def read_holder(path: Path) -> Holder | None:
    """The holder recorded in lock file ``path`` (``None`` when unreadable or empty)."""
    try:
        data = json.loads(Path(path).read_text() or "null")
        return Holder(str(data["host"]), int(data["pid"]), str(data["since"]), str(data["command"]))
    except (OSError, ValueError, TypeError, KeyError):
        return None


def _alive_here(holder: Holder | None) -> bool:
    """Whether ``holder`` is a live process of this host (unknown hosts count as alive)."""
    if holder is None:
        return False
    if holder.host != socket.gethostname():
        return True
    try:
        os.kill(holder.pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class StoreLock:
    """An exclusive lock on ``DIR/<name>.lock``; use as a context manager or call release()."""

    def __init__(self, path: Path, fd: int) -> None:
        self.path = path
        self._fd: int | None = fd

    def release(self) -> None:
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        try:
            fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)

    def __enter__(self) -> StoreLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def acquire(store: Path) -> StoreLock:
    """Take the exclusive lock of ``store`` without waiting, or raise :class:`StoreLockedError`.

    Creates ``store``'s parent directory if needed (and nothing else). The holder record is
    written into the lock file once the lock is held.
    """
    path = lock_path(store)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    deadline = time.monotonic() + _STALE_HOLDER_RETRY_S
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            break
        except OSError as err:
            if err.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                os.close(fd)
                raise
        holder = read_holder(path)
        if _alive_here(holder) or time.monotonic() > deadline:
            os.close(fd)
            who = holder.describe() if holder else "another process"
            raise StoreLockedError(
                f"{Path(store)} is in use by {who}: one run per store at a time "
                f"(lock {path}); wait for it to finish or stop it, then run again"
            )
        time.sleep(0.05)
    record = {
        "host": socket.gethostname(),
        "pid": os.getpid(),
        "since": utc_now(),
        "command": " ".join(os.path.basename(a) if i == 0 else a for i, a in enumerate(sys.argv)),
    }
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(record).encode(), 0)
    except OSError:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)
        raise
    return StoreLock(path, fd)


def is_held(store: Path) -> bool:
    """Whether some process holds ``store``'s lock right now (a non-blocking probe).

    False when there is no lock file: no ``cascade run`` of this version is writing the store.
    """
    path = lock_path(store)
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError as err:
        if err.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            return True
        raise
    finally:
        os.close(fd)  # closing the descriptor drops the shared probe lock
    return False


def holder_is_gone(store: Path) -> bool:
    """Whether ``store``'s lock provably belongs to a process that is gone: nobody holds it,
    and the process it records ran on this host and is not alive. False when there is no lock
    file, when it is held, or when its holder ran on another host (a lock on a filesystem that
    does not share locks between hosts would look free from here: never guess)."""
    path = lock_path(store)
    if not path.exists() or is_held(store):
        return False
    holder = read_holder(path)
    return holder is not None and holder.host == socket.gethostname() and not _alive_here(holder)


def truthful_status(recorded: str, store: Path) -> str:
    """``recorded`` status, except that ``running`` without a lock holder is reported as
    ``interrupted (process gone)``: the process that wrote it died without saying so."""
    if recorded == "running" and not is_held(store):
        return "interrupted (process gone)"
    return recorded
