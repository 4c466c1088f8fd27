"""Where a store lives: a local directory or an S3 prefix, and the one place that turns either
into a zarr store object (docs/user-guide.md#object-storage).

A location is written as a path (``results/quickstart.zarr``) or a URL
(``s3://bucket/prefix/quickstart.zarr``). :func:`as_path` turns either into the object the store
code works with: a :class:`pathlib.Path`, or an :class:`S3Path`, which answers the part of
``Path``'s interface the store code uses (``/``, ``name``, ``parent``, ``exists``,
``read_bytes``, ``write_bytes``, ``iterdir``, ``rglob``, ``unlink``, ...) with object-store calls
(obstore). :func:`zarr_store` turns either into what zarr opens: the path's text for a local
directory (exactly what the package always passed, so a local store is written byte for byte as
before), a ``zarr.storage.ObjectStore`` for an S3 prefix.

An ``S3Path`` is typed as a ``Path`` for the type checker (so the store code's signatures stay
as they are) but is none at run time: it has no ``__fspath__``, so ``open()``, ``os`` calls and
``Path(s3path)`` fail loudly instead of writing a local file named ``s3:/...``; every function
that may be handed one goes through :func:`as_path`, :func:`remove_tree`, :func:`copy_tree`.

Credentials and endpoint come from the standard places, never from the store nor the catalog,
and are never written, logged or put in an error message (:func:`s3_config`): the variables
``AWS_ACCESS_KEY_ID``, ``AWS_SECRET_ACCESS_KEY``, ``AWS_SESSION_TOKEN``, ``AWS_ENDPOINT_URL_S3``
/ ``AWS_ENDPOINT_URL`` (an S3-compatible server), ``AWS_REGION`` / ``AWS_DEFAULT_REGION``, then
the AWS shared files (``AWS_SHARED_CREDENTIALS_FILE``, default ``~/.aws/credentials``, and
``AWS_CONFIG_FILE``, default ``~/.aws/config``) for the profile ``AWS_PROFILE`` (default
``default``). The URL a catalog entry records is the location alone.
"""

from __future__ import annotations

import configparser
import contextlib
import io
import os
import re
import shutil
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, cast

__all__ = [
    "S3Path",
    "StoreLocationError",
    "as_path",
    "copy_tree",
    "describe_s3_error",
    "is_remote",
    "remove_tree",
    "s3_config",
    "zarr_store",
]

#: The schemes a ``--store`` may name besides a local path.
S3_SCHEME = "s3://"
_BUCKET = re.compile(r"^[a-z0-9][a-z0-9.\-]{1,61}[a-z0-9]$")


class StoreLocationError(ValueError):
    """A store location that cannot be used (a malformed URL, an unknown scheme)."""


def is_remote(location: object) -> bool:
    """Whether ``location`` (a path, an ``S3Path`` or a text) names object storage."""
    return isinstance(location, S3Path) or str(location).startswith(S3_SCHEME)


def as_path(location: str | os.PathLike[str] | S3Path) -> Path:
    """The store code's object for ``location``: an :class:`S3Path` for ``s3://bucket/key``, a
    ``Path`` for anything else (exactly ``Path(location)``). Any other URL scheme
    (``gs://``, ``http://``, ...) raises :class:`StoreLocationError`."""
    if isinstance(location, S3Path):
        return location
    text = os.fspath(location) if not isinstance(location, str) else location
    if text.startswith(S3_SCHEME):
        return S3Path.from_url(text)
    if re.match(r"^[A-Za-z][A-Za-z0-9+.\-]*://", text):
        raise StoreLocationError(
            f"{text}: unsupported store location (a local directory or s3://bucket/prefix)"
        )
    return Path(text)


def zarr_store(location: str | os.PathLike[str] | S3Path, *, read_only: bool = False) -> Any:
    """What zarr opens for ``location``: the path's text for a local directory (zarr makes its
    ``LocalStore`` from it, as the package always did), an ``ObjectStore`` over the prefix for
    an S3 location. This is the one place a location becomes a zarr store."""
    path = as_path(location)
    if isinstance(path, S3Path):
        from zarr.storage import ObjectStore

        return ObjectStore(path.object_store(prefix=True), read_only=read_only)
    return str(path)


# ------------------------------------------------------------------ credentials and endpoint


@dataclass(frozen=True)
class S3Config:
    """What a client needs to reach a bucket (never printed: ``repr`` hides the keys)."""

    access_key_id: str | None
    secret_access_key: str | None
    session_token: str | None
    endpoint: str | None
    region: str
    #: how long a failing request is retried before its error is raised [s]
    retry_timeout_s: float = 60.0

    def __repr__(self) -> str:  # (never the keys, in a traceback's locals or a log)
        return f"S3Config(endpoint={self.endpoint!r}, region={self.region!r}, keys=<hidden>)"


def _shared_file(variable: str, default: str) -> configparser.ConfigParser:
    parser = configparser.ConfigParser(interpolation=None)
    name = os.environ.get(variable) or os.path.expanduser(default)
    # (an unreadable file is a file without these settings)
    with contextlib.suppress(OSError, configparser.Error):
        parser.read(name, encoding="utf-8")
    return parser


def _profile_values(profile: str) -> dict[str, str]:
    """The profile's settings from the AWS shared files (credentials first, then config)."""
    values: dict[str, str] = {}
    config = _shared_file("AWS_CONFIG_FILE", "~/.aws/config")
    section = "default" if profile == "default" else f"profile {profile}"
    for name in (section, profile):
        if config.has_section(name):
            values.update(config[name])
            break
    creds = _shared_file("AWS_SHARED_CREDENTIALS_FILE", "~/.aws/credentials")
    if creds.has_section(profile):
        values.update(creds[profile])
    return values


def s3_config() -> S3Config:
    """Credentials, endpoint and region from the environment, then the AWS shared files."""
    env = os.environ
    files = _profile_values(env.get("AWS_PROFILE") or "default")

    def pick(variables: tuple[str, ...], key: str) -> str | None:
        for v in variables:
            if env.get(v):
                return env[v]
        return files.get(key) or None

    return S3Config(
        access_key_id=pick(("AWS_ACCESS_KEY_ID",), "aws_access_key_id"),
        secret_access_key=pick(("AWS_SECRET_ACCESS_KEY",), "aws_secret_access_key"),
        session_token=pick(("AWS_SESSION_TOKEN",), "aws_session_token"),
        endpoint=pick(("AWS_ENDPOINT_URL_S3", "AWS_ENDPOINT_URL"), "endpoint_url"),
        region=pick(("AWS_REGION", "AWS_DEFAULT_REGION"), "region") or "us-east-1",
        retry_timeout_s=_retry_timeout(),
    )


#: The variable that bounds how long a failing object-store request is retried [s].
RETRY_TIMEOUT_ENV = "CASCADE_S3_RETRY_TIMEOUT_S"


def _retry_timeout() -> float:
    """:data:`RETRY_TIMEOUT_ENV`, else 60 s (obstore's own default is 3 minutes a request: a
    run whose server went away would take that long per request to say so)."""
    text = os.environ.get(RETRY_TIMEOUT_ENV, "")
    try:
        value = float(text) if text else 60.0
    except ValueError:
        raise StoreLocationError(
            f"${RETRY_TIMEOUT_ENV}={text!r}: not a number of seconds"
        ) from None
    return max(0.0, value)


_stores: dict[tuple[str, str, S3Config], Any] = {}
_stores_lock = threading.Lock()


def _obstore(bucket: str, prefix: str) -> Any:
    """An obstore ``S3Store`` for ``bucket`` (under ``prefix``), made once per configuration
    (the configuration is read again each time: a changed environment gets a new client)."""
    from obstore.store import S3Store

    config = s3_config()
    key = (bucket, prefix, config)
    with _stores_lock:
        store = _stores.get(key)
        if store is None:
            options: dict[str, Any] = {"region": config.region}
            if config.access_key_id:
                options["access_key_id"] = config.access_key_id
            if config.secret_access_key:
                options["secret_access_key"] = config.secret_access_key
            if config.session_token:
                options["session_token"] = config.session_token
            import datetime

            timeout = datetime.timedelta(seconds=config.retry_timeout_s)
            client: dict[str, Any] = {"connect_timeout": datetime.timedelta(seconds=10)}
            if config.endpoint:
                options["endpoint"] = config.endpoint
                client["allow_http"] = config.endpoint.startswith("http://")
            store = S3Store(
                bucket,
                prefix=prefix or None,
                client_options=cast(Any, client),
                retry_config=cast(Any, {"max_retries": 10, "retry_timeout": timeout}),
                # no credentials: obstore's own chain (instance metadata and the like)
                skip_signature=False,
                **options,
            )
            _stores[key] = store
        return store


def is_object_store_error(err: BaseException) -> bool:
    """Whether ``err`` was raised by the object-store client (obstore)."""
    return type(err).__module__.split(".")[0] == "obstore"


def object_store_problem(err: BaseException, store: object) -> str | None:
    """One line saying what went wrong reaching ``store`` on object storage, or None when
    ``err`` is not the object-store client's. Says the server's error code (the XML body and
    anything it echoes of the request are left out) and what to check; never a credential."""
    if not is_object_store_error(err):
        return None
    text = str(err)
    code = re.search(r"<Code>([A-Za-z]+)</Code>", text)
    bucket = store.bucket if isinstance(store, S3Path) else "?"
    endpoint = s3_config().endpoint or "AWS's endpoint"
    name = code.group(1) if code else ""
    if name == "NoSuchBucket":
        return f"{store}: the bucket {bucket!r} does not exist at {endpoint}"
    if name in ("SignatureDoesNotMatch", "InvalidAccessKeyId", "AccessDenied") or (
        type(err).__name__ in ("PermissionDeniedError", "UnauthenticatedError")
    ):
        return (
            f"{store}: {endpoint} refused the request ({name or type(err).__name__}); check "
            "the credentials (AWS_ACCESS_KEY_ID and AWS_SECRET_ACCESS_KEY, or AWS_PROFILE and "
            "the AWS files) and the bucket's policy"
        )
    if re.search(r"(?i)connect|connection|dns error|timed out|timeout", text):
        return (
            f"{store}: cannot reach the S3 endpoint {endpoint} ({describe_s3_error(err)[:160]}); "
            "check AWS_ENDPOINT_URL (or --endpoint-url) and that the server is up, then run the "
            "same command again to resume"
        )
    return f"{store}: {describe_s3_error(err)}"


def describe_s3_error(err: BaseException) -> str:
    """One line for an object-store error: its class and the first line of its message, the
    server's XML body left out (it may echo the request's key id and string to sign)."""
    text = str(err).split("\n", 1)[0]
    text = text.split("<?xml", 1)[0].rstrip(": ")
    return f"{type(err).__name__}: {text[:300]}"


# ------------------------------------------------------------------ the path


@dataclass(frozen=True)
class _Stat:
    st_size: int
    st_mtime: float


if TYPE_CHECKING:  # the store code's signatures say Path: an S3Path goes where a Path goes
    _Base = Path
else:
    _Base = object


class S3Path(_Base):
    """An S3 object or prefix ``s3://bucket/key``, with the part of ``Path``'s interface the
    store code uses. A "directory" is a key prefix: it exists while an object is under it;
    ``mkdir`` and ``rmdir`` do nothing. Writes are whole-object PUTs, so a reader sees the old
    object or the new one, never a part (what :mod:`pipeline.store.atomic` gives locally)."""

    __slots__ = ("bucket", "key")

    def __init__(self, bucket: str, key: str = "") -> None:
        if not _BUCKET.match(bucket):
            raise StoreLocationError(f"s3://{bucket}: not a valid bucket name")
        object.__setattr__(self, "bucket", bucket)
        object.__setattr__(self, "key", key.strip("/"))

    bucket: str
    key: str

    @classmethod
    def from_url(cls, url: str) -> S3Path:
        if not url.startswith(S3_SCHEME):
            raise StoreLocationError(f"{url}: not an s3:// URL")
        rest = url[len(S3_SCHEME) :]
        bucket, _, key = rest.partition("/")
        if not bucket:
            raise StoreLocationError(f"{url}: no bucket (s3://bucket/prefix)")
        if "//" in key.strip("/") or any(p in (".", "..") for p in key.split("/")):
            raise StoreLocationError(f"{url}: empty, '.' or '..' parts in the key")
        return cls(bucket, key)

    # ---- pure path operations
    def __str__(self) -> str:
        return f"{S3_SCHEME}{self.bucket}/{self.key}" if self.key else f"{S3_SCHEME}{self.bucket}"

    def __repr__(self) -> str:
        return f"S3Path({str(self)!r})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, S3Path) and (self.bucket, self.key) == (other.bucket, other.key)

    def __hash__(self) -> int:
        return hash((self.bucket, self.key))

    def __lt__(self, other: object) -> bool:  # (sorted() of listings, as of Paths)
        if not isinstance(other, S3Path):
            return NotImplemented
        return (self.bucket, self.key) < (other.bucket, other.key)

    def __reduce__(self) -> tuple[Any, ...]:
        return (S3Path, (self.bucket, self.key))

    def __truediv__(self, part: str | os.PathLike[str]) -> S3Path:
        text = str(part).strip("/")
        return S3Path(self.bucket, f"{self.key}/{text}" if self.key else text)

    @property
    def name(self) -> str:
        return self.key.rsplit("/", 1)[-1]

    @property
    def suffix(self) -> str:
        name = self.name
        i = name.rfind(".")
        return name[i:] if 0 < i < len(name) - 1 else ""

    @property
    def stem(self) -> str:
        return self.name[: len(self.name) - len(self.suffix)] if self.suffix else self.name

    @property
    def parent(self) -> S3Path:
        return S3Path(self.bucket, self.key.rsplit("/", 1)[0] if "/" in self.key else "")

    @property
    def parents(self) -> list[S3Path]:
        out, p = [], self
        while p.key:
            p = p.parent
            out.append(p)
        return out

    @property
    def parts(self) -> tuple[str, ...]:
        return (f"{S3_SCHEME}{self.bucket}", *[p for p in self.key.split("/") if p])

    def with_name(self, name: str) -> S3Path:
        return self.parent / name

    def with_suffix(self, suffix: str) -> S3Path:
        return self.with_name(self.stem + suffix)

    def is_symlink(self) -> bool:
        return False  # (object storage has no links)

    def resolve(self, strict: bool = False) -> S3Path:
        return self

    def absolute(self) -> S3Path:
        return self

    def expanduser(self) -> S3Path:
        return self

    def relative_to(self, other: S3Path) -> Path:  # type: ignore[override]
        if other.bucket != self.bucket or not (
            not other.key or self.key == other.key or self.key.startswith(other.key + "/")
        ):
            raise ValueError(f"{self} is not under {other}")
        return Path(self.key[len(other.key) :].lstrip("/") or ".")

    # ---- object-store operations
    def object_store(self, prefix: bool = False) -> Any:
        """The obstore client of this bucket (rooted at this key with ``prefix``)."""
        return _obstore(self.bucket, self.key if prefix else "")

    def _store(self) -> Any:
        return _obstore(self.bucket, "")

    def is_file(self) -> bool:
        import obstore

        if not self.key:
            return False
        try:
            obstore.head(self._store(), self.key)
        except FileNotFoundError:
            return False
        return True

    def is_dir(self) -> bool:
        import obstore

        prefix = f"{self.key}/" if self.key else ""
        for batch in obstore.list(self._store(), prefix=prefix or None, chunk_size=1):
            if batch:
                return True
        return False

    def exists(self) -> bool:
        return self.is_file() or self.is_dir()

    def read_bytes(self) -> bytes:
        import obstore

        return bytes(obstore.get(self._store(), self.key).bytes())

    def read_text(self, encoding: str = "utf-8", errors: str = "strict") -> str:  # type: ignore[override]
        return self.read_bytes().decode(encoding, errors)

    def write_bytes(self, data: bytes) -> int:  # type: ignore[override]
        import obstore

        obstore.put(self._store(), self.key, bytes(data))
        return len(data)

    def write_text(self, text: str, encoding: str = "utf-8", errors: str = "strict") -> int:  # type: ignore[override]
        return self.write_bytes(text.encode(encoding, errors))

    def create_exclusively(self, data: bytes) -> bool:
        """Write ``data`` only if no object is at this key (a conditional PUT,
        ``If-None-Match: *``); False when one is."""
        import obstore
        from obstore.exceptions import AlreadyExistsError, PreconditionError

        try:
            obstore.put(self._store(), self.key, bytes(data), mode="create")
        except (AlreadyExistsError, PreconditionError):
            return False
        return True

    def open(self, mode: str = "r", **kwargs: Any) -> IO[Any]:  # type: ignore[override]
        if mode in ("rb", "r"):
            data = self.read_bytes()
            return io.BytesIO(data) if mode == "rb" else io.StringIO(data.decode())
        if mode in ("wb", "w"):
            return _Upload(self, text=mode == "w")
        raise ValueError(f"{self}: mode {mode!r} is not supported on object storage")

    def touch(self, exist_ok: bool = True) -> None:  # type: ignore[override]
        if not self.is_file():
            self.write_bytes(b"")

    def unlink(self, missing_ok: bool = False) -> None:
        import obstore

        if not missing_ok and not self.is_file():
            raise FileNotFoundError(f"{self}: no such object")
        obstore.delete(self._store(), self.key)

    def mkdir(self, mode: int = 0o777, parents: bool = False, exist_ok: bool = False) -> None:
        return None  # (a prefix exists while objects are under it)

    def rmdir(self) -> None:
        return None

    def stat(self) -> _Stat:  # type: ignore[override]
        import obstore

        meta = obstore.head(self._store(), self.key)
        return _Stat(int(meta["size"]), meta["last_modified"].timestamp())

    def _keys(self) -> Iterator[str]:
        import obstore

        prefix = f"{self.key}/" if self.key else None
        for batch in obstore.list(self._store(), prefix=prefix):
            for meta in batch:
                yield str(meta["path"])

    def iterdir(self) -> Iterator[S3Path]:  # type: ignore[override]
        import obstore

        prefix = f"{self.key}/" if self.key else None
        found = obstore.list_with_delimiter(self._store(), prefix=prefix)
        names = {p.rstrip("/") for p in found["common_prefixes"]}
        names |= {str(m["path"]) for m in found["objects"]}
        for key in sorted(names):
            yield S3Path(self.bucket, key)

    def glob(self, pattern: str) -> Iterator[S3Path]:  # type: ignore[override]
        """The objects and prefixes right under this prefix whose name matches ``pattern``."""
        import fnmatch

        for child in self.iterdir():
            if fnmatch.fnmatchcase(child.name, pattern):
                yield child

    def rglob(self, pattern: str) -> Iterator[S3Path]:  # type: ignore[override]
        """Every object under this prefix (``pattern`` must be ``*``: only whole listings)."""
        if pattern != "*":
            raise ValueError(f"{self}: only rglob('*') is supported on object storage")
        for key in self._keys():
            yield S3Path(self.bucket, key)

    def rename(self, target: S3Path | str) -> S3Path:  # type: ignore[override]
        """Move this object, or every object under this prefix, to ``target`` (copies, then
        deletes: unlike a local rename it is not atomic; the callers say what that means)."""
        import obstore

        dest = as_path(target)
        if not isinstance(dest, S3Path) or dest.bucket != self.bucket:
            raise ValueError(f"{self}: cannot rename to {target} (another bucket or a path)")
        store = self._store()
        if self.is_file():
            obstore.copy(store, self.key, dest.key)
            obstore.delete(store, self.key)
        keys = list(self._keys())
        for key in keys:
            obstore.copy(store, key, dest.key + key[len(self.key) :])
        for i in range(0, len(keys), 1000):
            obstore.delete(store, keys[i : i + 1000])
        return dest

    def replace(self, target: S3Path | str) -> S3Path:  # type: ignore[override]
        return self.rename(target)


class _Upload(io.BytesIO):
    """A file opened for writing on object storage: uploaded whole when closed."""

    def __init__(self, path: S3Path, text: bool) -> None:
        super().__init__()
        self._path = path
        self._text = text

    def write(self, data: Any) -> int:
        return super().write(data.encode() if isinstance(data, str) else data)

    def close(self) -> None:
        if not self.closed:
            self._path.write_bytes(self.getvalue())
        super().close()


def remove_tree(path: Path, *, ignore_errors: bool = False) -> None:
    """``shutil.rmtree`` of a directory, or the deletion of every object under a prefix."""
    if isinstance(path, S3Path):
        import obstore

        try:
            keys = list(path._keys())
            if path.is_file():
                keys.append(path.key)
            for i in range(0, len(keys), 1000):
                obstore.delete(path._store(), keys[i : i + 1000])
        except Exception:
            if not ignore_errors:
                raise
        return
    shutil.rmtree(path, ignore_errors=ignore_errors)


def copy_tree(src: Path, dst: Path) -> None:
    """``shutil.copytree`` of a directory, or the copy of every object under a prefix."""
    if isinstance(src, S3Path) or isinstance(dst, S3Path):
        if not (isinstance(src, S3Path) and isinstance(dst, S3Path) and src.bucket == dst.bucket):
            raise ValueError(f"cannot copy {src} to {dst} (across buckets or filesystems)")
        import obstore

        for key in list(src._keys()):
            obstore.copy(src._store(), key, dst.key + key[len(src.key) :])
        return
    shutil.copytree(src, dst)


def copy_file(src: Path, dst: Path) -> None:
    """``shutil.copyfile``, or an object copy (within a bucket)."""
    if isinstance(src, S3Path) or isinstance(dst, S3Path):
        dst.write_bytes(src.read_bytes())
        return
    shutil.copyfile(src, dst)
