"""``threshold_location`` (docs/thresholds.md#threshold-location): both settings against thresholds
computed by hand at 3 AU and 25 AU.

The hand values use only the nebula check values docs/model.md#nebula prints (``H``, ``rho_g`` and
``beta~`` at 1, 3 and 25 AU for ``F_rho = F_beta = 1``), ``M_sun`` and ``AU``, and the threshold
formulas written out here, not the code under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.model import thresholds
from pipeline.model.constants import AU, M_SUN
from pipeline.model.parameters import ModelParameterError, ModelParameters

# docs/model.md#nebula check values (F_rho = F_beta = 1): H [cm], rho_g [g/cm^3], beta~ [-]
NEBULA = {
    1.0: (6.6082e11, 1.2863e-9, 1.951e-3),
    3.0: (2.6091e12, 6.2697e-11, 3.380e-3),
    25.0: (3.6941e13, 1.8408e-13, 9.756e-3),
}
LOCAL = ModelParameters(threshold_location="local")
REFERENCE = ModelParameters(threshold_location="reference")
N = 9  # 2^(4N/9) = 16 and 2^(N/3) = 8: the level factors are exact small numbers
F_RHO, ALPHA, F_BETA = 0.3, 1e-3, 0.1
REL = 5e-4  # the printed nebula values carry 4-5 digits


def hand_K0(a_au: float, F_rho: float) -> float:
    """``3 M_sun / (4 pi rho_g(a) a^3)`` from the printed ``rho_g`` (``∝ F_rho``)."""
    _H, rho_g, _b = NEBULA[a_au]
    return 3.0 * M_SUN / (4.0 * math.pi * rho_g * F_rho * (a_au * AU) ** 3)


def hand_headwind(a_au: float, F_beta: float) -> float:
    """``a beta~(a) / H(a)`` from the printed values (``beta~ ∝ F_beta``)."""
    H, _rho, beta = NEBULA[a_au]
    return a_au * AU * beta * F_beta / H


def hand_phi1_over_S(a_au: float, location: str, f_1: float) -> float:
    if location == "local":
        return f_1 * 16.0 * hand_K0(a_au, F_RHO)
    return f_1 * 16.0 * hand_K0(1.0, F_RHO) * a_au ** (1.5 - 1.5)  # (a/a_o)^(p - 3/2), p = 3/2


def hand_phi2(a_au: float, location: str, f_2: float) -> float:
    where = a_au if location == "local" else 1.0
    factor = 1.0 if location == "local" else a_au ** ((1.5 - 1.5) / 2.0)
    K = hand_K0(where, F_RHO)
    return f_2 * 8.0 * hand_headwind(where, F_BETA) * math.sqrt(2.0 * K / ALPHA) * factor


@pytest.mark.parametrize("a_au", [3.0, 25.0])
@pytest.mark.parametrize("location", ["local", "reference"])
@pytest.mark.parametrize("f", [1.0, 1.0 / 3.0])  # nominal and relaxed
def test_thresholds_match_the_hand_computation(a_au: float, location: str, f: float) -> None:
    params = ModelParameters(threshold_location=location)
    a = a_au * AU
    got_1 = float(thresholds.rotation_threshold_coefficient(N, F_RHO, a, f, params=params))
    got_2 = float(thresholds.ram_pressure_threshold(N, ALPHA, F_RHO, F_BETA, a, f, params=params))
    assert got_1 == pytest.approx(hand_phi1_over_S(a_au, location, f), rel=REL)
    assert got_2 == pytest.approx(hand_phi2(a_au, location, f), rel=REL)


@pytest.mark.parametrize(
    ("a_au", "phi1_ratio", "phi2_ratio"),
    # the numbers, (a/a_o)^(-1/4) and (a/a_o)^(1/8) for T ∝ a^(-1/2)
    [(3.0, 0.760, 1.147), (25.0, 0.447, 1.495)],
)
def test_local_over_reference_is_the_power_law(
    a_au: float, phi1_ratio: float, phi2_ratio: float
) -> None:
    a = a_au * AU
    r1 = thresholds.rotation_threshold_coefficient(
        N, F_RHO, a, params=LOCAL
    ) / thresholds.rotation_threshold_coefficient(N, F_RHO, a, params=REFERENCE)
    r2 = thresholds.ram_pressure_threshold(
        N, ALPHA, F_RHO, F_BETA, a, params=LOCAL
    ) / thresholds.ram_pressure_threshold(N, ALPHA, F_RHO, F_BETA, a, params=REFERENCE)
    assert float(r1) == pytest.approx(a_au**-0.25, rel=1e-12)
    assert float(r2) == pytest.approx(a_au**0.125, rel=1e-12)
    assert float(r1) == pytest.approx(phi1_ratio, abs=5e-4)
    assert float(r2) == pytest.approx(phi2_ratio, abs=5e-4)


def test_the_mass_loading_floor_at_F_rho_0_3() -> None:
    """``Phi_1(S_min) = f_1 K_0``: with the reference location 367 (nominal) and 122 (relaxed),
    both above ``Phi_limit = 100``; locally at 25 AU 164 and 55 (docs/thresholds.md)."""
    s_min = thresholds.minimum_enstrophy(N)
    for location, a_au, nominal, relaxed in (
        ("reference", 25.0, 367.5, 122.5),
        ("local", 25.0, 164.4, 54.8),
        ("local", 3.0, 279.3, 93.1),
    ):
        params = ModelParameters(threshold_location=location)
        floor = [
            float(thresholds.rotation_threshold(N, s_min, 0.3, a_au * AU, f, params=params))
            for f in (1.0, 1.0 / 3.0)
        ]
        assert floor == pytest.approx([nominal, relaxed], abs=0.1)


def test_both_locations_agree_at_a_o() -> None:
    for params in (LOCAL, REFERENCE):
        assert float(thresholds.rotation_threshold_coefficient(N, 2.0, AU, params=params)) == (
            pytest.approx(float(thresholds.rotation_threshold_coefficient(N, 2.0, AU)), rel=1e-12)
        )
    np.testing.assert_allclose(
        thresholds.ram_pressure_threshold(N, ALPHA, 2.0, F_BETA, AU, params=LOCAL),
        thresholds.ram_pressure_threshold(N, ALPHA, 2.0, F_BETA, AU, params=REFERENCE),
        rtol=1e-12,
    )


def test_default_is_local_and_bad_names_are_refused() -> None:
    assert ModelParameters().threshold_location == "local"
    with pytest.raises(ModelParameterError, match=r"threshold_location.*'local'.*'reference'"):
        ModelParameters(threshold_location="at_1AU")
    with pytest.raises(ModelParameterError, match="threshold_location"):
        ModelParameters(threshold_location=1.0)  # type: ignore[arg-type]


@pytest.mark.parametrize("a_au", [3.0, 25.0])
@pytest.mark.parametrize("location", ["local", "reference"])
def test_size_floor_matches_the_hand_computation(a_au: float, location: str) -> None:
    """``D_min = (6 Phi_limit rho_g / (pi rho_s))^(1/3) f_2 H (a beta~/H)_t (2 K_0,t)^(1/2) /
    Phi_limit`` with ``_t`` where the thresholds are taken (docs/thresholds.md#size-floor)."""
    where = a_au if location == "local" else 1.0
    H, rho_g, _b = NEBULA[a_au]
    F_rho, F_beta, f_2 = 3.0, 0.03, 1.0 / 3.0
    l_star = f_2 * H * hand_headwind(where, F_beta) * math.sqrt(2.0 * hand_K0(where, F_rho)) / 100
    hand = (6.0 * 100.0 * rho_g * F_rho / (math.pi * 2.0)) ** (1 / 3) * l_star / 1e5
    params = ModelParameters(threshold_location=location)
    got = thresholds.minimum_planetesimal_diameter_km(a_au * AU, F_rho, F_beta, f_2, params=params)
    assert float(got) == pytest.approx(hand, rel=REL)


def test_size_floor_values_and_scaling() -> None:
    """311 km f_2 F_beta F_rho^(-1/6) at 3 AU as printed, x1.147 with local thresholds; HC20's
    "around 10 km nominal, about 3 km relaxed" is the F_beta = 0.03 column."""
    a = 3.0 * AU
    d = thresholds.minimum_planetesimal_diameter_km
    assert float(d(a, 1.0, 1.0, params=REFERENCE)) == pytest.approx(310.8, abs=0.1)
    assert float(d(a, 10.0, 0.1, 1 / 3, params=REFERENCE)) == pytest.approx(
        310.77 * 0.1 / 3 * 10 ** (-1 / 6), rel=1e-4
    )
    assert float(d(a, 1.0, 1.0) / d(a, 1.0, 1.0, params=REFERENCE)) == pytest.approx(3**0.125)
    assert float(d(a, 1.0, 0.03)) == pytest.approx(10.7, abs=0.05)
    assert float(d(a, 1.0, 0.03, 1 / 3)) == pytest.approx(3.57, abs=0.01)


def test_F_rho_0_3_is_reachable_from_a_shipped_sweep() -> None:
    """HC20's Fig. 8 statement (outer nebula, F_rho = 0.3, A/A_o up to 30) is evaluated by
    sweeps/paper-outer.toml, with the default threshold location and peak rule."""
    from pathlib import Path

    from pipeline.model import nebula
    from pipeline.model.parameters import DEFAULT_PARAMETERS
    from pipeline.sweep.spec import load_spec

    spec = load_spec(Path(__file__).resolve().parents[2] / "sweeps" / "paper-outer.toml")
    n = spec.nebula
    assert n.region == "outer" and spec.model == DEFAULT_PARAMETERS
    i_rho, i_A = list(n.F_rho).index(0.3), list(n.A_ratio).index(30.0)
    assert n.allowed_mask()[:, i_rho, i_A].all()  # every alpha and F_beta
    assert bool(nebula.in_mass_budget(nebula.region("outer"), 0.3, 30.0))
    assert {v.name for v in n.threshold_variants} == {"nominal", "relaxed"}
