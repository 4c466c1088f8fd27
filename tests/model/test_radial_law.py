"""The nebula law's scaling at 3 and 25 AU against hand values, and the radial rule
(docs/model.md#nebula, #thresholds, #drag, #radial-rule; issue 36).

Every expected value is computed here from the formulas written out (the law, the drag law,
K_0), with the physical constants of docs/model.md#constants, never from the functions tested.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.model import drag, nebula, radial, thresholds
from pipeline.model.constants import AU, GAMMA_ADIABATIC, K_B, M_EARTH, M_H2, M_SUN, SIGMA_H2, G

RTOL = 1e-12  # the formulas are the same floating-point operations up to their order


def _hand(a_au: float, F_rho: float = 1.0, F_beta: float = 1.0) -> dict[str, float]:
    """HC20's law at ``a_au`` written out (docs/model.md#nebula)."""
    a = a_au * AU
    sigma = F_rho * 1700.0 * a_au**-1.5
    T = 300.0 * a_au**-0.5
    c = math.sqrt(GAMMA_ADIABATIC * K_B * T / M_H2)
    omega = math.sqrt(G * M_SUN / a**3)
    H = c / omega
    rho_g = sigma / (2.0 * H)
    return {
        "sigma": sigma,
        "solids": 0.01 * sigma,
        "T": T,
        "omega": omega,
        "H": H,
        "rho_g": rho_g,
        "beta": F_beta * (H / a) ** 2,
        "K_0": 3.0 * M_SUN / (4.0 * math.pi * rho_g * a**3),
    }


def _hand_stokes(r_cm: float, a_au: float, F_rho: float, rho_m: float = 3.0) -> float:
    """``St_L = t_s Omega`` of the default drag law (Epstein with the continuous Stokes
    transition, docs/model.md#drag) written out."""
    h = _hand(a_au, F_rho)
    v_th = math.sqrt(8.0 * K_B * h["T"] / (math.pi * M_H2))
    mfp = M_H2 / (h["rho_g"] * SIGMA_H2)
    t_s = rho_m * r_cm / (h["rho_g"] * v_th) * (1.0 + 4.0 * r_cm / (9.0 * mfp))
    return t_s * h["omega"]


@pytest.mark.parametrize("a_au", [3.0, 25.0])
@pytest.mark.parametrize("F_rho", [1.0, 10.0])
def test_law_at_3_and_25_au_against_hand_values(a_au: float, F_rho: float) -> None:
    h = _hand(a_au, F_rho, F_beta=0.1)
    a = a_au * AU
    assert float(nebula.surface_density(a, F_rho)) == pytest.approx(h["sigma"], rel=RTOL)
    assert float(nebula.solids_surface_density(a, F_rho)) == pytest.approx(h["solids"], rel=RTOL)
    assert float(thresholds.K_0_local(a, F_rho)) == pytest.approx(h["K_0"], rel=RTOL)
    assert float(nebula.pressure_gradient_parameter(a, 0.1)) == pytest.approx(h["beta"], rel=RTOL)
    for r in (0.1, 1.0, 10.0):
        st = float(drag.stokes_number_of_radius(r, a, F_rho))
        assert st == pytest.approx(_hand_stokes(r, a_au, F_rho), rel=RTOL)


def test_check_values_of_the_physics_notes() -> None:
    """docs/model.md#nebula and #mass-budget's printed check values (4-5 digits)."""
    assert float(nebula.solids_surface_density(3 * AU)) == pytest.approx(3.272, abs=5e-4)
    assert float(nebula.solids_surface_density(25 * AU)) == pytest.approx(0.136, abs=5e-4)
    assert float(nebula.pressure_gradient_parameter(3 * AU)) == pytest.approx(3.380e-3, rel=3e-4)
    assert float(nebula.pressure_gradient_parameter(25 * AU)) == pytest.approx(9.756e-3, rel=1e-4)
    assert float(thresholds.K_0(1.0)) == pytest.approx(110.26, rel=1e-4)


def test_scaling_between_3_and_25_au() -> None:
    """The power laws' ratios: sigma ~ a^-p, K_0 ~ a^(p - 3/2) (H/a)^-1 ... as exponents."""
    r = 25.0 / 3.0
    s3, s25 = (float(nebula.surface_density(x * AU)) for x in (3.0, 25.0))
    assert s25 / s3 == pytest.approx(r**-1.5, rel=1e-12)
    # rho_g ~ a^(-p) / H, H ~ a^(3/2 - q/2) = a^1.25 -> K_0 ~ a^-3 / rho_g ~ a^(-3 + 2.75)
    k3, k25 = (float(thresholds.K_0_local(x * AU)) for x in (3.0, 25.0))
    assert k25 / k3 == pytest.approx(r**-0.25, rel=1e-12)
    # beta~ = (H/a)^2 ~ a^(2 (1.25 - 1)) = a^0.5
    b3, b25 = (float(nebula.pressure_gradient_parameter(x * AU)) for x in (3.0, 25.0))
    assert b25 / b3 == pytest.approx(r**0.5, rel=1e-12)


def test_the_ring_rule_gives_hc20s_inner_annulus_exactly_at_3_au() -> None:
    assert radial.ring_au(3.0) == (2.0, 4.0)
    a_in, a_out = radial.ring_au(25.0)
    assert a_in == pytest.approx(50 / 3) and a_out == pytest.approx(100 / 3)
    assert radial.ring_area_au2(3.0) == pytest.approx(math.pi * 12.0, rel=1e-15)


def test_region_at_a_distance_scales_budget_and_goal_with_the_ring_area() -> None:
    rule = radial.RadialRule((3.0, 25.0), 0.1, 2.0, 0.05)
    reg = radial.region_at(25.0, rule)
    area = math.pi * ((100 / 3) ** 2 - (50 / 3) ** 2)
    assert (reg.a1_au, reg.a2_au) == radial.ring_au(25.0)
    assert reg.solids_mass_min_earth == pytest.approx(0.1 * area)
    assert reg.solids_mass_max_earth == pytest.approx(2.0 * area)
    assert reg.M_goal_earth == pytest.approx(0.05 * area)
    # no budget: every combination in; the mass of the ring itself is the law's integral
    free = radial.region_at(25.0, radial.RadialRule((25.0,)))
    assert bool(nebula.in_mass_budget(free, 1e-6, 1e-6)) and bool(
        nebula.in_mass_budget(free, 1e6, 1)
    )
    m = float(nebula.solids_mass(free.a1_cm, free.a2_cm)) / M_EARTH
    # 2 pi A_o sigma_o a_o^1.5 (a2^0.5 - a1^0.5) / 0.5, by hand
    hand = 2 * math.pi * 0.01 * 1700.0 * AU**2 * ((100 / 3) ** 0.5 - (50 / 3) ** 0.5) / 0.5
    assert m == pytest.approx(hand / M_EARTH, rel=1e-12)


def test_snapping_to_the_st_l_grid() -> None:
    snapped = radial.snap_stokes([0.04, 0.0123, 1.0], 8)
    k = np.rint(8 * np.log10([0.04, 0.0123, 1.0]))
    assert np.array_equal(snapped, 10.0 ** (k / 8))
    # nearest in log: within half a grid step
    assert np.all(np.abs(np.log10(snapped / np.array([0.04, 0.0123, 1.0]))) <= 0.5 / 8 + 1e-12)
    # the cubes span every grid point between the extremes, descending
    cubes = radial.cube_stokes([0.011, 0.09], 4)
    assert cubes == tuple(float(x) for x in 10.0 ** (np.arange(-4, -9, -1) / 4))
