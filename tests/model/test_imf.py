"""Tests of pipeline.model.imf (docs/model.md#imf): sizes, peak, production rate (the region
integrals: test_region_integrals.py)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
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
from pipeline.model.imf import (
    clump_mass,
    imf_peak,
    planetesimal_diameter,
    planetesimal_mass,
    production_layer_height,
    production_rate,
)
from pipeline.model.nebula import goal_production_rate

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
