"""The ``--catalog DIR`` option every command that reads or registers runs takes, with one help
text saying where the catalog is found without it (docs/user-guide.md#catalog-location)."""

from __future__ import annotations

import argparse

CATALOG_HELP = (
    "catalog directory (default: $CASCADE_CATALOG, else the nearest catalog/ of this project "
    "from the current directory upward, else ./catalog; docs/user-guide.md#catalog-location)"
)


def add_catalog_option(parser: argparse.ArgumentParser, what: str = "") -> None:
    """Add ``--catalog DIR`` to ``parser``; ``what`` starts the help text (e.g. ``"catalog
    directory to register the run in"``), the default's rule follows."""
    text = CATALOG_HELP if not what else what + CATALOG_HELP.removeprefix("catalog directory")
    parser.add_argument("--catalog", default=None, metavar="DIR", help=text)
