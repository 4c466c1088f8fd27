"""Command line: ``cascade validate | run | verify | reevaluate | sbatch | tls-certs | catalog |
concentration | plot | report | explore | compare | paper`` (README.md#command-line).

Argument parsing and human output only; the work is done by the layers below
(docs/README.md#layers). :mod:`~pipeline.cli.parser` builds the parser from one module per
command (or small family), each of which parses its options, calls a lower layer and prints;
:mod:`~pipeline.cli.entry` runs it, and :mod:`~pipeline.cli.errors` says how a command fails:
one line on stderr, exit status 2 for errors a user can fix, 1 for the environment's.
"""

from __future__ import annotations

from pipeline.cli.entry import main
from pipeline.cli.errors import EXIT_ENVIRONMENT, EXIT_USAGE, UsageError, describe_os_error
from pipeline.cli.parser import build_parser, version_text
from pipeline.cli.progress import ProgressPrinter
from pipeline.cli.sigterm import SigtermGuard, Terminated

__all__ = [
    "EXIT_ENVIRONMENT",
    "EXIT_USAGE",
    "ProgressPrinter",
    "SigtermGuard",
    "Terminated",
    "UsageError",
    "build_parser",
    "describe_os_error",
    "main",
    "version_text",
]
