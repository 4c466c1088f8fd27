"""Planetesimal-formation thresholds (docs/model.md#thresholds, HC20 §2.3.3)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.model.constants import AU, M_SUN
from pipeline.model.nebula import gas_density
from pipeline.model.parameters import ModelParameters
from pipeline.model.thresholds import (
    K_0,
    THRESHOLD_VARIANTS,
    minimum_enstrophy,
    ram_pressure_threshold,
    rotation_threshold,
    rotation_threshold_coefficient,
    threshold_factors,
)
from tests.checkvalues import assert_printed

A3 = 3.0 * AU  # the check values are at 3 AU with F_rho = 10, F_beta = 1, alpha = 1e-3
# docs/model.md#thresholds prints the formulas and check values as HC20 print them: the
# "reference" threshold location (tests/model/test_threshold_location.py covers "local")
REF = ModelParameters(threshold_location="reference")

levels = st.integers(min_value=0, max_value=60)
alphas = st.floats(min_value=1e-5, max_value=1e-2)
F_rhos = st.floats(min_value=0.1, max_value=100.0)
F_betas = st.floats(min_value=1e-3, max_value=1.0)
a_aus = st.floats(min_value=0.5, max_value=50.0)


def test_K_0_check_values() -> None:
    assert_printed(K_0(10.0), "11.026")
    assert_printed(K_0(1.0), "110.26")
    # independent: 3 M_sun / (4 pi rho_go a_o^3)
    assert float(K_0(3.0)) == pytest.approx(
        3.0 * M_SUN / (4.0 * np.pi * float(gas_density(AU, 3.0)) * AU**3), rel=1e-14
    )


def test_level_18_check_values() -> None:
    assert_printed(rotation_threshold_coefficient(18, 10.0, A3, params=REF), "2822.7")
    assert_printed(minimum_enstrophy(18), "3.9062e-3")
    assert_printed(ram_pressure_threshold(18, 1e-3, 10.0, 1.0, A3, params=REF), "419.82")


def test_level_10_check_values() -> None:
    assert_printed(rotation_threshold_coefficient(10, 10.0, A3, params=REF), "240.07")
    assert_printed(ram_pressure_threshold(10, 1e-3, 10.0, 1.0, A3, params=REF), "66.117")


@settings(max_examples=60, deadline=None)
@given(N=levels, dN=st.integers(min_value=-20, max_value=20), F_rho=F_rhos, a_au=a_aus)
def test_rotation_threshold_level_scaling(N: int, dN: int, F_rho: float, a_au: float) -> None:
    a = a_au * AU
    ratio = rotation_threshold_coefficient(N + dN, F_rho, a) / rotation_threshold_coefficient(
        N, F_rho, a
    )
    assert float(ratio) == pytest.approx(2.0 ** (4.0 * dN / 9.0), rel=1e-12)
    s_ratio = minimum_enstrophy(N + dN) / minimum_enstrophy(N)
    assert float(s_ratio) == pytest.approx(2.0 ** (-4.0 * dN / 9.0), rel=1e-12)
    # Phi_1/S at the global-shear limit S_min is the level-independent K_0 (p = 3/2)
    assert float(rotation_threshold(N, minimum_enstrophy(N), F_rho, a, params=REF)) == (
        pytest.approx(float(K_0(F_rho)), rel=1e-12)
    )


@settings(max_examples=60, deadline=None)
@given(
    N=levels,
    dN=st.integers(min_value=-20, max_value=20),
    alpha=alphas,
    F_rho=F_rhos,
    F_beta=F_betas,
    a_au=a_aus,
)
def test_ram_pressure_level_scaling(
    N: int, dN: int, alpha: float, F_rho: float, F_beta: float, a_au: float
) -> None:
    a = a_au * AU
    ratio = ram_pressure_threshold(N + dN, alpha, F_rho, F_beta, a) / ram_pressure_threshold(
        N, alpha, F_rho, F_beta, a
    )
    assert float(ratio) == pytest.approx(2.0 ** (dN / 3.0), rel=1e-12)


@settings(max_examples=40, deadline=None)
@given(N=levels, alpha=alphas, F_rho=F_rhos, F_beta=F_betas, a_au=a_aus)
def test_ram_pressure_parameter_scaling(
    N: int, alpha: float, F_rho: float, F_beta: float, a_au: float
) -> None:
    a = a_au * AU
    base = float(ram_pressure_threshold(N, alpha, F_rho, F_beta, a))
    # Phi_2 ∝ F_beta (through beta~(a_o)), ∝ alpha^(-1/2), ∝ K_0^(1/2) ∝ F_rho^(-1/2)
    assert float(ram_pressure_threshold(N, alpha, F_rho, 0.5 * F_beta, a)) == pytest.approx(
        0.5 * base, rel=1e-12
    )
    assert float(ram_pressure_threshold(N, 4.0 * alpha, F_rho, F_beta, a)) == pytest.approx(
        0.5 * base, rel=1e-12
    )
    assert float(ram_pressure_threshold(N, alpha, 4.0 * F_rho, F_beta, a)) == pytest.approx(
        0.5 * base, rel=1e-12
    )
    # p = 3/2 and the reference location: neither threshold depends on the location
    assert float(ram_pressure_threshold(N, alpha, F_rho, F_beta, AU, params=REF)) == (
        pytest.approx(float(ram_pressure_threshold(N, alpha, F_rho, F_beta, a, params=REF)))
    )
    assert float(rotation_threshold_coefficient(N, F_rho, a, params=REF)) == pytest.approx(
        float(rotation_threshold_coefficient(N, F_rho, AU, params=REF)), rel=1e-12
    )


@settings(max_examples=40, deadline=None)
@given(N=levels, S=st.floats(min_value=1e-6, max_value=1e3), alpha=alphas, F_rho=F_rhos)
def test_relaxed_is_nominal_over_three(N: int, S: float, alpha: float, F_rho: float) -> None:
    f1n, f2n = threshold_factors("nominal")
    f1r, f2r = threshold_factors("relaxed")
    assert (f1n, f2n) == (1.0, 1.0)
    nominal_1 = float(rotation_threshold(N, S, F_rho, A3, f1n))
    relaxed_1 = float(rotation_threshold(N, S, F_rho, A3, f1r))
    assert relaxed_1 == pytest.approx(nominal_1 / 3.0, rel=1e-14)
    nominal_2 = float(ram_pressure_threshold(N, alpha, F_rho, 1.0, A3, f2n))
    relaxed_2 = float(ram_pressure_threshold(N, alpha, F_rho, 1.0, A3, f2r))
    assert relaxed_2 == pytest.approx(nominal_2 / 3.0, rel=1e-14)
    # default factors are the nominal ones
    assert float(rotation_threshold(N, S, F_rho, A3)) == nominal_1
    assert float(ram_pressure_threshold(N, alpha, F_rho, 1.0, A3)) == nominal_2


def test_rotation_threshold_linear_in_S() -> None:
    S = np.array([1e-3, 0.1, 1.0, 30.0])
    np.testing.assert_allclose(
        rotation_threshold(18, S, 10.0, A3),
        S * rotation_threshold_coefficient(18, 10.0, A3),
        rtol=1e-15,
    )


def test_broadcasting() -> None:
    N = np.arange(0, 31)[:, None]
    alpha = np.array([1e-4, 3e-4, 1e-3, 3e-3])[None, :]
    assert ram_pressure_threshold(N, alpha, 10.0, 1.0, A3).shape == (31, 4)
    assert rotation_threshold_coefficient(N, np.array([0.3, 1.0]), A3).shape == (31, 2)


def test_variants_and_unknown_name() -> None:
    assert set(THRESHOLD_VARIANTS) == {"nominal", "relaxed"}
    assert THRESHOLD_VARIANTS["relaxed"] == ("relaxed", 1.0 / 3.0, 1.0 / 3.0)
    assert all(name == v.name for name, v in THRESHOLD_VARIANTS.items())
    with pytest.raises(ValueError, match=r"'nominal'.*'relaxed'"):
        threshold_factors("strict")
