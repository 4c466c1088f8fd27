"""``cascade``'s entry point: parse, set up logging, run the command, and turn every expected
failure into one line on stderr and its exit status (:mod:`pipeline.cli.errors`)."""

from __future__ import annotations

import logging
import sys
from collections.abc import Sequence
from pathlib import Path

from pipeline.cli.errors import EXIT_ENVIRONMENT, UsageError, describe_os_error, fail
from pipeline.cli.parser import _join_negative_values, build_parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``cascade`` with ``argv`` (default: ``sys.argv[1:]``); return the exit status."""
    from pipeline.sweep.spec import SpecError

    parser = build_parser()
    args = parser.parse_args(_join_negative_values(sys.argv[1:] if argv is None else argv))
    level = logging.INFO if args.verbose else logging.WARNING
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    # Dask sets its own loggers to INFO; filter at the handler so -v alone decides.
    for handler in logging.getLogger().handlers:
        handler.setLevel(level)
    if getattr(args, "store", None) is not None:
        args.store = Path(args.store)
    try:
        status: int = args.func(args)
        return status
    except SpecError as err:
        return fail(str(err))
    except UsageError as err:
        return fail(str(err))
    except OSError as err:  # disk full, permission denied, read-only filesystem, ...
        if args.verbose:
            logging.getLogger("pipeline").exception("environment error")
        return fail(describe_os_error(err), EXIT_ENVIRONMENT)
    except KeyboardInterrupt:
        print("cascade: interrupted; run the same command again to resume", file=sys.stderr)
        return 130
