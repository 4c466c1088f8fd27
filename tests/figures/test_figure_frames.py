"""Each figure of a run's report fits the run's data (issue 38, item 3), `cascade paper` keeps
HC20's fixed frame for the peaks figures, and an error bar that leaves the frame is drawn as
stopped at it.

Limits are read from the figure objects (``ax.get_xlim``) and compared with the reader's data,
not with pixels.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from matplotlib.axes import Axes

from pipeline.figures import report
from pipeline.figures.kinds import Drawn, SelectionError, make_figure, peaks_dataset
from pipeline.figures.paper import paper_figures
from pipeline.figures.peaks import (
    D_RANGE_KM,
    GID_CLIPPED,
    RATE_RANGE,
    clipped_bar_ends,
    peak_points,
    peak_scatter_figure,
)
from pipeline.store.reader import RunReader, open_reader

#: "Nothing far outside": on each side, at most a factor 3 of room beyond the outermost datum, or
#: 10% of the axis' decades where the axis spans many (a margin that keeps symbols off the frame).
FACTOR = 3.0
FRACTION = 0.1


def _fits(lim: tuple[float, float], data: np.ndarray, what: str) -> None:
    """``lim`` covers every value of ``data`` (positive, finite) and little else."""
    lo, hi = float(lim[0]), float(lim[1])
    d = np.asarray(data, dtype=np.float64)
    d = d[np.isfinite(d) & (d > 0)]
    assert d.size, what
    room = max(math.log10(FACTOR), FRACTION * math.log10(hi / lo))
    assert lo <= d.min() and d.max() <= hi, (what, lim, d.min(), d.max())
    assert math.log10(d.min() / lo) <= room + 1e-12, (what, lim, d.min())
    assert math.log10(hi / d.max()) <= room + 1e-12, (what, lim, d.max())


def _visible(drawn: Drawn) -> list[Axes]:
    return [ax for ax in drawn.figure.axes if ax.get_visible()]


def _labelled_ticks(ax: Axes, which: str) -> list[str]:
    """The non-empty major tick labels inside the axis' view (after a draw)."""
    ax.figure.canvas.draw()
    axis = ax.xaxis if which == "x" else ax.yaxis
    lo, hi = sorted(ax.get_xlim() if which == "x" else ax.get_ylim())
    return [
        t.get_text()
        for t, v in zip(axis.get_ticklabels(), axis.get_ticklocs(), strict=True)
        if t.get_text() and lo * (1 - 1e-9) <= v <= hi * (1 + 1e-9)
    ]


def _report_figures(reader: RunReader, monkeypatch: pytest.MonkeyPatch) -> dict[str, Drawn]:
    """The figures `cascade report` draws for ``reader``, by kind (caught on their way)."""
    drawn: dict[str, Drawn] = {}

    def catch(kind: str, run: RunReader | None, selectors: dict[str, Any]) -> Drawn:
        out = make_figure(kind, run, selectors)
        drawn[out.kind] = out
        return out

    monkeypatch.setattr(report, "make_figure", catch)
    report.render_report(reader)
    return drawn


@pytest.mark.parametrize("method", ["exact", "montecarlo"])
def test_the_report_figures_fit_the_run(figure_runs, monkeypatch, method):
    reader = open_reader(figure_runs[method])
    drawn = _report_figures(reader, monkeypatch)
    assert {"peaks", "imf"} <= set(drawn)

    # peaks: every symbol and the plausible band inside, little else
    peaks = drawn["peaks"]
    pts = peak_points(peaks_dataset(reader, threshold=peaks.chosen["threshold"]))
    band = np.asarray(reader.model_parameters.rate_band)
    for ax in _visible(peaks):
        if pts["D_peak_km"].size:
            _fits(ax.get_xlim(), pts["D_peak_km"], "peaks D_peak")
            _fits(ax.get_ylim(), np.concatenate([pts["Mdot_ratio"], band]), "peaks rate")
            assert ax.get_xlim() != pytest.approx(D_RANGE_KM)  # not HC20's 0.3-3000 km
        else:  # nothing peaks at these thresholds: nothing to fit, HC20's frame
            assert ax.get_xlim() == pytest.approx(D_RANGE_KM)
            assert ax.get_ylim() == pytest.approx(RATE_RANGE)
    if method == "exact":  # (the small Monte-Carlo run has no peak at nominal thresholds)
        assert pts["D_peak_km"].size > 0

    # imf: the drawn levels of the chosen combination, with labelled ticks on both axes
    imf = drawn["imf"]
    curve = reader.imf_curve(**imf.chosen)
    D = np.asarray(curve["D_km"].values, dtype=np.float64)
    I_P = np.asarray(curve["I_P"].values, dtype=np.float64)
    shown = np.isfinite(D) & (I_P > 0)
    (ax,) = _visible(imf)
    _fits(ax.get_xlim(), D[shown], "imf D")
    _fits(ax.get_ylim(), I_P[shown], "imf I_P")
    for which in ("x", "y"):
        # (a narrow IMF axis labelled one or two ticks: 10^1 and 2x10^1)
        assert len(_labelled_ticks(ax, which)) >= 3, (which, _labelled_ticks(ax, which))


def test_a_narrow_log_axis_labels_three_ticks_or_more():
    """The tick rule on its own, over ranges from a factor 1.3 to two decades."""
    from pipeline.figures._common import legible_log_ticks, new_figure

    for lo, hi in [(24.8, 30.2), (30.0, 106.0), (2.3, 33.0), (3.2, 20.0), (3e-6, 1e-5), (1, 99)]:
        fig = new_figure()
        ax = fig.add_subplot()
        ax.set_xscale("log")
        ax.set_xlim(lo, hi)
        legible_log_ticks(ax.xaxis, lo, hi)
        labels = _labelled_ticks(ax, "x")
        assert 3 <= len(labels) <= 7, (lo, hi, labels)
        assert len(set(labels)) == len(labels), labels  # each a distinct number


def _paper_peaks_figures() -> list[Any]:
    # HC20 Figs. 3-8 are the peaks figures
    return [pf for pf in paper_figures() if pf.key[:6] in {f"fig-0{i}" for i in range(3, 9)}]


def test_cascade_paper_peaks_figures_keep_the_paper_frame(figure_runs):
    reader = open_reader(figure_runs["exact"])
    checked = 0
    for pf in _paper_peaks_figures():
        try:
            fig = pf.draw(reader)
        except SelectionError:  # fig-08's F_rho = 0.3 is not in this small run
            continue
        panels = [ax for ax in fig.axes if ax.get_visible()]
        assert panels, pf.key
        for ax in panels:
            assert ax.get_xlim() == pytest.approx(D_RANGE_KM), pf.key
            assert ax.get_ylim() == pytest.approx(RATE_RANGE), pf.key
        checked += 1
    assert checked >= 5
    # while the same figure for the run itself fits its data
    own = make_figure("peaks", reader, {"panels": "alpha", "threshold": "nominal"})
    assert _visible(own)[0].get_xlim() != pytest.approx(D_RANGE_KM)


@pytest.mark.parametrize("frame", ["data", "paper"])
def test_an_error_bar_beyond_the_frame_is_drawn_stopped_at_it(figure_runs, frame):
    """A rate whose standard error exceeds it has no lower bar end on a log axis: the bar stops
    at the frame, with a hollow arrow-head there and a legend entry; a short bar is drawn whole."""
    reader = open_reader(figure_runs["exact"])
    peaks = peaks_dataset(reader, threshold="nominal", alpha=1e-4)
    forms = peaks["forms"].values & np.isfinite(peaks["Mdot_ratio"].values)
    band = reader.model_parameters.rate_band
    in_band = forms & (peaks["Mdot_ratio"].values > band[0]) & (peaks["Mdot_ratio"].values < 1e5)
    flat = np.flatnonzero(in_band.ravel())
    assert flat.size >= 2, "the run needs two peaks inside the paper's frame"
    long_i, short_i = int(flat[0]), int(flat[1])
    M = peaks["Mdot_ratio"].values
    D = peaks["D_peak_km"].values
    stderr = np.full(M.shape, np.nan)
    stderr.ravel()[long_i] = 1.5 * M.ravel()[long_i]  # its lower end is negative
    stderr.ravel()[short_i] = 0.1 * M.ravel()[short_i]
    peaks["Mdot_ratio_stderr"] = (peaks["Mdot_ratio"].dims, stderr)
    peaks["D_peak_km_stderr"] = (peaks["D_peak_km"].dims, np.full(D.shape, np.nan))
    fig = peak_scatter_figure(peaks, panels="St_L", band=band, frame=frame)

    d_long, m_long = float(D.ravel()[long_i]), float(M.ravel()[long_i])
    d_short, m_short = float(D.ravel()[short_i]), float(M.ravel()[short_i])
    ends = [(ax, end) for ax in fig.axes for end in clipped_bar_ends(ax)]
    assert len(ends) == 1  # the long bar's lower end, and nothing else
    ax, (x, y) = ends[0]
    y0 = ax.get_ylim()[0]
    assert x == pytest.approx(d_long) and y == pytest.approx(y0)
    if frame == "paper":
        assert y0 == pytest.approx(RATE_RANGE[0])
    (head,) = [ln for ln in ax.lines if ln.get_gid() == GID_CLIPPED]
    assert head.get_marker() == "v" and head.get_markerfacecolor() == "white"
    # the bars themselves: the long one runs from the frame up to M + stderr, the short whole
    segments = [
        seg
        for a in fig.axes
        for c in a.containers
        if c.get_label() == "_peaks-errorbars"
        for col in c.lines[2]
        for seg in col.get_segments()
        if seg[0][1] != seg[1][1]  # the vertical bars (the horizontal ones have no length)
    ]
    by_x = {round(float(s[0][0]), 9): (float(min(s[:, 1])), float(max(s[:, 1]))) for s in segments}
    lo, hi = by_x[round(d_long, 9)]
    assert lo == pytest.approx(y0) and hi == pytest.approx(2.5 * m_long)
    lo, hi = by_x[round(d_short, 9)]
    assert lo == pytest.approx(0.9 * m_short) and hi == pytest.approx(1.1 * m_short)
    (legend,) = fig.legends
    assert "error bar beyond the frame" in [t.get_text() for t in legend.get_texts()]


def test_cascade_plot_frame_option(figure_runs, tmp_path, capsys, monkeypatch):
    """`--frame` reaches the peaks figure (data by default), and applies to no other kind."""
    from pipeline.cli import main
    from pipeline.figures import kinds

    frames: list[str] = []

    def record(*args: Any, **kwargs: Any) -> Any:
        frames.append(kwargs["frame"])
        return peak_scatter_figure(*args, **kwargs)

    monkeypatch.setattr(kinds, "peak_scatter_figure", record)
    run = str(figure_runs["exact"])
    assert main(["plot", "peaks", run, "-o", str(tmp_path / "a.png")]) == 0
    assert main(["plot", "peaks", run, "--frame", "paper", "-o", str(tmp_path / "b.png")]) == 0
    assert frames == ["data", "paper"]
    capsys.readouterr()
    assert main(["plot", "imf", run, "--frame", "paper", "-o", str(tmp_path / "c.png")]) == 2
    assert "--frame does not apply to figure kind 'imf'" in capsys.readouterr().err
    assert not (tmp_path / "c.png").exists()
