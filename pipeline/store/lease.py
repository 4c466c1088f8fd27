"""One writer per store on object storage: a lease object beside the store,
``s3://bucket/prefix/<name>.lock`` (docs/user-guide.md#object-storage).

Object storage has no ``flock``. A writer takes the store by creating the lease object with a
conditional write (``If-None-Match: *``, which S3, SeaweedFS, MinIO and the other common servers
honour): of two writers racing, exactly one create succeeds. The object records the holder
(owner, host, pid, command, since), a random ``token`` and ``expires``, the time until which the
lease is the holder's; a thread of the holder renews it every :data:`RENEW_EVERY_S` seconds,
each renewal a conditional write on the version it last wrote (``If-Match: <ETag>``), so a
holder whose lease was taken over learns it at the next renewal and never overwrites the new
holder's lease.

The documented rule for a stale lease (a killed run's): a writer that finds a lease whose
``expires`` is past takes it over with a conditional write on that lease's ETag (so of two
takers one wins), never earlier; the one exception is a holder that provably is gone, a
process of this very host that is not alive. A live holder renews long before expiry, so a
lease past its expiry has had no renewal for :data:`TTL_S` seconds: its holder is gone or cut
off.

Fencing: every region write of a task first reads the lease and compares its token with the one
the run was started with (:func:`check_token`); once another run has taken the lease over, the
workers of the old one stop writing (raise :class:`LeaseLostError`), wherever they run.
"""

from __future__ import annotations

import json
import logging
import os
import secrets
import socket
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

from pipeline.store import vocabulary
from pipeline.store.location import S3Path
from pipeline.store.run_store import RunStoreError, utc_now

log = logging.getLogger(__name__)

#: How long a lease is the holder's without a renewal [s].
TTL_S = 60.0
#: How often the holder renews it [s] (a third of the lease: two renewals may fail in a row).
RENEW_EVERY_S = TTL_S / 3


class LeaseHeldError(RunStoreError):
    """Another run holds the store's lease (it names the holder)."""


class LeaseLostError(RunStoreError):
    """This run's lease was taken over by another run: it must not write any more."""


@dataclass(frozen=True)
class LeaseRecord:
    """What a lease object says."""

    owner: str
    host: str
    pid: int
    command: str
    since: str
    token: str
    expires: float

    def describe(self) -> str:
        left = self.expires - time.time()
        when = f"expires in {left:.0f}s" if left > 0 else f"expired {-left:.0f}s ago"
        return (
            f"{self.owner} (pid {self.pid} on host {self.host} since {self.since}, "
            f"{self.command}; lease {when})"
        )

    def to_bytes(self) -> bytes:
        return json.dumps(self.__dict__, sort_keys=True).encode()

    @classmethod
    def from_bytes(cls, data: bytes) -> LeaseRecord:
        d = json.loads(data)
        return cls(
            owner=str(d.get("owner", "?")),
            host=str(d.get("host", "?")),
            pid=int(d.get("pid", -1)),
            command=str(d.get("command", "?")),
            since=str(d.get("since", "?")),
            token=str(d.get("token", "")),
            expires=float(d.get("expires", 0.0)),
        )


def lease_path(store: S3Path) -> S3Path:
    """The lease object of a store ``.../<name>.zarr``: ``.../<name>.lock``."""
    path = vocabulary.lock_path(store)
    assert isinstance(path, S3Path)
    return path


def _owner() -> str:
    try:
        import getpass

        return getpass.getuser()
    except Exception:  # (no user name in a container without one)
        return "?"


def _record(token: str, ttl: float) -> LeaseRecord:
    return LeaseRecord(
        owner=_owner(),
        host=socket.gethostname(),
        pid=os.getpid(),
        command=" ".join(os.path.basename(a) if i == 0 else a for i, a in enumerate(sys.argv))[
            :200
        ],
        since=utc_now(),
        token=token,
        expires=time.time() + ttl,
    )


def _read(path: S3Path) -> tuple[LeaseRecord, str] | None:
    """The lease at ``path`` and its ETag, or None when there is none."""
    import obstore

    try:
        got = obstore.get(path.object_store(), path.key)
    except FileNotFoundError:
        return None
    data = bytes(got.bytes())
    etag = str(got.meta.get("e_tag") or "")
    try:
        return LeaseRecord.from_bytes(data), etag
    except (ValueError, TypeError):
        # not a lease this code wrote: treated as held by "unknown", expired at once
        return LeaseRecord("?", "?", -1, "unreadable lease object", "?", "", 0.0), etag


def _put(path: S3Path, record: LeaseRecord, mode: Any) -> str | None:
    """Write ``record`` with ``mode`` (``"create"`` or ``{"e_tag": ...}``); its new ETag, or
    None when the condition failed."""
    import obstore
    from obstore.exceptions import AlreadyExistsError, PreconditionError

    try:
        result = obstore.put(path.object_store(), path.key, record.to_bytes(), mode=mode)
    except (AlreadyExistsError, PreconditionError):
        return None
    return str(result.get("e_tag") or "")


class Lease:
    """A held lease; renewed by a thread until :meth:`release` (a context manager too)."""

    def __init__(self, path: S3Path, record: LeaseRecord, etag: str, ttl: float) -> None:
        self.path = path
        self.record = record
        self.token = record.token
        self._etag = etag
        self._ttl = ttl
        self._stop = threading.Event()
        self.lost = threading.Event()
        self._thread = threading.Thread(target=self._renew_loop, name="lease-renewal", daemon=True)
        self._thread.start()

    @property
    def held(self) -> bool:
        return not self._stop.is_set() and not self.lost.is_set()

    def renew(self) -> bool:
        """Extend the lease (a conditional write on the version this holder wrote); False, and
        :attr:`lost` set, when another run has taken it over."""
        record = LeaseRecord(**{**self.record.__dict__, "expires": time.time() + self._ttl})
        etag = _put(self.path, record, {"e_tag": self._etag})
        if etag is None:
            self.lost.set()
            log.error("%s: this run's lease was taken over by another run", self.path)
            return False
        self.record, self._etag = record, etag
        return True

    def _renew_loop(self) -> None:
        while not self._stop.wait(self._ttl / 3):
            try:
                if not self.renew():
                    return
            except Exception as err:  # a server briefly unreachable: try again next round
                log.warning("%s: lease renewal failed (%s)", self.path, type(err).__name__)

    def release(self) -> None:
        """Stop renewing and delete the lease, if it is still this holder's."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=5)
        if self.lost.is_set():
            return
        try:
            current = _read(self.path)
            if current is not None and current[0].token == self.token:
                import obstore

                obstore.delete(self.path.object_store(), self.path.key)
        except Exception as err:  # (never hide the error the run is ending with)
            log.warning(
                "%s: the lease could not be released (%s); it expires by itself within %.0fs",
                self.path,
                type(err).__name__,
                self._ttl,
            )

    def __enter__(self) -> Lease:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def _provably_gone(record: LeaseRecord) -> bool:
    """Whether the lease's holder ran on this host as another process that is not alive (a
    killed run here: its lease need not be waited out)."""
    if record.host != socket.gethostname() or record.pid in (os.getpid(), -1):
        return False
    try:
        os.kill(record.pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


def acquire(store: S3Path, ttl: float | None = None) -> Lease:
    """Take ``store``'s lease, or raise :class:`LeaseHeldError` naming its holder. A lease past
    its expiry, or held by a process of this host that is gone, is taken over (conditionally
    on its ETag: of two takers one wins). ``ttl`` defaults to :data:`TTL_S`."""
    ttl = TTL_S if ttl is None else ttl
    path = lease_path(store)
    token = secrets.token_hex(16)
    record = _record(token, ttl)
    etag = _put(path, record, "create")
    if etag is not None:
        return Lease(path, record, etag, ttl)
    current = _read(path)
    if current is None:  # released meanwhile: try once more
        etag = _put(path, record, "create")
        if etag is not None:
            return Lease(path, record, etag, ttl)
        current = _read(path)
    if current is not None:
        held, held_tag = current
        if held.expires < time.time() or _provably_gone(held):
            etag = _put(path, record, {"e_tag": held_tag})
            if etag is not None:
                log.warning("%s: took over the expired lease of %s", path, held.describe())
                return Lease(path, record, etag, ttl)
            current = _read(path)
    who = current[0].describe() if current else "another run"
    raise LeaseHeldError(
        f"{store} is in use by {who}: one run per store at a time (lease {path}); wait for it "
        "to finish or stop it, then run again (a killed run's lease is taken over once it "
        "has expired)"
    )


def check_token(store: S3Path, token: str) -> None:
    """Raise :class:`LeaseLostError` unless ``store``'s lease still carries ``token`` (the
    fence every region write passes first)."""
    current = _read(lease_path(store))
    if current is None or current[0].token != token:
        holder = current[0].describe() if current else "nobody"
        raise LeaseLostError(
            f"{store}: this run's lease is gone (now held by {holder}); not writing"
        )


def is_held(store: S3Path) -> bool:
    """Whether a lease on ``store`` is unexpired now."""
    current = _read(lease_path(store))
    return current is not None and current[0].expires >= time.time()
