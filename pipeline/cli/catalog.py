"""``cascade catalog list | show NAME | rm NAME``: the registered runs."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING

from pipeline.cli.catalog_option import add_catalog_option
from pipeline.cli.errors import fail

if TYPE_CHECKING:
    from pipeline.cli.subcommands import Subcommands
    from pipeline.store.catalog import CatalogEntry


def add_parser(sub: Subcommands) -> None:
    """Register ``catalog`` and its actions."""
    c = sub.add_parser(
        "catalog",
        help="registered runs",
        description="List the registered runs, or show one run's catalog entry.",
    )
    add_catalog_option(c)
    csub = c.add_subparsers(dest="catalog_command", required=True, metavar="ACTION")
    csub.add_parser("list", help="list registered runs: name, status, method, created, store")
    show = csub.add_parser("show", help="show one run's entry")
    show.add_argument("name", help="the run's name (the sweep's name)")
    rm = csub.add_parser(
        "rm",
        help="delete a run's store, shard files and catalog entry (only what is provably the "
        "run's; not while it runs or is read)",
    )
    rm.add_argument("name", help="the run's name (the sweep's name)")
    rm.add_argument("--yes", action="store_true", help="do not ask for confirmation")
    c.set_defaults(func=cmd_catalog)


def cmd_catalog(args: argparse.Namespace) -> int:
    """``cascade catalog list | show NAME | rm NAME``."""
    from pipeline.store import catalog

    if args.catalog_command == "list":
        try:
            entries, broken = catalog.scan_entries(args.catalog)
        except catalog.CatalogError as err:
            return fail(str(err))
        for path, reason in broken:
            print(f"cascade: warning: {path}: {reason}", file=sys.stderr)
        if not entries:
            what = "no readable runs" if broken else "no runs"
            print(f"{what} registered in {catalog.catalog_dir(args.catalog)}")
            return 0
        # as they are now: a "running" whose process is gone, results of an older evaluation
        print(catalog_table(catalog.with_current_statuses(entries)))
        return 0
    if args.catalog_command == "rm":
        return _catalog_rm(args)
    try:
        entry = catalog.read_entry(args.name, args.catalog)
    except catalog.CatalogError as err:
        return fail(str(err))
    print(catalog.entry_path(args.name, args.catalog).read_text(), end="")
    for run in entry.runs:
        now = catalog.current_status(run)
        if now != run.status:
            print(f"# status now: {now} ({run.store})")
    return 0


def _catalog_rm(args: argparse.Namespace) -> int:
    """``cascade catalog rm NAME [--yes]``: delete a finished run's store, shards and entry."""
    from pipeline.store import catalog, catalog_removal

    try:
        plan = catalog_removal.plan_removal(args.name, args.catalog)
    except catalog.CatalogError as err:
        return fail(str(err))
    what = ", ".join(str(p) for p in plan.paths) or "no files"
    size = f"{plan.nbytes / 1e9:.2f} GB" if plan.nbytes >= 1e7 else f"{plan.nbytes / 1e6:.2f} MB"
    print(f"run {args.name!r}: {what} ({size}) and {plan.entry_file}")
    for store in plan.gone:
        print(f"  {store}: the store is gone; its catalog entry only is removed for it")
    for note in plan.kept:  # (what is not shown to be the run's stays, each said once)
        print(f"  {note}")
    if not args.yes:
        if not sys.stdin.isatty():
            return fail(f"catalog rm {args.name}: not removed; confirm with --yes")
        if input("remove? [y/N] ").strip().lower() not in ("y", "yes"):
            print("not removed")
            return 1
    try:
        # (takes every store's lock first: refused while one is held)
        catalog_removal.remove_run(plan)
    except catalog.CatalogError as err:
        return fail(str(err))
    print(f"removed run {args.name!r}")
    return 0


def catalog_table(entries: Sequence[CatalogEntry]) -> str:
    """``cascade catalog list``: a header row, then one aligned row per store of each entry
    (every store a sweep was run into, in registration order)."""
    header = ("NAME", "STATUS", "METHOD", "CREATED", "STORE")
    rows = [header] + [
        (e.name, r.status, e.method, r.created, r.store) for e in entries for r in e.runs
    ]
    widths = [max(len(r[k]) for r in rows) for k in range(len(header) - 1)]
    return "\n".join(
        "  ".join(f"{v:<{w}}" for v, w in zip(r[:-1], widths, strict=True)) + "  " + r[-1]
        for r in rows
    )
