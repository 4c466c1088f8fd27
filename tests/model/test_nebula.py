"""Nebula model, regions and mass budget (docs/model.md#nebula, #mass-budget; HC20 §2.3.1–2.3.2)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate

from pipeline.model.constants import AU, M_EARTH
from pipeline.model.nebula import (
    REGIONS,
    Region,
    gas_density,
    in_mass_budget,
    kepler_frequency,
    large_eddy_time,
    largest_eddy_scale,
    mean_mass_loading,
    particle_layer_thickness,
    pressure_gradient_parameter,
    region,
    scale_height,
    solids_mass,
    solids_surface_density,
    sound_speed,
    surface_density,
    temperature,
)
from tests.checkvalues import assert_printed

# docs/model.md#nebula check values (F_rho = F_beta = 1): a_AU, T, c, Omega, H, rho_g, beta~
TABLE_6 = [
    (1.0, "300", "1.3158e5", "1.9912e-7", "6.6082e11", "1.2863e-9", "1.951e-3"),
    (3.0, "173.21", "9.9981e4", "3.8321e-8", "2.6091e12", "6.2697e-11", "3.380e-3"),
    (25.0, "60.0", "5.8846e4", "1.5930e-9", "3.6941e13", "1.8408e-13", "9.756e-3"),
]


@pytest.mark.parametrize(("a_au", "T", "c", "Omega", "H", "rho_g", "beta"), TABLE_6)
def test_check_table_6(
    a_au: float, T: str, c: str, Omega: str, H: str, rho_g: str, beta: str
) -> None:
    a = a_au * AU
    assert_printed(temperature(a), T)
    assert_printed(sound_speed(temperature(a)), c)
    assert_printed(kepler_frequency(a), Omega)
    assert_printed(scale_height(a), H)
    assert_printed(gas_density(a), rho_g)
    assert_printed(pressure_gradient_parameter(a), beta)


def test_mmsn_solids_mass_and_surface_density() -> None:
    assert_printed(solids_mass(2 * AU, 4 * AU) / M_EARTH, "4.69")
    assert_printed(solids_mass(16 * AU, 30 * AU) / M_EARTH, "11.83")
    assert_printed(solids_surface_density(3 * AU), "3.272")
    assert_printed(solids_surface_density(25 * AU), "0.136")


def test_scalings_and_limits() -> None:
    a = np.array([1.0, 3.0, 25.0]) * AU
    # the gas scales with F_rho, the headwind with F_beta; T, H and Omega do not
    np.testing.assert_allclose(gas_density(a, 7.0), 7.0 * gas_density(a), rtol=1e-14)
    np.testing.assert_allclose(surface_density(a, 0.3), 0.3 * surface_density(a), rtol=1e-14)
    np.testing.assert_allclose(
        pressure_gradient_parameter(a, 0.01), 0.01 * pressure_gradient_parameter(a), rtol=1e-14
    )
    np.testing.assert_allclose(
        solids_surface_density(a, 3.0, 10.0), 30.0 * solids_surface_density(a), rtol=1e-14
    )
    # H = c / Omega, vertical hydrostatic balance
    np.testing.assert_allclose(
        scale_height(a) * kepler_frequency(a), sound_speed(temperature(a)), rtol=1e-14
    )
    np.testing.assert_allclose(large_eddy_time(a) * kepler_frequency(a), 1.0, rtol=1e-14)
    np.testing.assert_allclose(largest_eddy_scale(a, 1e-4), 1e-2 * scale_height(a), rtol=1e-14)
    # St_L << alpha: no settling; St_L >> alpha: h_d -> H sqrt(alpha / St_L)
    np.testing.assert_allclose(particle_layer_thickness(a, 1e-12, 1e-3), scale_height(a), rtol=1e-8)
    np.testing.assert_allclose(
        particle_layer_thickness(a, 1.0, 1e-8), scale_height(a) * 1e-4, rtol=1e-7
    )
    assert float(mean_mass_loading(1e-12, 1e-3, 3.0)) == pytest.approx(0.03, rel=1e-8)
    # <Phi> = A H / h_d at every location
    St_L, alpha, A_ratio = 0.04, 1e-4, 3.0
    np.testing.assert_allclose(
        mean_mass_loading(St_L, alpha, A_ratio),
        0.01 * A_ratio * scale_height(a) / particle_layer_thickness(a, St_L, alpha),
        rtol=1e-14,
    )


def test_broadcasting() -> None:
    a = np.array([2.0, 3.0, 4.0])[:, None] * AU
    F_rho = np.array([0.3, 1.0, 3.0, 10.0])[None, :]
    assert gas_density(a, F_rho).shape == (3, 4)
    assert solids_mass(a, 2 * a, F_rho, 1.0).shape == (3, 4)
    assert in_mass_budget(REGIONS["inner"], F_rho, np.array([[1.0], [3.0]])).shape == (2, 4)


def _quad_solids_mass(a1_au: float, a2_au: float, F_rho: float, A_ratio: float) -> float:
    """Independent reference: integral 2 pi a A sigma(a) da by adaptive quadrature [g]."""

    def integrand(a_au: float) -> float:
        sigma = F_rho * 1700.0 * a_au**-1.5
        return 2.0 * np.pi * (a_au * AU) * 0.01 * A_ratio * sigma * AU

    value, _ = integrate.quad(integrand, a1_au, a2_au, epsabs=0.0, epsrel=1e-13, limit=200)
    return value


@settings(max_examples=60, deadline=None)
@given(
    a1_au=st.floats(min_value=0.1, max_value=100.0),
    width=st.floats(min_value=1e-3, max_value=5.0),  # a2 = a1 (1 + width)
    F_rho=st.floats(min_value=0.01, max_value=100.0),
    A_ratio=st.floats(min_value=0.1, max_value=100.0),
)
def test_solids_mass_matches_quadrature(
    a1_au: float, width: float, F_rho: float, A_ratio: float
) -> None:
    a2_au = a1_au * (1.0 + width)
    expected = _quad_solids_mass(a1_au, a2_au, F_rho, A_ratio)
    got = float(solids_mass(a1_au * AU, a2_au * AU, F_rho, A_ratio))
    assert got == pytest.approx(expected, rel=1e-9)


@settings(max_examples=60, deadline=None)
@given(
    name=st.sampled_from(sorted(REGIONS)),
    F_rho=st.floats(min_value=0.01, max_value=1000.0),
    A_ratio=st.floats(min_value=0.1, max_value=300.0),
)
def test_in_mass_budget_matches_direct_integral(name: str, F_rho: float, A_ratio: float) -> None:
    r = REGIONS[name]
    m = _quad_solids_mass(r.a1_au, r.a2_au, F_rho, A_ratio) / M_EARTH
    # stay clear of the limits by more than the quadrature error
    lo, hi = r.solids_mass_min_earth, r.solids_mass_max_earth
    if min(abs(m / lo - 1.0), abs(m / hi - 1.0)) < 1e-9:
        return
    assert bool(in_mass_budget(r, F_rho, A_ratio)) == (lo <= m <= hi)


def test_in_mass_budget_paper_grid() -> None:
    # docs/model.md#parameter-grids grid, compared with the quadrature reference point by point
    F_rho = np.array([0.3, 1.0, 3.0, 10.0, 30.0])
    A_ratio = np.array([1.0, 3.0, 10.0, 30.0])
    for r in REGIONS.values():
        got = in_mass_budget(r, F_rho[:, None], A_ratio[None, :])
        for i, f in enumerate(F_rho):
            for j, A in enumerate(A_ratio):
                m = _quad_solids_mass(r.a1_au, r.a2_au, f, A) / M_EARTH
                assert got[i, j] == (r.solids_mass_min_earth <= m <= r.solids_mass_max_earth)
    # the MMSN itself is below the inner budget (4.69 < 5) and inside the outer one
    assert not in_mass_budget(REGIONS["inner"], 1.0, 1.0)
    assert in_mass_budget(REGIONS["outer"], 1.0, 1.0)


def test_in_mass_budget_limits_inclusive() -> None:
    r = REGIONS["inner"]
    m = float(solids_mass(r.a1_cm, r.a2_cm, 2.0, 3.0)) / M_EARTH
    at_lower = dataclasses.replace(r, solids_mass_min_earth=m)
    at_upper = dataclasses.replace(r, solids_mass_max_earth=m, solids_mass_min_earth=0.0)
    assert in_mass_budget(at_lower, 2.0, 3.0)
    assert in_mass_budget(at_upper, 2.0, 3.0)
    assert not in_mass_budget(at_lower, 2.0, 3.0 * (1.0 - 1e-12))
    assert not in_mass_budget(at_upper, 2.0, 3.0 * (1.0 + 1e-12))


def test_regions_table_6_1() -> None:
    inner, outer = region("inner"), region("outer")
    assert (inner.a_au, inner.a1_au, inner.a2_au) == (3.0, 2.0, 4.0)
    assert (inner.solids_mass_min_earth, inner.solids_mass_max_earth) == (5.0, 250.0)
    assert inner.M_goal_earth == 2.0
    assert (outer.a_au, outer.a1_au, outer.a2_au) == (25.0, 16.0, 30.0)
    assert (outer.solids_mass_min_earth, outer.solids_mass_max_earth) == (10.0, 2000.0)
    assert outer.M_goal_earth == 40.0
    assert inner.a_cm == pytest.approx(3.0 * 1.496e13, rel=1e-15)
    assert outer.a1_cm == pytest.approx(16.0 * 1.496e13, rel=1e-15)
    assert outer.a2_cm == pytest.approx(30.0 * 1.496e13, rel=1e-15)
    assert inner.M_goal_g == pytest.approx(2.0 * 5.972e27, rel=1e-15)
    assert all(k == v.name for k, v in REGIONS.items())
    with pytest.raises(dataclasses.FrozenInstanceError):
        inner.a_au = 4.0
    assert isinstance(inner, Region)


def test_unknown_region_names_choices() -> None:
    with pytest.raises(ValueError, match=r"'inner'.*'outer'"):
        region("middle")
