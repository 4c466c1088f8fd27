"""`cascade explore` of a radial run (docs/regions.md#radial): the distance and particle
selectors' panel embeds, for each distance and particle, the radial group's values there; a
one-region run's page has no such panel. The last test drives the selectors in headless
Chromium."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from bokeh.document import Document

from pipeline.figures.encoding import f_rho_colours
from pipeline.figures.explore import build_layout, explorer_data, render_explorer
from pipeline.figures.explore_radial import RADIAL_MODEL_NAMES, radial_points
from pipeline.model.forming import is_forming
from pipeline.store.reader import open_reader
from pipeline.sweep.spec import parse_spec
from tests.figures.test_radial_figure import SPEC

OTHER = ("alpha", "F_rho", "A_ratio", "F_beta")


@pytest.fixture(scope="module")
def radial_store(tmp_path_factory, dask_inproc):
    """A tiny finished radial run with a goal rule (test_radial_figure's spec)."""
    from pipeline.sweep.runner import run_sweep

    root = tmp_path_factory.mktemp("explore-radial")
    text = SPEC.format(goal="M_goal_earth_per_au2 = 0.05").replace("fig-radial", "explore-radial")
    report = run_sweep(parse_spec(text), root, catalog_dir=root / "catalog", client=dask_inproc)
    return report.store


def _rows_at(points, i_a, i_p, threshold):
    return [
        k
        for k in range(len(points["a_au"]))
        if points["i_a_au"][k] == i_a
        and points["i_particle"][k] == i_p
        and points["threshold"][k] == threshold
    ]


@pytest.mark.parametrize(
    ("a_au", "r_p_cm", "threshold"), [(10.0, 3.0, "nominal"), (1.0, 0.3, "relaxed")]
)
def test_the_embedded_rows_of_a_distance_and_radius_are_the_radial_groups(
    radial_store, a_au, r_p_cm, threshold
):
    data = explorer_data(open_reader(radial_store))
    assert data.radial is not None
    radial = data.radial
    assert radial.particle_dim == "r_p_cm" and radial.y_name == "Mdot_ratio"
    ds = xr.open_zarr(str(radial_store), group="radial", chunks=None)
    cell = (
        ds.drop_dims("N")
        .sel(a_au=a_au, r_p_cm=r_p_cm, threshold=threshold)
        .transpose(*OTHER)
        .load()
    )
    peak = cell["has_admissible_peak"].values.astype(bool)
    D = cell["D_peak_km"].values
    ratio = cell["Mdot_ratio"].values
    expected = peak & (D > 0) & (ratio > 0) & np.isfinite(D) & np.isfinite(ratio)
    assert expected.any(), "the selection should have combinations with a peak"
    i_a, i_p = radial.a_au.index(a_au), radial.particles.index(r_p_cm)
    rows = _rows_at(radial.points, i_a, i_p, threshold)
    p = radial.points
    got = {
        tuple(float(p[d][k]) for d in OTHER): (p["D_peak_km"][k], p["y"][k], p["forming"][k])
        for k in rows
    }
    band = (
        float(ds.attrs["model_rate_band_min"]),
        float(ds.attrs["model_rate_band_max"]),
    )
    forming = is_forming(peak, ratio, band)
    want = {}
    for idx in zip(*np.nonzero(expected), strict=True):
        key = tuple(float(cell[d].values[i]) for d, i in zip(OTHER, idx, strict=True))
        want[key] = (D[idx], ratio[idx], "yes" if forming[idx] else "no")
    assert got.keys() == want.keys()
    for key, (d, r, f) in want.items():
        assert got[key][0] == pytest.approx(d, rel=1e-12)
        assert got[key][1] == pytest.approx(r, rel=1e-12)
        assert got[key][2] == f
    # colours of the encoding, filled only where forming
    colours = f_rho_colours([float(f) for f in ds["F_rho"].values])
    for k in rows:
        assert p["line_color"][k] == colours[float(p["F_rho"][k])]
        filled = p["fill_color"][k] == p["line_color"][k]
        assert filled == (p["forming"][k] == "yes")


def test_the_page_has_the_selectors_and_shows_the_first_selection(radial_store):
    data = explorer_data(open_reader(radial_store))
    doc = Document()
    doc.add_root(build_layout(data))
    distance = doc.get_model_by_name(RADIAL_MODEL_NAMES["distance"])
    particle = doc.get_model_by_name(RADIAL_MODEL_NAMES["particle"])
    threshold = doc.get_model_by_name(RADIAL_MODEL_NAMES["threshold"])
    assert distance.options == ["a = 1 AU", "a = 3 AU", "a = 10 AU", "a = 25 AU"]
    assert particle.options == ["r_p = 0.3 cm", "r_p = 3 cm"]
    assert threshold.value == "nominal"
    shown = doc.get_model_by_name(RADIAL_MODEL_NAMES["points"]).data
    assert data.radial is not None
    rows = _rows_at(data.radial.points, 0, 0, "nominal")
    assert list(shown["D_peak_km"]) == [data.radial.points["D_peak_km"][k] for k in rows]
    html = render_explorer(open_reader(radial_store))
    for name in RADIAL_MODEL_NAMES.values():
        assert name in html


def test_without_a_goal_the_vertical_axis_is_the_formation_time(radial_store):
    ds = xr.open_zarr(str(radial_store), group="radial", chunks=None).load()
    ds.attrs["goal"] = "undefined: no goal rule given"
    radial = radial_points(ds)
    assert radial.y_name == "formation_time_Myr"
    y, t = np.asarray(radial.points["y"]), np.asarray(radial.points["formation_time_Myr"])
    np.testing.assert_array_equal(y, t)
    assert (y > 0).all()


def test_a_one_region_run_has_no_radial_panel(figure_runs):
    reader = open_reader(figure_runs["exact"])
    data = explorer_data(reader)
    assert data.radial is None
    layout = build_layout(data)
    # the one-region page as before: header, peaks with filters, selection, IMF and joint PDF
    assert len(layout.children) == 4
    html = render_explorer(reader)
    assert "explore-radial" not in html


def test_in_the_browser_the_selectors_show_that_selections_combinations(
    radial_store, chromium, tmp_path
):
    """Headless Chromium: choosing a distance, a radius and a threshold variant shows exactly the
    embedded rows of that selection, and the page logs no error."""
    from pipeline.figures.explore import write_explorer
    from tests.chromium import playwright_context
    from tests.explore_page import OpenPage

    reader = open_reader(radial_store)
    radial = explorer_data(reader).radial
    assert radial is not None
    path = write_explorer(reader, tmp_path / "radial.html")
    with playwright_context(chromium, {"width": 1400, "height": 1600}) as browser:
        page = OpenPage(browser, path)
        try:
            for a_au, r_p, threshold in ((10.0, 3.0, "nominal"), (1.0, 0.3, "relaxed")):
                page.set_model(RADIAL_MODEL_NAMES["distance"], "value", f"a = {a_au:g} AU")
                page.set_model(RADIAL_MODEL_NAMES["particle"], "value", f"r_p = {r_p:g} cm")
                page.set_model(RADIAL_MODEL_NAMES["threshold"], "value", threshold)
                rows = _rows_at(
                    radial.points, radial.a_au.index(a_au), radial.particles.index(r_p), threshold
                )
                shown = page.column(RADIAL_MODEL_NAMES["points"], "D_peak_km")
                want = [radial.points["D_peak_km"][k] for k in rows]
                np.testing.assert_allclose(shown, want, rtol=1e-12)
                assert page.column(RADIAL_MODEL_NAMES["points"], "a_au") == [a_au] * len(rows)
                text = page.model(RADIAL_MODEL_NAMES["count"], "text")
                assert f'data-shown="{len(rows)}"' in text
            assert page.errors == []
            assert [m for m in page.console if m[0] in ("error", "warning")] == []
        finally:
            page.close()
