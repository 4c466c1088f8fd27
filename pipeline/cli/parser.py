"""The ``cascade`` argument parser: one-line argument errors, ``--version``, negative numbers
as option values, and every command's subparser (each registered by its command's module, in
the order ``cascade --help`` lists them)."""

from __future__ import annotations

import argparse
import re
from collections.abc import Sequence
from typing import NoReturn

from pipeline.cli import (
    catalog,
    cluster_commands,
    compare,
    concentration,
    figures,
    paper,
    reevaluate,
    run,
    validate,
    verify,
)
from pipeline.cli.subcommands import OneLineParser


def version_text() -> str:
    """``cascade --version``: the package version and the git revision of its source tree."""
    from pipeline.provenance import git_revision, package_version

    rev = git_revision()
    where = "git revision unknown (not a git checkout)" if rev == "unknown" else f"git {rev}"
    return f"cascade-pipeline {package_version()} ({where})"


class _VersionAction(argparse.Action):
    """Like argparse's ``version`` action, but works out the git revision only when asked."""

    def __init__(self, option_strings: Sequence[str], dest: str, help: str | None = None) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, help=help)

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: object,
        option_string: str | None = None,
    ) -> NoReturn:
        print(version_text())
        parser.exit(0)


_NEGATIVE_NUMBER = re.compile(r"^-(\d|\.\d)")


def _join_negative_values(argv: Sequence[str]) -> list[str]:
    """``--alpha -1e-4`` -> ``--alpha=-1e-4``: argparse would take ``-1e-4`` for an option, and
    the user deserves the error about the value, not about a missing argument."""
    out: list[str] = []
    for token in argv:
        if (
            out
            and _NEGATIVE_NUMBER.match(token)
            and out[-1].startswith("--")
            and "=" not in out[-1]
        ):
            out[-1] = f"{out[-1]}={token}"
        else:
            out.append(token)
    return out


def build_parser() -> argparse.ArgumentParser:
    """The parser of every command; each subparser's ``func`` runs its command."""
    p = OneLineParser(
        prog="cascade",
        description="Cascade model of planetesimal formation (Hartlep & Cuzzi 2020) sweeps.",
        epilog="Documentation: docs/README.md (model: docs/model.md; stored variables: "
        "docs/variables.md; sweep spec: docs/spec.md).",
    )
    p.add_argument(
        "--version", action=_VersionAction, help="print the package version and git revision"
    )
    p.add_argument("-v", "--verbose", action="store_true", help="log library messages")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    validate.add_parser(sub)
    run.add_parser(sub)
    cluster_commands.add_parsers(sub)
    verify.add_parser(sub)
    reevaluate.add_parser(sub)
    catalog.add_parser(sub)
    concentration.add_parser(sub)
    compare.add_parser(sub)
    figures.add_plot_and_report_parsers(sub)
    figures.add_explore_parser(sub)
    paper.add_parser(sub)
    return p
