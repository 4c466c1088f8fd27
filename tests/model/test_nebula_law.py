"""The nebula law as parameters and explicit regions (issue 36; docs/model.md#nebula,
#mass-budget, #drag).

Hand values: every expected number here is computed in this file from the formulas of
docs/model.md#nebula, #thresholds and #drag with the constants of docs/model.md#constants typed
in again, not by calling the functions under test; the printed check values of
docs/model.md#nebula and #mass-budget pin HC20's law.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pipeline.model import drag, nebula, thresholds
from pipeline.model.combinations import CombinationGrid, region_of_attrs
from pipeline.model.evaluation import evaluate_stokes
from pipeline.model.grid import BinGrid
from pipeline.model.parameters import ModelParameters
from pipeline.model.thresholds import THRESHOLD_VARIANTS
from tests.checkvalues import assert_printed
from tests.exact_helpers import exact_level_probabilities

# docs/model.md#constants, typed again (CGS)
G, M_SUN, AU, K_B, M_H2, GAMMA = 6.674e-8, 1.989e33, 1.496e13, 1.381e-16, 3.35e-24, 1.4
M_EARTH, A_O, SIGMA_H2 = 5.972e27, 0.01, 2.0e-15

#: a law unlike HC20's in every constant (a lighter star, a flatter and cooler disk, another
#: reference distance)
OTHER = nebula.NebulaLaw(
    sigma_o_g_cm2=900.0, p=1.0, T_o_K=150.0, q=0.6, M_star_msun=0.5, a_o_au=2.0
)
LAWS = {"hc20": nebula.HC20_LAW, "other": OTHER}


class Hand:
    """The nebula of docs/model.md#nebula at distance ``a_au`` by hand."""

    def __init__(self, law: nebula.NebulaLaw, a_au: float, F_rho: float = 1.0) -> None:
        self.law, self.F_rho = law, F_rho
        self.a = a_au * AU
        x = a_au / law.a_o_au
        self.sigma = F_rho * law.sigma_o_g_cm2 * x ** (-law.p)
        self.T = law.T_o_K * x ** (-law.q)
        self.c = math.sqrt(GAMMA * K_B * self.T / M_H2)
        self.M = law.M_star_msun * M_SUN
        self.Omega = math.sqrt(G * self.M / self.a**3)
        self.H = self.c / self.Omega
        self.rho_g = self.sigma / (2 * self.H)

    def solids_sigma(self, A_ratio: float = 1.0) -> float:
        return A_O * A_ratio * self.sigma

    def beta(self, F_beta: float = 1.0) -> float:
        return F_beta * (self.H / self.a) ** 2

    def K_0_local(self) -> float:
        return 3 * self.M / (4 * math.pi * self.rho_g * self.a**3)

    def stokes_of_radius(self, r: float, rho_m: float = 3.0) -> float:
        """docs/model.md#drag, the default (epstein-stokes) law: St_L = t_s(r) Omega."""
        v_th = math.sqrt(8 * K_B * self.T / (math.pi * M_H2))
        lam = M_H2 / (self.rho_g * SIGMA_H2)
        t_s = rho_m * r / (self.rho_g * v_th) * (1 + 4 * r / (9 * lam))
        return t_s * self.Omega


def annulus_mass(law: nebula.NebulaLaw, a1_au: float, a2_au: float, F_rho: float, A: float):
    """integral_{a1}^{a2} 2 pi a A sigma(a) da, by the trapezoid rule on a fine grid (not the
    closed form the code uses)."""
    a = np.linspace(a1_au, a2_au, 200_001) * AU
    sigma = F_rho * law.sigma_o_g_cm2 * (a / (law.a_o_au * AU)) ** (-law.p)
    return float(np.trapezoid(2 * np.pi * a * A_O * A * sigma, a))


@pytest.mark.parametrize("law_name", sorted(LAWS))
@pytest.mark.parametrize("a_au", [3.0, 25.0])
def test_the_law_at_3_and_25_au_against_hand_values(law_name: str, a_au: float) -> None:
    law = LAWS[law_name]
    F_rho, F_beta, A_ratio = 3.0, 0.1, 10.0
    h = Hand(law, a_au, F_rho)
    a = a_au * AU
    rel = 1e-12
    assert math.isclose(float(nebula.surface_density(a, F_rho, law=law)), h.sigma, rel_tol=rel)
    assert math.isclose(
        float(nebula.solids_surface_density(a, F_rho, A_ratio, law=law)),
        h.solids_sigma(A_ratio),
        rel_tol=rel,
    )
    assert math.isclose(float(nebula.temperature(a, law=law)), h.T, rel_tol=rel)
    assert math.isclose(float(nebula.kepler_frequency(a, law=law)), h.Omega, rel_tol=rel)
    assert math.isclose(float(nebula.scale_height(a, law=law)), h.H, rel_tol=rel)
    assert math.isclose(float(nebula.gas_density(a, F_rho, law=law)), h.rho_g, rel_tol=rel)
    assert math.isclose(
        float(nebula.pressure_gradient_parameter(a, F_beta, law=law)), h.beta(F_beta), rel_tol=rel
    )
    assert math.isclose(float(thresholds.K_0_local(a, F_rho, law=law)), h.K_0_local(), rel_tol=rel)
    # K_0 "as printed": at a_o of the law
    ref = Hand(law, law.a_o_au, F_rho)
    assert math.isclose(float(thresholds.K_0(F_rho, law=law)), ref.K_0_local(), rel_tol=rel)
    # St_L of a fixed radius, both ways
    r = 1.0  # cm
    st = h.stokes_of_radius(r)
    got = float(drag.stokes_number_of_radius(r, a, F_rho, nebula_law=law))
    assert math.isclose(got, st, rel_tol=rel)
    back = float(drag.particle_radius_from_stokes(st, a, F_rho, nebula_law=law))
    assert math.isclose(back, r, rel_tol=1e-10)


def test_hc20_printed_values_hold_for_the_default_law() -> None:
    """docs/model.md#nebula, #mass-budget, #thresholds, as printed."""
    for a_au, sigma_s, beta in ((3.0, "3.2717", "3.380e-3"), (25.0, "0.136", "9.756e-3")):
        h = Hand(nebula.HC20_LAW, a_au)
        assert_printed(h.solids_sigma(), sigma_s)
        assert_printed(h.beta(), beta)
    assert_printed(Hand(nebula.HC20_LAW, 1.0).K_0_local(), "110.26")
    assert_printed(Hand(nebula.HC20_LAW, 1.0, 10.0).K_0_local(), "11.026")
    assert_printed(annulus_mass(nebula.HC20_LAW, 2, 4, 1, 1) / M_EARTH, "4.6897")
    assert_printed(annulus_mass(nebula.HC20_LAW, 16, 30, 1, 1) / M_EARTH, "11.826")


@pytest.mark.parametrize("law_name", sorted(LAWS))
def test_annulus_mass_and_budget_follow_the_law(law_name: str) -> None:
    law = LAWS[law_name]
    for a1, a2 in ((2.0, 4.0), (16.0, 30.0)):
        expected = annulus_mass(law, a1, a2, 3.0, 10.0)
        got = float(nebula.solids_mass(a1 * AU, a2 * AU, 3.0, 10.0, law=law))
        assert math.isclose(got, expected, rel_tol=1e-9)
    # the budget is the region's mass range over the mass of the region's law
    inner = dataclasses.replace(nebula.REGIONS["inner"], law=law)
    F_rho = np.array([0.3, 1.0, 3.0, 10.0, 30.0])[:, None]
    A = np.array([1.0, 3.0, 10.0])[None, :]
    mass = np.vectorize(lambda f, x: annulus_mass(law, 2.0, 4.0, f, x))(F_rho, A) / M_EARTH
    expected_ok = (mass >= 5.0) & (mass <= 250.0)
    assert (nebula.in_mass_budget(inner, F_rho, A) == expected_ok).all()


def test_a_lighter_star_scales_omega_k0_and_h_as_the_formulas_say() -> None:
    """Halving M_star: Omega, rho_g and K_0(a) over sqrt(2), H times sqrt(2), beta~ times 2."""
    light = nebula.NebulaLaw(M_star_msun=0.5)
    a = 3.0 * AU
    s = math.sqrt(2.0)
    pairs = [
        (nebula.kepler_frequency(a, law=light), nebula.kepler_frequency(a) / s),
        (nebula.scale_height(a, law=light), nebula.scale_height(a) * s),
        (nebula.gas_density(a, law=light), nebula.gas_density(a) / s),
        (thresholds.K_0_local(a, law=light), thresholds.K_0_local(a) / s),
        (
            nebula.pressure_gradient_parameter(a, law=light),
            2 * nebula.pressure_gradient_parameter(a),
        ),
    ]
    for got, expected in pairs:
        assert math.isclose(float(got), float(expected), rel_tol=1e-12)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("sigma_o_g_cm2", 0.0),
        ("p", -1.0),
        ("T_o_K", math.nan),
        ("q", math.inf),
        ("M_star_msun", -1),
    ],
)
def test_law_rejects_non_positive_or_non_finite(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=rf"^{field}: must be finite and > 0"):
        nebula.NebulaLaw(**{field: value})


# ---------------------------------------------------------------- presets = explicit regions

GRID = BinGrid(64, -4.0, 4.0)


def _combos(region: nebula.Region) -> CombinationGrid:
    return CombinationGrid(
        region=region,
        alpha=(1e-4, 1e-3),
        F_rho=(0.3, 1.0, 3.0, 10.0),
        A_ratio=(1.0, 3.0, 10.0),
        F_beta=(1.0, 0.1),
        thresholds=(THRESHOLD_VARIANTS["nominal"], THRESHOLD_VARIANTS["relaxed"]),
    )


def _arrays(ev: object) -> dict[str, np.ndarray]:
    out = {}
    for f in dataclasses.fields(ev):  # type: ignore[arg-type]
        value = getattr(ev, f.name)
        if value is not None:
            out[f.name] = np.asarray(value)
    return out


@pytest.mark.parametrize("preset", ["inner", "outer"])
@pytest.mark.parametrize("location", ["local", "reference"])
def test_a_preset_and_its_explicit_table_evaluate_bit_identically(
    preset: str, location: str
) -> None:
    """The presets are the explicit table filled in: evaluating a tiny exact cube with the
    region written out (under another name, so nothing can look it up by name) gives the same
    bits as with the preset."""
    named = nebula.REGIONS[preset]
    explicit = nebula.explicit_region(named.definition(), name="written-out")
    assert explicit != named and explicit.definition() == named.definition()
    params = ModelParameters(threshold_location=location)
    St_L = 0.04
    levels = list(exact_level_probabilities(St_L, 14, GRID))
    a = _arrays(evaluate_stokes(St_L, iter(levels), GRID, _combos(named), params=params))
    b = _arrays(evaluate_stokes(St_L, iter(levels), GRID, _combos(explicit), params=params))
    assert a.keys() == b.keys()
    for name in a:
        assert a[name].dtype == b[name].dtype, name
        assert np.array_equal(a[name], b[name], equal_nan=a[name].dtype.kind == "f"), name
    # the cube is not trivial here: something is in the budget and has I_P > 0
    assert a["in_budget"].any() and (np.nan_to_num(a["I_P"]) > 0).any()


def test_the_evaluation_uses_the_region_law_everywhere() -> None:
    """One law written at two reference distances (``a_o`` = 1 AU and 3 AU with ``sigma_o``,
    ``T_o`` moved along the power laws) is the same nebula: every result agrees to rounding.
    A different star moves the results; the stored particle radius is the drag law's radius
    in the region's law, by hand."""
    x = 3.0
    moved = nebula.NebulaLaw(
        sigma_o_g_cm2=1700.0 * x**-1.5, p=1.5, T_o_K=300.0 * x**-0.5, q=0.5, a_o_au=x
    )
    St_L = 0.04
    levels = list(exact_level_probabilities(St_L, 14, GRID))
    inner = nebula.REGIONS["inner"]
    evs = {
        name: _arrays(
            evaluate_stokes(St_L, iter(levels), GRID, _combos(dataclasses.replace(inner, law=law)))
        )
        for name, law in (("hc20", nebula.HC20_LAW), ("moved", moved), ("light", OTHER))
    }
    base, same, other = evs["hc20"], evs["moved"], evs["light"]
    for name in base:
        if base[name].dtype.kind == "f":
            np.testing.assert_allclose(same[name], base[name], rtol=1e-9, err_msg=name)
        else:
            assert np.array_equal(same[name], base[name]), name
    ok = other["in_budget"]
    assert not np.array_equal(ok, base["in_budget"])  # the budget follows the law
    # the particle radius of each evaluated combination, by hand, in the other law
    combos = _combos(dataclasses.replace(inner, law=OTHER))
    mesh = combos.mesh()
    checked = 0
    for idx in zip(*np.nonzero(ok), strict=True):
        F_rho = float(mesh["F_rho"][idx])
        h = Hand(OTHER, inner.a_au, F_rho)
        r = float(other["r_p_cm"][idx])
        assert math.isclose(h.stokes_of_radius(r), St_L, rel_tol=1e-10)
        # the production rate (docs/model.md#imf) from the stored peak, in the other law
        if other["N_peak"][idx] < 0:
            continue
        alpha, F_beta = float(mesh["alpha"][idx]), float(mesh["F_beta"][idx])
        h_d = h.H / math.sqrt(1 + St_L / alpha)
        layer = min(h_d, h.H * math.sqrt(h.beta(F_beta)))
        area = math.pi * ((inner.a2_au * AU) ** 2 - (inner.a1_au * AU) ** 2)
        peak = float(other["I_P_peak"][idx]) * float(other["Phibar_peak"][idx])
        Mdot = 2 * area * layer * h.rho_g * peak * h.Omega
        assert math.isclose(float(other["Mdot_pa"][idx]), Mdot, rel_tol=1e-10)
        checked += 1
    assert checked > 0


def test_region_attrs_round_trip() -> None:
    custom = nebula.explicit_region(
        {
            "a_au": 10.0,
            "a_in_au": 8.0,
            "a_out_au": 12.5,
            "solids_mass_min_earth": 0.0,
            "solids_mass_max_earth": 1e3,
            "M_goal_earth": 5.0,
        },
        OTHER,
    )
    for region in (
        nebula.REGIONS["inner"],
        custom,
        dataclasses.replace(custom, law=nebula.HC20_LAW),
    ):
        attrs = _combos(region).attrs()
        assert region_of_attrs(attrs) == region
    # a preset in HC20's law writes no new attributes: its stores are what they were
    attrs = _combos(nebula.REGIONS["outer"]).attrs()
    assert not [k for k in attrs if k.startswith(("region_", "nebula_"))]
    # a store written before regions and laws could be chosen reads as its preset
    assert region_of_attrs({"region": "outer"}) == nebula.REGIONS["outer"]


@pytest.mark.parametrize(
    ("values", "key"),
    [
        ({"a_au": 5.0}, "a_au"),
        ({"a_au": 1.0}, "a_au"),
        ({"a_in_au": 4.0}, "a_out_au"),
        ({"a_out_au": 1.0}, "a_out_au"),
        ({"solids_mass_max_earth": 1.0}, "solids_mass_max_earth"),
        ({"M_goal_earth": -1.0}, "M_goal_earth"),
        ({"a_in_au": math.nan}, "a_in_au"),
    ],
)
def test_explicit_region_names_the_bad_key(values: dict[str, float], key: str) -> None:
    base = nebula.REGIONS["inner"].definition()
    with pytest.raises(ValueError, match=rf"^{key}: "):
        nebula.explicit_region(base | values)
    with pytest.raises(ValueError, match=r"^bogus: unknown key"):
        nebula.explicit_region(base | {"bogus": 1.0})


def test_figures_take_the_law_from_the_region() -> None:
    """The figures that recompute nebula quantities (settling, joint PDF thresholds) use the
    region's law, so a run in another law is drawn in that law."""
    from pipeline.figures.joint_pdf import threshold_values
    from pipeline.figures.settling import stokes_number
    from pipeline.model.parameters import DEFAULT_PARAMETERS
    from pipeline.store.combination import Combination

    region = dataclasses.replace(nebula.REGIONS["outer"], law=OTHER)
    h = Hand(OTHER, region.a_au, 3.0)
    st = float(stokes_number(np.array([1.0]), region, F_rho=3.0)[0])
    assert math.isclose(st, h.stokes_of_radius(1.0), rel_tol=1e-12)
    c = Combination(region, 0.04, 1e-3, 3.0, 1.0, 1.0, "nominal")
    N = 10
    expected = 2.0 ** (4 * N / 9) * h.K_0_local()  # local thresholds (the default)
    phi1_over_S = threshold_values(c, N, params=DEFAULT_PARAMETERS)["phi1_over_S"]
    assert math.isclose(phi1_over_S, expected, rel_tol=1e-12)
