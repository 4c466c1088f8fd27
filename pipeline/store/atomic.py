"""The one atomic file write of the package: a temporary file beside the target, then a rename.

Every file a user or a reader may find half-written otherwise (catalog entries, shard files, a
store's chunk files written or copied whole, report pages, figures) goes through
:func:`write_atomically`: a reader sees the old file or the new one, never a part, and a write
that fails (a full disk, an exception, an interrupt) leaves the old file and no temporary file.
A SIGKILL between the write and the rename can leave the temporary file itself; its name
(``.<name>.tmp-<pid>-<random>``, hidden, beside the target) is never taken for the target.

Imports only the standard library: every layer (store, sweep, figures, cli) may use it.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable
from pathlib import Path

from pipeline.store.location import S3Path, as_path

__all__ = ["TMP_MARKER", "temporary_path", "write_atomically"]

#: Part of every temporary file's name (tests look for leftovers by it).
TMP_MARKER = ".tmp-"

#: What :func:`write_atomically` writes: the bytes, a text (UTF-8), or a function that writes
#: the temporary file at the path it is given (e.g. ``fig.savefig``, a zip writer, a copy).
Content = bytes | str | Callable[[Path], object]


def temporary_path(path: Path) -> Path:
    """A fresh temporary name beside ``path``: ``DIR/.<name>.tmp-<pid>-<random>`` (unique across
    processes and threads, so concurrent writers of one target never share a temporary file)."""
    return path.with_name(f".{path.name}{TMP_MARKER}{os.getpid()}-{uuid.uuid4().hex[:12]}")


def write_atomically(
    path: str | os.PathLike[str], content: Content, *, fsync: bool = False
) -> Path:
    """Write ``content`` to ``path`` atomically and return ``path`` (as a ``Path``).

    With ``fsync`` the temporary file is flushed to disk before the rename, so that after a
    crash of the machine (not only of the process) the target is the old or the whole new file.
    An ``OSError`` that names no file (a failed write or close) is given the target's path, so
    every error says which file could not be written.
    """
    path = as_path(path)
    if isinstance(path, S3Path):  # a PUT is atomic: the object is the old or the new one
        return _put_object(path, content)
    tmp = temporary_path(path)
    try:
        if isinstance(content, bytes):
            tmp.write_bytes(content)
        elif isinstance(content, str):
            tmp.write_text(content, encoding="utf-8")
        else:
            content(tmp)
        if fsync:
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        if not err.filename:
            err.filename = str(path)
        raise
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _put_object(path: S3Path, content: Content) -> Path:
    """:func:`write_atomically` on object storage: one PUT of the whole content (a function's
    output is written to a local temporary file first, then sent)."""
    import tempfile

    if isinstance(content, bytes):
        path.write_bytes(content)
    elif isinstance(content, str):
        path.write_bytes(content.encode("utf-8"))
    else:
        with tempfile.TemporaryDirectory(prefix="cascade-put-") as tmp:
            local = Path(tmp) / path.name
            content(local)
            path.write_bytes(local.read_bytes())
    return path
