"""Tests of pipeline.model.region_integrals (docs/model.md#imf): ``I_P`` and ``Phibar`` of one
level, the fast integrator against the brute-force mask, and its sums over the non-zero box."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.model.grid import BinGrid
from pipeline.model.region_integrals import LevelRegionIntegrator, region_integrals_bruteforce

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
    from pipeline.model.region_integrals import _log10_thresholds, _region_sums_in_box, _suffix_sums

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
    from pipeline.model.region_integrals import _column_totals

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
    from pipeline.model.region_integrals import _nonzero_box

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
