"""HC20 Figs. 5-8 as the paper composes them (docs/paper.md#figures): only the St_L panels where
something forms, the others named below the figure; Figs. 6-7 without the particles larger than
5 cm, said below the figure too."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from pipeline.figures.peaks import GID_FLAGGED, GID_POINTS, left_out_note, peak_scatter_figure

BAND = (1e-2, 1e2)
ST_L = [0.16, 0.04, 0.01, 0.0001]
ALPHA = [1e-4, 1e-3]


def _peaks() -> xr.Dataset:
    """Four St_L, two alpha: St_L = 0.16 peaks but far above the band (drawn, not forming),
    0.04 and 0.01 form, 0.0001 has no peak. Radii 20, 5.5, 1 and 0.2 cm."""
    shape = (len(ST_L), len(ALPHA), 1, 1, 1)
    coords = {"St_L": ST_L, "alpha": ALPHA, "F_rho": [1.0], "A_ratio": [1.0], "F_beta": [1.0]}
    dims = tuple(coords)
    rate = np.broadcast_to(np.array([1e4, 1.0, 3.0, np.nan])[:, None, None, None, None], shape)
    D = np.broadcast_to(np.array([300.0, 50.0, 20.0, np.nan])[:, None, None, None, None], shape)
    r = np.broadcast_to(np.array([20.0, 5.5, 1.0, 0.2])[:, None, None, None, None], shape)
    return xr.Dataset(
        {
            "forms": (dims, np.isfinite(rate)),
            "D_peak_km": (dims, D.copy()),
            "Mdot_ratio": (dims, rate.copy()),
            "over_mass_limit": (dims, np.zeros(shape, dtype=bool)),
            "r_p_cm": (dims, r.copy()),
        },
        coords=coords,
    )


def _titles(fig) -> list[str]:
    return [ax.get_title().split("\n")[0] for ax in fig.axes if ax.get_visible()]


def _drawn(fig) -> int:
    return sum(
        len(line.get_xdata())
        for ax in fig.axes
        for line in ax.get_lines()
        if line.get_gid() in (GID_POINTS, GID_FLAGGED)
    )


def test_only_the_st_l_panels_where_something_forms_are_drawn_the_others_named():
    every = peak_scatter_figure(_peaks(), panels="St_L", band=BAND, frame="paper")
    assert _titles(every) == [f"St_L = {s:g}" for s in ST_L]
    assert left_out_note(every) == ""
    fig = peak_scatter_figure(_peaks(), panels="St_L", band=BAND, frame="paper",
                              forming_panels=True)  # fmt: skip
    assert _titles(fig) == ["St_L = 0.04", "St_L = 0.01"]
    note = left_out_note(fig)
    assert "nothing forms" in note and "St_L = 0.16, 0.0001" in note, note
    # a panel whose peaks all lie outside the band is left out although it has symbols
    assert _drawn(fig) == 4 < _drawn(every)


def test_nothing_forming_anywhere_keeps_every_panel():
    peaks = _peaks()
    peaks["Mdot_ratio"] = peaks["Mdot_ratio"] * 1e6  # every rate far above the band
    fig = peak_scatter_figure(peaks, panels="St_L", band=BAND, forming_panels=True)
    assert len(_titles(fig)) == len(ST_L)
    assert left_out_note(fig) == ""


def test_particles_larger_than_the_limit_are_left_out_and_counted():
    peaks = _peaks()
    fig = peak_scatter_figure(peaks, panels="alpha", band=BAND, frame="paper", max_radius_cm=5.0)
    # St_L = 0.16 (20 cm) and 0.04 (5.5 cm) have peaks at both alpha: four left out; the
    # 1 cm peaks (St_L = 0.01) remain, 0.2 cm has none
    assert _drawn(fig) == 2
    assert "larger than r_p = 5 cm (4 IMF peaks)" in left_out_note(fig)
    # the limit is inclusive of its value: 5.5 cm stays at a limit of 5.5
    kept = peak_scatter_figure(peaks, panels="alpha", band=BAND, max_radius_cm=5.5)
    assert _drawn(kept) == 4 and "(2 IMF peaks)" in left_out_note(kept)
    # with the St_L panels, the 5.5 cm panel now forms nothing and is left out as well
    both = peak_scatter_figure(peaks, panels="St_L", band=BAND, max_radius_cm=5.0,
                               forming_panels=True)  # fmt: skip
    assert _titles(both) == ["St_L = 0.01"]
    assert "St_L = 0.16, 0.04, 0.0001" in left_out_note(both)


def test_a_bad_radius_limit_is_one_clear_error(figure_runs):
    from pipeline.figures import make_figure
    from pipeline.figures.kinds import SelectionError
    from pipeline.store.reader import open_reader

    reader = open_reader(figure_runs["exact"])
    with pytest.raises(SelectionError, match="--max-radius-cm"):
        make_figure("peaks", reader, {"max_radius_cm": -1.0})


@pytest.mark.parametrize("key", ["fig-05a", "fig-05b", "fig-07a", "fig-07b"])
def test_paper_st_l_figures_draw_exactly_the_forming_panels(figure_runs, key):
    """The paper's Figs. 5 and 7 on a stored run (it has no F_rho = 0.3 for Fig. 8): the panels
    drawn are the St_L values at which the run's own forming fact is true somewhere, Fig. 7
    without the particles above 5 cm."""
    from pipeline.figures.paper import MAX_RADIUS_CM, paper_figures
    from pipeline.store.reader import open_reader

    reader = open_reader(figure_runs["exact"])
    (pf,) = [p for p in paper_figures() if p.key == key]
    threshold = "relaxed" if key.endswith("b") else "nominal"
    if threshold not in reader.axes["threshold"]:
        pytest.skip(f"the figure run has no {threshold} variant")
    peaks = reader.peaks(threshold=threshold)
    fig = pf.draw(reader)
    forming = peaks["forming"]
    if key.startswith("fig-07"):
        forming = forming & ~(peaks["r_p_cm"] > MAX_RADIUS_CM)
    per_St = forming.any([d for d in forming.dims if d != "St_L"])
    want = [float(s) for s, f in zip(peaks["St_L"].values, per_St.values, strict=True) if f]
    if not want or len(want) == peaks.sizes["St_L"]:
        want = [float(s) for s in peaks["St_L"].values]  # nothing to leave out
    got = [float(t.partition(" = ")[2]) for t in _titles(fig)]
    assert got == pytest.approx(want)
    assert ("nothing forms" in left_out_note(fig)) == (len(want) < peaks.sizes["St_L"])


def test_cascade_plot_takes_the_options(figure_runs, tmp_path, capsys):
    """``cascade plot peaks --forming-panels --max-radius-cm`` (in-process): written, and a bad
    radius is one line naming the option, nothing written."""
    from pipeline.cli import main

    out = tmp_path / "p.png"
    argv = ["plot", "peaks", str(figure_runs["exact"]), "--panels", "St_L", "--forming-panels"]
    assert main([*argv, "--max-radius-cm", "5", "-o", str(out)]) == 0
    assert out.stat().st_size > 1000
    capsys.readouterr()
    bad = tmp_path / "bad.png"
    assert main([*argv, "--max-radius-cm", "0", "-o", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--max-radius-cm" in err[0], err
    assert not bad.exists()


def test_the_paper_page_says_what_each_figure_left_out(figure_runs, tmp_path, monkeypatch):
    """The caption of a figure that left panels or particles out says so, in the note's words;
    a figure that left nothing out has no such line."""
    import html
    from dataclasses import replace

    from pipeline.analysis.claims import Runs
    from pipeline.figures import paper
    from pipeline.store.reader import open_reader

    figures = {pf.key: pf for pf in paper.paper_figures()}
    # Fig. 7 (nominal) drawn from the exact figure run (an inner run; the draw does not care)
    subset = [replace(figures["fig-07a"], run="inner"), figures["fig-03"]]
    monkeypatch.setattr(paper, "paper_figures", lambda: subset)
    reader = open_reader(figure_runs["exact"])
    note = left_out_note(subset[0].draw(reader))
    assert "larger than r_p = 5 cm" in note
    text = paper.write_paper(Runs(inner=reader), tmp_path, choices=False).read_text()
    fig7, fig3 = (text.split(f'<figure id="{k}">', 1)[1].split("</figure>", 1)[0]
                  for k in ("fig-07a", "fig-03"))  # fmt: skip
    assert f"<b>Left out:</b> {html.escape(note, quote=True)}." in fig7
    assert "Left out" not in fig3
