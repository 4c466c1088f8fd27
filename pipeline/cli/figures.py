"""``cascade plot KIND``, ``cascade report RUN`` and ``cascade explore RUN``: the figures, the
report and the explorer live in :mod:`pipeline.figures`; this module only parses and prints."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pipeline.cli.catalog_option import add_catalog_option
from pipeline.cli.errors import UsageError
from pipeline.cli.progress import HEARTBEAT_S, Heartbeat

if TYPE_CHECKING:
    from pipeline.cli.subcommands import Subcommands
    from pipeline.store.reader import RunReader

_SELECTOR_OPTIONS = (
    ("St_L", "--St-L", "Stokes number St_L (kinds concentration: a comma-separated list)"),
    ("alpha", "--alpha", "turbulence alpha (concentration, settling: a comma-separated list)"),
    ("F_rho", "--F-rho", "gas density factor F_rho"),
    ("A_ratio", "--A-ratio", "solids-to-gas ratio A/A_o"),
    ("F_beta", "--F-beta", "headwind factor F_beta"),
    ("ell_km", "--ell-km", "spatial scales in km, comma-separated (concentration)"),
)


def _number_list(option: str, text: str) -> list[float]:
    """A comma-separated list of finite numbers (UsageError naming ``option``)."""
    values = []
    for item in text.split(","):
        try:
            value = float(item)
        except ValueError:
            raise UsageError(f"{option}: not a number: {item.strip()!r}") from None
        if value != value or value in (float("inf"), float("-inf")):
            raise UsageError(f"{option}: not a finite number: {item.strip()!r}")
        values.append(value)
    return values


def _figure_selectors(args: argparse.Namespace) -> dict[str, Any]:
    """The selectors of :func:`pipeline.figures.make_figure` from the options."""
    selectors: dict[str, Any] = {}
    for dest, option, _ in _SELECTOR_OPTIONS:
        text = getattr(args, dest)
        selectors[dest] = None if text is None else _number_list(option, text)
    selectors["threshold"] = args.threshold
    selectors["level"] = args.level
    selectors["panels"] = args.panels
    selectors["region"] = args.region
    selectors["frame"] = args.frame
    selectors["sizes"] = args.sizes
    selectors["alpha_labels"] = True if args.alpha_labels else None
    selectors["forming_panels"] = True if args.forming_panels else None
    selectors["max_radius_cm"] = args.max_radius_cm
    selectors["contours"] = args.contours
    selectors["ranges"] = True if args.ranges else None
    return selectors


def _open_run_for_figures(run: str | None, catalog_dir: str | None) -> RunReader | None:
    """The reader of ``run`` (None without one; UsageError if it cannot be opened)."""
    from pipeline.store.reader import RunReadError, open_reader

    if run is None:
        return None
    try:
        return open_reader(run, catalog_dir)
    except RunReadError as err:
        raise UsageError(str(err)) from None


def cmd_plot(args: argparse.Namespace) -> int:
    """Draw one figure kind into ``args.output``."""
    from pipeline.figures import SelectionError, make_figure, save_figure
    from pipeline.figures._common import output_format
    from pipeline.figures.kinds import kind_name
    from pipeline.figures.names import KINDS

    try:
        kind = kind_name(args.kind)
        output_format(args.output)
    except (SelectionError, ValueError) as err:
        raise UsageError(str(err)) from None
    out = Path(args.output)
    if not out.parent.is_dir():
        raise UsageError(f"-o {out}: directory {out.parent} does not exist")
    selectors = _figure_selectors(args)
    reader = _open_run_for_figures(args.run, args.catalog)
    try:
        drawn = make_figure(kind, reader, selectors)
    except SelectionError as err:
        raise UsageError(str(err)) from None
    save_figure(drawn.figure, out)
    print(f"wrote {out} ({kind}: HC20 {KINDS[kind][0]}, {KINDS[kind][1]})")
    if drawn.chosen:
        print(f"  defaults chosen: {drawn.describe()}")
    for note in drawn.notes:
        print(f"  {note}")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    """Write the run's HTML report."""
    from pipeline.figures.report import default_report_path, write_report

    out = Path(args.output) if args.output else None
    if out is not None:
        if out.suffix.lower() not in (".html", ".htm"):
            raise UsageError(f"-o {out}: the report is HTML; give a .html file name")
        if not out.parent.is_dir():
            raise UsageError(f"-o {out}: directory {out.parent} does not exist")
    reader = _open_run_for_figures(args.run, args.catalog)
    assert reader is not None
    target = out or default_report_path(reader)
    with Heartbeat(sys.stderr, HEARTBEAT_S, f"writing the report {target}"):
        path = write_report(reader, target)
    print(f"report: {path}")
    return 0


def cmd_explore(args: argparse.Namespace) -> int:
    """Write the run's interactive explorer page."""
    from pipeline.figures.explore import default_explorer_path, write_explorer

    out = Path(args.output) if args.output else None
    if out is not None:
        if out.suffix.lower() not in (".html", ".htm"):
            raise UsageError(f"-o {out}: the explorer is HTML; give a .html file name")
        if not out.parent.is_dir():
            raise UsageError(f"-o {out}: directory {out.parent} does not exist")
    reader = _open_run_for_figures(args.run, args.catalog)
    assert reader is not None
    target = out or default_explorer_path(reader)
    with Heartbeat(sys.stderr, HEARTBEAT_S, f"writing the explorer {target}"):
        path = write_explorer(reader, target)
    print(f"explorer: {path} ({path.stat().st_size / 1e6:.1f} MB)")
    return 0


def add_plot_and_report_parsers(sub: Subcommands) -> None:
    """Register ``plot`` and ``report``."""
    from pipeline.figures.names import KINDS

    kinds = ", ".join(f"{k} (HC20 {v[0]})" for k, v in KINDS.items())
    pl = sub.add_parser(
        "plot",
        help="draw one of HC20's figures 2-11 by kind name (docs/paper.md#figures)",
        description=f"Figure kinds in HC20's order: {kinds}. Omitted selectors get the defaults "
        "cascade report and cascade paper use too (printed).",
    )
    pl.add_argument("kind", help="figure kind by name: " + ", ".join(KINDS))
    pl.add_argument("run", nargs="?", help="run store path or catalog name")
    pl.add_argument("-o", "--output", required=True, help="output file (.png, .pdf or .svg)")
    for dest, option, text in _SELECTOR_OPTIONS:
        pl.add_argument(option, dest=dest, default=None, help=text)
    pl.add_argument("--threshold", default=None, help="threshold variant, e.g. nominal")
    pl.add_argument("--level", type=int, default=None, help="cascade level N (joint-pdf)")
    pl.add_argument(
        "--panels",
        default=None,
        help="peaks: panels by alpha (HC20 Figs. 3, 6), threshold (Fig. 4) or St_L (Figs. 5, 7, 8)",
    )
    pl.add_argument("--region", default=None, help="inner or outer (kinds needing no run)")
    pl.add_argument(
        "--frame",
        default=None,
        choices=("data", "paper"),
        help="peaks: axes that fit the run's data (default) or HC20's fixed frame "
        "(0.3-3000 km, 1e-6..1e6, as cascade paper draws)",
    )
    pl.add_argument(
        "--sizes",
        default=None,
        choices=("St_L", "radius"),
        help="peaks: symbol size by St_L where several share a panel (default) or by the "
        "particle radius, as HC20 Figs. 3-8 (cascade paper)",
    )
    pl.add_argument(
        "--alpha-labels",
        action="store_true",
        help="peaks: print each symbol's alpha above it (HC20 Figs. 4, 5, 7, 8; the default "
        "for --panels threshold)",
    )
    pl.add_argument(
        "--forming-panels",
        action="store_true",
        help="peaks: draw only the panels where something forms, naming the others below the "
        "figure (HC20 Figs. 5, 7, 8; cascade paper)",
    )
    pl.add_argument(
        "--max-radius-cm",
        type=float,
        default=None,
        help="peaks: leave out combinations whose particle radius exceeds this [cm], saying so "
        "below the figure (HC20 Figs. 6, 7: 5)",
    )
    pl.add_argument(
        "--contours",
        default=None,
        choices=("all", "forming"),
        help="diameter: contour the probability of every clump (grey, default) or the forming "
        "probability only (purple, as HC20 Fig. 9 and cascade paper)",
    )
    pl.add_argument(
        "--ranges",
        action="store_true",
        help="diameter: vertical bars of each curve's range over the run's F_rho, A/A_o, "
        "F_beta and thresholds (HC20 Fig. 9, cascade paper)",
    )
    add_catalog_option(pl)
    pl.set_defaults(func=cmd_plot)

    rp = sub.add_parser(
        "report", help="one self-contained HTML page for a run, with every figure kind"
    )
    rp.add_argument("run", help="run store path or catalog name")
    rp.add_argument(
        "-o", "--output", default=None, help="HTML file (default: beside the store; in the "
        "current directory for a run in a bucket)"
    )  # fmt: skip
    add_catalog_option(rp)
    rp.set_defaults(func=cmd_report)


def add_explore_parser(sub: Subcommands) -> None:
    """Register ``explore``."""
    ex = sub.add_parser(
        "explore",
        help="one self-contained interactive HTML page for a run (docs/explore.md)",
        description="Every combination's IMF peak, filtered live; hover for its "
        "parameters, click for its IMF and thresholds. Opens from disk, offline.",
    )
    ex.add_argument("run", help="run store path or catalog name")
    ex.add_argument(
        "-o", "--output", default=None, help="HTML file (default: <name>-explore.html beside "
        "the store; in the current directory for a run in a bucket)"
    )  # fmt: skip
    add_catalog_option(ex)
    ex.set_defaults(func=cmd_explore)
