"""``cascade report``: one self-contained HTML page per run.

The page holds the run's provenance and spec, a table per ``(St_L, threshold)`` of what forms,
the smallest forming ``St_L`` per threshold variant, the mass-budget mask, the samples per level
of a Monte-Carlo run, and every figure kind of :mod:`pipeline.figures` at the defaults
``cascade plot KIND RUN`` would choose. Figures are embedded as PNG ``data:`` URIs and the style
sheet is inline: the file opens from disk, offline, and refers to nothing outside itself.

Only the planes the figures draw are read (one plane for the joint PDF, the C-marginals of one
``St_L`` for the diameter figure), never the whole cube.
"""

from __future__ import annotations

import base64
import html
import logging
import os
import time
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path

from pipeline.analysis import summaries
from pipeline.figures._common import fmt, png_bytes, report_dpi, write_atomically
from pipeline.figures.explore import explorer_link_html
from pipeline.figures.kinds import KINDS, Drawn, SelectionError, make_figure
from pipeline.figures.names import RADIAL_KINDS
from pipeline.store.location import is_remote
from pipeline.store.reader import RunReader
from pipeline.store.vocabulary import LEVEL_DIM, ST_L_DIM, THRESHOLD_DIM

log = logging.getLogger(__name__)

STYLE = """
body { font-family: system-ui, -apple-system, "DejaVu Sans", sans-serif; margin: 2em auto;
       max-width: 1150px; color: #222; background: #fff; line-height: 1.4; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; }
h2 { font-size: 1.25em; border-bottom: 1px solid #ccc; margin-top: 1.6em; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th { background: #f0f0f0; }
td.l, th.l { text-align: left; }
pre { background: #f6f6f6; padding: 0.8em; overflow-x: auto; font-size: 0.85em; }
figure { margin: 1em 0 2em; }
figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.85em; color: #444; }
code { background: #f3f3f3; padding: 0 0.2em; }
.status-complete { color: #176117; font-weight: bold; }
.muted { color: #666; }
"""


def default_report_path(reader: RunReader) -> Path:
    """``DIR/<name>.html`` beside the run's ``DIR/<name>.zarr`` store; ``<name>.html`` in the
    current directory for a store in a bucket (a page is read from local disk, and a reading
    command writes nothing into the run's prefix: docs/user-guide.md#object-storage)."""
    if is_remote(reader.store):
        return Path(reader.store.with_suffix(".html").name)
    return reader.store.with_suffix(".html")


def _e(text: object) -> str:
    return html.escape(str(text), quote=True)


def _range(pair: tuple[float, float] | None, digits: int = 3) -> str:
    if pair is None:
        return "–"
    lo, hi = pair
    return f"{lo:.{digits}g}" if lo == hi else f"{lo:.{digits}g} – {hi:.{digits}g}"


def _table(header: list[str], rows: Sequence[Sequence[object]], left: int = 0) -> str:
    """An HTML table; the first ``left`` columns are left-aligned."""

    def cell(tag: str, i: int, v: object) -> str:
        cls = ' class="l"' if i < left else ""
        return f"<{tag}{cls}>{_e(v)}</{tag}>"

    head = "".join(cell("th", i, h) for i, h in enumerate(header))
    body = "".join(
        "<tr>" + "".join(cell("td", i, v) for i, v in enumerate(r)) + "</tr>" for r in rows
    )
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _provenance(reader: RunReader) -> str:
    p = reader.provenance()
    rows = [
        ["run", p["name"]],
        ["store", p["store"]],
        ["method", p["method"]],
        ["status", p["status"]],
        ["spec hash", p["spec_hash"]],
        ["package version", p["package_version"]],
        ["git revision", p["git_revision"]],
        ["created", p["created"]],
        ["finished", p["finished"]],
    ]
    if p.get("seed") not in (None, -1):
        rows.append(["seed", p["seed"]])
    libs = ", ".join(f"{k} {v}" for k, v in sorted(p["library_versions"].items()))
    rows.append(["libraries", libs])
    body = "".join(
        f'<tr><th class="l">{_e(k)}</th><td class="l">{_e(v)}</td></tr>' for k, v in rows
    )
    return f"<table><tbody>{body}</tbody></table>"


OVER_MASS_LIMIT_NOTE = (
    '<p class="muted">"Peak above mass-loading limit" counts forming combinations whose every '
    "forming level has clumps with more than <code>phi_limit</code> times as much solid as gas "
    "(<code>over_mass_limit</code>): the peak was taken there anyway, beyond where the cascade "
    "is trusted (the particles would act back on the turbulence). They form planetesimals "
    "readily; their sizes and rates are extrapolations. Leave them out of quantitative "
    "statements, or select <code>peak_state == 3</code> (docs/variables.md#over-mass-limit).</p>"
)
"""What a reader should make of ``over_mass_limit`` (docs/variables.md#over-mass-limit)."""


def _forming_table(reader: RunReader) -> str:
    """Per ``(St_L, threshold)``: what forms (docs/thresholds.md#forming), with the ranges of
    the forming combinations only, and the two facts short of forming beside it."""
    lo, hi = reader.model_parameters.rate_band
    rows = []
    for r in summaries.summary_by_St_L_threshold(reader):
        rows.append(
            [
                fmt(r[ST_L_DIM]),
                r[THRESHOLD_DIM],
                r["evaluated"],
                r["admissible_peaks"],
                r["forming"],
                r["over_mass_limit"],
                _range(r["D_peak_km"]),
                _range(r["Mdot_ratio"]),
            ]
        )
    header = [
        ST_L_DIM,
        THRESHOLD_DIM,
        "evaluated",
        "with an admissible peak",
        f"forming (Mdot ratio in {fmt(lo)}..{fmt(hi)})",
        "peak above mass-loading limit",
        "D_peak of the forming [km]",
        "Mdot_pa / Mdot_goal of the forming",
    ]
    return _table(header, rows, left=2)


def _error_bars(reader: RunReader) -> str:
    """Per ``(St_L, threshold)``: how well the forming peaks are sampled, and their relative
    standard errors (docs/error-bars.md#jackknife; absent for exact runs)."""
    import numpy as np

    ds = reader.results()
    if "D_peak_km_stderr" not in ds:
        return (
            '<p class="muted">No Monte-Carlo error estimate in this run (exact solver, or '
            "<code>cascade.error_groups = 1</code>).</p>"
        )
    G = int(ds["D_peak_km_stderr"].attrs.get("error_groups", 0))
    forming = reader.peaks()["forming"]  # docs/thresholds.md#forming, as every other table
    rows = []
    for st in ds[ST_L_DIM].values:
        for t in ds[THRESHOLD_DIM].values:
            sel = ds.sel(St_L=st, threshold=t)
            f = forming.sel(St_L=st, threshold=t).transpose(*sel["D_peak_km"].dims)
            forms = np.asarray(f.values, dtype=bool)
            n_in = np.asarray(sel["n_region_samples"].values)[forms]
            rel = []
            for name in ("D_peak_km", "Mdot_ratio"):
                v = np.asarray(sel[name].values, dtype=np.float64)[forms]
                se = np.asarray(sel[f"{name}_stderr"].values, dtype=np.float64)[forms]
                with np.errstate(divide="ignore", invalid="ignore"):
                    r = se / np.abs(v)
                r = r[np.isfinite(r)]
                rel.append(f"{100 * np.median(r):.2g}%" if r.size else "–")
            rows.append([fmt(float(st)), str(t), int(forms.sum()), int((n_in >= 10).sum()), *rel])
    header = [
        ST_L_DIM,
        THRESHOLD_DIM,
        "forming",
        "peaks with >= 10 samples in the region",
        "median SE / D_peak",
        "median SE / Mdot ratio",
    ]
    return (
        f"<p>Jackknife over {G} groups of shards; <code>n_region_samples</code> counts the "
        "samples inside the forming region at the peak level. Compare against the exact "
        "solver with <code>cascade compare</code>.</p>" + _table(header, rows, left=2)
    )


def _smallest_forming(reader: RunReader) -> str:
    rows = [
        [t, "none forms" if st is None else fmt(st)]
        for t, st in summaries.smallest_forming_St_L(reader).items()
    ]
    return _table(["threshold variant", "smallest forming St_L"], rows, left=1)


def _budget(reader: RunReader) -> str:
    b = summaries.budget_summary(reader)
    lo, hi = b["budget_earth_masses"]
    text = (
        f"<p>Region <b>{_e(b['region'])}</b>: the annulus solids mass must lie in "
        f"{fmt(lo)}–{fmt(hi)} Earth masses (HC20 §2.3.2). Of the {b['combinations']} nebula "
        f"combinations (alpha × F_rho × A/A_o × F_beta, the same for every St_L and threshold "
        f"variant) <b>{b['evaluated']}</b> were evaluated; {b['outside_budget']} lie outside the "
        f"budget and {b['excluded_by_restrict']} more are excluded by the spec's "
        "<code>restrict</code> rules. Masked combinations hold NaN and appear in no figure.</p>"
    )
    if b["outside_budget_pairs"]:
        rows = [
            [fmt(r["F_rho"]), fmt(r["A_ratio"]), f"{r['solids_earth_masses']:.4g}"]
            for r in b["outside_budget_pairs"]
        ]
        text += _table(["F_rho", "A/A_o", "solids mass [M_earth]"], rows)
    return text


def _samples(reader: RunReader) -> str:
    n = reader.samples_per_level()
    if n is None:
        return (
            '<p class="muted">Exact solver: the infinite-sample limit of the cascade; no samples.'
            "</p>"
        )
    st = [float(v) for v in n[ST_L_DIM].values]
    levels = [int(N) for N in n[LEVEL_DIM].values]
    counts = [[int(n.sel(St_L=s, N=N)) for s in st] for N in levels]
    rows: list[list[object]] = []
    for first, last, factor in level_runs(counts):
        lo, hi = levels[first], levels[last]
        if first == last:
            rows.append([lo, *[f"{c:,}" for c in counts[first]]])
        elif factor == 1:
            rows.append([f"{lo}–{hi}", *[f"{c:,} each" for c in counts[first]]])
        else:
            rows.append([
                f"{lo}–{hi}",
                *[f"{a:,} → {b:,} (×{factor} per level)"
                  for a, b in zip(counts[first], counts[last], strict=True)],
            ])  # fmt: skip
    total = [f"{int(n.sel(St_L=s).sum()):,}" for s in st]
    rows.append(["all", *total])
    return _table([LEVEL_DIM, *[f"St_L = {fmt(s)}" for s in st]], rows)


def level_runs(counts: Sequence[Sequence[int]]) -> list[tuple[int, int, int]]:
    """``(first, last, factor)`` index ranges of consecutive levels whose samples (``counts[k]``,
    one per St_L) grow by the same integer ``factor`` from level to level for every St_L (1:
    unchanged), so the samples table is a few rows, not one per level (issue 38)."""
    out: list[tuple[int, int, int]] = []
    k = 0
    while k < len(counts):
        last, factor = k, 0
        if k + 1 < len(counts) and all(a > 0 for a in counts[k]):
            ratios = {b / a for a, b in zip(counts[k], counts[k + 1], strict=True)}
            (r,) = ratios if len(ratios) == 1 else (0.0,)
            if r >= 1 and r == int(r):
                factor = int(r)
                while last + 1 < len(counts) and all(
                    b == a * factor for a, b in zip(counts[last], counts[last + 1], strict=True)
                ):
                    last += 1
        out.append((k, last, factor or 1))
        k = last + 1
    return out


def _figure(kind: str, draw: Callable[[], Drawn]) -> str:
    hc20, what = KINDS[kind]
    t0 = time.perf_counter()
    try:
        drawn = draw()
    except SelectionError as err:
        return (
            f"<figure><figcaption><b>{_e(kind)}</b> (HC20 {_e(hc20)}): not drawn — {_e(err)}"
            "</figcaption></figure>"
        )
    data = base64.b64encode(png_bytes(drawn.figure, dpi=report_dpi(drawn.figure))).decode("ascii")
    log.info("report figure %s drawn in %.2f s", kind, time.perf_counter() - t0)
    caption = f"<b>{_e(kind)}</b> (HC20 {_e(hc20)}): {_e(what)}."
    if drawn.chosen:
        caption += f" Selection: <code>{_e(drawn.describe())}</code>."
    for note in drawn.notes:
        caption += f" {_e(note[0].upper() + note[1:])}."
    caption += (
        f" Redraw with <code>cascade plot {_e(kind)} RUN {_e(drawn.describe())} -o F.png</code>"
    )
    return (
        f'<figure id="fig-{_e(kind)}"><img alt="{_e(kind)} figure" '
        f'src="data:image/png;base64,{data}"><figcaption>{caption}</figcaption></figure>'
    )


def render_report(reader: RunReader) -> str:
    """The report of a complete run as one HTML document (a string)."""
    reader.require_complete()
    name = reader.name
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>cascade run {_e(name)}</title><style>{STYLE}</style></head><body>",
        f"<h1>Cascade run <code>{_e(name)}</code></h1>",
        f'<p>Status <span class="status-{_e(reader.status)}">{_e(reader.status)}</span>; '
        f"method {_e(reader.method)}; region {_e(reader.region.name)} "
        f"({fmt(reader.region.a_au)} AU); {len(reader.St_L)} St_L, levels "
        f"{min(reader.levels)}–{max(reader.levels)}, {reader.grid.bins}² bins. "
        "Hartlep &amp; Cuzzi 2020 (ApJ 892:120) cascade model.</p>",
        explorer_link_html(reader),  # "" unless `cascade explore` wrote one beside the store
        "<h2>Provenance</h2>",
        _provenance(reader),
        "<h2>Spec</h2>",
        f"<pre>{_e(reader.spec_text)}</pre>",
        "<h2>What forms planetesimals, per St_L and threshold variant</h2>",
        _forming_table(reader),
        OVER_MASS_LIMIT_NOTE,
        "<h2>Monte-Carlo error bars</h2>",
        _error_bars(reader),
        "<h2>Smallest forming St_L per threshold variant</h2>",
        _smallest_forming(reader),
        "<h2>Mass budget</h2>",
        _budget(reader),
        "<h2>Samples per level</h2>",
        _samples(reader),
        "<h2>Figures</h2>",
        '<p class="muted">Each at the defaults <code>cascade plot</code> chooses for this run.</p>',
    ]
    # the radial kind only for a run with a radial group (docs/regions.md#radial)
    radial_run = (reader.store / "radial").is_dir()
    for kind in KINDS:
        if kind in RADIAL_KINDS and not radial_run:
            continue
        parts.append(_figure(kind, partial(make_figure, kind, reader, {})))
    parts.append(
        f'<p class="muted">Written by cascade-pipeline {_e(reader.provenance()["package_version"])}'
        f" on {_e(time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime()))}.</p>"
    )
    parts.append("</body></html>")
    return "\n".join(parts)


def write_report(reader: RunReader, path: str | os.PathLike[str]) -> Path:
    """Render the report and write it to ``path`` atomically; returns the path."""
    return write_atomically(path, render_report(reader).encode("utf-8"))


__all__ = ["default_report_path", "render_report", "write_report"]
