"""One writer or many readers per store: an OS file lock beside the store, ``DIR/<name>.lock``.

Writers take it exclusively (:func:`acquire`): ``cascade run`` before it creates, deletes or
writes anything of the run (store, shard files, catalog entry), ``cascade reevaluate`` and
``cascade catalog rm``; each holds it until it is done (``cascade run`` until it exits). Readers
take it shared (:func:`acquire_shared`): ``pipeline.open_run`` for the lifetime of the tree it
returns, the run reader of report, plot and explore, ``cascade verify``. So a store is never
removed or rewritten under a reader, and never read while ``rm`` deletes it; a writer refused
because of readers says who they are. The kernel releases a lock when its process dies, however
it dies (SIGKILL included).

A reader never waits for nor disturbs a writer: while a writer holds the exclusive lock (a run
in progress), a reader takes no lock and reads as before (what a run in progress has written;
docs/integrity-checks.md). Such a reader is not protected against a later ``rm``; ``rm`` of a
run in progress is refused anyway while its writer lives.

The lock file records who holds it, one JSON line per holder (host, pid, start time, command,
and ``"mode": "shared"`` for a reader): the writer's record replaces the file's content, each
reader appends its own line. A refusal names the live holders in one line.

The lock is also the truth about ``running``: a store or catalog entry that says ``running``
while nobody holds its lock belongs to a process that is gone (:func:`is_held`).

``fcntl.flock`` locks are per open file description and work across processes of one host; on
network filesystems they are only as good as the filesystem's lock support (NFSv4 and Lustre
support them; run every client of one store on a filesystem that does).
"""

from __future__ import annotations

import errno
import fcntl
import gc
import json
import logging
import os
import socket
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from pipeline.store import lease, vocabulary
from pipeline.store.lease import Lease
from pipeline.store.location import S3Path, as_path
from pipeline.store.run_store import RunStoreError, utc_now

#: A second run that finds the lock held by a process that is not alive (a ``is_held`` probe or
#: a process being torn down by the kernel) retries for this long before giving up [s].
_STALE_HOLDER_RETRY_S = 2.0
#: Readers stop recording themselves in a lock file larger than this [bytes] (records of readers
#: that are gone are only dropped when the next writer takes the lock); they still hold it.
_MAX_RECORDS_BYTES = 1 << 20
_BUSY = (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES)

log = logging.getLogger(__name__)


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
    shared: bool = False  # a reader's record

    def describe(self) -> str:
        return f"pid {self.pid} on host {self.host} since {self.since} ({self.command})"


def _records(path: Path) -> list[Holder]:
    """Every holder record of lock file ``path``, in order (unreadable lines skipped)."""
    try:
        text = Path(path).read_text(errors="replace")
    except OSError:
        return []
    out = []
    for line in text.splitlines():
        try:
            d = json.loads(line)
            out.append(
                Holder(
                    str(d["host"]),
                    int(d["pid"]),
                    str(d["since"]),
                    str(d["command"]),
                    d.get("mode") == "shared",
                )
            )
        except (ValueError, TypeError, KeyError, AttributeError):
            continue
    return out


def read_holder(path: Path) -> Holder | None:
    """The writer recorded in lock file ``path`` (``None`` when unreadable or none)."""
    return next((h for h in _records(path) if not h.shared), None)


def _flock_pids(path: Path) -> set[int] | None:
    """The pids of this host holding a ``flock`` on ``path``'s file (Linux ``/proc/locks``), or
    None when that cannot be told. A reader's record stays in the file after it closes; this
    tells which readers still hold the lock."""
    try:
        inode = os.stat(path).st_ino
        lines = Path("/proc/locks").read_text().splitlines()
    except OSError:
        return None
    pids = set()
    for line in lines:
        parts = line.split()
        # "1: FLOCK  ADVISORY  READ  12345 08:01:123456 0 EOF" (a "->" marks a waiter)
        if len(parts) < 6 or parts[1] != "FLOCK" or parts[2] == "->":
            continue
        try:
            if int(parts[5].rsplit(":", 1)[1]) == inode:
                pids.add(int(parts[4]))
        except (ValueError, IndexError):
            continue
    return pids


def live_readers(path: Path) -> list[Holder]:
    """The readers recorded in lock file ``path`` that still hold it, as far as can be told:
    alive (readers of other hosts count as alive), and on Linux listed as holding its lock."""
    here = socket.gethostname()
    holding = _flock_pids(path)
    seen: set[tuple[str, int]] = set()
    out = []
    for h in _records(path):
        if not h.shared or (h.host, h.pid) in seen or not _alive_here(h):
            continue
        if h.host == here and holding is not None and h.pid not in holding:
            continue
        seen.add((h.host, h.pid))
        out.append(h)
    return out


def describe_readers(readers: list[Holder]) -> str:
    """``"pid 1 on host h since ... (cmd)"``, joined by ``"; "`` (at most 3 named)."""
    shown = "; ".join(r.describe() for r in readers[:3])
    more = len(readers) - 3
    return shown + (f"; and {more} more reader(s)" if more > 0 else "")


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
    """An exclusive (or, from :func:`acquire_shared`, shared) lock on ``DIR/<name>.lock``; use as
    a context manager or call release() (idempotent)."""

    def __init__(self, path: Path, fd: int, shared: bool = False) -> None:
        self.path = path
        self.shared = shared
        self._fd: int | None = fd

    @property
    def held(self) -> bool:
        return self._fd is not None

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


def _record(shared: bool) -> bytes:
    record: dict[str, object] = {
        "host": socket.gethostname(),
        "pid": os.getpid(),
        "since": utc_now(),
        "command": " ".join(os.path.basename(a) if i == 0 else a for i, a in enumerate(sys.argv)),
    }
    if shared:
        record["mode"] = "shared"
    return (json.dumps(record) + "\n").encode()


def _same_file(fd: int, path: Path) -> bool:
    """Whether ``path`` still names the file open as ``fd`` (a remover unlinks a lock file while
    holding it: a lock taken on the unlinked file protects nothing and is taken again)."""
    try:
        a, b = os.fstat(fd), os.stat(path)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


def _only_readers(fd: int) -> bool:
    """After an exclusive lock was refused: whether only readers hold it (a shared probe on our
    own descriptor succeeds), released again at once."""
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError as err:
        if err.errno in _BUSY:
            return False
        raise
    fcntl.flock(fd, fcntl.LOCK_UN)
    return True


def _only_this_process(readers: list[Holder]) -> bool:
    """Whether every reader in ``readers`` is this very process."""
    here = socket.gethostname()
    return all(r.host == here and r.pid == os.getpid() for r in readers)


def acquire(store: Path) -> StoreLock | Lease:
    """Take the exclusive lock of ``store`` without waiting, or raise :class:`StoreLockedError`
    naming who holds it: the writer, or the readers (:func:`acquire_shared`) still holding it.

    Creates ``store``'s parent directory if needed (and nothing else). The holder record is
    written into the lock file once the lock is held. A store on object storage has a lease
    instead (:mod:`pipeline.store.lease`; refused with
    :class:`~pipeline.store.lease.LeaseHeldError`).
    """
    if isinstance(store, S3Path):
        return lease.acquire(store)
    path = lock_path(store)
    path.parent.mkdir(parents=True, exist_ok=True)
    deadline = time.monotonic() + _STALE_HOLDER_RETRY_S
    collected = False
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            if err.errno not in _BUSY:
                os.close(fd)
                raise
        else:
            if _same_file(fd, path):
                break
            os.close(fd)  # (removed and perhaps re-created meanwhile: lock the file there now)
            continue
        try:
            readers = live_readers(path) if _only_readers(fd) else None
        finally:
            os.close(fd)
        holder = read_holder(path)
        if readers and not collected and _only_this_process(readers):
            # A tree this process dropped holds its shared lock until the garbage collector
            # finalizes it (a DataTree's parent/child links are a reference cycle, so dropping
            # it frees nothing at once): collect once, and a tree still in use still refuses.
            collected = True
            gc.collect()
            continue
        if readers:
            raise StoreLockedError(
                f"{Path(store)} is being read by {describe_readers(readers)} (lock {path}); "
                "close it there (the tree of open_run, a report, plot, explore or verify), "
                "then try again"
            )
        if (readers is None and _alive_here(holder)) or time.monotonic() > deadline:
            who = holder.describe() if holder and readers is None else "another process"
            raise StoreLockedError(
                f"{Path(store)} is in use by {who}: one run per store at a time "
                f"(lock {path}); wait for it to finish or stop it, then run again"
            )
        time.sleep(0.05)
    try:
        os.ftruncate(fd, 0)  # (the records of readers that are gone go with it)
        os.pwrite(fd, _record(shared=False), 0)
    except OSError:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)
        raise
    return StoreLock(path, fd)


def acquire_shared(store: Path) -> StoreLock | None:
    """Take ``store``'s lock shared, as a reader, without waiting; ``None`` when no lock is
    taken, and the reader goes on without one:

    - a writer holds it exclusively (a run in progress: readers never wait for or disturb it);
    - the lock file can neither be opened nor created (a read-only directory, where nothing
      can remove or rewrite the store either).

    The reader's record is appended to the lock file. Release the lock (``release()``) when
    done; the kernel releases it when the process ends.
    """
    if isinstance(store, S3Path):
        return None  # (object storage: readers take no lease; docs/user-guide.md)
    path = lock_path(store)
    if not as_path(store).exists():
        return None  # (nothing to hold; a reader of a missing store creates no lock file)
    for _attempt in range(3):
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_APPEND, 0o644)
            writable = True
        except OSError:
            try:
                fd = os.open(path, os.O_RDONLY)
            except OSError as err:
                log.debug("%s: reading without a lock (%s)", store, err)
                return None
            writable = False
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError as err:
            os.close(fd)
            if err.errno in _BUSY:
                return None  # a writer holds it
            raise
        if not _same_file(fd, path):
            os.close(fd)  # (removed meanwhile by a remover that held it: try the new one)
            continue
        if writable:
            try:
                if os.fstat(fd).st_size < _MAX_RECORDS_BYTES:
                    os.write(fd, _record(shared=True))
            except OSError as err:  # (a full disk: held all the same, only not named)
                log.debug("%s: reader not recorded (%s)", path, err)
        return StoreLock(path, fd, shared=True)
    return None


def is_held(store: Path) -> bool:
    """Whether some process holds ``store``'s lock exclusively (a writer) right now (a
    non-blocking probe; readers holding it shared do not count).

    False when there is no lock file: no ``cascade run`` of this version is writing the store.
    On object storage: whether an unexpired lease is on it.
    """
    if isinstance(store, S3Path):
        return lease.is_held(store)
    path = lock_path(store)
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError as err:
        if err.errno in _BUSY:
            return True
        raise
    finally:
        os.close(fd)  # closing the descriptor drops the shared probe lock
    return False


def readers_of(store: Path) -> list[Holder]:
    """The readers holding ``store``'s lock shared right now, by their records
    (:func:`live_readers`); empty when a writer holds it or nobody is recorded. A probe with a
    shared lock only: it never makes a reader or writer arriving meanwhile think the store is
    being written (``acquire`` tells exactly whether anyone holds it)."""
    if isinstance(store, S3Path):
        return []
    path = lock_path(store)
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return []
    try:
        if not _only_readers(fd):
            return []  # a writer holds it
    finally:
        os.close(fd)
    return live_readers(path)


def holder_is_gone(store: Path) -> bool:
    """Whether ``store``'s lock provably belongs to a process that is gone: nobody holds it,
    and the process it records ran on this host and is not alive. False when there is no lock
    file, when it is held, or when its holder ran on another host (a lock on a filesystem that
    does not share locks between hosts would look free from here: never guess)."""
    if isinstance(store, S3Path):
        return False  # (a lease says when it expires, not whether its holder lives)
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
