"""``cascade reevaluate RUN``: a run's results evaluated again from its stored cube."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from pipeline.cli.catalog_option import add_catalog_option
from pipeline.cli.errors import fail
from pipeline.cli.summaries import forming_summary_lines

if TYPE_CHECKING:
    from pipeline.cli.subcommands import Subcommands


def add_parser(sub: Subcommands) -> None:
    """Register ``reevaluate``."""
    rev = sub.add_parser(
        "reevaluate",
        help="evaluate a run's results again from its stored cube (no solving)",
        description="Re-evaluate the imf results of a run from its stored cube with this code's "
        "evaluation version (docs/thresholds.md#versions): the new imf group is written beside "
        "the old one and swapped in atomically (a kill leaves the old or the new results), "
        "the cube is only read. For a store evaluated by another version, which `cascade run` "
        "refuses to resume. Refused while another process reads or writes the run.",
    )
    rev.add_argument("run", help="a RUN.zarr path or a run name in the catalog")
    add_catalog_option(rev)
    rev.set_defaults(func=cmd_reevaluate)


def cmd_reevaluate(args: argparse.Namespace) -> int:
    """``cascade reevaluate RUN``: the run's results again from its stored cube
    (:func:`pipeline.sweep.reuse.reevaluate_store`), then the run summary's forming lines."""
    from pipeline.store import catalog, run_store
    from pipeline.store.lock import StoreLockedError
    from pipeline.store.reader import RunReader
    from pipeline.sweep.reuse import reevaluate_store
    from pipeline.sweep.spec import SpecError

    try:
        store = catalog.resolve_store(args.run, args.catalog)
        run_store.read_attrs(store)
        done = reevaluate_store(store, progress=print)
    except (catalog.CatalogError, run_store.RunStoreError, StoreLockedError, SpecError) as err:
        return fail(str(err))
    print(
        f"{store}: evaluation version {done.from_version} -> {done.to_version}, "
        f"{len(done.St_L)} St_L in {done.seconds:.1f}s (cube read, nothing solved)"
    )
    if done.pending:
        print(
            f"  cube incomplete for St_L {', '.join(f'{s:g}' for s in done.pending)}: "
            "`cascade run` of the same spec finishes them"
        )
        return 0
    if done.error_bars_unknown:
        print("  Monte-Carlo error bars stored as unknown: the run's shard files are gone")
    with RunReader(store) as reevaluated:  # the one door: the new results checked, then read
        summary = reevaluated.summary()
    for line in forming_summary_lines(summary):
        print(line)
    return 0
