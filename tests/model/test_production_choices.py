"""The two readings of HC20 §2.4's production rate that are ``[model]`` keys: ``T_pa`` (the clump
formation time, ``1/Omega`` or one orbit) and ``layer_beta`` (whether ``beta~`` in the layer
thickness ``h = min(h_d, H sqrt(beta~))`` carries ``F_beta``), docs/model.md#production-rate.

Each non-default value must change ``Mdot_pa`` by the factor its formula gives (computed here by
hand) and nothing else; the defaults must give what the evaluation gave before the keys existed.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pipeline.model import imf, nebula
from pipeline.model.evaluation import CombinationGrid, StokesEvaluation, evaluate_stokes
from pipeline.model.grid import BinGrid
from pipeline.model.parameters import (
    CHOICE_PARAMETERS,
    DEFAULT_PARAMETERS,
    ModelParameterError,
    ModelParameters,
)
from pipeline.model.thresholds import THRESHOLD_VARIANTS, ThresholdVariant
from pipeline.store import imf_attrs
from pipeline.store.results import model_attrs
from pipeline.sweep.spec import SpecError, parse_spec
from tests.conftest import small_spec_text

GRID = BinGrid(48, -4.0, 4.0)
ST_L = 0.04


def _levels(n_levels: int, seed: int) -> list[tuple[int, np.ndarray]]:
    """Random positive probability grids that widen with N (a stand-in for a cascade)."""
    rng = np.random.default_rng(seed)
    c = GRID.centers
    out = []
    for N in range(1, n_levels + 1):
        w = 0.15 * N**0.5
        P = np.exp(-(c[:, None] ** 2 + c[None, :] ** 2) / (2 * w * w))
        P = P * rng.uniform(0.5, 1.5, P.shape)
        out.append((N, P / P.sum()))
    return out


def _combos() -> CombinationGrid:
    # alpha = 1e-2 keeps h_d near H (St_L << alpha): there H sqrt(beta~) is the smaller branch
    # and layer_beta matters; alpha = 1e-4 settles the layer below it for the larger F_beta.
    return CombinationGrid(
        region=nebula.region("inner"),
        alpha=(1e-4, 1e-2),
        F_rho=(0.3, 3.0),
        A_ratio=(1.0, 10.0),
        F_beta=(1.0, 0.1, 0.01),
        thresholds=(THRESHOLD_VARIANTS["nominal"], ThresholdVariant("relaxed", 1 / 3, 1 / 3)),
    )


def _evaluate(params: ModelParameters = DEFAULT_PARAMETERS) -> StokesEvaluation:
    return evaluate_stokes(ST_L, iter(_levels(12, seed=3)), GRID, _combos(), params=params)


@pytest.fixture(scope="module")
def default() -> StokesEvaluation:
    ev = _evaluate()
    assert (ev.Mdot_pa[ev.in_budget] > 0).sum() >= 10  # enough forming rows to compare
    return ev


def _assert_same_except_rate(a: StokesEvaluation, b: StokesEvaluation) -> None:
    """Everything but the rates is identical: the keys enter the production rate only."""
    for name in ("I_P", "Phibar", "D_peak_km", "I_P_peak", "Phibar_peak", "r_p_cm"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(a.N_peak, b.N_peak)
    np.testing.assert_array_equal(a.has_admissible_peak, b.has_admissible_peak)


def test_defaults_give_the_rate_of_the_formula_before_the_keys_bit_for_bit(
    default: StokesEvaluation,
) -> None:
    """The rate as the evaluation computed it before ``T_pa`` and ``layer_beta`` existed:
    ``beta~ = F_beta (H/a)^2`` and ``T_pa = 1/Omega``, same functions, same operation order."""
    combos = _combos()
    region = combos.region
    a = region.a_cm
    m = combos.mesh()
    ok = default.in_budget
    H = float(nebula.scale_height(a))
    h = imf.production_layer_height(
        nebula.particle_layer_thickness(a, ST_L, m["alpha"][ok]),
        H,
        nebula.pressure_gradient_parameter(a, m["F_beta"][ok]),
    )
    found = default.N_peak[ok] >= 0
    old = np.where(
        found,
        imf.production_rate(
            region.a1_cm,
            region.a2_cm,
            h,
            nebula.gas_density(a, m["F_rho"][ok]),
            np.nan_to_num(default.I_P_peak[ok]),
            np.nan_to_num(default.Phibar_peak[ok]),
            float(nebula.large_eddy_time(a)),
        ),
        0.0,
    )
    np.testing.assert_array_equal(default.Mdot_pa[ok], old)
    explicit = _evaluate(ModelParameters(T_pa="inverse_omega", layer_beta="F_beta"))
    for name in ("Mdot_pa", "Mdot_ratio", "Mdot_ratio_unrestricted", "rate_in_band"):
        np.testing.assert_array_equal(getattr(explicit, name), getattr(default, name))


def test_an_orbit_divides_every_rate_by_two_pi(default: StokesEvaluation) -> None:
    orbit = _evaluate(ModelParameters(T_pa="orbit"))
    _assert_same_except_rate(orbit, default)
    rated = default.Mdot_pa > 0
    assert rated.sum() >= 10
    np.testing.assert_allclose(
        orbit.Mdot_pa[rated] / default.Mdot_pa[rated], 1.0 / (2.0 * np.pi), rtol=1e-14
    )
    assert (orbit.Mdot_pa[default.in_budget & ~rated] == 0.0).all()
    np.testing.assert_allclose(
        orbit.Mdot_ratio_unrestricted[rated],
        default.Mdot_ratio_unrestricted[rated] / (2.0 * np.pi),
        rtol=1e-14,
    )


def test_an_unscaled_layer_changes_the_rate_by_the_ratio_of_the_two_thicknesses(
    default: StokesEvaluation,
) -> None:
    unscaled = _evaluate(ModelParameters(layer_beta="unscaled"))
    _assert_same_except_rate(unscaled, default)
    combos = _combos()
    a = combos.region.a_cm
    m = combos.mesh()
    H = nebula.scale_height(a)
    h_d = H / np.sqrt(1.0 + ST_L / m["alpha"])
    h_with = np.minimum(h_d, H * np.sqrt(m["F_beta"]) * H / a)  # beta~ = F_beta (H/a)^2
    h_without = np.minimum(h_d, H * H / a)  # beta~ = (H/a)^2
    expected = h_without / h_with
    rated = default.Mdot_pa > 0
    np.testing.assert_allclose(
        unscaled.Mdot_pa[rated] / default.Mdot_pa[rated], expected[rated], rtol=1e-12
    )
    # the factor is 1 where the layer is settled below both, and up to 1/sqrt(F_beta) = 10 where
    # the second branch of the min applies: both cases are among the rated combinations
    assert np.isclose(expected[rated], 1.0).any()
    assert (expected[rated] > 1.5).any()
    tenfold = rated & (m["F_beta"] == 0.01) & (m["alpha"] == 1e-2)
    assert tenfold.any()
    np.testing.assert_allclose(expected[tenfold], 10.0, rtol=1e-12)


@pytest.mark.parametrize(("key", "bad"), [("T_pa", "2pi"), ("layer_beta", "with_F_beta")])
def test_a_bad_value_is_one_line_naming_the_key_and_the_allowed_values(key: str, bad: str) -> None:
    text = small_spec_text() + f'\n[model]\n{key} = "{bad}"\n'
    with pytest.raises(SpecError) as info:
        parse_spec(text, path="sweeps/x.toml")
    assert info.value.key == f"model.{key}"
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"sweeps/x.toml: model.{key}: ")
    for allowed in CHOICE_PARAMETERS[key]:
        assert repr(allowed) in message
    with pytest.raises(ModelParameterError) as direct:
        ModelParameters(**{key: bad})
    assert direct.value.key == key


def test_the_pure_functions_refuse_an_unknown_reading() -> None:
    with pytest.raises(ValueError, match="T_pa"):
        imf.formation_time(1.0, "year")
    with pytest.raises(ValueError, match="layer_beta"):
        imf.layer_F_beta(0.1, "none")
    assert imf.formation_time(2.0, "orbit") == pytest.approx(4.0 * np.pi, rel=1e-15)
    np.testing.assert_array_equal(imf.layer_F_beta([0.1, 0.01], "unscaled"), [1.0, 1.0])


def test_the_keys_enter_the_identity_only_when_set() -> None:
    plain = parse_spec(small_spec_text())
    we3 = parse_spec(small_spec_text() + "\n[model]\nWe_star = 3.0\n")
    # a non-default table written before the keys existed: its canonical form lacks them
    assert "T_pa" not in we3.canonical_toml() and "layer_beta" not in we3.canonical_toml()
    restated = parse_spec(
        small_spec_text() + '\n[model]\nWe_star = 3.0\nT_pa = "inverse_omega"\n'
        'layer_beta = "F_beta"\n'
    )
    assert restated.spec_hash == we3.spec_hash
    orbit = parse_spec(small_spec_text() + '\n[model]\nT_pa = "orbit"\n')
    assert 'T_pa = "orbit"' in orbit.canonical_toml()
    assert orbit.spec_hash not in (plain.spec_hash, we3.spec_hash)
    assert parse_spec(orbit.canonical_toml()) == orbit
    # the evaluation-only keys leave the cube identity alone: the cube is reused
    assert orbit.cube_identity == plain.cube_identity


def test_the_store_records_both_keys_and_older_stores_read_as_the_defaults() -> None:
    params = replace(DEFAULT_PARAMETERS, T_pa="orbit", layer_beta="unscaled")
    attrs = {imf_attrs.EVALUATION_VERSION_ATTR: imf_attrs.EVALUATION_VERSION, **model_attrs(params)}
    assert attrs["model_T_pa"] == "orbit" and attrs["model_layer_beta"] == "unscaled"
    assert imf_attrs.model_parameters_of(attrs) == params
    older = {k: v for k, v in attrs.items() if k not in ("model_T_pa", "model_layer_beta")}
    back = imf_attrs.model_parameters_of(older)
    assert (back.T_pa, back.layer_beta) == ("inverse_omega", "F_beta")
