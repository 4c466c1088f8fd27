"""``cascade paper``: HC20 reproduced (docs/paper.md). The paper sweeps' runs come from
:mod:`pipeline.sweep.paper_runs` (reused from the catalog or run now); :mod:`pipeline.figures.paper`
draws the figures, checks the claims (:mod:`pipeline.analysis.claims`) and writes the page."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from pipeline.cli.catalog_option import add_catalog_option
from pipeline.cli.errors import UsageError
from pipeline.cli.progress import HEARTBEAT_S, ProgressPrinter

if TYPE_CHECKING:
    from pipeline.cli.subcommands import Subcommands
    from pipeline.sweep.spec import SweepSpec


def add_parser(sub: Subcommands) -> None:
    """Register ``paper``."""
    default_sweeps = Path(__file__).resolve().parents[2] / "sweeps"
    pp = sub.add_parser(
        "paper",
        help="reproduce HC20: its Figs. 2-11 and every claim checked, on one page (docs/paper.md)",
        description="Runs the paper sweeps (paper-inner, paper-outer) or reuses complete runs of "
        "the same spec from the catalog, then writes DIR/paper.html with every figure (also as "
        "PNG and PDF) and every claim with its verdict.",
    )
    pp.add_argument("--out", default="paper", help="output directory (default ./paper)")
    pp.add_argument("--store", default="results", help="where new runs are written (./results)")
    add_catalog_option(pp)
    pp.add_argument(
        "--sweeps", default=str(default_sweeps), help="directory of paper-inner/outer.toml"
    )
    pp.add_argument(
        "--no-choices",
        dest="choices",
        action="store_false",
        help="leave out the matrix of verdicts under every inferred model choice "
        "(docs/paper.md#choices; it re-evaluates both cubes in memory, about a minute)",
    )
    pp.set_defaults(func=cmd_paper)


def cmd_paper(args: argparse.Namespace) -> int:
    """Write ``args.out/paper.html`` from the paper sweeps' runs, computing those not reusable."""
    import time

    from pipeline.analysis.claims import Runs
    from pipeline.figures.paper import write_paper
    from pipeline.provenance import __version__, git_revision
    from pipeline.sweep.paper_runs import MissingPaperSweepError, load_paper_specs, run_or_reuse

    started = time.perf_counter()
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: is a file, not a directory")
    if not out.parent.is_dir():
        raise UsageError(f"--out {out}: directory {out.parent} does not exist")
    sweeps = Path(args.sweeps)
    try:  # every spec is checked before anything runs
        specs = load_paper_specs(sweeps)
    except MissingPaperSweepError as err:
        raise UsageError(f"--sweeps {sweeps}: no {err.file} there") from None

    def announce(spec: SweepSpec) -> None:
        print(f"paper: running {spec.name} (not in the catalog with spec hash "
              f"{spec.spec_hash[:12]})")  # fmt: skip

    readers, notes = {}, {}
    for role, spec in specs.items():
        with ProgressPrinter(heartbeat_s=HEARTBEAT_S) as printer:
            done = run_or_reuse(
                spec,
                Path(args.store),
                catalog_dir=args.catalog,
                progress=printer,
                before_running=announce,
            )
        if done.computed_s is None:
            notes[spec.name] = f"reused from the catalog ({done.store})"
        else:
            notes[spec.name] = f"computed now in {done.computed_s:.0f} s ({done.store})"
        readers[role] = done.reader
    path = write_paper(
        Runs(inner=readers["inner"], outer=readers["outer"]),
        out,
        started=started,
        code_version=__version__,
        code_revision=git_revision(),
        run_notes=notes,
        choices=args.choices,
    )
    print(f"paper: {path} ({time.perf_counter() - started:.1f} s)")
    return 0
