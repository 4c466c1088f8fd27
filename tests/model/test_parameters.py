"""The model parameters object and its use by the multipliers, thresholds, IMF and evaluation."""

from __future__ import annotations

import ast
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pipeline.model import constants as const
from pipeline.model import nebula
from pipeline.model.combinations import CombinationGrid
from pipeline.model.evaluation import evaluate_stokes
from pipeline.model.grid import BinGrid
from pipeline.model.multipliers import beta_C, beta_min, beta_S, scale_ratio, split_betas
from pipeline.model.parameters import (
    DEFAULT_PARAMETERS,
    PARAMETER_NAMES,
    ModelParameterError,
    ModelParameters,
)
from pipeline.model.thresholds import (
    THRESHOLD_VARIANTS,
    minimum_enstrophy,
    ram_pressure_threshold,
    rotation_threshold_coefficient,
)

ROOT = Path(__file__).resolve().parents[2]
A3 = 3.0 * const.AU


def test_defaults_are_model_md_values() -> None:
    p = DEFAULT_PARAMETERS
    assert p.as_dict() == {
        "gamma": 0.3,
        "beta_1": 11.0,
        "beta_2": 3.0,
        "ell_1": 0.5,
        "ell_2": 0.0625,
        "beta_S1": 22.65,
        "We_star": 1.0,
        "phi_limit": 100.0,
        "rho_s": 2.0,
        "phi1_factor": 1.0,
        "threshold_location": "local",
        "peak_rule": "levels",
        "rate_band_min": 0.01,
        "rate_band_max": 100.0,
        "T_pa": "inverse_omega",
        "layer_beta": "F_beta",
    }
    assert tuple(p.as_dict()) == PARAMETER_NAMES
    assert ModelParameters() == p and hash(ModelParameters()) == hash(p)


@pytest.mark.parametrize(
    ("changes", "key"),
    [
        ({"gamma": 1.5}, "gamma"),
        ({"gamma": -0.1}, "gamma"),
        ({"beta_1": 0.0}, "beta_1"),
        ({"beta_2": -3.0}, "beta_2"),
        ({"beta_S1": float("nan")}, "beta_S1"),
        ({"We_star": float("inf")}, "We_star"),
        ({"phi_limit": 0.0}, "phi_limit"),
        ({"rho_s": -2.0}, "rho_s"),
        ({"phi1_factor": 0.0}, "phi1_factor"),
        ({"ell_1": 1.5}, "ell_1"),
        ({"ell_2": 0.5}, "ell_2"),  # not below ell_1 = 0.5
        ({"ell_2": 0.0}, "ell_2"),
        ({"We_star": True}, "We_star"),
        ({"rho_s": "2"}, "rho_s"),
    ],
)
def test_invalid_parameters_name_the_field(changes: dict, key: str) -> None:
    with pytest.raises(ModelParameterError) as info:
        ModelParameters(**changes)
    assert info.value.key == key
    assert str(info.value).startswith(f"{key}: ")


def test_from_mapping_rejects_unknown_keys_and_stores_floats() -> None:
    with pytest.raises(ModelParameterError) as info:
        ModelParameters.from_mapping({"We": 3})
    assert info.value.key == "We"
    p = ModelParameters.from_mapping({"We_star": 3})
    assert isinstance(p.We_star, float) and p.We_star == 3.0
    assert p.differences(DEFAULT_PARAMETERS) == ("We_star",)


# ---------------------------------------- multipliers (docs/model.md#multipliers)


def test_default_parameters_reproduce_the_multipliers_bit_for_bit() -> None:
    levels = np.arange(0, 61)
    for St_L in (0.16, 0.04, 0.0025, 1e-4):
        got = split_betas(St_L, levels, DEFAULT_PARAMETERS)
        ref = split_betas(St_L, levels)
        np.testing.assert_array_equal(got[0], ref[0])
        np.testing.assert_array_equal(got[1], ref[1])


@given(
    beta_1=st.floats(1.5, 50.0),
    beta_2=st.floats(1.0, 10.0),
    beta_S1=st.floats(1.5, 60.0),
    n1=st.integers(0, 6),
    gap=st.integers(3, 12),
)
def test_power_law_passes_through_its_anchors(
    beta_1: float, beta_2: float, beta_S1: float, n1: int, gap: int
) -> None:
    """beta_min(l_1) = beta_1, beta_S(l_1) = beta_S1, both equal beta_2 at l_2 and below."""
    n2 = n1 + gap
    p = ModelParameters(
        beta_1=beta_1,
        beta_2=beta_2,
        beta_S1=beta_S1,
        ell_1=float(scale_ratio(n1)),
        ell_2=float(scale_ratio(n2)),
    )
    np.testing.assert_allclose(beta_min(n1, p), beta_1, rtol=1e-12)
    np.testing.assert_allclose(beta_S(n1, p), beta_S1, rtol=1e-12)
    np.testing.assert_allclose(beta_min(n2, p), beta_2, rtol=1e-12)
    np.testing.assert_allclose(beta_S(n2, p), beta_2, rtol=1e-12)
    np.testing.assert_array_equal(beta_min(n2 + np.arange(1, 5), p), beta_2)
    # the Stokes-number factor of HC20 §2.1.1 does not depend on the parameters
    St_L = 0.02
    np.testing.assert_allclose(
        beta_C(St_L, n1, p) / beta_min(n1, p), beta_C(St_L, n1) / beta_min(n1), rtol=1e-12
    )


# ---------------------------------------- thresholds (docs/model.md#thresholds)

levels_st = st.integers(0, 60)
alpha_st = st.floats(1e-5, 1e-2)
F_st = st.floats(0.1, 30.0)
we_st = st.floats(0.1, 100.0)


@given(N=levels_st, alpha=alpha_st, F_rho=F_st, F_beta=F_st, We=we_st)
def test_ram_pressure_threshold_scales_as_inverse_sqrt_weber(
    N: int, alpha: float, F_rho: float, F_beta: float, We: float
) -> None:
    base = ram_pressure_threshold(N, alpha, F_rho, F_beta, A3)
    got = ram_pressure_threshold(N, alpha, F_rho, F_beta, A3, params=ModelParameters(We_star=We))
    np.testing.assert_allclose(got / base, We**-0.5, rtol=1e-13)


def test_defaults_keep_the_model_md_check_values() -> None:
    # docs/model.md#thresholds check values: 3 AU, F_rho = 10, F_beta = 1, alpha = 1e-3, N = 18,
    # the thresholds as printed (the reference location)
    p = ModelParameters(threshold_location="reference")
    np.testing.assert_allclose(
        rotation_threshold_coefficient(18, 10.0, A3, params=p), 2822.7, rtol=2e-5
    )
    np.testing.assert_allclose(
        ram_pressure_threshold(18, 1e-3, 10.0, 1.0, A3, params=p), 419.82, rtol=2e-5
    )


@given(N=levels_st, F_rho=F_st, factor=st.floats(0.01, 100.0))
def test_phi1_factor_multiplies_the_rotation_threshold(N: int, F_rho: float, factor: float) -> None:
    base = rotation_threshold_coefficient(N, F_rho, A3, 1.0 / 3.0)
    got = rotation_threshold_coefficient(
        N, F_rho, A3, 1.0 / 3.0, params=ModelParameters(phi1_factor=factor)
    )
    np.testing.assert_allclose(got / base, factor, rtol=1e-14)


# ---------------------------------------- evaluation (docs/model.md#imf)

GRID = BinGrid(48, -6.0, 6.0)


def _combos() -> CombinationGrid:
    return CombinationGrid(
        region=nebula.region("inner"),
        alpha=(1e-4, 1e-3),
        F_rho=(1.0, 10.0),
        A_ratio=(1.0, 10.0),
        F_beta=(1.0, 0.1),
        thresholds=(THRESHOLD_VARIANTS["nominal"], THRESHOLD_VARIANTS["relaxed"]),
    )


def _levels(seed: int, n_levels: int) -> list[tuple[int, np.ndarray]]:
    """Random non-negative per-bin probabilities, heavy in the high-C corner sometimes."""
    rng = np.random.default_rng(seed)
    out = []
    for N in range(1, n_levels + 1):
        P = rng.random((GRID.bins, GRID.bins)) ** 4
        P /= P.sum()
        out.append((N, P))
    return out


@given(
    seed=st.integers(0, 2**16),
    we_low=st.floats(0.1, 30.0),
    ratio=st.floats(1.0, 30.0),
    n_levels=st.integers(1, 12),
)
def test_a_larger_weber_number_never_reduces_the_forming_region(
    seed: int, we_low: float, ratio: float, n_levels: int
) -> None:
    """Phi_2 falls as We* grows, so R_N can only grow: I_P per level never decreases, and every
    combination that formed planetesimals still does (docs/model.md#thresholds, #imf)."""
    levels = _levels(seed, n_levels)
    combos = _combos()
    lo = evaluate_stokes(0.04, levels, GRID, combos, params=ModelParameters(We_star=we_low))
    hi = evaluate_stokes(0.04, levels, GRID, combos, params=ModelParameters(We_star=we_low * ratio))
    ok = lo.in_budget
    assert np.all(hi.I_P[ok] >= lo.I_P[ok])
    assert np.all(hi.has_admissible_peak[lo.has_admissible_peak])


@given(
    i=st.integers(0, GRID.bins - 1),
    j=st.integers(0, GRID.bins - 1),
    N=st.integers(1, 40),
    we_low=st.floats(0.1, 30.0),
    ratio=st.floats(1.0, 30.0),
)
def test_every_bin_in_the_region_stays_in_it_at_larger_weber(
    i: int, j: int, N: int, we_low: float, ratio: float
) -> None:
    """Bin by bin: a delta at bin (i, j) has I_P = 1 exactly when the bin is in R_N."""
    P = np.zeros((GRID.bins, GRID.bins))
    P[i, j] = 1.0
    combos = _combos()
    lo = evaluate_stokes(0.04, [(N, P)], GRID, combos, params=ModelParameters(We_star=we_low))
    hi = evaluate_stokes(
        0.04, [(N, P)], GRID, combos, params=ModelParameters(We_star=we_low * ratio)
    )
    inside_lo = lo.I_P[lo.in_budget] == 1.0
    inside_hi = hi.I_P[hi.in_budget] == 1.0
    assert np.all(inside_hi[inside_lo])


def test_weber_number_changes_the_region_somewhere() -> None:
    """Guard for the property tests above: a different We* is not a no-op on this grid."""
    levels = _levels(1, 10)
    combos = _combos()
    lo = evaluate_stokes(0.04, levels, GRID, combos, params=ModelParameters(We_star=1.0))
    hi = evaluate_stokes(0.04, levels, GRID, combos, params=ModelParameters(We_star=10.0))
    ok = lo.in_budget
    assert np.any(hi.I_P[ok] > lo.I_P[ok])


def test_evaluation_uses_rho_s_and_phi_limit() -> None:
    levels = _levels(3, 10)
    combos = _combos()
    base = evaluate_stokes(0.04, levels, GRID, combos)
    dense = evaluate_stokes(0.04, levels, GRID, combos, params=ModelParameters(rho_s=16.0))
    ok = base.in_budget
    # D = (6 M / (pi rho_s))^(1/3): eight times the density halves every diameter
    np.testing.assert_allclose(dense.D_km[ok], base.D_km[ok] / 2.0, rtol=1e-14)
    np.testing.assert_array_equal(dense.I_P[ok], base.I_P[ok])
    # the mass-loading limit only decides which levels qualify for the peak
    tight = evaluate_stokes(0.04, levels, GRID, combos, params=ModelParameters(phi_limit=1e-30))
    np.testing.assert_array_equal(tight.I_P[ok], base.I_P[ok])
    forming = base.has_forming_probability
    assert forming.any()
    assert np.all(tight.over_mass_limit[forming])
    assert not tight.has_admissible_peak.any() and np.all(tight.N_peak[forming] == -1)
    # the unrestricted peak does not depend on the limit
    np.testing.assert_array_equal(tight.N_peak_unrestricted, base.N_peak_unrestricted)
    loose = evaluate_stokes(0.04, levels, GRID, combos, params=ModelParameters(phi_limit=1e300))
    assert not loose.over_mass_limit.any()


def test_explicit_defaults_give_identical_evaluations() -> None:
    levels = _levels(5, 8)
    combos = _combos()
    a = evaluate_stokes(0.01, levels, GRID, combos)
    b = evaluate_stokes(0.01, levels, GRID, combos, params=replace(DEFAULT_PARAMETERS))
    for name in ("I_P", "Phibar", "D_km", "D_peak_km", "N_peak", "Mdot_ratio"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_minimum_enstrophy_is_not_a_model_parameter() -> None:
    np.testing.assert_array_equal(minimum_enstrophy(np.arange(5)), 2.0 ** (-4 * np.arange(5) / 9))


# ---------------------------------------- no hidden constants

SPEC_CHANGEABLE = {
    "GAMMA_CORRELATION",
    "BETA1_C",
    "BETA1_S",
    "BETA2",
    "L1_OVER_L",
    "L2_OVER_L",
    "WEBER_CRITICAL",
    "PHI_LIMIT",
    "RHO_PLANETESIMAL",
    "PHI1_FACTOR",
}


def _model_sources() -> list[Path]:
    return sorted((ROOT / "pipeline").rglob("*.py"))


@pytest.mark.parametrize("path", _model_sources(), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_function_reads_a_spec_changeable_constant(path: Path) -> None:
    """Only constants.py (where they are defined) and parameters.py (the defaults) may name the
    constants a [model] table can change; everything else takes a ModelParameters."""
    if path.name in ("constants.py", "parameters.py") and path.parent.name == "model":
        return
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Name) and node.id in SPEC_CHANGEABLE:
            pytest.fail(f"{path.relative_to(ROOT)}:{node.lineno} reads {node.id}")
        if isinstance(node, ast.Attribute) and node.attr in SPEC_CHANGEABLE:
            pytest.fail(f"{path.relative_to(ROOT)}:{node.lineno} reads .{node.attr}")
        if isinstance(node, ast.alias) and node.name in SPEC_CHANGEABLE:
            pytest.fail(f"{path.relative_to(ROOT)} imports {node.name}")
