"""The six figure kinds on small real runs: assertions on the artists, not only on files."""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest
import xarray as xr
from matplotlib.collections import PathCollection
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


# ------------------------------------------------------------------ 1: joint PDF


@pytest.mark.parametrize("method", METHODS)
def test_joint_pdf_thresholds_sit_where_the_model_puts_them(figure_runs, method):
    reader = open_reader(figure_runs[method])
    c = forming_combination(reader, threshold="relaxed")
    N = 9
    fig = joint_pdf_figure(reader.probability_plane(c.St_L, N), c)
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
    fig = joint_pdf_figure(plane, c)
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


# ------------------------------------------------------------------ 2: IMF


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


# ------------------------------------------------------------------ 3: peaks scatter


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("panels", ["alpha", "St_L", "threshold"])
def test_peak_scatter_has_one_point_per_forming_combination(figure_runs, method, panels):
    reader = open_reader(figure_runs[method])
    raw = xr.open_zarr(figure_runs[method], group="imf").load()
    fixed = {} if panels == "threshold" else {"threshold": "nominal"}
    fig = peak_scatter_figure(reader.peaks(**fixed), panels=panels)
    visible = [ax for ax in fig.axes if ax.get_visible()]
    values = list(raw[panels].values)
    assert len(visible) == len(values)
    for ax, value in zip(visible, values, strict=True):
        sub = raw.sel({panels: value, **fixed})
        forms = sub["forms_planetesimals"].values
        expected = sorted(
            zip(sub["Mdot_ratio"].values[forms], sub["D_peak_km"].values[forms], strict=True)
        )
        colls = [c for c in ax.collections if isinstance(c, PathCollection)]
        got = sorted(tuple(p) for c in colls for p in c.get_offsets())
        assert len(got) == int(forms.sum())
        np.testing.assert_array_equal(
            np.array(got).reshape(-1, 2), np.array(expected).reshape(-1, 2)
        )
        assert f"({int(forms.sum())} forming)" in ax.get_title()
        (band,) = [p for p in ax.patches if p.get_gid() == "plausible-band"]
        box = band.get_bbox()  # x in data coordinates (axvspan: y spans the axes)
        assert np.isclose(box.x0, 1e-2) and np.isclose(box.x1, 1e2)


def test_peak_scatter_encodes_F_rho_A_ratio_F_beta_and_radius(figure_runs):
    reader = open_reader(figure_runs["exact"])
    peaks = reader.peaks(threshold="relaxed", St_L=0.04)
    fig = peak_scatter_figure(peaks, panels="alpha")
    ax = fig.axes[0]
    alpha0 = float(peaks["alpha"].values[0])
    sub = peaks.sel(alpha=alpha0)
    colls = [c for c in ax.collections if isinstance(c, PathCollection)]
    edge_by_F = {}
    for coll in colls:
        for (x, y), face in zip(coll.get_offsets(), coll.get_facecolors(), strict=True):
            hit = sub.where((sub["Mdot_ratio"] == x) & (sub["D_peak_km"] == y), drop=True)
            F_rho = float(hit["F_rho"].values[0])
            F_beta = float(hit["F_beta"].values[0])
            edge_by_F.setdefault(F_rho, set()).add(tuple(np.round(coll.get_edgecolors()[0], 6)))
            # the largest F_beta is filled with the edge colour, the smallest is white
            if F_beta == 1.0:
                np.testing.assert_allclose(face[:3], coll.get_edgecolors()[0][:3])
            else:
                np.testing.assert_allclose(face[:3], 1.0)
    # one colour per F_rho, different between F_rho
    assert all(len(v) == 1 for v in edge_by_F.values())
    assert len({next(iter(v)) for v in edge_by_F.values()}) == len(edge_by_F)
    # larger particles (larger F_rho at fixed St_L) get larger markers
    sizes = {}
    for coll in colls:
        (x, y) = coll.get_offsets()[0]
        hit = sub.where((sub["Mdot_ratio"] == x) & (sub["D_peak_km"] == y), drop=True)
        sizes[float(hit["r_p_cm"].max())] = float(coll.get_sizes()[0])
    radii = sorted(sizes)
    assert [sizes[r] for r in radii] == sorted(sizes[r] for r in radii)
    assert sizes[radii[-1]] > sizes[radii[0]]


# ------------------------------------------------------------------ 4: F_p(>C)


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
            # the level of each scale is said in the panel's title
            said = re.search(r"levels N = ([\d, ]+)", fig.axes[0].get_title()).group(1)
            assert N in {int(x) for x in said.split(",")}
    assert fig.axes[0].get_xlabel().startswith("concentration factor C")


def test_concentration_rejects_a_scale_above_the_largest_eddy():
    with pytest.raises(ValueError, match="exceeds the largest eddy"):
        concentration_figure([0.04], [1e-4], [1e7], INNER, BinGrid(100, -10.0, 10.0))


# ------------------------------------------------------------------ 5: H/h_d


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


# ------------------------------------------------------------------ 6: D against l


@pytest.mark.parametrize("method", METHODS)
def test_diameter_curves_and_contours(figure_runs, method):
    reader = open_reader(figure_runs[method])
    c = forming_combination(reader)
    marginals = reader.c_marginals(c.St_L)
    fig = diameter_scale_figure(marginals, c, peak=(1e5, 100.0))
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
    rows = reader.forming_combinations(St_L=0.04)
    trusted = rows[~rows["over_mass_limit"]]
    best = trusted.iloc[int(np.argmin(np.abs(np.log10(trusted["Mdot_ratio"]))))]
    assert all(best[d] == v for d, v in sel.items())
    joint = make_figure("joint-pdf", reader, {"St_L": [0.04]})
    assert joint.chosen["level"] == int(reader.imf_curve(**sel)["N_peak"])


def test_library_uses_no_pyplot():
    code = (
        "import sys; from pipeline.figures import settling_figure; "
        "from pipeline.model import nebula; "
        "settling_figure([1e-4], nebula.region('inner')).savefig('/dev/null', format='png'); "
        "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
