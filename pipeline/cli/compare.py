"""``cascade compare RUN_A RUN_B``: two runs over their common coordinates, with verdicts."""

from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING

from pipeline.cli.catalog_option import add_catalog_option
from pipeline.cli.errors import fail

if TYPE_CHECKING:
    from pipeline.cli.subcommands import Subcommands


def add_parser(sub: Subcommands) -> None:
    """Register ``compare``."""
    m = sub.add_parser(
        "compare", help="compare two runs over their common coordinates (e.g. MC vs exact)"
    )
    m.add_argument("run_a", help="run name (catalog) or path to RUN.zarr")
    m.add_argument("run_b", help="run name (catalog) or path to RUN.zarr")
    m.add_argument(
        "--min-samples",
        type=int,
        default=10,
        help="samples in the forming region that resolve it (k, default 10)",
    )
    m.add_argument("--z-max", type=float, default=3.0, help="largest |z| that agrees (default 3)")
    m.add_argument(
        "--tolerance-dex",
        type=float,
        default=0.01,
        help="largest |dlog10| that agrees when neither run has errors (default 0.01)",
    )
    add_catalog_option(m)
    m.add_argument("--json", action="store_true", help="print one JSON object")
    m.set_defaults(func=cmd_compare)


def cmd_compare(args: argparse.Namespace) -> int:
    """Print the comparison as text or, with ``--json``, one JSON object."""
    from pipeline.analysis.compare import CompareError, compare_runs, format_comparison
    from pipeline.store import catalog

    try:
        stores = [catalog.resolve_store(r, args.catalog) for r in (args.run_a, args.run_b)]
        result = compare_runs(
            stores[0],
            stores[1],
            min_samples=args.min_samples,
            z_max=args.z_max,
            tolerance_dex=args.tolerance_dex,
        )
    except (CompareError, catalog.CatalogError) as err:
        return fail(str(err))
    print(json.dumps(result.as_dict()) if args.json else format_comparison(result))
    return 0
