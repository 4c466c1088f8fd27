"""Tests of pipeline.model.concentration (docs/model.md#concentration, HC20 §3.5)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from pipeline.model.concentration import (
    c_marginal,
    concentration_exceeded_by,
    level_for_scale,
    mass_weighted_exceedance,
)
from pipeline.model.grid import BinGrid


def test_c_marginal_sums_over_S_axis() -> None:
    P = np.arange(24.0).reshape(2, 3, 4)  # [..., i_C, j_S]
    np.testing.assert_array_equal(c_marginal(P), P.sum(axis=2))
    assert c_marginal(P).shape == (2, 3)
    with pytest.raises(ValueError):
        c_marginal(np.ones(5))


def test_two_bin_distribution_is_exact() -> None:
    grid = BinGrid(10, -5.0, 5.0)  # centres -4.5, ..., 4.5
    P_C = np.zeros(10)
    P_C[3] = 0.9  # C = 10**-1.5
    P_C[7] = 0.1  # C = 10**2.5
    Ca, Cb = 10**-1.5, 10**2.5
    fb = 0.1 * Cb / (0.9 * Ca + 0.1 * Cb)  # mass fraction in the dense bin
    F = mass_weighted_exceedance(grid, P_C)
    expected = np.array([1.0, 1.0, 1.0, fb, fb, fb, fb, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(F, expected, rtol=1e-14, atol=0)
    # Inverse at the node value: the largest C still exceeded by that fraction is the centre
    # just below the dense bin (bins 4-6 are empty, F is flat there).
    assert concentration_exceeded_by(grid, P_C, fb) == pytest.approx(10**1.5, rel=1e-13)
    # Between fb and 1 the answer lies in (C_2, C_3] (the sparse bin's mass spread there),
    # linear in log10 C: half-way in F -> half-way in log10 C.
    half = 0.5 * (1.0 + fb)
    assert np.log10(concentration_exceeded_by(grid, P_C, half)) == pytest.approx(-2.0, abs=1e-12)
    # Below fb the answer lies in (C_6, C_7] = (10**1.5, 10**2.5]; F -> 0 approaches C_7.
    small = concentration_exceeded_by(grid, P_C, [fb / 2, 1e-12])
    np.testing.assert_allclose(np.log10(small), [2.0, 2.5], atol=1e-10)


def test_lognormal_analytic() -> None:
    # ln C ~ N(-s^2/2, s^2) has <C> = 1; weighted by C it is N(+s^2/2, s^2), so
    # F_p(>C) = Q((ln C - s^2/2)/s) (standard normal survival function).
    sig = 1.2
    grid = BinGrid(6000, -6.0, 6.0)  # 0.002 decades per bin
    ln_edges = grid.edges * np.log(10.0)
    P_C = np.diff(stats.norm.cdf(ln_edges, loc=-0.5 * sig**2, scale=sig))
    F = mass_weighted_exceedance(grid, P_C)
    # The mass of bins above centre i is the mass above the upper edge of bin i.
    analytic = stats.norm.sf(ln_edges[1:], loc=0.5 * sig**2, scale=sig)
    sel = analytic > 1e-8
    np.testing.assert_allclose(F[sel], analytic[sel], rtol=2e-3)
    # Inverse: the analytic quantile within one bin width in log10 C.
    fractions = np.array([0.9, 0.5, 0.3, 0.1, 0.01, 1e-4, 1e-6])
    C = concentration_exceeded_by(grid, P_C, fractions)
    C_exact = np.exp(0.5 * sig**2 + sig * stats.norm.isf(fractions))
    np.testing.assert_allclose(np.log10(C), np.log10(C_exact), atol=grid.width)


def test_exceedance_monotone_and_limits() -> None:
    rng = np.random.default_rng(4)
    grid = BinGrid(200, -4.0, 4.0)
    P_C = rng.random(200) * np.exp(-0.5 * (grid.centers / 0.5) ** 2)
    F = mass_weighted_exceedance(grid, P_C)
    assert np.all(np.diff(F) <= 0.0)
    assert F[0] == pytest.approx(1.0, abs=1e-12)  # the bottom bins hold no mass
    assert F[-1] == 0.0
    # Batched input along leading axes, and an empty distribution gives NaN.
    batch = np.stack([P_C, np.zeros(200)])
    Fb = mass_weighted_exceedance(grid, batch)
    np.testing.assert_array_equal(Fb[0], F)
    assert np.isnan(Fb[1]).all()


def test_concentration_errors() -> None:
    grid = BinGrid(10, -1.0, 1.0)
    P_C = np.ones(10)
    for bad in (0.0, 1.0, -0.1, 1.5, np.nan):
        with pytest.raises(ValueError):
            concentration_exceeded_by(grid, P_C, bad)
    with pytest.raises(ValueError):
        concentration_exceeded_by(grid, np.zeros(10), 0.5)
    with pytest.raises(ValueError):
        mass_weighted_exceedance(grid, np.ones(9))
    with pytest.raises(ValueError):
        mass_weighted_exceedance(grid, -np.ones(10))


@st.composite
def _marginal(draw: st.DrawFn) -> tuple[BinGrid, np.ndarray]:
    bins = draw(st.integers(3, 80))
    lo = draw(st.floats(-8.0, 0.0))
    grid = BinGrid(bins, lo, lo + draw(st.floats(0.5, 16.0)))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    P_C = rng.random(bins) * (rng.random(bins) < 0.6)
    P_C[rng.integers(bins)] += 0.5  # some mass
    return grid, P_C


@settings(max_examples=200, deadline=None)
@given(_marginal(), st.floats(1e-9, 1.0 - 1e-9))
def test_inverse_round_trip(case: tuple[BinGrid, np.ndarray], frac: float) -> None:
    grid, P_C = case
    C = float(concentration_exceeded_by(grid, P_C, frac))
    F_nodes = mass_weighted_exceedance(grid, P_C)
    # Evaluate the documented interpolant independently (np.interp in log10 C) at log10 C.
    x = np.concatenate(([grid.centers[0] - grid.width], grid.centers))
    G = np.concatenate(([1.0], F_nodes))
    lc = np.log10(C)
    assert x[0] - 1e-9 <= lc <= x[-1] + 1e-9
    assert np.interp(lc, x, G) == pytest.approx(frac, rel=1e-8, abs=1e-12)
    # And at bin-centre values where F strictly decreases on both sides, the inverse is C_i.
    for i in range(1, grid.bins - 1):
        if F_nodes[i - 1] > F_nodes[i] > F_nodes[i + 1] and 0.0 < F_nodes[i] < 1.0:
            Ci = float(concentration_exceeded_by(grid, P_C, F_nodes[i]))
            assert np.log10(Ci) == pytest.approx(grid.centers[i], abs=1e-9)


def test_level_for_scale() -> None:
    L = 3.7e10
    N = np.arange(0, 61)
    ell = L * 2.0 ** (-N / 3.0)
    np.testing.assert_array_equal(level_for_scale(ell, L), N)
    assert int(level_for_scale(L, L)) == 0
    # Nearest level: 0.4 of a level deeper than N = 10 still maps to 10, 0.6 maps to 11.
    assert int(level_for_scale(L * 2.0 ** (-10.4 / 3.0), L)) == 10
    assert int(level_for_scale(L * 2.0 ** (-10.6 / 3.0), L)) == 11
    with pytest.raises(ValueError):
        level_for_scale(1.01 * L, L)
    with pytest.raises(ValueError):
        level_for_scale(0.0, L)
