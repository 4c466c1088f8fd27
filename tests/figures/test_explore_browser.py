"""`cascade explore` pages driven in Debian's headless Chromium through Playwright.

Filters change the number of points shown to the count the store gives; clicking a point loads
that combination's IMF (compared with the store); hovering shows its parameters; the page makes
no network request and logs no console error; a screenshot is not blank. With CI set, a missing
browser fails these tests instead of skipping them.
"""

from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from matplotlib import image as mpimg

from pipeline.figures.explore import FILTER_PREFIX, MODEL_NAMES, write_explorer
from pipeline.store.reader import SELECTOR_DIMS, open_reader
from tests.chromium import playwright_context
from tests.explore_page import POINTS_ON_SCREEN, OpenPage

VIEWPORT = {"width": 1400, "height": 1300}


@pytest.fixture(scope="module")
def pages(figure_runs, tmp_path_factory) -> dict[str, Path]:
    where = tmp_path_factory.mktemp("explore-pages")
    return {
        method: write_explorer(open_reader(store), where / f"{method}.html")
        for method, store in figure_runs.items()
    }


@pytest.fixture(scope="module")
def browser(chromium):
    """One headless Chromium (the system's, fresh profile) for the module; closed after."""
    with playwright_context(chromium, VIEWPORT) as context:
        yield context


@pytest.fixture(scope="module")
def exact_page(browser, pages):
    page = OpenPage(browser, pages["exact"])
    yield page
    page.close()


@pytest.fixture(scope="module")
def exact_table(figure_runs):
    """One row per combination of the exact run with an IMF peak, read with xarray alone (not
    the explorer): a trusted peak, or (``over_mass_limit``, every forming level over the limit)
    the unrestricted peak, whose values replace the peak columns there."""
    raw = xr.open_zarr(figure_runs["exact"], group="imf").load()
    table = raw.drop_dims("N").to_dataframe().reset_index()
    over = table["in_budget"].to_numpy(dtype=bool) & table["over_mass_limit"].to_numpy(dtype=bool)
    for peak, unrestricted in (
        ("D_peak_km", "D_peak_unrestricted_km"),
        ("Mdot_ratio", "Mdot_ratio_unrestricted"),
        ("N_peak", "N_peak_unrestricted"),
    ):
        table.loc[over, peak] = table.loc[over, unrestricted]
    table["over_mass_limit"] = over
    keep = table["has_admissible_peak"].to_numpy(dtype=bool) | over
    return table[keep].reset_index(drop=True)


def test_page_loads_offline_without_errors_and_is_not_blank(exact_page, exact_table, tmp_path):
    p = exact_page
    assert p.requests == [p.path.as_uri()]  # the file itself, nothing else
    assert p.errors == []
    assert [m for m in p.console if m[0] in ("error", "warning")] == []
    assert p.shown() == len(exact_table) > 20
    # the total is said once, in the count's wording since issue 35 ("N of M combinations with
    # an IMF peak shown; K forming ...")
    total = f"of {len(exact_table)} combinations with an IMF peak shown"
    assert p.model(MODEL_NAMES["count"], "text").count(total) == 1
    shot = tmp_path / "explore.png"
    p.page.screenshot(path=str(shot))
    pixels = mpimg.imread(io.BytesIO(shot.read_bytes()), format="png")
    assert pixels.shape[:2] == (VIEWPORT["height"], VIEWPORT["width"])
    rgb = pixels[..., :3]
    gray = rgb.mean(axis=-1)
    assert (gray < 0.3).mean() > 0.003  # text, axes
    assert np.unique(np.round(rgb.reshape(-1, 3), 2), axis=0).shape[0] > 30  # coloured points


def test_clicking_filters_shows_the_stores_count(exact_page, exact_table):
    p, t = exact_page, exact_table
    relaxed = p.page.get_by_label("relaxed", exact=True)
    relaxed.click()  # un-tick the relaxed threshold variant
    nominal = t[t["threshold"] == "nominal"]
    assert p.shown() == len(nominal) < len(t)
    assert p.model(f"{FILTER_PREFIX}threshold", "active") == [0]
    p.page.get_by_label("0.0001", exact=True).click()  # and alpha = 1e-4
    assert p.shown() == int((nominal["alpha"] == 1e-3).sum())
    assert set(p.column(MODEL_NAMES["points"], "alpha")) <= {1e-3}
    relaxed.click()
    p.page.get_by_label("0.0001", exact=True).click()
    assert p.shown() == len(t)
    # every swept dimension has a filter; un-ticking all of one shows nothing
    for d in SELECTOR_DIMS:
        p.set_model(f"{FILTER_PREFIX}{d}", "active", [])
        assert p.shown() == 0
        labels = p.model(f"{FILTER_PREFIX}{d}", "labels")
        assert len(labels) >= 2
        p.set_model(f"{FILTER_PREFIX}{d}", "active", list(range(len(labels))))
        assert p.shown() == len(t)


def test_band_and_mass_limit_options_show_the_stores_count(exact_page, exact_table):
    p, t = exact_page, exact_table
    ratio = t["Mdot_ratio"].to_numpy()
    over = t["over_mass_limit"].to_numpy(dtype=bool)
    # Since evaluation version 2 a combination whose clumps all lie over the mass-loading limit
    # has no peak: it is drawn at its unrestricted peak, apart, and hiding those leaves exactly
    # the others (the fixture has such combinations)
    assert 0 < over.sum() < len(t)
    assert p.shown() == len(t)  # shown by default
    assert sorted(p.column(MODEL_NAMES["points"], "over")).count("yes") == over.sum()
    p.set_model(MODEL_NAMES["options"], "active", [])  # hide peaks above the limit
    assert p.shown() == int((~over).sum())
    assert set(p.column(MODEL_NAMES["points"], "over")) == {"no"}
    lo, hi = np.quantile(np.log10(ratio), [0.25, 0.75])
    lo, hi = np.floor(lo * 4) / 4, np.ceil(hi * 4) / 4  # on the slider's 0.25 steps
    p.set_model(MODEL_NAMES["band"], "value", [lo, hi])
    p.set_model(MODEL_NAMES["options"], "active", [0, 1])  # all peaks, only inside the band
    inside = (ratio >= 10.0**lo) & (ratio <= 10.0**hi)
    assert 0 < p.shown() == int(inside.sum()) < len(t)
    p.set_model(MODEL_NAMES["options"], "active", [0])
    assert p.shown() == len(t)
    text = p.model(MODEL_NAMES["count"], "text")
    assert f"; {int((inside & ~over).sum())} forming (trusted peak, rate inside" in text
    p.set_model(MODEL_NAMES["band"], "value", [-2, 2])
    # the band as the page first wrote it (Python's .3g), not 0.0100..100 (issue 38)
    assert "forming (trusted peak, rate inside 0.01..100);" in p.model(MODEL_NAMES["count"], "text")
    p.set_model(MODEL_NAMES["band"], "value", [-5.5, 3.25])
    assert "inside 3.16e-06..1.78e+03);" in p.model(MODEL_NAMES["count"], "text")
    p.set_model(MODEL_NAMES["band"], "value", [-2, 2])


def _isolated_point(p: OpenPage, over: bool | None = None) -> tuple[int, float, float]:
    """The shown point farthest from every other (so the mouse hits it alone), inside the frame;
    with ``over``, only among the points over (True) or within (False) the mass-loading limit."""
    g = p.js(POINTS_ON_SCREEN)
    x, y = np.asarray(g["x"]), np.asarray(g["y"])
    left, top, right, bottom = g["frame"]
    inside = (x > left + 10) & (x < right - 10) & (y > top + 10) & (y < bottom - 10)
    if over is not None:
        inside &= (np.asarray(p.column(MODEL_NAMES["points"], "over")) == "yes") == over
    d = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :])
    np.fill_diagonal(d, np.inf)
    score = np.where(inside, d.min(axis=1), -1.0)
    k = int(np.argmax(score))
    # BokehJS hits a marker inside its square of side `size`: no other square may hold the
    # point's centre, whatever the marker sizes (issue 38 made them St_L's, up to 16 px)
    clear = max(12.0, float(np.max(p.column(MODEL_NAMES["points"], "size"))) / np.sqrt(2) + 2)
    assert score[k] > clear, "no point is clear of the others"
    return k, float(x[k]), float(y[k])


def _selectors(p: OpenPage, k: int) -> dict:
    source = MODEL_NAMES["points"]
    return {d: p.column(source, d)[k] for d in SELECTOR_DIMS}


@pytest.mark.parametrize("over", [False, True], ids=["trusted-peak", "over-the-limit"])
def test_hover_shows_the_points_parameters(exact_page, exact_table, over):
    p = exact_page
    k, x, y = _isolated_point(p, over)
    p.page.mouse.move(x - 40, y - 40)
    p.page.mouse.move(x, y, steps=5)
    tip = p.page.locator(".bk-tooltip-content").first
    tip.wait_for()
    text = tip.inner_text()
    sel = _selectors(p, k)
    row = exact_table.loc[
        np.logical_and.reduce([exact_table[d] == v for d, v in sel.items()])
    ].iloc[0]  # fmt: skip
    for label, value in (
        ("St_L", f"{row['St_L']:g}"),
        ("alpha", f"{row['alpha']:g}"),
        ("F_rho", f"{row['F_rho']:g}"),
        ("A/A_o", f"{row['A_ratio']:g}"),
        ("F_beta", f"{row['F_beta']:g}"),
        ("threshold", row["threshold"]),
        ("particle radius", f"{row['r_p_cm']:.3g} cm"),
        ("D_peak", f"{row['D_peak_km']:.4g} km"),
        ("Mdot_pa/Mdot_goal", f"{row['Mdot_ratio']:.4g}"),
        ("peak level N", f"{int(row['N_peak'])}"),
    ):
        assert re.search(rf"^{re.escape(label)}:\s*{re.escape(value)}$", text, re.M), (label, text)
    limit = "above the mass-loading limit" if row["over_mass_limit"] else "within the limit"
    assert limit in text
    assert bool(row["over_mass_limit"]) == over
    kind = "unrestricted (every forming level over the mass-loading limit)" if over else "trusted"
    assert re.search(rf"^peak:\s*{re.escape(kind)}$", text, re.M), text
    p.page.mouse.move(5, 5)


@pytest.mark.parametrize("over", [False, True], ids=["trusted-peak", "over-the-limit"])
def test_clicking_a_point_loads_its_imf_from_the_store(exact_page, figure_runs, over):
    p = exact_page
    k, x, y = _isolated_point(p, over)
    combo = p.column(MODEL_NAMES["points"], "combo")[k]
    p.page.mouse.click(x, y)
    # The selection callback fills the IMF sources and then writes the selected combination's
    # Div (data-combo) last: wait for this point's, not for any IMF at all (on the second click
    # the previous point's IMF satisfied that at once, before this click was handled)
    p.page.wait_for_function(
        '([n, c]) => Bokeh.documents[0].get_model_by_name(n).text.includes(`data-combo="${c}"`)',
        arg=[MODEL_NAMES["selected"], combo],
    )
    selected = "() => Array.from(Bokeh.documents[0].get_model_by_name('explore-points')"
    assert p.js(selected + ".selected.indices)") == [k]
    sel = _selectors(p, k)
    stored = xr.open_zarr(figure_runs["exact"], group="imf").sel(sel).load()
    I_P, D = stored["I_P"].values, stored["D_km"].values
    drawn = np.isfinite(D) & (I_P > 0)
    imf = MODEL_NAMES["imf"]
    np.testing.assert_array_equal(p.column(imf, "N"), stored["N"].values[drawn])
    np.testing.assert_allclose(p.column(imf, "I"), I_P[drawn], rtol=1e-6)
    np.testing.assert_allclose(p.column(imf, "D"), D[drawn], rtol=1e-6)
    # levels above the mass-loading limit are the hollow ones
    above = stored["Phibar"].values[drawn] > 100.0
    np.testing.assert_allclose(p.column("explore-imf-above", "I"), I_P[drawn][above], rtol=1e-6)
    # the peak marked: the trusted one, or over the limit the unrestricted one
    peak = stored["D_peak_unrestricted_km" if over else "D_peak_km"]
    assert bool(stored["over_mass_limit"]) == over
    np.testing.assert_allclose(p.column("explore-imf-peak", "D"), [peak], rtol=1e-12)
    assert p.column("explore-imf-errors", "D") == []  # exact: no error bars
    label = (
        f"St_L={sel['St_L']:g} alpha={sel['alpha']:g} F_rho={sel['F_rho']:g} "
        f"A/A_o={sel['A_ratio']:g} F_beta={sel['F_beta']:g} {sel['threshold']}"
    )
    assert label in p.model(MODEL_NAMES["selected"], "text")
    # the joint PDF of (St_L, N_peak) is drawn with the thresholds
    assert len(p.column(MODEL_NAMES["joint_pdf"], "image")) == 1
    assert len(p.column("explore-phi1", "x")) == 2
    assert p.errors == [] and [m for m in p.console if m[0] == "error"] == []


def test_monte_carlo_page_has_error_bars(browser, pages, figure_runs):
    p = OpenPage(browser, pages["montecarlo"])
    try:
        assert p.errors == [] and p.requests == [p.path.as_uri()]
        assert p.shown() >= 1
        p.js("() => { Bokeh.documents[0].get_model_by_name('explore-points')"
             ".selected.indices = [0] }")  # fmt: skip
        p.page.wait_for_function(
            "() => Bokeh.documents[0].get_model_by_name('explore-imf').data.D.length > 0"
        )
        sel = _selectors(p, 0)
        stored = xr.open_zarr(figure_runs["montecarlo"], group="imf").sel(sel).load()
        I_P, D = stored["I_P"].values, stored["D_km"].values
        drawn = np.isfinite(D) & (I_P > 0)
        upper = np.asarray(p.column("explore-imf-errors", "upper"))
        se = stored["I_P_stderr"].values[drawn]
        np.testing.assert_allclose(upper - I_P[drawn], se, rtol=1e-5, atol=1e-12 * I_P.max())
        text = p.model(MODEL_NAMES["selected"], "text")
        assert f"± {float(stored['D_peak_km_stderr']):.2g}" in text
        assert [m for m in p.console if m[0] in ("error", "warning")] == []
    finally:
        p.close()


def test_a_page_with_no_forming_combination_loads_without_errors(browser, figure_runs, tmp_path):
    import dataclasses

    from bokeh.embed import file_html
    from bokeh.resources import INLINE

    from pipeline.figures.explore import build_layout, explorer_data

    data = explorer_data(open_reader(figure_runs["montecarlo"]))
    empty = dataclasses.replace(
        data,
        points={k: v[:0] for k, v in data.points.items()},
        levels={k: v[:0] for k, v in data.levels.items()},
        planes={k: v[:0] for k, v in data.planes.items()},
    )
    path = tmp_path / "empty.html"
    path.write_text(file_html(build_layout(empty), INLINE, title="nothing forms"))
    p = OpenPage(browser, path)
    try:
        assert p.shown() == 0
        p.set_model(f"{FILTER_PREFIX}alpha", "active", [0])  # filtering nothing is fine too
        assert p.shown() == 0
        assert p.errors == [] and [m for m in p.console if m[0] in ("error", "warning")] == []
    finally:
        p.close()
