"""The report of a demo-like run, rendered in Debian's headless Chromium (issue 38, "Done when"):
no figure is drawn at coordinates the run does not have, and the report and the explorer draw
``F_rho = 10`` in the same colour, read from the pixels each page renders. Screenshots of both
pages are kept in the test's ``tmp_path``.

The runs are the figure runs (tests/conftest.py ``figure_runs``, Monte-Carlo and exact): the
demo's two St_L (0.04, 0.01), alpha 1e-4 and 1e-3, F_rho 1 and 10, so that a figure drawn at the
paper's coordinates (eight St_L down to 1e-4, alpha 3e-3; issue 38) would show values they do
not have.
"""

from __future__ import annotations

import base64
import contextlib
import io
import re
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib import image as mpimg
from matplotlib.figure import Figure
from matplotlib.text import Text

from pipeline.figures._common import png_bytes, report_dpi
from pipeline.figures.encoding import f_rho_colours, hex_rgb
from pipeline.figures.explore import MODEL_NAMES, default_explorer_path, write_explorer
from pipeline.figures.imf import GID_ABOVE, GID_WITHIN
from pipeline.figures.kinds import KINDS, make_figure, peaks_dataset
from pipeline.figures.names import RADIAL_KINDS
from pipeline.figures.peaks import GID_FLAGGED, GID_POINTS
from pipeline.figures.report import default_report_path, write_report
from pipeline.store.reader import RunReader, open_reader
from pipeline.store.vocabulary import ST_L_DIM, THRESHOLD_DIM
from tests.chromium import playwright_context
from tests.explore_page import POINTS_ON_SCREEN, OpenPage

VIEWPORT = {"width": 1280, "height": 1300}
#: One 8-bit step of a colour channel, in [0, 1].
STEP = 1.0 / 255.0

# Every figure of the report as the browser decoded it: its id, the image's data URI, its natural
# size, and whether decoding finished.
REPORT_FIGURES = """() => Array.from(document.querySelectorAll('figure[id^="fig-"]'), (f) => {
  const img = f.querySelector('img');
  return {id: f.id, src: img.src, width: img.naturalWidth, height: img.naturalHeight,
          complete: img.complete};
})"""

# The RGB (0..255) of pixels of a decoded report image, read back from a canvas it is drawn on.
IMAGE_PIXELS = """([id, points]) => {
  const img = document.querySelector('#' + id + ' img');
  const canvas = document.createElement('canvas');
  canvas.width = img.naturalWidth;
  canvas.height = img.naturalHeight;
  const ctx = canvas.getContext('2d');
  ctx.drawImage(img, 0, 0);
  return points.map(([x, y]) => Array.from(ctx.getImageData(x, y, 1, 1).data.slice(0, 3)));
}"""

# The fill colours of the explorer's peaks legend entries labelled ``label``.
LEGEND_COLOURS = """(label) => {
  const v = (s) => (s !== null && typeof s === 'object' && 'value' in s) ? s.value : s;
  const fig = Bokeh.documents[0].get_model_by_name('explore-peaks-figure');
  const legend = [...fig.right, ...fig.center, ...fig.left, ...fig.above, ...fig.below]
    .find((m) => m.items !== undefined);
  return legend.items.filter((i) => v(i.label) === label)
    .map((i) => v(i.renderers[0].glyph.fill_color));
}"""


@pytest.fixture(scope="module")
def written(figure_runs, tmp_path_factory) -> dict[str, tuple[RunReader, Path, Path]]:
    """Per method, a copy of the figure run with its explorer beside it, then its report (which
    links the explorer): ``{method: (reader, report, explorer)}``."""
    out = {}
    for method, source in figure_runs.items():
        where = tmp_path_factory.mktemp(f"report-browser-{method}")
        store = where / source.name
        shutil.copytree(source, store)
        reader = open_reader(store)
        explorer = write_explorer(reader, default_explorer_path(reader))
        out[method] = (reader, write_report(reader, default_report_path(reader)), explorer)
    return out


@pytest.fixture(scope="module")
def browser(chromium):
    with playwright_context(chromium, VIEWPORT) as context:
        yield context


@contextlib.contextmanager
def open_report(browser, report: Path) -> Iterator[Any]:
    """The report open in Chromium, every image decoded, no page error."""
    page = browser.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    try:
        page.goto(report.as_uri())
        page.wait_for_function(
            "() => Array.from(document.images).every((i) => i.complete && i.naturalWidth > 0)",
            timeout=60_000,
        )
        assert errors == []
        yield page
    finally:
        page.close()


def _screenshot(page, path: Path, full_page: bool = False) -> np.ndarray:
    """A screenshot saved at ``path`` (kept with the test's files) and its pixels, RGB in [0, 1]."""
    page.screenshot(path=str(path), full_page=full_page)
    return mpimg.imread(io.BytesIO(path.read_bytes()), format="png")[..., :3]


def _rendered_figures(page) -> dict[str, dict[str, Any]]:
    figures = {f["id"].removeprefix("fig-"): f for f in page.evaluate(REPORT_FIGURES)}
    for kind, f in figures.items():
        assert f["complete"] and f["width"] > 300 and f["height"] > 200, kind
    return figures


def _the_shown_figure(reader: RunReader, kind: str, src: str) -> Figure:
    """The figure object of ``kind`` the report shows: drawn again as the report draws it and
    checked byte for byte against the image the browser decoded."""
    drawn = make_figure(kind, reader, {})
    png = png_bytes(drawn.figure, dpi=report_dpi(drawn.figure))
    assert base64.b64decode(src.split(",", 1)[1]) == png, f"{kind}: not the figure shown"
    return drawn.figure


_LABEL = re.compile(r"(St_L|alpha|F_rho|A/A_o|F_beta) ?= ?([0-9]+(?:\.[0-9]+)?(?:e[+-]?[0-9]+)?)")
_DIMS = {
    "St_L": ST_L_DIM,
    "alpha": "alpha",
    "F_rho": "F_rho",
    "A/A_o": "A_ratio",
    "F_beta": "F_beta",
}


def _labelled_values(texts: list[str]) -> dict[str, set[float]]:
    """The coordinates ``name = value`` (or ``name=value``) written in ``texts``, by dimension."""
    out: dict[str, set[float]] = {}
    for text in texts:
        for name, value in _LABEL.findall(text):
            out.setdefault(_DIMS[name], set()).add(float(value))
    return out


def _texts(fig: Figure) -> list[str]:
    """Every text of ``fig`` (titles, legend entries, labels, annotations) and every gid."""
    out = [t.get_text() for t in fig.findobj(Text)]
    out += [a.get_gid() for a in fig.findobj() if a.get_gid()]
    return [t for t in out if t]


def _in_run(reader: RunReader, dim: str, values: set[float]) -> bool:
    run = np.asarray([float(v) for v in reader.axes[dim]])
    return all(np.isclose(run, v, rtol=1e-9, atol=0).any() for v in values)


def _run_label(reader: RunReader, dim: str, value: float) -> float:
    """The run's own (stored) label of ``dim`` that ``value`` (as a figure writes it) is."""
    (label,) = [float(v) for v in reader.axes[dim] if np.isclose(float(v), value, rtol=1e-9)]
    return label


def _set(reader: RunReader, dim: str) -> set[float]:
    return {float(v) for v in reader.axes[dim]}


@pytest.mark.parametrize("method", ["montecarlo", "exact"])
def test_no_report_figure_is_drawn_at_coordinates_outside_the_run(
    browser, written, method, tmp_path
):
    reader, report, explorer = written[method]
    with open_report(browser, report) as page:
        _at_the_runs_coordinates(page, reader, explorer, tmp_path)


def _at_the_runs_coordinates(
    report_page, reader: RunReader, explorer: Path, tmp_path: Path
) -> None:
    shot = _screenshot(report_page, tmp_path / "report.png", full_page=True)
    gray = shot.mean(axis=-1)
    assert (gray < 0.3).mean() > 0.002 and np.unique(np.round(shot, 2), axis=0).size > 30
    link = report_page.locator(f'a[href="{explorer.name}"]')
    assert link.count() == 1  # the report links the explorer beside the store
    figures = _rendered_figures(report_page)
    # a one-region run: every kind but the radial ones (only a radial run's report has them)
    assert not (reader.store / "radial").exists()
    kinds = [k for k in KINDS if k not in RADIAL_KINDS]
    assert sorted(figures) == sorted(kinds)
    for kind in kinds:
        fig = _the_shown_figure(reader, kind, figures[kind]["src"])
        values = _labelled_values(_texts(fig))
        assert values, f"{kind}: no coordinate written on the figure"
        for dim, shown in values.items():
            assert _in_run(reader, dim, shown), (kind, dim, sorted(shown), reader.axes[dim])
        if kind == "concentration":  # one panel per St_L of the run, one line style per alpha
            assert values[ST_L_DIM] == _set(reader, ST_L_DIM)
            assert values["alpha"] == _set(reader, "alpha")
        if kind == "settling":  # one curve per alpha of the run, its St_L marked
            assert values["alpha"] == _set(reader, "alpha")
            assert values[ST_L_DIM] == _set(reader, ST_L_DIM)
        if kind in ("imf", "diameter", "joint-pdf"):  # one combination of the run, all labelled
            assert set(values) == {ST_L_DIM, "alpha", "F_rho", "A_ratio", "F_beta"}, kind
            assert all(len(v) == 1 for v in values.values()), (kind, values)
        if kind == "imf":  # and the curve drawn is that combination's stored IMF
            sel = {d: _run_label(reader, d, next(iter(values[d]))) for d in values}
            (threshold,) = {t for t in reader.axes[THRESHOLD_DIM] if t in fig.axes[0].get_title()}
            curve = reader.imf_curve(**sel, threshold=threshold)
            D = np.concatenate([
                np.asarray(line.get_xdata(), dtype=np.float64)
                for line in fig.axes[0].lines if line.get_gid() in (GID_WITHIN, GID_ABOVE)
            ])  # fmt: skip
            stored = np.asarray(curve["D_km"].values)[np.asarray(curve["I_P"].values) > 0]
            np.testing.assert_allclose(np.sort(D), np.sort(stored[np.isfinite(stored)]))
        if kind == "peaks":  # every symbol is the peak of one of the run's combinations
            peaks = peaks_dataset(reader, threshold="nominal")
            D = np.asarray(peaks["D_peak_km"].values).ravel()
            M = np.asarray(peaks["Mdot_ratio"].values).ravel()
            for ax in fig.axes:
                for line in ax.lines:
                    if line.get_gid() not in (GID_POINTS, GID_FLAGGED):
                        continue
                    for x, y in zip(line.get_xdata(), line.get_ydata(), strict=True):
                        assert (np.isclose(D, x, rtol=1e-12) & np.isclose(M, y, rtol=1e-12)).any()


def _marker_pixels(fig: Figure, dpi: float) -> list[tuple[Any, float, float, float]]:
    """``(line, column, row, radius)`` in the PNG at ``dpi`` of every symbol of every peaks
    line: the pixel of its centre and its radius [px]."""
    # drawn at the PNG's resolution: the constrained layout moves with it (by pixels)
    fig.set_dpi(dpi)
    fig.canvas.draw()
    height = fig.bbox.height
    out = []
    for ax in fig.axes:
        for line in ax.lines:
            if line.get_gid() not in (GID_POINTS, GID_FLAGGED):
                continue
            xy = ax.transData.transform(np.column_stack([line.get_xdata(), line.get_ydata()]))
            radius = line.get_markersize() / 72.0 * dpi / 2
            out += [(line, x, height - y, radius) for x, y in xy]
    return out


def _report_F_rho_colour(page, reader: RunReader, src: str, F_rho: float) -> np.ndarray:
    """The colour [0, 1] the rendered report's peaks image has inside a filled, isolated symbol of
    ``F_rho`` (a circle: the smallest A/A_o), off its centre, clear of its error bars."""
    drawn = make_figure("peaks", reader, {})
    fig = drawn.figure
    dpi = report_dpi(fig)
    assert base64.b64decode(src.split(",", 1)[1]) == png_bytes(fig, dpi=dpi)
    table = peaks_dataset(reader, threshold=drawn.chosen[THRESHOLD_DIM])[["D_peak_km"]]
    table = table.to_dataframe().reset_index()
    D, F = table["D_peak_km"].to_numpy(), table["F_rho"].to_numpy()
    marks = _marker_pixels(fig, dpi)
    xy = np.array([(x, y) for _, x, y, _ in marks])
    candidates = []
    for k, (line, x, y, r) in enumerate(marks):
        # the F_rho of the combinations drawn by this line (one line per F_rho and the rest)
        (f,) = {F[np.isclose(D, d, rtol=1e-12)][0] for d in line.get_xdata()}
        circle = line.get_marker() == "o" and line.get_fillstyle() == "full"
        if float(f) == F_rho and circle and line.get_alpha() in (None, 1.0) and r >= 3:
            others = np.delete(xy, k, axis=0)
            clear = np.hypot(*(others - (x, y)).T).min() if len(others) else np.inf
            candidates.append((clear, x, y, r))
    assert candidates, f"no filled circle of F_rho = {F_rho} in the peaks figure"
    clear, x, y, r = max(candidates)
    assert clear > 2.5 * r, "no symbol is clear of the others"
    # a point halfway to the rim, on the diagonal: inside the circle, off the error bars' cross
    probe = [
        [round(x + sx * 0.45 * r), round(y + sy * 0.45 * r)] for sx in (-1, 1) for sy in (-1, 1)
    ]
    pixels = np.asarray(page.evaluate(IMAGE_PIXELS, ["fig-peaks", probe]), dtype=np.float64)
    return np.median(pixels / 255.0, axis=0)


def _explorer_F_rho_colour(page: OpenPage, shot: np.ndarray, F_rho: float) -> np.ndarray:
    """The colour [0, 1] the explorer's screenshot ``shot`` shows at the centre of an isolated
    filled circle of ``F_rho`` within the mass-loading limit, with the glyph's fill alpha over
    the background beside it undone."""
    g = page.js(POINTS_ON_SCREEN)
    x, y = np.asarray(g["x"]), np.asarray(g["y"])
    left, top, right, bottom = g["frame"]
    points = MODEL_NAMES["points"]
    f_rho = np.asarray(page.column(points, "F_rho"), dtype=np.float64)
    beta = np.asarray(page.column(points, "F_beta"), dtype=np.float64)
    a_ratio = np.asarray(page.column(points, "A_ratio"), dtype=np.float64)
    pick = (
        (f_rho == F_rho)
        & (beta == beta.max())  # the largest F_beta: the colour itself, unfaded
        & (a_ratio == a_ratio.min())  # a circle
        & (np.asarray(page.column(points, "over")) == "no")
        & (x > left + 20) & (x < right - 20) & (y > top + 20) & (y < bottom - 20)
    )  # fmt: skip
    assert pick.any(), f"no filled circle of F_rho = {F_rho} in the explorer"
    assert set(np.asarray(page.column(points, "marker"))[pick]) == {"circle"}
    d = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :])
    np.fill_diagonal(d, np.inf)
    k = int(np.argmax(np.where(pick, d.min(axis=1), -1.0)))
    size = float(page.column(points, "size")[k])
    assert d[k].min() > 1.5 * size, "no symbol is clear of the others"
    alpha = page.js(
        "() => Bokeh.documents[0].get_model_by_name('explore-within-limit').glyph.fill_alpha.value"
    )
    cx, cy = round(x[k]), round(y[k])
    centre = np.median(shot[cy - 1 : cy + 2, cx - 1 : cx + 2].reshape(-1, 3), axis=0)
    # the background just beside the symbol (the way away from its nearest neighbour)
    j = int(np.argmin(d[k]))
    away = np.array([x[k] - x[j], y[k] - y[j]]) / d[k, j]
    bx, by = np.round(np.array([x[k], y[k]]) + away * (size / 2 + 4)).astype(int)
    background = shot[by, bx]
    return (centre - (1.0 - alpha) * background) / alpha


def test_report_and_explorer_draw_F_rho_10_in_the_same_colour(browser, written, tmp_path):
    # the exact run: the Monte-Carlo figure run's 4000 cascades give no nominal peak to draw
    reader, report, explorer = written["exact"]
    assert 10.0 in _set(reader, "F_rho")
    expected = np.asarray(hex_rgb(f_rho_colours(_set(reader, "F_rho"))[10.0]))
    with open_report(browser, report) as report_page:
        _screenshot(report_page, tmp_path / "report.png", full_page=True)
        figures = _rendered_figures(report_page)
        in_report = _report_F_rho_colour(report_page, reader, figures["peaks"]["src"], 10.0)
    page = OpenPage(browser, explorer)
    try:
        assert page.errors == []
        shot = _screenshot(page.page, tmp_path / "explorer.png")
        in_explorer = _explorer_F_rho_colour(page, shot, 10.0)
        # and the page's own legend entry of F_rho = 10 carries the same colour
        legend = page.js(LEGEND_COLOURS, "F_rho = 10")
    finally:
        page.close()
    np.testing.assert_allclose(in_report, expected, atol=2 * STEP)
    np.testing.assert_allclose(in_explorer, expected, atol=4 * STEP)
    np.testing.assert_allclose(in_explorer, in_report, atol=5 * STEP)
    assert len(legend) == 1 and np.allclose(hex_rgb(legend[0]), expected, atol=STEP)
    # the other F_rho is another colour: the check tells colours apart
    (other,) = _set(reader, "F_rho") - {10.0}
    assert (
        np.abs(np.asarray(hex_rgb(f_rho_colours(_set(reader, "F_rho"))[other])) - in_report).max()
        > 0.2
    )
