"""The argument parser class of ``cascade`` and the type each command module registers its
subcommand in.

A module of its own so that the command modules (``run``, ``verify``, ...) and the parser that
imports them do not import each other: the commands need only this type, the parser needs the
commands.
"""

from __future__ import annotations

import argparse
from typing import NoReturn, TypeAlias

from pipeline.cli.errors import EXIT_USAGE

__all__ = ["OneLineParser", "Subcommands"]


class OneLineParser(argparse.ArgumentParser):
    """Argument errors as one line (plus a pointer to --help), exit status 2."""

    def error(self, message: str) -> NoReturn:
        # every error line starts `cascade: error:`, a subcommand's too (its prog is named in
        # the pointer to its help)
        self.exit(EXIT_USAGE, f"cascade: error: {message} (see {self.prog} --help)\n")


Subcommands: TypeAlias = "argparse._SubParsersAction[OneLineParser]"
"""What each command module's ``add_parser`` registers its command in."""
