"""Multiplier parameters and the beta distribution (docs/model.md#levels to #multipliers,
HC20 §2.1.1–2.1.2)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate

from pipeline.model.multipliers import (
    beta_C,
    beta_cdf,
    beta_min,
    beta_pdf,
    beta_quantile,
    beta_S,
    log_multiplier_cdf,
    scale_ratio,
    split_betas,
)
from tests.checkvalues import assert_printed

# beta log-uniform in [1, 1e6]: the range the cascade reaches
# (docs/model.md#multiplier-check-values)
betas = st.floats(min_value=0.0, max_value=6.0).map(lambda e: 10.0**e)
probabilities = st.floats(min_value=1e-6, max_value=0.5)


def _std(beta: float) -> float:
    """Standard deviation of Beta(beta, beta), ``1 / (2 sqrt(2 beta + 1))``."""
    return 0.5 / np.sqrt(2.0 * beta + 1.0)


def _window(beta: float) -> tuple[float, float]:
    """An interval around 1/2 holding all but ~exp(-800) of Beta(beta, beta)'s mass."""
    half = 40.0 * _std(beta)
    return max(0.0, 0.5 - half), min(1.0, 0.5 + half)


# docs/model.md#multiplier-check-values check values
TABLE_3_5 = [
    (0.04, 0, "83.254", "44.434"),
    (0.04, 3, "31.389", "22.65"),
    (0.04, 12, "2.8309", "3"),
    (0.04, 18, "5.7047", "3"),
    (0.0025, 30, "2.8309", "3"),
    (0.16, 45, "27989", "3"),
]


@pytest.mark.parametrize(("St_L", "N", "bC", "bS"), TABLE_3_5)
def test_check_table_3_5(St_L: float, N: int, bC: str, bS: str) -> None:
    assert_printed(beta_C(St_L, N), bC)
    assert_printed(beta_S(N), bS)
    got_C, got_S = split_betas(St_L, N)
    assert_printed(got_C, bC)
    assert_printed(got_S, bS)


@settings(max_examples=60, deadline=None)
@given(beta=betas)
def test_beta_pdf_integrates_to_one(beta: float) -> None:
    lo, hi = _window(beta)
    total, _ = integrate.quad(
        lambda m: float(beta_pdf(m, beta)),
        lo,
        hi,
        points=[0.5],
        epsabs=0.0,
        epsrel=1e-11,
        limit=200,
    )
    assert total == pytest.approx(1.0, rel=1e-8)


def test_beta_pdf_zero_outside_unit_interval() -> None:
    assert np.all(beta_pdf(np.array([-0.1, 1.1]), 3.0) == 0.0)
    # beta = 1 is the uniform distribution (interior points: the endpoints are measure zero)
    np.testing.assert_allclose(beta_pdf(np.linspace(0.05, 0.95, 19), 1.0), 1.0, rtol=1e-12)


@settings(max_examples=60, deadline=None)
@given(beta=betas, q=probabilities)
def test_quantile_symmetry(beta: float, q: float) -> None:
    # Q(q) = 1 - Q(1 - q): the distribution is symmetric about 1/2
    assert beta_quantile(q, beta) == pytest.approx(1.0 - beta_quantile(1.0 - q, beta), abs=1e-11)


@settings(max_examples=60, deadline=None)
@given(beta=betas, q=st.floats(min_value=1e-6, max_value=1.0 - 1e-6))
def test_cdf_inverts_quantile(beta: float, q: float) -> None:
    assert beta_cdf(beta_quantile(q, beta), beta) == pytest.approx(q, rel=1e-9)


@settings(max_examples=40, deadline=None)
@given(beta=betas)
def test_quantile_matches_quadrature_cdf(beta: float) -> None:
    # Independent reference: the cdf at the 90 % quantile, integrated from the density.
    m90 = float(beta_quantile(0.9, beta))
    lo, _ = _window(beta)
    mass, _ = integrate.quad(
        lambda m: float(beta_pdf(m, beta)),
        lo,
        m90,
        points=[0.5] if lo < 0.5 < m90 else None,
        epsabs=0.0,
        epsrel=1e-11,
        limit=200,
    )
    assert mass == pytest.approx(0.9, rel=1e-7)


def test_tiny_stokes_number_means_no_clustering() -> None:
    # St_L -> 0: particles follow the gas, beta_C huge, multipliers all ~1/2.
    bC = float(beta_C(1e-6, 0))
    assert bC > 1e5
    # Variance by quadrature in units of the expected width (m = 1/2 + sigma t).
    sigma = 1.0 / np.sqrt(8.0 * bC)
    var_t, _ = integrate.quad(
        lambda t: t * t * sigma * float(beta_pdf(0.5 + sigma * t, bC)),
        -40.0,
        40.0,
        points=[0.0],
        epsabs=0.0,
        epsrel=1e-10,
        limit=200,
    )
    assert np.sqrt(var_t) * sigma == pytest.approx(sigma, rel=1e-4)
    assert sigma < 1e-3
    # The quantiles resolve that narrow peak: one sigma either side holds ~68.27 %.
    inside = beta_cdf(0.5 + sigma, bC) - beta_cdf(0.5 - sigma, bC)
    assert inside == pytest.approx(0.682689, abs=1e-4)


@pytest.mark.parametrize("N", [12, 13, 15, 20, 30, 45, 60])
@pytest.mark.parametrize("St_L", [1e-4, 0.0025, 0.04, 0.16])
def test_small_scales_use_beta_2(St_L: float, N: int) -> None:
    # l_N < L/16 for N > 12 (and = L/16 at N = 12, where both branches give beta_2)
    assert scale_ratio(N) <= 1.0 / 16.0 * (1.0 + 1e-12)
    assert float(beta_min(N)) == pytest.approx(3.0, rel=1e-12)
    assert float(beta_S(N)) == pytest.approx(3.0, rel=1e-12)
    st_l = St_L * 2.0 ** (2.0 * N / 9.0)
    expected = ((st_l / 0.15) ** -1.2 + (st_l / 0.45) ** 1.55) * 3.0
    assert float(beta_C(St_L, N)) == pytest.approx(expected, rel=1e-12)


def test_beta_min_anchor_points() -> None:
    # l_1 = L/2 is level 3, l_2 = L/16 level 12 (docs/model.md#beta-c to #beta-s)
    assert float(beta_min(3)) == pytest.approx(11.0, rel=1e-12)
    assert float(beta_S(3)) == pytest.approx(22.65, rel=1e-12)
    assert float(beta_min(12)) == pytest.approx(3.0, rel=1e-12)
    # The power law also applies above l_1, where it exceeds beta_1.
    assert float(beta_min(0)) > 11.0
    assert float(beta_S(0)) > 22.65
    levels = np.arange(0, 13)
    assert np.all(np.diff(beta_min(levels)) < 0)
    assert np.all(np.diff(beta_S(levels)) < 0)


@settings(max_examples=40, deadline=None)
@given(St_L=st.floats(min_value=1e-4, max_value=0.2), N=st.integers(min_value=0, max_value=59))
def test_split_betas_uses_parent_level(St_L: float, N: int) -> None:
    bC, bS = split_betas(St_L, N)
    assert float(bC) == float(beta_C(St_L, N))
    assert float(bS) == float(beta_S(N))
    # and not the child's, wherever the two differ
    if N < 12:
        assert float(bS) != float(beta_S(N + 1))
    assert float(bC) != float(beta_C(St_L, N + 1))


@settings(max_examples=40, deadline=None)
@given(beta=betas)
def test_log_multiplier_cdf_half_mass_each_sign(beta: float) -> None:
    assert float(log_multiplier_cdf(0.0, beta)) == pytest.approx(0.5, abs=1e-12)
    assert float(log_multiplier_cdf(np.log(2.0), beta)) == pytest.approx(1.0, abs=1e-15)
    assert float(log_multiplier_cdf(5.0, beta)) == 1.0
    assert float(log_multiplier_cdf(-800.0, beta)) == 0.0
    # P(ln 2m <= x) = P(m <= e^x / 2)
    x = -0.3 / np.sqrt(beta)
    assert float(log_multiplier_cdf(x, beta)) == pytest.approx(
        float(beta_cdf(0.5 * np.exp(x), beta)), rel=1e-14
    )


def test_uniform_case_includes_the_endpoints() -> None:
    # beta = 1 is the uniform density on the closed interval [0, 1]
    np.testing.assert_array_equal(beta_pdf(np.array([0.0, 0.3, 1.0]), 1.0), [1.0, 1.0, 1.0])
