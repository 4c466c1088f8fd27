"""How the command line fails: exit statuses, the one-line error, and the text of an
environment's error (README.md#command-line).

Every expected failure prints one line on stderr, without a traceback (``-v`` adds it): exit
status 2 for errors a user can fix (bad spec, bad arguments, a store of another spec or in use by
another run), 1 for the environment's (disk full, permission denied, read-only filesystem, a
scheduler that cannot be reached) and for damage found by ``verify``.
"""

from __future__ import annotations

import sys

EXIT_USAGE = 2
EXIT_ENVIRONMENT = 1


class UsageError(Exception):
    """A user error: printed as one line, exit status 2."""


def fail(message: str, status: int = EXIT_USAGE) -> int:
    """Print ``message`` as one ``cascade: error:`` line on stderr; return ``status``."""
    print(f"cascade: error: {' '.join(str(message).split())}", file=sys.stderr)
    return status


def describe_os_error(err: OSError) -> str:
    """One line naming the path and the reason, with what to do for the common cases."""
    import errno

    where = err.filename or ""
    if err.filename2:
        where = f"{where} -> {err.filename2}"
    reason = err.strerror or str(err)
    if getattr(err, "reading", False):  # a file the checks may not read, not a write
        hint = "; make it readable (its permissions) and run the same command again"
        return f"{where}: {reason}{hint}" if where else f"{reason}{hint}"
    hint = {
        errno.ENOSPC: "; free some space and run the same command again to resume",
        errno.EDQUOT: "; free some space and run the same command again to resume",
        errno.EACCES: "; the store, its directory and the catalog must be writable",
        errno.EROFS: "; the store, its directory and the catalog must be on a writable filesystem",
    }.get(err.errno or 0, "")
    return f"{where}: {reason}{hint}" if where else f"{reason}{hint}"
