"""``cascade``'s entry point: parse, set up logging, run the command, and turn every expected
failure into one line on stderr and its exit status (:mod:`pipeline.cli.errors`)."""

from __future__ import annotations

import logging
import sys
from collections.abc import Sequence

from pipeline.cli.errors import EXIT_ENVIRONMENT, UsageError, describe_os_error, fail
from pipeline.cli.parser import _join_negative_values, build_parser


def _is_spec_error(err: BaseException) -> bool:
    """Whether ``err`` is a SpecError (only raised once its module is loaded: commands that
    read no spec, such as ``cascade verify``, never load the spec's imports, scipy among them)."""
    spec = sys.modules.get("pipeline.sweep.spec")
    return spec is not None and isinstance(err, spec.SpecError)


def _is_damaged_run_error(err: BaseException) -> bool:
    """Whether ``err`` is a DamagedRunError (a damaged run refused by a reader: one line, exit
    1, as ``cascade verify`` reports damage; its module is only looked at once loaded)."""
    checksums = sys.modules.get("pipeline.store.integrity.checksums")
    return checksums is not None and isinstance(err, checksums.DamagedRunError)


#: The status of a process whose output pipe closed: what a shell reports for a tool that
#: SIGPIPE ended (128 + 13), as `yes | head -1` shows.
EXIT_PIPE_CLOSED = 141


def _reader_gone() -> int:
    """Stop quietly, as Unix tools do when the reader of their output exits: no message (the
    reader chose to stop reading), and nothing more is written into the closed pipe."""
    import os

    try:
        # what is still buffered cannot be written: send it, and any later write, to /dev/null
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):  # stdout is not a file descriptor (in-process tests)
        pass
    return EXIT_PIPE_CLOSED


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``cascade`` with ``argv`` (default: ``sys.argv[1:]``); return the exit status."""
    parser = build_parser()
    args = parser.parse_args(_join_negative_values(sys.argv[1:] if argv is None else argv))
    level = logging.INFO if args.verbose else logging.WARNING
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    # Dask sets its own loggers to INFO; filter at the handler so -v alone decides.
    for handler in logging.getLogger().handlers:
        handler.setLevel(level)
    if getattr(args, "store", None) is not None:
        # no file system takes a NUL in a path: Python raises ValueError, not OSError, for it
        if "\x00" in str(args.store):
            return fail(f"--store {str(args.store)!r}: a path cannot contain a NUL character")
        from pipeline.store.location import StoreLocationError, as_path

        try:
            args.store = as_path(args.store)  # a Path, or an S3Path for s3://bucket/prefix
        except StoreLocationError as err:
            return fail(f"--store {err}")
    try:
        status: int = args.func(args)
        # a reader that went away (`cascade validate ... | head -1`) is found here, not while
        # Python shuts down, where it would print a warning and change the status
        sys.stdout.flush()
        return status
    except BrokenPipeError:
        return _reader_gone()
    except Exception as err:
        if _is_spec_error(err):
            return fail(str(err))
        if isinstance(err, UsageError):
            return fail(str(err))
        if _is_damaged_run_error(err):
            return fail(str(err), EXIT_ENVIRONMENT)
        if not isinstance(err, OSError):
            raise
        # disk full, permission denied, read-only filesystem, ...
        if args.verbose:
            logging.getLogger("pipeline").exception("environment error")
        return fail(describe_os_error(err), EXIT_ENVIRONMENT)
    except KeyboardInterrupt:
        print("cascade: interrupted; run the same command again to resume", file=sys.stderr)
        return 130
