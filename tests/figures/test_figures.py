"""The six figure kinds on small real runs: assertions on the artists, not only on files."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import xarray as xr
from matplotlib.figure import Figure

from pipeline.figures import (
    concentration_figure,
    diameter_scale_figure,
    imf_figure,
    joint_pdf_figure,
    make_figure,
    peak_scatter_figure,
    settling_figure,
)
from pipeline.figures.peaks import PLAUSIBLE_BAND, greyed_legend_labels
from pipeline.model import concentration, concentration_query, drag, nebula, thresholds
from pipeline.model.constants import KM, PHI_LIMIT
from pipeline.model.grid import BinGrid
from pipeline.store.reader import open_reader

METHODS = ("montecarlo", "exact")
INNER = nebula.region("inner")


def by_gid(fig: Figure, gid: str) -> list:
    return [a for a in fig.findobj() if a.get_gid() == gid]


def forming_combination(reader, **fixed):
    rows = reader.forming_combinations(**fixed)
    assert len(rows), "the fixture run must form planetesimals somewhere"
    row = rows.iloc[0]
    return reader.combination(
        **{d: row[d] for d in ("St_L", "alpha", "F_rho", "A_ratio", "F_beta", "threshold")}
    )


# ------------------------------------------------------------------ joint-pdf (HC20 Fig. 2a)


@pytest.mark.parametrize("method", METHODS)
def test_joint_pdf_thresholds_sit_where_the_model_puts_them(figure_runs, method):
    reader = open_reader(figure_runs[method])
    c = forming_combination(reader, threshold="relaxed")
    N = 9
    fig = joint_pdf_figure(reader.probability_plane(c.St_L, N), c, params=reader.model_parameters)
    a = INNER.a_cm
    phi2 = float(thresholds.ram_pressure_threshold(N, c.alpha, c.F_rho, c.F_beta, a, 1 / 3))
    s_min = float(thresholds.minimum_enstrophy(N))
    k1 = float(thresholds.rotation_threshold_coefficient(N, c.F_rho, a, 1 / 3))
    (line2,) = by_gid(fig, "threshold-Phi_2")
    np.testing.assert_allclose(line2.get_ydata(), phi2, rtol=1e-12)
    (line_s,) = by_gid(fig, "threshold-S_min")
    np.testing.assert_allclose(line_s.get_xdata(), s_min, rtol=1e-12)
    (line1,) = by_gid(fig, "threshold-Phi_1")
    x, y = np.asarray(line1.get_xdata()), np.asarray(line1.get_ydata())
    np.testing.assert_allclose(y / x, k1, rtol=1e-12)
    # the shaded region satisfies all three conditions (and touches Phi = max(Phi_1, Phi_2))
    (region,) = by_gid(fig, "forming-region")
    verts = np.concatenate([p.vertices for p in region.get_paths()])
    S, Phi = verts[:, 0], verts[:, 1]
    assert (s_min * (1 - 1e-12) <= S).all()
    assert (Phi >= np.maximum(k1 * S, phi2) * (1 - 1e-9)).all()
    assert np.isclose(Phi.min(), max(k1 * s_min, phi2), rtol=1e-9)
    ax = fig.axes[0]
    assert ax.get_xscale() == "log" and "enstrophy" in ax.get_xlabel()
    assert "Phi" in ax.get_ylabel()


def test_joint_pdf_contours_follow_phi_equals_C_mean_phi(figure_runs):
    reader = open_reader(figure_runs["exact"])
    c = forming_combination(reader)
    plane = reader.probability_plane(c.St_L, 6)
    fig = joint_pdf_figure(plane, c, params=reader.model_parameters)
    contour = next(a for a in fig.axes[0].get_children() if hasattr(a, "levels"))
    # the densest contour band encloses the most probable bin, at Phi = <Phi> C
    mean_phi = float(nebula.mean_mass_loading(c.St_L, c.alpha, c.A_ratio))
    i, j = np.unravel_index(np.argmax(plane.values), plane.shape)
    Phi_peak = mean_phi * 10.0 ** plane["log10_C"].values[i]
    S_peak = 10.0 ** plane["log10_S"].values[j]
    top_paths = contour.get_paths()[-1]
    assert top_paths.vertices.size
    verts = top_paths.vertices
    assert verts[:, 0].min() <= S_peak * 1.6 and verts[:, 0].max() >= S_peak / 1.6
    assert verts[:, 1].min() <= Phi_peak * 1.6 and verts[:, 1].max() >= Phi_peak / 1.6


# ------------------------------------------------------------------ imf (HC20 Fig. 2b)


@pytest.mark.parametrize("method", METHODS)
def test_imf_peak_marker_and_the_levels_above_the_limit(figure_runs, method):
    reader = open_reader(figure_runs[method])
    raw = xr.open_zarr(figure_runs[method], group="imf").load()
    rows = reader.forming_combinations()
    # prefer a combination with some levels above the mass-loading limit
    best = None
    for _, row in rows.iterrows():
        sel = {d: row[d] for d in ("St_L", "alpha", "F_rho", "A_ratio", "F_beta", "threshold")}
        sub = raw.sel(sel)
        n_above = int(((sub["Phibar"] > PHI_LIMIT) & (sub["I_P"] > 0)).sum())
        if best is None or n_above > best[1]:
            best = (sel, n_above)
    sel, n_above = best
    sub = raw.sel(sel)
    fig = imf_figure(reader.imf_curve(**sel))
    (peak,) = by_gid(fig, "imf-peak")
    assert peak.get_xdata()[0] == float(sub["D_peak_km"])
    assert peak.get_ydata()[0] == float(sub["I_P_peak"])
    (above,) = by_gid(fig, "imf-above-limit")
    (within,) = by_gid(fig, "imf-within-limit")
    assert len(above.get_xdata()) == n_above
    assert above.get_markerfacecolor() == "none"
    n_within = int(((sub["Phibar"] <= PHI_LIMIT) & (sub["I_P"] > 0)).sum())
    assert len(within.get_xdata()) == n_within
    np.testing.assert_array_equal(
        np.sort(np.concatenate([within.get_ydata(), above.get_ydata()])),
        np.sort(sub["I_P"].values[sub["I_P"].values > 0]),
    )


def test_imf_without_a_peak_says_so(figure_runs):
    reader = open_reader(figure_runs["montecarlo"])
    peaks = reader.peaks()
    flat = peaks[["forms", "in_budget"]].to_dataframe().reset_index()
    row = flat[flat["in_budget"] & ~flat["forms"]].iloc[0]
    sel = {d: row[d] for d in ("St_L", "alpha", "F_rho", "A_ratio", "F_beta", "threshold")}
    fig = imf_figure(reader.imf_curve(**sel))
    assert not by_gid(fig, "imf-peak")
    assert any("no level forms" in t.get_text() for t in fig.axes[0].texts)


# ------------------------------------------------------------------ peaks (HC20 Figs. 3-8)


def _symbols(ax):
    """(x, y, line) of every drawn peak symbol of a panel (trusted and flagged)."""
    out = []
    for line in ax.lines:
        if line.get_gid() in ("peaks", "peaks-flagged"):
            for x, y in zip(line.get_xdata(), line.get_ydata(), strict=True):
                out.append((float(x), float(y), line))
    return out


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("panels", ["alpha", "St_L", "threshold"])
def test_peak_scatter_puts_D_peak_horizontal_one_symbol_per_peak(figure_runs, method, panels):
    reader = open_reader(figure_runs[method])
    raw = xr.open_zarr(figure_runs[method], group="imf").load()
    fixed = {} if panels == "threshold" else {"threshold": "nominal"}
    fig = peak_scatter_figure(
        reader.peaks(**fixed), panels=panels, band=PLAUSIBLE_BAND, frame="paper"
    )
    visible = [ax for ax in fig.axes if ax.get_visible()]
    values = list(raw[panels].values)
    assert len(visible) == len(values)
    for ax, value in zip(visible, values, strict=True):
        sub = raw.sel({panels: value, **fixed})
        forms = sub["has_admissible_peak"].values
        over = sub["over_mass_limit"].values
        D, M = sub["D_peak_km"].values, sub["Mdot_ratio"].values
        # HC20 §3.1: D_peak horizontal, Mdot_pa/Mdot_goal vertical
        expected = sorted(zip(D[forms], M[forms], strict=True))
        drawn = _symbols(ax)
        np.testing.assert_array_equal(
            np.array(sorted((x, y) for x, y, _ in drawn)).reshape(-1, 2),
            np.array(expected).reshape(-1, 2),
        )
        flagged = sorted((x, y) for x, y, line in drawn if line.get_gid() == "peaks-flagged")
        assert flagged == sorted(zip(D[forms & over], M[forms & over], strict=True))
        for _, _, line in drawn:  # flagged peaks are drawn faint, trusted ones opaque
            assert line.get_alpha() == (0.35 if line.get_gid() == "peaks-flagged" else 1.0)
        # "plausible" counts the HC20 definition, computed here from the stored variables
        inside = (D >= 0.3) & (D <= 3000) & (M >= 1e-6) & (M <= 1e6)
        plausible = forms & ~over & (M >= 1e-2) & (M <= 1e2) & inside
        assert f"\n{int(plausible.sum())} plausible" in ax.get_title()
        # HC20's fixed ranges, the same in every panel and every run
        assert ax.get_xlim() == pytest.approx((0.3, 3000.0))
        assert ax.get_ylim() == pytest.approx((1e-6, 1e6))
        assert ax.get_xscale() == ax.get_yscale() == "log"
        (band,) = [p for p in ax.patches if p.get_gid() == "plausible-band"]
        box = band.get_bbox()  # axhspan: y in data coordinates, x spans the axes
        assert np.isclose(box.y0, 1e-2) and np.isclose(box.y1, 1e2)
        off = [ln for ln in ax.lines if ln.get_gid() == "peaks-off-scale"]
        assert sum(len(ln.get_xdata()) for ln in off) == int((forms & ~inside).sum())
    assert "D_{peak}" in visible[-1].get_xlabel() and "[km]" in visible[-1].get_xlabel()
    assert "M_{goal}" in visible[0].get_ylabel()


def test_peak_scatter_encoding_legend_and_greyed_entries(figure_runs):
    reader = open_reader(figure_runs["exact"])
    peaks = reader.peaks(threshold="relaxed")
    # (HC20's frame: this run has symbols outside it, whose values the legend greys out)
    fig = peak_scatter_figure(peaks, panels="alpha", band=PLAUSIBLE_BAND, frame="paper")
    lines = [ln for ax in fig.axes for ln in ax.lines if ln.get_gid() in ("peaks", "peaks-flagged")]
    colour_of, marker_of, fill_of, size_of = {}, {}, {}, {}
    for ax, alpha in zip(fig.axes, peaks["alpha"].values, strict=True):
        flat = peaks.sel(alpha=alpha).stack(p=("St_L", "F_rho", "A_ratio", "F_beta"))
        for x, y, line in _symbols(ax):
            hits = np.flatnonzero(
                (flat["D_peak_km"].values == x) & (flat["Mdot_ratio"].values == y)
            )
            if len(hits) != 1:  # two combinations with the same peak: cannot tell which
                continue
            i = int(hits[0])
            labels = {d: float(flat[d].values[i]) for d in ("F_rho", "A_ratio", "F_beta", "St_L")}
            colour_of.setdefault(labels["F_rho"], set()).add(line.get_color())
            marker_of.setdefault(labels["A_ratio"], set()).add(line.get_marker())
            fill_of.setdefault(labels["F_beta"], set()).add(line.get_fillstyle())
            size_of.setdefault(labels["St_L"], set()).add(line.get_markersize())
    assert lines
    for table in (colour_of, marker_of, fill_of, size_of):  # one style per value, all different
        assert all(len(v) == 1 for v in table.values()), table
        assert len({next(iter(v)) for v in table.values()}) == len(table), table
    assert fill_of[1.0] == {"full"} and fill_of[0.1] == {"none"}
    sizes = [next(iter(size_of[s])) for s in sorted(size_of)]
    assert sizes == sorted(sizes)  # larger St_L, larger symbol
    # the legend lists every value of every encoded dimension ...
    (legend,) = fig.legends
    texts = [t.get_text() for t in legend.get_texts()]
    for d, name in (("F_rho", "F_rho"), ("A_ratio", "A/A_o"), ("F_beta", "F_beta")):
        for v in peaks[d].values:
            assert f"{name} = {float(v):g}" in texts
    for v in peaks["St_L"].values:
        assert f"St_L = {float(v):g}" in texts
    assert len(texts) == len(set(texts))  # no two entries alike
    # ... and greys out exactly the values with no symbol inside the plotted range
    D, M = peaks["D_peak_km"], peaks["Mdot_ratio"]
    inside = peaks["forms"] & (D >= 0.3) & (D <= 3000) & (M >= 1e-6) & (M <= 1e6)
    expected = set()
    for d, name in (
        ("F_rho", "F_rho"),
        ("A_ratio", "A/A_o"),
        ("F_beta", "F_beta"),
        ("St_L", "St_L"),
    ):
        for v in peaks[d].values:
            if not bool(inside.sel({d: v}).any()):
                expected.add(f"{name} = {float(v):g}")
    assert set(greyed_legend_labels(fig)) == expected
    # A/A_o = 30 exists only with F_rho = 1 here: F_rho = 10 alone never produces it
    fig10 = peak_scatter_figure(
        reader.peaks(threshold="relaxed", F_rho=10),
        panels="alpha",
        band=PLAUSIBLE_BAND,
        frame="paper",
    )
    assert "A/A_o = 30" in greyed_legend_labels(fig10)


def test_peak_scatter_error_bars_only_for_monte_carlo(figure_runs):
    from pipeline.figures.kinds import peaks_dataset

    counts = {}
    for method in METHODS:
        reader = open_reader(figure_runs[method])
        fig = peak_scatter_figure(
            peaks_dataset(reader, threshold="relaxed"), panels="St_L", band=PLAUSIBLE_BAND
        )
        bars = [c for ax in fig.axes for c in ax.containers if c.get_label() == "_peaks-errorbars"]
        counts[method] = sum(len(c.lines[0].get_xdata()) for c in bars)
    raw = xr.open_zarr(figure_runs["montecarlo"], group="imf").load().sel(threshold="relaxed")
    has_error = np.isfinite(raw["D_peak_km_stderr"]) | np.isfinite(raw["Mdot_ratio_stderr"])
    assert counts["exact"] == 0  # the exact solver has no sampling error
    assert counts["montecarlo"] == int((raw["has_admissible_peak"] & has_error).sum()) > 0


def test_threshold_panels_print_alpha_by_each_symbol(figure_runs):
    reader = open_reader(figure_runs["exact"])
    drawn = make_figure("peaks", reader, {"panels": "threshold"})
    assert {"F_rho", "A_ratio"} <= set(drawn.chosen)  # HC20 Fig. 4 shows one pair
    for ax in drawn.figure.axes:
        (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
        inside = [(x, y) for x, y, _ in _symbols(ax) if x0 <= x <= x1 and y0 <= y <= y1]
        labels = [t for t in ax.texts if t.get_gid() == "peaks-alpha-label"]
        assert len(labels) == len(inside)
        assert {t.get_text() for t in labels} <= {"1e-4", "1e-3"}


# ------------------------------------------------------------------ concentration (HC20 Fig. 10)


def test_concentration_curves_are_the_exact_marginal_exceedance():
    grid = BinGrid(400, -10.0, 10.0)
    fig = concentration_figure([0.04], [1e-4, 1e-3], [100.0, 1000.0], INNER, grid)
    for alpha in (1e-4, 1e-3):
        for ell in (100.0, 1000.0):
            (line,) = by_gid(fig, f"Fp-St_L=0.04-alpha={alpha:g}-ell={ell:g}")
            L = float(nebula.largest_eddy_scale(INNER.a_cm, alpha))
            N = round(3 * np.log2(L / (ell * KM)))
            F = concentration.mass_weighted_exceedance(
                grid, concentration_query.exact_c_marginal(0.04, N, grid)
            )
            keep = np.isfinite(F) & (F >= 1e-6)
            np.testing.assert_allclose(line.get_xdata(), 10.0 ** grid.centers[keep])
            np.testing.assert_allclose(line.get_ydata(), F[keep])
            # each curve's legend entry names its scale, alpha and level (the mapping is the
            # same in every panel: the level depends on alpha and l, not on St_L)
            assert line.get_label() == f"l = {ell:g} km, alpha = {alpha:g} (N = {N})"
    assert fig.axes[0].get_title().startswith("St_L = 0.04, r_p = ")  # HC20 Fig. 10 gives r_p
    assert fig.axes[0].get_xlabel().startswith("concentration factor C")


def test_concentration_rejects_a_scale_above_the_largest_eddy():
    with pytest.raises(ValueError, match="exceeds the largest eddy"):
        concentration_figure([0.04], [1e-4], [1e7], INNER, BinGrid(100, -10.0, 10.0))


# ------------------------------------------------------------------ settling (HC20 Fig. 11)


def test_settling_factor_is_sqrt_one_plus_St_over_alpha():
    r = np.logspace(-3, 2, 50)
    fig = settling_figure([1e-4, 1e-3], INNER, F_rho=3.0, r_cm=r, mark_St_L=[0.01])
    a = INNER.a_cm
    for alpha in (1e-4, 1e-3):
        (line,) = by_gid(fig, f"settling-alpha={alpha:g}")
        y = np.asarray(line.get_ydata())
        St = (y**2 - 1.0) * alpha
        # inverting the drag law gives back the radii drawn (an independent path)
        r_back = drag.particle_radius_from_stokes(St, a, 3.0)
        np.testing.assert_allclose(r_back, r, rtol=1e-8)
    (mark,) = by_gid(fig, "St_L=0.01")
    np.testing.assert_allclose(
        mark.get_xdata()[0], drag.particle_radius_from_stokes(0.01, a, 3.0), rtol=1e-12
    )


# ------------------------------------------------------------------ diameter (HC20 Fig. 9)


@pytest.mark.parametrize("method", METHODS)
def test_diameter_curves_and_contours(figure_runs, method):
    reader = open_reader(figure_runs[method])
    c = forming_combination(reader)
    marginals = reader.c_marginals(c.St_L)
    fig = diameter_scale_figure(marginals, c, params=reader.model_parameters, peak=(1e5, 100.0))
    N = np.arange(1, 13, dtype=float)
    a = INNER.a_cm
    L = float(nebula.largest_eddy_scale(a, c.alpha))
    l = L * 2.0 ** (-N / 3.0)
    rho_g = float(nebula.gas_density(a, c.F_rho))

    def D(phi):
        return (6.0 * phi * rho_g * l**3 / (np.pi * 2.0)) ** (1.0 / 3.0) / KM

    phi2 = thresholds.ram_pressure_threshold(N, c.alpha, c.F_rho, c.F_beta, a, c.f_2)
    mean_phi = float(nebula.mean_mass_loading(c.St_L, c.alpha, c.A_ratio))
    for gid, expected in (
        ("D-ram-pressure-min", D(phi2)),
        ("D-mass-loading-max", D(100.0)),
        ("D-unclustered", D(mean_phi)),
    ):
        (line,) = by_gid(fig, gid)
        np.testing.assert_allclose(line.get_xdata(), l / KM, rtol=1e-12)
        np.testing.assert_allclose(line.get_ydata(), expected, rtol=1e-12)
    (peak,) = by_gid(fig, "D-imf-peak")
    assert (peak.get_xdata()[0], peak.get_ydata()[0]) == (1e5, 100.0)
    contour = next(a for a in fig.axes[0].get_children() if hasattr(a, "levels"))
    # the most probable C at the deepest level lies inside the top contour band
    verts = np.concatenate([p.vertices for p in contour.get_paths()[-2:] if p.vertices.size])
    assert verts[:, 0].min() <= l[-1] * 1.01


def test_make_figure_defaults_prefer_a_forming_trusted_combination(figure_runs):
    reader = open_reader(figure_runs["exact"])
    drawn = make_figure("imf", reader, {"St_L": [0.04]})
    assert "St_L" not in drawn.chosen and set(drawn.chosen) == {
        "alpha",
        "F_rho",
        "A_ratio",
        "F_beta",
        "threshold",
    }
    sel = {"St_L": 0.04, **drawn.chosen}
    assert sel["threshold"] == "nominal"  # the variant `peaks` draws: one default everywhere
    rows = reader.forming_combinations(St_L=0.04, threshold="nominal")
    ratio = rows["Mdot_ratio"]
    trusted = rows[~rows["over_mass_limit"] & (ratio >= 1e-2) & (ratio <= 1e2)]
    best = trusted.iloc[int(np.argmin(np.abs(np.log10(trusted["Mdot_ratio"]))))]
    assert all(best[d] == v for d, v in sel.items())
    joint = make_figure("joint-pdf", reader, {"St_L": [0.04]})
    assert joint.chosen["level"] == int(reader.imf_curve(**sel)["N_peak"])


def test_monte_carlo_defaults_are_well_sampled_or_say_why_not(figure_runs, monkeypatch):
    from pipeline.analysis import default_case

    reader = open_reader(figure_runs["montecarlo"])
    raw = xr.open_zarr(figure_runs["montecarlo"], group="imf").load()
    n = raw["n_region_samples"].where(raw["has_admissible_peak"], 0)
    most = int(n.max())
    assert 0 < most < 100  # the tiny run: no combination reaches the 100 samples required
    drawn = make_figure("imf", reader, {})
    warning = [t for t in drawn.figure.texts if t.get_gid() == "sampling-warning"]
    assert len(warning) == 1 and "100 Monte-Carlo samples" in warning[0].get_text()
    # with a requirement the run can meet, the default meets it, and no warning is drawn
    monkeypatch.setattr(default_case, "MIN_REGION_SAMPLES", most)
    drawn = make_figure("imf", reader, {})
    labels = {
        d: drawn.chosen[d] for d in ("St_L", "alpha", "F_rho", "A_ratio", "F_beta", "threshold")
    }
    assert int(n.sel(labels)) >= most
    assert not [t for t in drawn.figure.texts if t.get_gid() == "sampling-warning"]


def test_library_uses_no_pyplot():
    code = (
        "import sys; from pipeline.figures import settling_figure; "
        "from pipeline.model import nebula; "
        "settling_figure([1e-4], nebula.region('inner')).savefig('/dev/null', format='png'); "
        "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
