"""Tests of pipeline.model.imf (docs/model.md#imf): region integrals, sizes, peak, production
rate."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.model.constants import (
    AU,
    GAMMA_ADIABATIC,
    K_B,
    M_EARTH,
    M_H2,
    M_SUN,
    YEAR,
    G,
)
from pipeline.model.grid import BinGrid
from pipeline.model.imf import (
    LevelRegionIntegrator,
    clump_mass,
    imf_peak,
    planetesimal_diameter,
    planetesimal_mass,
    production_layer_height,
    production_rate,
    region_integrals_bruteforce,
)
from pipeline.model.nebula import goal_production_rate

# --------------------------------------------------------------------------------------------
# Region integrals: analytic small cases
# --------------------------------------------------------------------------------------------


def test_region_hand_counted_4x4() -> None:
    # Centres -1.5, -0.5, 0.5, 1.5 on both axes. With <Phi> = 1 and Phi_1/S = 1 the rotation
    # condition is c_i >= s_j (diagonal included: exact ties); Phi_2 = 1 keeps rows c_i >= 0
    # (i = 2, 3); S_min = 0.1 keeps columns s_j >= -1 (j = 1, 2, 3).
    # Region: row 2 -> j = 1, 2; row 3 -> j = 1, 2, 3: five bins.
    grid = BinGrid(4, -2.0, 2.0)
    P = np.ones((4, 4))
    expected_I = 5.0
    expected_phibar = (2 * 10**0.5 + 3 * 10**1.5) / 5.0
    fast = LevelRegionIntegrator(P, grid)
    ip, Phibar = fast.integrate(1.0, 1.0, 1.0, 0.1)
    assert ip == pytest.approx(expected_I, rel=1e-15)
    assert Phibar == pytest.approx(expected_phibar, rel=1e-14)
    ipb, Phib = region_integrals_bruteforce(P, grid, 1.0, 1.0, 1.0, 0.1)
    assert ipb == pytest.approx(expected_I, rel=1e-15)
    assert Phib == pytest.approx(expected_phibar, rel=1e-14)
    # <Phi> = 2 doubles Phibar and shifts the C-conditions by log10 2 = 0.301 decades:
    # rotation c_i + 0.301 >= s_j adds nothing new on this grid, ram c_i >= -0.301 still rows
    # 2, 3; so ip is unchanged and Phibar doubles.
    ip2, Phibar2 = fast.integrate(2.0, 1.0, 1.0, 0.1)
    assert ip2 == pytest.approx(expected_I, rel=1e-15)
    assert Phibar2 == pytest.approx(2.0 * expected_phibar, rel=1e-14)


def test_no_thresholds_gives_whole_grid() -> None:
    grid = BinGrid(30, -3.0, 3.0)
    rng = np.random.default_rng(3)
    P = rng.random((30, 30))
    C = 10.0**grid.centers
    ip, Phibar = LevelRegionIntegrator(P, grid).integrate(0.7, 0.0, 0.0, 0.0)
    assert ip == pytest.approx(P.sum(), rel=1e-13)
    assert Phibar == pytest.approx(0.7 * (C[:, None] * P).sum() / P.sum(), rel=1e-13)


def test_empty_region_is_nan() -> None:
    grid = BinGrid(10, -1.0, 1.0)
    P = np.ones((10, 10))
    # Phi_2 far above any <Phi> C on the grid.
    ip, Phibar = LevelRegionIntegrator(P, grid).integrate([1.0, 1.0], 1.0, [1e3, 1.0], 0.0)
    assert ip[0] == 0.0 and np.isnan(Phibar[0])
    assert ip[1] > 0.0 and np.isfinite(Phibar[1])
    # Zero probability inside a non-empty region also gives NaN (I_P == 0).
    P0 = np.zeros((10, 10))
    ip0, Phibar0 = LevelRegionIntegrator(P0, grid).integrate(1.0, 1.0, 1.0, 0.0)
    assert ip0 == 0.0 and np.isnan(Phibar0)


def test_relative_accuracy_far_tail() -> None:
    # A bulk of order 1 and a region holding only 1e-30: prefix-sum differences would lose all
    # digits; the suffix formulation must not.
    grid = BinGrid(40, -2.0, 2.0)
    P = np.full((40, 40), 1e-30)
    P[:20, :] = 1.0  # c < 0 rows: excluded by Phi_2 = 1 (c >= 0)
    ip, Phibar = LevelRegionIntegrator(P, grid).integrate(1.0, 0.0, 1.0, 0.0)
    assert ip == pytest.approx(20 * 40 * 1e-30, rel=1e-13)
    C = 10.0 ** grid.centers[20:]
    assert Phibar == pytest.approx(C.sum() / 20.0, rel=1e-13)


def test_broadcasting_shapes() -> None:
    grid = BinGrid(20, -2.0, 2.0)
    P = np.random.default_rng(5).random((20, 20))
    mean_phi = np.array([[0.3], [1.0], [3.0]])
    phi2 = np.array([[0.1, 1.0, 10.0, 0.0]])
    ip, Phibar = LevelRegionIntegrator(P, grid).integrate(mean_phi, 2.0, phi2, 0.05)
    assert ip.shape == Phibar.shape == (3, 4)
    ipb, Phib = region_integrals_bruteforce(P, grid, mean_phi, 2.0, phi2, 0.05)
    np.testing.assert_allclose(ip, ipb, rtol=1e-12, atol=0)
    np.testing.assert_allclose(Phibar, Phib, rtol=1e-12, atol=0)


def test_input_validation() -> None:
    grid = BinGrid(8, -1.0, 1.0)
    with pytest.raises(ValueError, match="shape"):
        LevelRegionIntegrator(np.ones((8, 7)), grid)
    with pytest.raises(ValueError, match="finite"):
        LevelRegionIntegrator(np.full((8, 8), np.nan), grid)
    fast = LevelRegionIntegrator(np.ones((8, 8)), grid)
    with pytest.raises(ValueError, match="phi2"):
        fast.integrate(1.0, 1.0, -1.0, 0.1)
    with pytest.raises(ValueError, match="s_min"):
        fast.integrate(1.0, 1.0, 1.0, np.nan)


def test_prepared_memory_is_small_multiple_of_P() -> None:
    grid = BinGrid(50, -2.0, 2.0)
    fast = LevelRegionIntegrator(np.ones((50, 50)), grid)
    assert fast.nbytes <= 2.2 * 50 * 50 * 8
    assert fast.total == pytest.approx(2500.0)


# --------------------------------------------------------------------------------------------
# Region integrals: fast == brute force (property test, including exact ties)
# --------------------------------------------------------------------------------------------


@st.composite
def _level_case(draw: st.DrawFn) -> tuple:
    bins = draw(st.integers(4, 60))
    lo = draw(st.floats(-6.0, 2.0))
    span = draw(st.floats(0.5, 12.0))
    grid = BinGrid(bins, lo, lo + span)
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    kind = draw(st.sampled_from(["uniform", "wide", "sparse"]))
    if kind == "uniform":
        P = rng.random((bins, bins))
    elif kind == "wide":  # 60 decades of dynamic range
        P = 10.0 ** rng.uniform(-60.0, 0.0, (bins, bins))
    else:
        P = rng.random((bins, bins)) * (rng.random((bins, bins)) < 0.3)
    P[rng.random((bins, bins)) < 0.2] = 0.0

    c = grid.centers
    K = draw(st.integers(1, 12))

    def value(kind: str) -> float:
        if kind == "zero":
            return 0.0
        if kind == "centre":  # a threshold whose log10 may land exactly on a bin centre
            return float(10.0 ** c[rng.integers(bins)])
        if kind == "one":
            return 1.0
        if kind == "centre_diff":  # exact tie candidates for the slope-1 line
            return float(10.0 ** (c[rng.integers(bins)] - c[rng.integers(bins)]))
        return float(10.0 ** rng.uniform(lo - 2.0, lo + span + 2.0))

    kinds = st.sampled_from(["zero", "centre", "one", "centre_diff", "random"])
    cols = []
    for _ in range(4):
        cols.append([value(draw(kinds)) for _ in range(K)])
    # <Phi> = 0 would be unphysical; keep it positive but allow ties through "one"/"centre".
    cols[0] = [v if v > 0 else 1.0 for v in cols[0]]
    return grid, P, [np.array(x) for x in cols]


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_level_case())
def test_fast_matches_bruteforce(case: tuple) -> None:
    grid, P, (mean_phi, phi1, phi2, s_min) = case
    fast = LevelRegionIntegrator(P, grid)
    ip, Phibar = fast.integrate(mean_phi, phi1, phi2, s_min)
    ipb, Phib = region_integrals_bruteforce(P, grid, mean_phi, phi1, phi2, s_min)
    np.testing.assert_array_equal(np.isnan(Phibar), np.isnan(Phib))
    np.testing.assert_array_equal(ip == 0.0, ipb == 0.0)
    np.testing.assert_allclose(ip, ipb, rtol=1e-12, atol=0)
    np.testing.assert_allclose(Phibar, Phib, rtol=1e-12, atol=0)


def test_fast_matches_bruteforce_on_exact_diagonal_ties() -> None:
    # <Phi> = Phi_1/S = 1: rotation is c_i >= s_j on identical centre arrays, so every diagonal
    # bin is an exact tie, and ties of Phi_2/S_min on centres (10**c round-trips for these c).
    grid = BinGrid(16, -4.0, 4.0)  # centres are exact multiples of 0.25
    rng = np.random.default_rng(11)
    P = rng.random((16, 16))
    c = grid.centers
    phi2 = 10.0 ** c[[0, 5, 8, 15]]
    s_min = 10.0 ** c[[3, 8, 0, 12]]
    assert np.all(np.log10(phi2) == c[[0, 5, 8, 15]])  # these are exact ties
    ip, Phibar = LevelRegionIntegrator(P, grid).integrate(1.0, 1.0, phi2, s_min)
    for k, (i0, j0) in enumerate(zip([0, 5, 8, 15], [3, 8, 0, 12], strict=True)):
        ii, jj = np.meshgrid(np.arange(16), np.arange(16), indexing="ij")
        mask = (ii >= jj) & (ii >= i0) & (jj >= j0)  # tie bins included (>=)
        assert ip[k] == pytest.approx(P[mask].sum(), rel=1e-13)
        C = 10.0 ** c[:, None]
        assert Phibar[k] == pytest.approx((C * P)[mask].sum() / P[mask].sum(), rel=1e-13)


# --------------------------------------------------------------------------------------------
# Region integrals: the sums over the non-zero box are the whole grid's, bit for bit
# --------------------------------------------------------------------------------------------


def _whole_grid_integrals(
    P: np.ndarray, grid: BinGrid, *inputs: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The integrator's sums without the box: suffix sums of every bin of the grid, summed
    from row 0, column 0 by the same kernel (what the integrator computed before the box)."""
    from pipeline.model.imf import _log10_thresholds, _region_sums_in_box, _suffix_sums

    _, lm, l1, l2, ls = _log10_thresholds(*inputs)
    c = np.ascontiguousarray(grid.centers)
    j_start = np.searchsorted(c, ls, side="left").astype(np.int64)
    suffix = np.empty((grid.bins + 1, grid.bins, 2))
    _suffix_sums(np.ascontiguousarray(P), np.power(10.0, c), suffix)
    return _region_sums_in_box(suffix, 0, 0, c, c, lm, l1, l2, j_start)


@st.composite
def _boxed_levels(draw: st.DrawFn) -> tuple:
    """Two planes of one grid, each zero (some of it -0.0) outside a box of its own, and
    threshold inputs whose regions start below, inside and above the boxes."""
    bins = draw(st.integers(3, 40))
    grid = BinGrid(bins, -3.0, 3.0)
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    planes = []
    for _ in range(2):
        r0, r1 = sorted(draw(st.integers(0, bins)) for _ in range(2))
        c0, c1 = sorted(draw(st.integers(0, bins)) for _ in range(2))
        P = np.where(rng.random((bins, bins)) < 0.5, -0.0, 0.0)
        P[r0:r1, c0:c1] = rng.random((r1 - r0, c1 - c0))
        dtype = draw(st.sampled_from([np.float32, np.float64]))
        planes.append(P.astype(dtype))
    K = draw(st.integers(1, 10))
    inputs = (
        10.0 ** rng.uniform(-3.0, 3.0, K),
        np.where(rng.random(K) < 0.3, 0.0, 10.0 ** rng.uniform(-4.0, 4.0, K)),
        np.where(rng.random(K) < 0.3, 0.0, 10.0 ** rng.uniform(-4.0, 4.0, K)),
        np.where(rng.random(K) < 0.3, 0.0, 10.0 ** rng.uniform(-4.0, 4.0, K)),
    )
    return grid, planes, inputs


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_boxed_levels())
def test_box_sums_are_the_whole_grids_bits(case: tuple) -> None:
    from pipeline.model.imf import _column_totals

    grid, (P1, P2), inputs = case
    C = np.power(10.0, np.ascontiguousarray(grid.centers))
    fast = LevelRegionIntegrator(P1, grid)
    for P in (P1, P2, P1):  # re-prepared: a smaller or larger box than the buffer's last
        fast.prepare(P)
        ip, Phibar = fast.integrate(*inputs)
        total, moment = _whole_grid_integrals(P, grid, *inputs)
        np.testing.assert_array_equal(ip, total)
        ok = total != 0.0
        np.testing.assert_array_equal(Phibar[ok], inputs[0][ok] * (moment[ok] / total[ok]))
        assert np.isnan(Phibar[~ok]).all()
        whole_columns = _column_totals(np.ascontiguousarray(P), C, 0, grid.bins, 0, grid.bins)
        assert fast.total == float(whole_columns[0].sum())


def test_nonzero_box() -> None:
    from pipeline.model.imf import _nonzero_box

    P = np.zeros((6, 5))
    assert _nonzero_box(P) == (0, 0, 0, 0)
    P[0, 4] = -0.0  # negative zero is zero
    assert _nonzero_box(P) == (0, 0, 0, 0)
    P[2, 1] = 1e-300
    P[4, 3] = np.nan  # not zero: inside the box (and rejected by prepare)
    assert _nonzero_box(P) == (2, 5, 1, 4)
    assert _nonzero_box(np.ones((3, 3), dtype=np.float32)) == (0, 3, 0, 3)


def test_plane_of_zeros_and_nan_outside_the_bulk() -> None:
    grid = BinGrid(10, -1.0, 1.0)
    fast = LevelRegionIntegrator(np.zeros((10, 10)), grid)
    ip, Phibar = fast.integrate([1.0, 3.0], 0.0, [0.0, 1.0], 0.0)
    np.testing.assert_array_equal(ip, [0.0, 0.0])
    assert np.isnan(Phibar).all() and fast.total == 0.0
    P = np.zeros((10, 10))
    P[4:6, 4:6] = 1.0
    P[9, 0] = np.nan  # far from the bulk: the box reaches it, and prepare refuses the plane
    with pytest.raises(ValueError, match="finite"):
        fast.prepare(P)


# --------------------------------------------------------------------------------------------
# Clump mass and planetesimal size
# --------------------------------------------------------------------------------------------


def test_diameter_check_value() -> None:
    # A 100 km body of density 2 g/cm^3 has M = pi/6 * 2 * (1e7 cm)^3 = 1.0471976e21 g.
    M = np.pi / 6.0 * 2.0 * 1e21
    assert planetesimal_diameter(M, 2.0) == pytest.approx(1e7, rel=1e-14)
    assert planetesimal_mass(1e7) == pytest.approx(M, rel=1e-14)  # default rho_s = 2
    assert clump_mass(50.0, 6.27e-11, 1e10) == pytest.approx(50.0 * 6.27e-11 * 1e30)


@given(
    st.floats(1e-10, 1e30, allow_nan=False, allow_infinity=False),
    st.floats(0.1, 10.0, allow_nan=False, allow_infinity=False),
)
def test_diameter_mass_round_trip(M: float, rho_s: float) -> None:
    D = planetesimal_diameter(M, rho_s)
    assert planetesimal_mass(D, rho_s) == pytest.approx(M, rel=1e-13)


# --------------------------------------------------------------------------------------------
# IMF peak rules
# --------------------------------------------------------------------------------------------


def test_imf_peak_rules() -> None:
    nan = np.nan
    I_P = np.array(
        [
            [1e-5, 3e-4, 9e-4, 2e-4],  # level 2 is largest but over the limit -> level 1
            [1e-5, 3e-4, 9e-4, 2e-4],  # all over the limit -> no peak, flagged (largest: 2)
            [0.0, 0.0, nan, 0.0],  # nothing positive -> -1
            [2e-4, 5e-4, 5e-4, 1e-4],  # tie -> shallowest (1)
            [1e-4, 2e-4, 0.0, 0.0],  # Phibar exactly at the limit qualifies
        ]
    )
    Phibar = np.array(
        [
            [10.0, 80.0, 150.0, 20.0],
            [300.0, 200.0, 150.0, 101.0],
            [nan, nan, nan, nan],
            [5.0, 6.0, 7.0, 8.0],
            [50.0, 100.0, nan, nan],
        ]
    )
    peak = imf_peak(I_P, Phibar)  # the default rule, "levels"
    np.testing.assert_array_equal(peak.index, [1, -1, -1, 1, 1])
    np.testing.assert_array_equal(peak.unrestricted_index, [2, 2, -1, 1, 1])
    np.testing.assert_array_equal(peak.over_mass_limit, [False, True, False, False, False])
    np.testing.assert_array_equal(peak.I_P_peak, [3e-4, nan, nan, 5e-4, 2e-4])
    np.testing.assert_array_equal(peak.Phibar_peak, [80.0, nan, nan, 6.0, 100.0])
    assert peak.index.dtype == np.int64
    # "peak": the global peak of row 0 is over the limit, so row 0 has no admissible peak
    glob = imf_peak(I_P, Phibar, rule="peak")
    np.testing.assert_array_equal(glob.index, [-1, -1, -1, 1, 1])
    np.testing.assert_array_equal(glob.over_mass_limit, [True, True, False, False, False])
    # A different limit changes the answer of row 0.
    assert imf_peak(I_P[0], Phibar[0], phi_limit=200.0).index == 2


def test_imf_peak_leading_dims_and_errors() -> None:
    rng = np.random.default_rng(2)
    I_P = rng.random((3, 4, 7))
    Phibar = rng.uniform(0.0, 200.0, (3, 4, 7))
    peak = imf_peak(I_P, Phibar)
    assert peak.index.shape == (3, 4)
    # Independent reference: a plain loop.
    for a in range(3):
        for b in range(4):
            ok = [n for n in range(7) if Phibar[a, b, n] <= 100.0]
            if ok:
                best = max(ok, key=lambda n: I_P[a, b, n])
                assert peak.index[a, b] == best and not peak.over_mass_limit[a, b]
            else:
                assert peak.index[a, b] == int(np.argmax(I_P[a, b]))
                assert peak.over_mass_limit[a, b]
    with pytest.raises(ValueError):
        imf_peak(I_P, Phibar[..., :3])
    with pytest.raises(ValueError):
        imf_peak(np.float64(1.0), np.float64(1.0))


# --------------------------------------------------------------------------------------------
# Production rate (HC20 §2.4) with MMSN values at 3 AU computed inline (docs/model.md#nebula)
# --------------------------------------------------------------------------------------------


def test_production_rate_mmsn_3au() -> None:
    a = 3.0 * AU
    T = 300.0 * 3.0**-0.5
    c_s = np.sqrt(GAMMA_ADIABATIC * K_B * T / M_H2)
    Omega = np.sqrt(G * M_SUN / a**3)
    H_gas = c_s / Omega
    sigma = 1700.0 * 3.0**-1.5
    rho_g = sigma / (2.0 * H_gas)
    beta_tilde = (H_gas / a) ** 2
    # The inline nebula reproduces the docs/model.md#nebula check values.
    assert H_gas == pytest.approx(2.6091e12, rel=1e-4)
    assert rho_g == pytest.approx(6.2697e-11, rel=1e-4)
    assert beta_tilde == pytest.approx(3.380e-3, rel=1e-3)

    St_L, alpha = 0.04, 1e-3
    h_d = H_gas / np.sqrt(1.0 + St_L / alpha)  # 0.156 H > H sqrt(beta~) = 0.058 H
    h = production_layer_height(h_d, H_gas, beta_tilde)
    assert h == pytest.approx(H_gas * np.sqrt(beta_tilde), rel=1e-15)
    # For strongly settled particles the layer is h_d.
    assert production_layer_height(1e-3 * H_gas, H_gas, beta_tilde) == pytest.approx(1e-3 * H_gas)

    I_P, Phibar = 2.5e-4, 42.0
    T_pa = 1.0 / Omega
    # Hand arrangement: the annulus 2-4 AU has area pi (16 - 4) AU^2 = 12 pi AU^2; the layer
    # of half-thickness h holds 2 h rho_g per unit area; a fraction I_P of it, loaded Phibar
    # times, is converted every T_pa.
    area = 12.0 * np.pi * AU**2
    expected = area * (2.0 * h) * rho_g * I_P * Phibar * Omega
    rate = production_rate(2.0 * AU, 4.0 * AU, h, rho_g, I_P, Phibar, T_pa)
    assert rate == pytest.approx(expected, rel=1e-13)
    # Order of magnitude sanity: h = 1.517e11 cm, 12 pi AU^2 = 8.437e27 cm^2.
    assert expected == pytest.approx(
        8.4371e27 * 2 * 1.5169e11 * 6.2697e-11 * 2.5e-4 * 42.0 * 3.8321e-8, rel=1e-3
    )

    goal = goal_production_rate(2.0 * M_EARTH)
    assert goal == pytest.approx(2.0 * 5.972e27 / (2e6 * 3.156e7), rel=1e-13)
    assert goal_production_rate(1.0, T_neb=YEAR) == pytest.approx(1.0 / 3.156e7)


def test_prepare_reuses_buffer_and_matches_fresh() -> None:
    grid = BinGrid(25, -3.0, 3.0)
    rng = np.random.default_rng(9)
    P1, P2 = rng.random((25, 25)), rng.random((25, 25))
    args = (np.array([0.5, 2.0]), np.array([1.0, 0.1]), np.array([0.2, 3.0]), 0.01)
    reused = LevelRegionIntegrator(P1, grid)
    first = reused.integrate(*args)
    reused.prepare(P2)
    second = reused.integrate(*args)
    fresh = LevelRegionIntegrator(P2, grid).integrate(*args)
    np.testing.assert_array_equal(second[0], fresh[0])
    np.testing.assert_array_equal(second[1], fresh[1])
    # Earlier results are independent of the buffer.
    np.testing.assert_array_equal(first[0], LevelRegionIntegrator(P1, grid).integrate(*args)[0])
