"""evaluate_stokes against a plain per-combination loop using the brute-force region mask."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.model import constants as const
from pipeline.model import nebula, thresholds
from pipeline.model.evaluation import CombinationGrid, evaluate_stokes
from pipeline.model.grid import BinGrid
from pipeline.model.parameters import ModelParameters
from pipeline.model.region_integrals import region_integrals_bruteforce
from pipeline.model.thresholds import THRESHOLD_VARIANTS, ThresholdVariant

GRID = BinGrid(48, -4.0, 4.0)


def blob_levels(levels: int, seed: int) -> list[tuple[int, np.ndarray]]:
    """Random positive probability grids that widen with N (a stand-in for a cascade)."""
    rng = np.random.default_rng(seed)
    c = GRID.centers
    out = []
    for N in range(1, levels + 1):
        w = 0.15 * N**0.5
        P = np.exp(-(c[:, None] ** 2 + c[None, :] ** 2) / (2 * w * w)) * rng.uniform(
            0.5, 1.5, (GRID.bins, GRID.bins)
        )
        out.append((N, P / P.sum()))
    return out


@pytest.fixture
def combos() -> CombinationGrid:
    return CombinationGrid(
        region=nebula.region("inner"),
        alpha=(1e-4, 1e-3),
        F_rho=(0.3, 3.0, 100.0),  # 100 breaks the budget: must come out masked
        A_ratio=(1.0, 10.0),
        F_beta=(1.0, 0.1),
        thresholds=(THRESHOLD_VARIANTS["nominal"], ThresholdVariant("relaxed", 1 / 3, 1 / 3)),
    )


@pytest.mark.parametrize(
    ("location", "rule"),
    [("local", "levels"), ("reference", "levels"), ("local", "peak"), ("reference", "peak")],
)
def test_matches_per_combination_loop(combos: CombinationGrid, location: str, rule: str) -> None:
    St_L = 0.04
    levels = blob_levels(12, seed=5)
    params = ModelParameters(threshold_location=location, peak_rule=rule)
    ev = evaluate_stokes(St_L, iter(levels), GRID, combos, params=params)
    region = combos.region
    a = region.a_cm
    H = nebula.scale_height(a)
    for idx in np.ndindex(combos.shape):
        ia, ir, iA, ib, it = idx
        alpha, F_rho = combos.alpha[ia], combos.F_rho[ir]
        A_ratio, F_beta = combos.A_ratio[iA], combos.F_beta[ib]
        _, f1, f2 = combos.thresholds[it]
        solids = nebula.solids_mass(region.a1_cm, region.a2_cm, F_rho, A_ratio) / const.M_EARTH
        budget = region.solids_mass_min_earth <= solids <= region.solids_mass_max_earth
        assert ev.in_budget[idx] == budget
        if not budget:
            assert np.isnan(ev.D_peak_km[idx]) and ev.N_peak[idx] == -1
            assert np.isnan(ev.I_P[idx]).all()
            continue
        mean_phi = const.A_O * A_ratio * np.sqrt(1 + St_L / alpha)
        rho_g = nebula.gas_density(a, F_rho)
        L = H * np.sqrt(alpha)
        ips, phis, ds = [], [], []
        for N, P in levels:
            ip, phib = region_integrals_bruteforce(
                P,
                GRID,
                mean_phi,
                thresholds.rotation_threshold_coefficient(N, F_rho, a, f1, params=params),
                thresholds.ram_pressure_threshold(N, alpha, F_rho, F_beta, a, f2, params=params),
                thresholds.minimum_enstrophy(N),
            )
            ips.append(float(ip))
            phis.append(float(phib))
            M = phis[-1] * rho_g * (L * 2.0 ** (-N / 3)) ** 3
            ds.append((6 * M / (np.pi * const.RHO_PLANETESIMAL)) ** (1 / 3) / const.KM)
        np.testing.assert_allclose(ev.I_P[idx], ips, rtol=1e-12, atol=0)
        np.testing.assert_allclose(ev.D_km[idx], ds, rtol=1e-12)
        ok = [k for k in range(len(ips)) if ips[k] > 0 and phis[k] <= const.PHI_LIMIT]
        anyk = [k for k in range(len(ips)) if ips[k] > 0]
        assert ev.has_forming_probability[idx] == bool(anyk)
        if anyk:
            glob = max(anyk, key=lambda j: (ips[j], -j))
            assert ev.N_peak_unrestricted[idx] == glob + 1
        if rule == "levels":
            chosen = max(ok, key=lambda j: (ips[j], -j)) if ok else None
        else:
            chosen = glob if anyk and phis[glob] <= const.PHI_LIMIT else None
        assert ev.over_mass_limit[idx] == (bool(anyk) and chosen is None)
        assert ev.has_admissible_peak[idx] == (chosen is not None)
        if chosen is None:
            assert ev.N_peak[idx] == -1 and not ev.has_admissible_peak[idx]
            assert not ev.rate_in_band[idx]
            assert np.isnan(ev.I_P_peak[idx]) and ev.Mdot_pa[idx] == 0.0
            continue
        k = chosen
        assert ev.N_peak[idx] == k + 1
        np.testing.assert_allclose(ev.D_peak_km[idx], ds[k], rtol=1e-12)
        h_d = H / np.sqrt(1 + St_L / alpha)
        h = min(h_d, H * np.sqrt(F_beta * (H / a) ** 2))
        Omega = np.sqrt(const.G * const.M_SUN / a**3)
        mdot = 2 * np.pi * (region.a2_cm**2 - region.a1_cm**2) * h * rho_g * ips[k] * phis[k]
        mdot *= Omega  # divided by T_pa = 1/Omega
        goal = region.M_goal_g / const.T_NEB
        np.testing.assert_allclose(ev.Mdot_ratio[idx], mdot / goal, rtol=1e-10)
        assert ev.rate_in_band[idx] == (1e-2 <= mdot / goal <= 1e2)
    assert ev.in_budget.any() and not ev.in_budget.all()


def test_allowed_mask_excludes_combinations(combos: CombinationGrid) -> None:
    from dataclasses import replace

    allowed = np.ones(combos.shape, dtype=bool)
    allowed[0] = False  # drop alpha = 1e-4 entirely
    ev = evaluate_stokes(0.04, iter(blob_levels(4, seed=1)), GRID, replace(combos, allowed=allowed))
    assert not ev.in_budget[0].any()
    assert np.isnan(ev.I_P[0]).all()
    assert ev.in_budget[1].any()


def test_nothing_forms_gives_nan_peaks_and_zero_rate(combos: CombinationGrid) -> None:
    """All probability in the lowest-C bin: no clump reaches a threshold at any level."""
    P = np.zeros((GRID.bins, GRID.bins))
    P[0, GRID.bins // 2] = 1.0
    ev = evaluate_stokes(0.04, iter([(N, P) for N in range(1, 5)]), GRID, combos)
    ok = ev.in_budget
    assert ok.any() and not ev.has_admissible_peak.any()
    assert np.isnan(ev.I_P_peak).all()  # documented by ImfPeak: NaN where nothing forms
    assert np.isnan(ev.D_peak_km).all() and np.isnan(ev.Phibar_peak).all()
    assert (ev.N_peak == -1).all()
    np.testing.assert_array_equal(ev.Mdot_pa[ok], 0.0)
    np.testing.assert_array_equal(ev.Mdot_ratio[ok], 0.0)
    assert np.isnan(ev.Mdot_pa[~ok]).all()
    np.testing.assert_array_equal(ev.I_P[ok], 0.0)
