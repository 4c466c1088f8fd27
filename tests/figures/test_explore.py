"""`cascade explore`: what the interactive page embeds, checked against the store (no browser).

The browser half (filters, selection, tooltip, no network, no console error) is
tests/figures/test_explore_browser.py.
"""

from __future__ import annotations

import itertools
import json
import re
import shutil
from html.parser import HTMLParser

import numpy as np
import pytest
import xarray as xr

from pipeline.cli import main
from pipeline.figures._common import coarsen
from pipeline.figures.explore import (
    MODEL_NAMES,
    PLANE_DECADES,
    PLAUSIBLE_BAND,
    default_explorer_path,
    explorer_data,
    explorer_link_html,
    render_explorer,
)
from pipeline.figures.joint_pdf import threshold_values
from pipeline.store.reader import SELECTOR_DIMS, UNRESTRICTED_VARIABLES, open_reader

PARAMS = ("St_L", "alpha", "F_rho", "A_ratio", "F_beta")


@pytest.fixture(scope="module", params=["montecarlo", "exact"])
def run(request, figure_runs):
    reader = open_reader(figure_runs[request.param])
    return request.param, reader, explorer_data(reader)


def _key(row) -> tuple:
    return (*tuple(float(row[d]) for d in PARAMS), str(row["threshold"]))


def _point_keys(data) -> list[tuple]:
    p = data.points
    return [
        (*tuple(float(p[d][k]) for d in PARAMS), p["threshold"][k]) for k in range(len(p["combo"]))
    ]


def _peak_table(raw: xr.Dataset):
    """One row per combination with an IMF peak, from the stored variables alone: a trusted
    peak (``has_admissible_peak``), or where every forming level is over the mass-loading limit
    (``over_mass_limit``) the unrestricted peak, whose values replace the peak columns there
    (its mass is the clump mass ``M_g`` at its level)."""
    table = raw.drop_dims("N").to_dataframe().reset_index()
    over = table["in_budget"].to_numpy(dtype=bool) & table["over_mass_limit"].to_numpy(dtype=bool)
    for peak, unrestricted in (
        ("D_peak_km", "D_peak_unrestricted_km"),
        ("Mdot_ratio", "Mdot_ratio_unrestricted"),
        ("N_peak", "N_peak_unrestricted"),
        ("Phibar_peak", "Phibar_peak_unrestricted"),
    ):
        table.loc[over, peak] = table.loc[over, unrestricted]
    for i in np.flatnonzero(over):
        row = table.iloc[i]
        sel = {d: row[d] for d in SELECTOR_DIMS}
        stored = raw.sel(sel).sel(N=int(row["N_peak"]))
        table.loc[i, "M_peak_g"] = float(stored["M_g"])
        table.loc[i, "I_P_peak"] = float(stored["I_P"])
    table["over_mass_limit"] = over
    return table[table["has_admissible_peak"].to_numpy(dtype=bool) | over]


def test_every_forming_combination_is_one_point_with_its_peak(run, figure_runs):
    method, reader, data = run
    raw = xr.open_zarr(figure_runs[method], group="imf").load()
    forming = _peak_table(raw)
    # the fixture runs: the exact one has 52 combinations with a peak (14 of them only over the
    # mass-loading limit), the small Monte-Carlo one 1
    assert len(forming) >= (1 if method == "montecarlo" else 20)
    if method == "exact":
        assert 0 < forming["over_mass_limit"].sum() < len(forming)
    expected = {_key(r): r for _, r in forming.iterrows()}
    keys = _point_keys(data)
    assert len(keys) == len(set(keys)) == len(expected)
    p = data.points
    for k, key in enumerate(keys):
        row = expected[key]
        assert p["D_peak_km"][k] == pytest.approx(row["D_peak_km"], rel=1e-12)
        assert p["Mdot_ratio"][k] == pytest.approx(row["Mdot_ratio"], rel=1e-12)
        assert p["r_p_cm"][k] == pytest.approx(row["r_p_cm"], rel=1e-12)
        assert p["N_peak"][k] == int(row["N_peak"])
        assert (p["over"][k] == "yes") == bool(row["over_mass_limit"])
        assert p["M_peak_g"][k] == pytest.approx(row["M_peak_g"], rel=1e-12)
        assert p["I_P_peak"][k] == pytest.approx(row["I_P_peak"], rel=1e-12)
        assert (p["peak_kind"][k] == "trusted") == (not row["over_mass_limit"])
        # each i_<dim> indexes the value in the run's axis (what the check boxes filter on)
        for d in SELECTOR_DIMS:
            axis_value = reader.axes[d][p[f"i_{d}"][k]]
            assert axis_value == (key[-1] if d == "threshold" else key[PARAMS.index(d)])
        if row["over_mass_limit"]:  # the errors are those of a trusted peak: none here
            assert "±" not in p["D_text"][k] + p["M_text"][k]
            assert "unrestricted peak above the mass-loading limit" in p["flags"][k]
        elif method == "montecarlo":
            se = row["D_peak_km_stderr"]
            assert f"± {se:.2g}" in p["D_text"][k] or not np.isfinite(se)
        else:
            assert "±" not in p["D_text"][k] + p["M_text"][k]
    assert data.has_errors == (method == "montecarlo")


def test_each_points_imf_slice_is_the_stored_imf_where_it_forms(run, figure_runs):
    method, _reader, data = run
    raw = xr.open_zarr(figure_runs[method], group="imf")
    p, lev = data.points, data.levels
    for k in range(len(p["combo"])):
        sel = {d: (p[d][k] if d != "threshold" else p["threshold"][k]) for d in SELECTOR_DIMS}
        stored = raw.sel(sel).load()
        I_P = stored["I_P"].values
        D = stored["D_km"].values
        drawn = np.isfinite(D) & (I_P > 0)
        s, n = p["imf_start"][k], p["imf_count"][k]
        assert n == drawn.sum() > 0
        np.testing.assert_array_equal(lev["N"][s : s + n], stored["N"].values[drawn])
        np.testing.assert_allclose(lev["I_P"][s : s + n], I_P[drawn], rtol=1e-6)
        np.testing.assert_allclose(lev["D_km"][s : s + n], D[drawn], rtol=1e-6)
        np.testing.assert_allclose(lev["Phibar"][s : s + n], stored["Phibar"].values[drawn],
                                   rtol=1e-6)  # fmt: skip
        if method == "montecarlo":
            np.testing.assert_allclose(
                lev["I_P_stderr"][s : s + n], stored["I_P_stderr"].values[drawn], rtol=1e-6
            )
        # the peak level is one of the drawn levels, at the stored peak diameter
        at = np.flatnonzero(lev["N"][s : s + n] == p["N_peak"][k])
        assert at.size == 1
        assert lev["D_km"][s + at[0]] == pytest.approx(p["D_peak_km"][k], rel=1e-6)
    assert "I_P_stderr" in lev if method == "montecarlo" else "I_P_stderr" not in lev


def test_thresholds_are_those_of_the_joint_pdf_figure_at_the_peak_level(run):
    _method, reader, data = run
    p = data.points
    for k in range(0, len(p["combo"]), 3):
        sel = {d: (p[d][k] if d != "threshold" else p["threshold"][k]) for d in SELECTOR_DIMS}
        th = threshold_values(
            reader.combination(**sel), int(p["N_peak"][k]), params=reader.model_parameters
        )
        assert 10 ** p["log10_mean_phi"][k] == pytest.approx(th["mean_phi"], rel=1e-12)
        assert 10 ** p["log10_phi1_over_S"][k] == pytest.approx(th["phi1_over_S"], rel=1e-12)
        assert 10 ** p["log10_phi2"][k] == pytest.approx(th["phi2"], rel=1e-12)
        assert 10 ** p["log10_s_min"][k] == pytest.approx(th["s_min"], rel=1e-12)


def test_planes_decode_to_the_stored_probability_density(run):
    _method, reader, data = run
    p, planes = data.points, data.planes
    pairs = {(float(s), int(n)) for s, n in zip(p["St_L"], p["N_peak"], strict=True)}
    assert len(planes["q"]) == len(pairs)  # one plane per distinct (St_L, N_peak)
    for k in range(len(planes["q"])):
        St_L, N = float(planes["St_L"][k]), int(planes["N"][k])
        assert (St_L, N) in pairs
        P = reader.probability_plane(St_L, N).transpose("log10_C", "log10_S").values
        c = reader.probability_plane(St_L, N)["log10_C"].values
        # the fixture grid (100 bins) fits PLANE_BINS unchanged: no block sums
        P, _ = coarsen(P.astype(np.float64), 0, c, 100)
        width = (reader.grid.log10_max - reader.grid.log10_min) / reader.grid.bins
        with np.errstate(divide="ignore"):
            density = np.log10(P / width**2)
        q = planes["q"][k]
        assert q.shape == data.plane_bins == P.shape
        top = planes["top"][k]
        assert top == pytest.approx(np.nanmax(density[np.isfinite(density)]), abs=1e-9)
        step = PLANE_DECADES / 254
        shown = q > 0
        np.testing.assert_array_equal(shown, np.isfinite(density) & (density >= top - 12.0))
        decoded = top - PLANE_DECADES + (q[shown].astype(np.float64) - 1) * step
        assert np.max(np.abs(decoded - density[shown])) <= step / 2 + 1e-9
    # every point's plane is its own (St_L, N_peak)
    for k in range(len(p["combo"])):
        j = p["plane"][k]
        assert (float(planes["St_L"][j]), int(planes["N"][j])) == (p["St_L"][k], p["N_peak"][k])


def _legend_colours(fig) -> dict[float, str]:
    """``{F_rho: colour}`` of a peaks figure's legend entries ``F_rho = X``."""
    from matplotlib.colors import to_hex

    legend = fig.legends[0]
    return {
        float(text.get_text().split("= ")[1]): to_hex(handle.get_color())
        for text, handle in zip(legend.get_texts(), legend.legend_handles, strict=True)
        if text.get_text().startswith("F_rho = ")
    }


def test_encodings_follow_the_peaks_figure(run):
    from pipeline.figures import peaks
    from pipeline.figures.encoding import f_rho_colours

    _, reader, data = run
    p = data.points
    assert PLAUSIBLE_BAND == peaks.PLAUSIBLE_BAND
    # the F_rho colours are those the report's peaks figure draws (pipeline.figures.encoding)
    band = reader.model_parameters.rate_band
    figure = _legend_colours(peaks.peak_scatter_figure(reader.peaks(), band=band))
    assert figure == {float(f): c.lower() for f, c in f_rho_colours(data.axes["F_rho"]).items()}
    assert 10.0 in figure  # (the value the issue saw pale yellow-green in the explorer)
    for f, c in zip(p["F_rho"], p["line_color"], strict=True):
        assert c.lower() == figure[float(f)]
    colour_of: dict[float, str] = {}
    marker_of: dict[float, str] = {}
    for f, a, c, m in zip(p["F_rho"], p["A_ratio"], p["line_color"], p["marker"], strict=True):
        assert colour_of.setdefault(float(f), c) == c  # colour: F_rho alone
        assert marker_of.setdefault(float(a), m) == m  # marker: A/A_o alone
    assert len(set(colour_of.values())) == len(colour_of)
    assert len(set(marker_of.values())) == len(marker_of)

    def whiteness(hex_colour: str) -> int:
        return sum(int(hex_colour[i : i + 2], 16) for i in (1, 3, 5))

    # fill: at the same F_rho, the smaller F_beta is the paler fill
    for f in colour_of:
        by_beta = {
            float(b): whiteness(fc)
            for ff, b, fc in zip(p["F_rho"], p["F_beta"], p["fill_color"], strict=True)
            if ff == f
        }
        betas = sorted(by_beta)
        assert all(by_beta[lo] > by_beta[hi] for lo, hi in itertools.pairwise(betas))
    # size is St_L (as in the figures: pipeline.figures.encoding), growing with it
    size_of: dict[float, float] = {}
    for st, size in zip(p["St_L"], p["size"], strict=True):
        assert size_of.setdefault(float(st), float(size)) == float(size)
    ordered = [size_of[st] for st in sorted(size_of)]
    assert all(lo < hi for lo, hi in itertools.pairwise(ordered))
    if len(ordered) > 1:
        assert ordered[-1] - ordered[0] > 5


class _Tags(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.refs: list[tuple[str, str, str]] = []

    def handle_starttag(self, tag, attrs):
        for k, v in attrs:
            if k in ("src", "href") or (tag == "link"):
                self.refs.append((tag, k, v or ""))


def test_page_is_one_file_with_the_runs_provenance(figure_runs):
    reader = open_reader(figure_runs["montecarlo"])
    text = render_explorer(reader)
    tags = _Tags()
    tags.feed(text)
    assert tags.refs == []  # no script src, no style sheet link, no link at all
    assert '<script type="text/javascript">' in text or "<script>" in text
    attrs = xr.open_zarr(figure_runs["montecarlo"]).attrs
    for key in ("spec_hash", "package_version", "git_revision"):
        assert str(attrs[key]) in text, key
    assert "fig-montecarlo" in text and "montecarlo" in text
    # the document JSON names every model the browser tests and users query
    doc_json = re.search(r'<script type="application/json" id="[^"]+">\s*(.*?)\s*</script>',
                         text, re.S)  # fmt: skip
    assert doc_json is not None
    names = set(re.findall(r'"name":"([^"]+)"', doc_json.group(1)))
    assert set(MODEL_NAMES.values()) <= names, set(MODEL_NAMES.values()) - names
    for d in SELECTOR_DIMS:
        assert f"explore-filter-{d}" in names
    json.loads(doc_json.group(1))


# ------------------------------------------------------------------ command line and report


@pytest.fixture()
def store_copy(figure_runs, tmp_path):
    store = tmp_path / "fig-exact.zarr"
    shutil.copytree(figure_runs["exact"], store)
    return store


def test_cli_writes_beside_the_store_by_default(store_copy, capsys):
    assert main(["explore", str(store_copy)]) == 0
    out = capsys.readouterr().out.strip()
    path = store_copy.with_name("fig-exact-explore.html")
    assert out.startswith(f"explorer: {path} (")
    assert path.stat().st_size > 100_000
    assert default_explorer_path(open_reader(store_copy)) == path


@pytest.mark.parametrize(
    "output, message",
    [
        ("page.png", "the explorer is HTML; give a .html file name"),
        ("missing/page.html", "does not exist"),
    ],
)
def test_cli_bad_output_is_one_line_and_writes_nothing(store_copy, tmp_path, capsys, output,
                                                       message):  # fmt: skip
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(["explore", str(store_copy), "-o", str(tmp_path / output)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("cascade: error: -o ")
    assert message in err
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_cli_not_a_run_is_one_line(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["explore", str(tmp_path / "empty"), "--catalog", str(tmp_path / "cat")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a run store" in err
    assert list((tmp_path / "empty").iterdir()) == []


def test_report_links_the_explorer_only_when_it_exists(store_copy, monkeypatch):
    from pipeline.figures import report
    from pipeline.figures.kinds import SelectionError

    def no_figure(kind, *args, **kwargs):
        raise SelectionError("not drawn in this test")  # the figures are report tests' business

    monkeypatch.setattr(report, "make_figure", no_figure)
    render_report = report.render_report
    reader = open_reader(store_copy)
    assert explorer_link_html(reader) == ""
    assert "-explore.html" not in render_report(reader)
    assert main(["explore", str(store_copy)]) == 0
    link = explorer_link_html(reader)
    assert '<a href="fig-exact-explore.html">' in link
    assert link in render_report(reader)


def test_a_run_where_nothing_forms_still_makes_a_page(figure_runs):
    import dataclasses

    from bokeh.embed import file_html
    from bokeh.resources import INLINE

    from pipeline.figures.explore import build_layout

    data = explorer_data(open_reader(figure_runs["montecarlo"]))
    empty = dataclasses.replace(
        data,
        points={k: v[:0] for k, v in data.points.items()},
        levels={k: v[:0] for k, v in data.levels.items()},
        planes={k: v[:0] for k, v in data.planes.items()},
    )
    text = file_html(build_layout(empty), INLINE, title="nothing forms")
    assert "0&lt;/b&gt; of 0 combinations with an IMF peak shown" in text  # the count, in the JSON


def test_a_store_of_evaluation_version_1_still_makes_its_page(figure_runs, tmp_path):
    """A version-1 store has no unrestricted variables: its peaks over the limit are its stored
    peaks (version 1 kept the global peak and flagged it); here, a version-2 run laid out as
    version 1 (tests/sweep/test_reevaluate.py), whose stored peak is NaN there, so only the trusted
    peaks are drawn, exactly those of the version-2 page."""
    from tests.sweep.test_reevaluate import _as_version_1

    old = open_reader(_as_version_1(figure_runs["exact"], tmp_path))
    assert not any(name in old.peaks() for name in UNRESTRICTED_VARIABLES)
    data = explorer_data(old)
    new = explorer_data(open_reader(figure_runs["exact"]))
    trusted = [k for k, o in enumerate(new.points["over"]) if o == "no"]
    assert 0 < len(trusted) < len(new.points["combo"])
    assert _point_keys(data) == [_point_keys(new)[k] for k in trusted]
    np.testing.assert_array_equal(data.points["D_peak_km"], new.points["D_peak_km"][trusted])
    assert "explore-within-limit" in render_explorer(old)
