"""Figure kind ``radial`` (docs/regions.md#radial): the artists of a small radial run's figure,
``cascade plot``'s kind, the report of a radial run and of a one-region one."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from matplotlib.colors import to_hex

from pipeline.figures import radial as radial_fig
from pipeline.figures.encoding import f_rho_colours
from pipeline.sweep.spec import parse_spec

SPEC = """
name = "fig-radial"
[cascade]
method = "exact"
levels = 12
bins = 100
log10_range = [-10.0, 10.0]
[nebula]
region = "inner"
alpha = [1e-4, 1e-3]
F_rho = [1, 10]
A_ratio = [1, 3]
F_beta = [1, 0.1]
thresholds = ["nominal", "relaxed"]
[nebula.radial]
a_au = [1, 3, 10, 25]
r_p_cm = [0.3, 3]
{goal}
"""


@pytest.fixture(scope="module")
def radial_runs(tmp_path_factory, dask_inproc):
    """``{"no-goal": store, "goal": store}``: tiny finished radial runs."""
    from pipeline.sweep.runner import run_sweep

    root = tmp_path_factory.mktemp("radial-fig")
    out = {}
    for name, goal in (("no-goal", ""), ("goal", "M_goal_earth_per_au2 = 0.05")):
        text = SPEC.format(goal=goal).replace("fig-radial", f"fig-radial-{name}")
        report = run_sweep(parse_spec(text), root, catalog_dir=root / "catalog", client=dask_inproc)
        out[name] = report.store
    return out


def _gids(fig, gid):
    return [a for ax in fig.axes for a in ax.get_children() if a.get_gid() == gid]


def test_the_figure_has_a_column_per_radius_and_the_bands_in_the_run_colours(radial_runs):
    ds = xr.open_zarr(str(radial_runs["no-goal"]), group="radial", chunks=None)
    fig = radial_fig.radial_figure(ds, "nominal")
    assert len(fig.axes) == 2 * 2  # two rows (D_peak, formation time) x two radii
    titles = [ax.get_title() for ax in fig.axes[:2]]
    assert titles == ["r_p = 0.3 cm", "r_p = 3 cm"]
    # one median line and one band per F_rho in each panel, in the encoding's colours
    medians = _gids(fig, radial_fig.GID_MEDIAN)
    assert len(medians) == 4 * 2
    colours = set(f_rho_colours([1.0, 10.0]).values())
    assert {to_hex(m.get_color()) for m in medians} == {c.lower() for c in colours}
    assert len(_gids(fig, radial_fig.GID_BAND)) == 4 * 2
    # HC20's two regions shaded in every panel
    assert len(_gids(fig, radial_fig.GID_REGION)) == 4 * 2
    # the medians are the data's: D_peak of r_p = 3 cm, F_rho = 10 at each distance
    top_right = [m for m in _gids(fig, radial_fig.GID_MEDIAN) if m.axes is fig.axes[1]]
    cell = ds.sel(threshold="nominal", r_p_cm=3.0, F_rho=10.0)
    d = cell["D_peak_km"].transpose("a_au", ...).values.reshape(4, -1)
    ok = cell["has_admissible_peak"].transpose("a_au", ...).values.reshape(4, -1)
    expected = [np.median(d[i][ok[i]]) if ok[i].any() else np.nan for i in range(4)]
    drawn = [m for m in top_right if to_hex(m.get_color()) == f_rho_colours([1, 10])[10.0].lower()]
    np.testing.assert_allclose(drawn[0].get_ydata(), expected, rtol=1e-12)
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "forming undefined (no goal rule)" in labels and "HC20's regions" in labels


def test_forming_markers_follow_the_goal(radial_runs):
    ds = xr.open_zarr(str(radial_runs["goal"]), group="radial", chunks=None)
    fig = radial_fig.radial_figure(ds, "relaxed")
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "none forming" in labels and "some forming" in labels


def test_cascade_plot_kind_and_the_report(radial_runs, figure_runs, monkeypatch):
    from pipeline.figures import SelectionError, make_figure
    from pipeline.figures import report as report_module
    from pipeline.figures.kinds import Drawn
    from pipeline.figures.report import render_report
    from pipeline.store.reader import RunReader

    with RunReader(radial_runs["no-goal"]) as reader:
        drawn = make_figure("radial", reader, {})
        assert drawn.chosen == {"threshold": "nominal"} and drawn.notes
        with pytest.raises(SelectionError, match="--threshold strict"):
            make_figure("radial", reader, {"threshold": "strict"})
    with (
        RunReader(figure_runs["exact"]) as reader,
        pytest.raises(SelectionError, match="no radial results"),
    ):
        make_figure("radial", reader, {})

    # the report draws the radial kind for a radial run only (each figure stubbed: the
    # report's figures are tests/figures/test_report.py's)
    asked: list[str] = []

    def stub(kind, reader, selectors):
        asked.append(kind)
        return Drawn(drawn.figure, kind)

    monkeypatch.setattr(report_module, "make_figure", stub)
    for store, radial_kind in ((radial_runs["no-goal"], True), (figure_runs["exact"], False)):
        asked.clear()
        with RunReader(store) as reader:
            html = render_report(reader)
        assert ("radial" in asked) is radial_kind and ('id="fig-radial"' in html) is radial_kind
        assert "peaks" in asked
