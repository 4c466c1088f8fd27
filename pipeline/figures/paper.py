"""The paper page of ``cascade paper``: HC20's Figs. 2-11 as the paper composes them, every claim
of docs/paper.md#claims with a verdict, and the provenance of every number.

:func:`paper_figures` lists the figures (each a caption in our words, what to compare, and a
function drawing it from the runs); :func:`write_paper` draws them, writes each as PNG and PDF,
checks the claims (:mod:`pipeline.analysis.claims`) and writes one self-contained HTML page.
Running or reusing the sweeps is the command's job (``pipeline.cli``), not this module's.
"""

from __future__ import annotations

import base64
import html
import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from matplotlib.figure import Figure

from pipeline.analysis.choices import CHOICE_KEYS, ChoicesMatrix, choices_matrix
from pipeline.analysis.claims import DIFFERS, ClaimResult, Runs, check_claims
from pipeline.analysis.statement_claims import fig2_combination
from pipeline.analysis.verdict_rules import RESOLVED_SAMPLES
from pipeline.figures._common import png_bytes, report_dpi, save_figure, write_atomically
from pipeline.figures.imf import imf_figure
from pipeline.figures.kinds import DEFAULT_ALPHAS, DEFAULT_SETTLING_F_RHO, make_figure
from pipeline.figures.peaks import left_out_note
from pipeline.figures.report import STYLE
from pipeline.store.reader import RunReader

log = logging.getLogger(__name__)

PAGE_STYLE = (
    STYLE
    + """
td.reproduced { color: #176117; font-weight: bold; }
td.differs { color: #a33c00; font-weight: bold; }
td.not-comparable { color: #666; font-weight: bold; }
td.l { max-width: 28em; }
table.choices td, table.choices th { text-align: center; padding: 2px 4px; }
table.choices th.own { background: #e8f0e8; }
b.unresolved { color: #a33c00; }
span.beside { color: #444; }
"""
)


@dataclass(frozen=True)
class PaperFigure:
    """One HC20 figure as the paper composes it."""

    key: str  # file stem, e.g. "fig-05a"
    hc20: str  # "Fig. 5 (a-e)"
    caption: str  # HC20's caption, in our words
    compare: str  # what to look at against the paper
    run: str | None  # "inner", "outer" or None (no run needed)
    draw: Callable[[RunReader | None], Figure]


#: HC20 Figs. 6 and 7 omit particles larger than this radius [cm] (claim C11).
MAX_RADIUS_CM = 5.0


def _kind(kind: str, **selectors: object) -> Callable[[RunReader | None], Figure]:
    return lambda reader: make_figure(kind, reader, selectors).figure


def _paper_peaks(**selectors: object) -> Callable[[RunReader | None], Figure]:
    """A peaks figure as HC20 composes Figs. 3-8: its fixed frame, symbols sized by particle
    radius."""
    return _kind("peaks", frame="paper", sizes="radius", **selectors)


def _paper_st_l_panels(**selectors: object) -> Callable[[RunReader | None], Figure]:
    """HC20 Figs. 5, 7, 8: one panel per St_L, only those where something forms (the others
    named below the figure and in the caption), each symbol's alpha printed above it."""
    return _paper_peaks(alpha_labels=True, forming_panels=True, panels="St_L", **selectors)


def _fig2(kind: str) -> Callable[[RunReader | None], Figure]:
    """HC20 Fig. 2 (a: ``joint-pdf`` at the peak level, b: ``imf`` as HC20 draws it, the peak a
    circle and the levels above the limit red) for the combination closest to HC20's case
    (claim C20, :func:`pipeline.analysis.statement_claims.fig2_combination`); the figures'
    default combination when nothing forms at ``St_L = 0.04``."""

    def draw(reader: RunReader | None) -> Figure:
        assert reader is not None
        found = fig2_combination(reader)
        if found is None:
            return make_figure(kind, reader, {}).figure
        selectors, _n = found
        combination = reader.combination(**selectors)
        N_peak = int(reader.peaks(**selectors)["N_peak"])
        if kind == "joint-pdf":
            return make_figure(kind, reader, {**selectors, "level": N_peak}).figure
        curve = reader.imf_curve(**selectors)
        return imf_figure(curve, title=f"IMF, {combination.label()} (HC20 Fig. 2)", hc20=True)

    return draw


def paper_figures() -> list[PaperFigure]:
    """HC20's Figs. 2-11 in the paper's order (Fig. 1, a cartoon, has no data)."""
    # The peaks figures in HC20's fixed frame (frame="paper"): compared with the paper's and with
    # each other, not fitted to each run as `cascade plot` and the report do.
    return [
        PaperFigure(
            "fig-02a", "Fig. 2a",
            "The joint distribution of mass loading and enstrophy at the IMF peak level of the "
            "inner-nebula combination closest to HC20's Fig. 2 (St_L = 0.04, peak at N = 18, "
            "29.5 km; claim C20 names it), with the rotation (Phi_1), ram-pressure (Phi_2) and "
            "shear (S_min) thresholds; clumps in the shaded corner become planetesimals.",
            "Contours centred on Phi = <Phi>, S ~ 1; the forming corner a small tail of them.",
            "inner", _fig2("joint-pdf"),
        ),
        PaperFigure(
            "fig-02b", "Fig. 2b",
            "The IMF of the same combination: the probability that a clump of each level forms "
            "a planetesimal, against that planetesimal's diameter; as in HC20 the peak is "
            "circled and the levels above the mass-loading limit are red.",
            "A single-humped curve with its peak at N = 18, about 30 km (C20).",
            "inner", _fig2("imf"),
        ),
        PaperFigure(
            "fig-03", "Fig. 3",
            "Inner nebula, nominal thresholds: each combination's IMF peak diameter and its "
            "production rate relative to the goal, one panel per alpha.",
            "Smaller F_beta moves symbols up and left; larger alpha slightly right and down "
            "(C4, C5).",
            "inner", _paper_peaks(panels="alpha", threshold="nominal"),
        ),
        PaperFigure(
            "fig-04", "Fig. 4",
            "Inner nebula, all alpha together, one panel per threshold variant, for one "
            "(F_rho, A/A_o) pair; each symbol labelled with its alpha.",
            "Relaxing the thresholds adds small, fast-forming symbols at the small-St_L end.",
            "inner", _paper_peaks(panels="threshold"),
        ),
        PaperFigure(
            "fig-05a", "Fig. 5 (a-e)",
            "Inner nebula, nominal thresholds, one panel per St_L where something forms (as "
            "HC20: the others are named below the figure).",
            "Which St_L panels still hold symbols in the plausible band (C1: from 0.01 up).",
            "inner", _paper_st_l_panels(threshold="nominal"),
        ),
        PaperFigure(
            "fig-05b", "Fig. 5 (f, g)",
            "Inner nebula, relaxed thresholds, one panel per St_L where something forms.",
            "The smallest St_L that forms moves down one step (C2: 0.005), with small bodies.",
            "inner", _paper_st_l_panels(threshold="relaxed"),
        ),
        PaperFigure(
            "fig-06", "Fig. 6",
            "Outer nebula, nominal thresholds, one panel per alpha; as in HC20, particles "
            "larger than 5 cm are left out (C11).",
            "More symbols above 100 km than in Fig. 3 (C8).",
            "outer", _paper_peaks(panels="alpha", threshold="nominal", max_radius_cm=MAX_RADIUS_CM),
        ),
        PaperFigure(
            "fig-07a", "Fig. 7 (nominal)",
            "Outer nebula, nominal thresholds, one panel per St_L where something forms; "
            "particles larger than 5 cm left out, as in HC20.",
            "Formation at plausible rates down to St_L = 0.005 (C7).",
            "outer", _paper_st_l_panels(threshold="nominal", max_radius_cm=MAX_RADIUS_CM),
        ),
        PaperFigure(
            "fig-07b", "Fig. 7 (relaxed)",
            "Outer nebula, relaxed thresholds, one panel per St_L where something forms; "
            "particles larger than 5 cm left out, as in HC20.",
            "The same smallest St_L as nominal (C7).",
            "outer", _paper_st_l_panels(threshold="relaxed", max_radius_cm=MAX_RADIUS_CM),
        ),
        PaperFigure(
            "fig-08", "Fig. 8",
            "Outer nebula with gas below the MMSN (F_rho = 0.3), relaxed thresholds, one panel "
            "per St_L where something forms.",
            "Formation only at large solids-to-gas ratios, from St_L = 0.01 (C10).",
            "outer",
            _paper_st_l_panels(threshold="relaxed", F_rho=[0.3]),
        ),
        PaperFigure(
            "fig-09", "Fig. 9",
            "Size limits: planetesimal diameter against clump size, with the ram-pressure "
            "minimum (blue), the mass-loading maximum (red) and the unclustered value (green) "
            "over the cascade's forming probability of each diameter (purple, as HC20: only "
            "the clumps inside the forming region); vertical bars give each line's range over "
            "the run's F_rho, A/A_o, F_beta and thresholds.",
            "Where blue and red cross is the smallest clump that can form a planetesimal; the "
            "probability falls away from the green line (C14, C15).",
            "inner", _kind("diameter", contours="forming", ranges=True),
        ),
        PaperFigure(
            "fig-10", "Fig. 10",
            "The fraction of particles in regions denser than C, one panel per St_L, for four "
            "scales and two alpha (3 AU).",
            "C of 10-30 reached by a per cent of the particles on 100-1000 km scales at cm "
            "sizes; small particles hardly concentrate (C16, C17).",
            None, _kind("concentration"),
        ),
        PaperFigure(
            "fig-11", "Fig. 11",
            "The settling factor H/h_d against particle radius for the four alpha, at 3 AU with "
            "ten times the MMSN gas.",
            "Settling by factors of a few for cm particles at alpha = 1e-4 (Table 3a, C18).",
            "inner", _kind("settling", alpha=list(DEFAULT_ALPHAS), F_rho=DEFAULT_SETTLING_F_RHO),
        ),
    ]  # fmt: skip


def _e(text: object) -> str:
    return html.escape(str(text), quote=True)


def _claims_table(results: list[ClaimResult]) -> str:
    head = (
        "<tr><th class='l'>claim</th><th class='l'>HC20</th><th class='l'>what HC20 says</th>"
        "<th class='l'>HC20's value</th><th class='l'>this project</th><th class='l'>verdict</th>"
        "<th class='l'>verdict rule</th><th class='l'>why it differs</th>"
        "<th class='l'>what HC20 could see</th></tr>"
    )
    rows = []
    for c in results:
        cls = c.verdict.replace(" ", "-")
        reason = _e(c.reason)
        if c.verdict == DIFFERS:
            reason += ' (<a href="#differences">see below</a>)'
        # facts reported beside the verdict, each its own line (not judged)
        value = _e(c.value) + "".join(f'<br><span class="beside">{_e(b)}</span>' for b in c.beside)
        seen = _e(c.detectability)
        if c.unresolved:
            seen = (
                '<b class="unresolved">rests on combinations HC20 could not have resolved</b>: '
                + seen
            )
        rows.append(
            f'<tr id="claim-{_e(c.id)}"><td class="l">{_e(c.id)}</td><td class="l">{_e(c.where)}'
            f'</td><td class="l">{_e(c.statement)}</td><td class="l">{_e(c.paper)}</td>'
            f'<td class="l">{value}</td><td class="{cls}">{_e(c.verdict)}</td>'
            f'<td class="l rule">{_e(c.rule)}</td><td class="l">{reason}</td>'
            f'<td class="l">{seen}</td></tr>'
        )
    return f"<table><thead>{head}</thead><tbody>{''.join(rows)}</tbody></table>"


#: How the matrix's column heads print each choice's value.
_CHOICE_LABELS = {
    "local": "local", "reference": "as printed", "levels": "levels", "peak": "peak",
    "inverse_omega": "1/Omega", "orbit": "2 pi/Omega", "F_beta": "with F_beta",
    "unscaled": "without F_beta",
}  # fmt: skip
_SHORT = {"reproduced": "R", "differs": "D", "not comparable": "–"}


def _choices_section(matrix: ChoicesMatrix | None, error: str) -> str:
    """The claims x choices matrix (docs/paper.md#choices)."""
    intro = (
        '<h2 id="choices">Which inferred choices decide the verdicts</h2><p class="muted">Both '
        "runs evaluated again in memory from their cubes (nothing solved or written) under every "
        "combination of the model choices HC20 leaves open (docs/paper.md#choices); each cell is "
        "the claim's verdict under its column's choices by the same rules (R reproduced, D "
        "differs, – not comparable). The concentration claims need no run and are left out.</p>"
    )
    if matrix is None:
        return intro + f"<p>Not computed: {_e(error)}</p>"
    heads = []
    for key in CHOICE_KEYS:
        cells = "".join(
            f'<th class="{"own" if k == matrix.own else ""}">{_e(_CHOICE_LABELS[c[key]])}</th>'
            for k, c in enumerate(matrix.choices)
        )
        heads.append(f"<tr><th class='l'>{_e(key)}</th>{cells}<th></th></tr>")
    rows = []
    for cid in matrix.claims:
        cells = "".join(
            f'<td class="{v.replace(" ", "-")}" title="{_e(v)}">{_SHORT[v]}</td>'
            for v in matrix.verdicts[cid]
        )
        decided = ", ".join(matrix.decided_by(cid)) or "none"
        rows.append(f"<tr><td class='l'>{_e(cid)}</td>{cells}<td class='l'>{_e(decided)}</td></tr>")
    totals = "".join(f"<td>{matrix.reproduced(k)}</td>" for k in range(len(matrix.choices)))
    rows.append(f"<tr><td class='l'>reproduced</td>{totals}<td></td></tr>")
    own = (
        f"The runs' own choices are column {matrix.own + 1} (highlighted), the verdicts above."
        if matrix.own >= 0
        else "The two runs were evaluated with different choices."
    )
    return (
        intro
        + "<table class='choices'><thead>"
        + "".join(heads)
        + "<tr><th class='l'>claim</th>"
        + "".join(f"<th>{k + 1}</th>" for k in range(len(matrix.choices)))
        + "<th class='l'>changes with</th></tr></thead><tbody>"
        + "".join(rows)
        + f"</tbody></table><p class='muted'>{own} \"changes with\": the choices whose value "
        f"alone, the others fixed, changes the verdict somewhere. Computed in "
        f"{matrix.seconds:.1f} s.</p>"
    )


def _table3_section() -> str:
    """Table 3 (b, c) entry by entry, the project's values beside HC20's (claim C28)."""
    from pipeline.analysis.concentration_claims import TABLE3_TOLERANCE, table3_entries

    head = "".join(
        f"<th class='l'>{h}</th>"
        for h in ("scale", "r_p", "F_p(>C)", "alpha", "HC20 TC", "project TC (ends)",
                  "HC20 total", "project total (ends)", "agrees")
    )  # fmt: skip
    rows = []
    for e in table3_entries():
        cells = (
            f"{e.scales_km[0]:g}-{e.scales_km[1]:g} km", f"{e.r_cm:g} cm",
            f"{100 * e.fraction:g} %", f"{e.alpha:g}", f"{e.paper:g}",
            f"{e.project[0]:.2g} / {e.project[1]:.2g}", f"{e.paper_total:g}",
            f"{e.project_total[0]:.2g} / {e.project_total[1]:.2g}",
        )  # fmt: skip
        verdict = ("reproduced", "yes") if e.agrees else ("differs", "no")
        rows.append(
            "<tr>"
            + "".join(f"<td class='l'>{_e(v)}</td>" for v in cells)
            + f'<td class="{verdict[0]}">{verdict[1]}</td></tr>'
        )
    return (
        '<h2 id="table3">HC20 Table 3 (b, c), entry by entry</h2><p class="muted">The TC factor '
        "C exceeded by each mass fraction F_p(>C) of the particles, at 3 AU with F_rho = 10 "
        "(exact one-point C marginal, 2000 bins), and the total enhancement (settling x the "
        "radial factor 10 x TC). HC20 does not say which scale inside each range it used: the "
        "project's values are given at both ends (the first at the smaller scale); an entry "
        f"agrees (claim C28) when HC20's TC lies within a factor {TABLE3_TOLERANCE:g} of the "
        "project's range over the two ends. HC20 prints the 11 cm alpha = 1e-4 totals red "
        "(suspect, over 100).</p>"
        f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table>"
    )


def _provenance(readers: dict[str, RunReader], code_version: str, code_revision: str) -> str:
    rows = []
    for role, r in readers.items():
        p = r.provenance()
        rows.append(
            [role, p["name"], p["spec_hash"][:16], p["package_version"], p["git_revision"][:12],
             p["finished"], str(p["store"])]
        )  # fmt: skip
    head = "".join(
        f"<th class='l'>{h}</th>"
        for h in ("role", "run", "spec hash", "written by", "git revision", "finished", "store")
    )
    body = "".join(
        "<tr>" + "".join(f"<td class='l'>{_e(v)}</td>" for v in r) + "</tr>" for r in rows
    )
    return (
        f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"
        f"<p>Figures and claims computed by cascade-pipeline {_e(code_version)} "
        f"(git {_e(code_revision[:12] or 'unknown')}). Claims C16-C19, C28 and C29 need no run: "
        "they are the exact one-point C marginal on 2000 bins (docs/model.md#concentration); "
        "C27 is the nebula's budgets.</p>"
    )


def write_paper(
    runs: Runs,
    out_dir: str | os.PathLike[str],
    *,
    started: float | None = None,
    code_version: str = "",
    code_revision: str = "",
    run_notes: dict[str, str] | None = None,
    choices: bool = True,
) -> Path:
    """Draw every figure (PNG and PDF into ``out_dir``), check every claim, write
    ``out_dir/paper.html``; returns its path. ``started`` (a ``time.perf_counter()`` value)
    dates the total time printed; ``run_notes`` says per run whether it was run or reused.
    ``choices``: add the claims x choices matrix (docs/paper.md#choices), whose pass over the
    cubes also gives claim C15 its share above the mass-loading limit."""
    t0 = time.perf_counter() if started is None else started
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    readers = {k: v for k, v in (("inner", runs.inner), ("outer", runs.outer)) if v is not None}
    sections = []
    for pf in paper_figures():
        reader = readers.get(pf.run) if pf.run else None
        if pf.run and reader is None:
            sections.append(
                f'<figure id="{pf.key}"><figcaption><b>HC20 {_e(pf.hc20)}</b>: not drawn, the '
                f"{_e(pf.run)} sweep is missing.</figcaption></figure>"
            )
            continue
        t = time.perf_counter()
        fig = pf.draw(reader)
        # One PNG rendering serves the file and the page (at the page's size, so its fonts read
        # at their nominal size); the PDF is the print version.
        png = png_bytes(fig, dpi=report_dpi(fig))
        write_atomically(out / f"{pf.key}.png", png)
        save_figure(fig, out / f"{pf.key}.pdf")
        data = base64.b64encode(png).decode("ascii")
        log.info("paper figure %s drawn in %.1f s", pf.key, time.perf_counter() - t)
        source = f" Run: <code>{_e(reader.name)}</code>." if reader is not None else ""
        left_out = left_out_note(fig)
        if left_out:  # (said below the figure too; here it can be searched and copied)
            source = f" <b>Left out:</b> {_e(left_out)}." + source
        sections.append(
            f'<figure id="{pf.key}"><img alt="HC20 {_e(pf.hc20)}" '
            f'src="data:image/png;base64,{data}"><figcaption><b>HC20 {_e(pf.hc20)}.</b> '
            f"{_e(pf.caption)} <b>Compare:</b> {_e(pf.compare)}{source} Files: "
            f"<code>{pf.key}.png</code>, <code>{pf.key}.pdf</code>.</figcaption></figure>"
        )
    matrix, matrix_error = None, "the page was written without it (--no-choices)"
    if choices and readers:
        try:
            matrix = choices_matrix(runs)
        except ValueError as err:  # a Monte-Carlo run or an incomplete cube
            matrix_error = str(err)
        if matrix is not None and matrix.above_limit:
            runs = replace(runs, above_limit=matrix.above_limit)
    t = time.perf_counter()
    results = check_claims(runs)
    log.info("claims checked in %.1f s", time.perf_counter() - t)
    counts = {v: sum(c.verdict == v for c in results) for v in {c.verdict for c in results}}
    differing = [c for c in results if c.verdict == DIFFERS]
    notes = "".join(f"<li><code>{_e(k)}</code>: {_e(v)}</li>" for k, v in (run_notes or {}).items())
    total = time.perf_counter() - t0
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>HC20 reproduced by cascade-pipeline</title><style>{PAGE_STYLE}</style></head>",
        "<body><h1>Hartlep &amp; Cuzzi (2020) reproduced</h1>",
        "<p>Every figure of HC20 from 2 to 11 as the paper composes it, and every claim of "
        "docs/paper.md#claims checked on the project's runs. Verdicts: "
        + ", ".join(f"{n} {_e(v)}" for v, n in sorted(counts.items()))
        + f". Total time {total:.1f} s.</p>",
        "<h2>Runs and provenance</h2>",
        f"<ul>{notes}</ul>" if notes else "",
        _provenance(readers, code_version, code_revision),
        "<h2>Claims</h2>",
        '<p class="muted">"Forms" means: inside the mass budget, an IMF peak the mass-loading '
        "rule admits, and Mdot_pa/Mdot_goal within 1e-2..1e2 (docs/paper.md#forming). The rule "
        "of each verdict is in its row, as docs/paper.md#rules states it; the last column gives, "
        "for a smallest-St_L claim, the expected number of HC20 Monte-Carlo samples (its Table 2 "
        f"cascades) in the forming region of the deciding combinations: below "
        f"{RESOLVED_SAMPLES:g} HC20 could not have resolved them.</p>",
        _claims_table(results),
        '<h2 id="differences">Where the project differs</h2>',
        "<ul>"
        + "".join(
            f"<li><b>{_e(c.id)}</b> ({_e(c.where)}): {_e(c.reason)} Project: {_e(c.value)}; "
            f"HC20: {_e(c.paper)}.</li>"
            for c in differing
        )
        + "</ul>"
        if differing
        else "<p>Nowhere.</p>",
        _choices_section(matrix, matrix_error),
        _table3_section(),
        "<h2>Figures</h2>",
        '<p class="muted">Peaks figures: D_peak horizontal, Mdot_pa/Mdot_goal vertical; colour '
        "F_rho, shape A/A_o, fill F_beta, size the particle radius (as HC20; the smallest and "
        "largest forming radius in the legend); faint with a cross: above the mass-loading "
        "limit; greyed legend entries: nothing of that value inside the frame "
        "(docs/paper.md#figures).</p>",
        *sections,
        f'<p class="muted">Written {_e(time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()))} '
        f"in {time.perf_counter() - t0:.1f} s.</p>",
        "</body></html>",
    ]
    return write_atomically(out / "paper.html", "\n".join(parts).encode("utf-8"))


__all__ = ["PaperFigure", "paper_figures", "write_paper"]
