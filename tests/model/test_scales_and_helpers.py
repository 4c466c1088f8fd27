"""Public model functions no other test calls directly: the level of a scale and the Stokes number
there (pipeline.model.multipliers), the local K_0 (pipeline.model.thresholds), the increment's
spread and the lattice margin (pipeline.model.exact.lattice), the float64 conversion
(pipeline.model.arrays) and the argument errors of uncertainty.group_region_sums.

Expected values are the documented formulas worked by hand (docs/model.md#levels, #beta-c,
#thresholds, docs/thresholds.md#threshold-location) or independent integrals (scipy).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, special

from pipeline.model.arrays import f64
from pipeline.model.constants import AU, M_SUN
from pipeline.model.exact.lattice import (
    DEFAULT_MARGIN_DECADES,
    default_margin_bins,
    increment_sigma,
)
from pipeline.model.grid import BinGrid
from pipeline.model.multipliers import level_from_scale_ratio, local_stokes_number, scale_ratio
from pipeline.model.nebula import gas_density
from pipeline.model.thresholds import K_0, K_0_local
from pipeline.model.uncertainty import LevelThresholds, group_region_sums


def test_level_of_a_scale_inverts_the_cell_size_and_rounds_to_the_nearest() -> None:
    levels = np.arange(0, 61)
    np.testing.assert_array_equal(level_from_scale_ratio(scale_ratio(levels)), levels)
    # l/L = 1/2 is three levels (2^(-N/3)); 1/8 is nine
    assert int(level_from_scale_ratio(0.5)) == 3
    assert int(level_from_scale_ratio(0.125)) == 9
    # between levels 3 and 4 the nearer one: 3 log2(L/l) = 3.4 -> 3, 3.6 -> 4
    assert int(level_from_scale_ratio(2 ** (-3.4 / 3))) == 3
    assert int(level_from_scale_ratio(2 ** (-3.6 / 3))) == 4
    assert level_from_scale_ratio([1.0, 0.5]).dtype == np.int64


def test_local_stokes_number_grows_by_two_to_the_two_ninths_per_level() -> None:
    # St_l = St_L 2^(2N/9): level 0 is the largest eddy, level 9 is 4 St_L, level 18 16 St_L
    np.testing.assert_allclose(local_stokes_number(0.01, [0, 9, 18]), [0.01, 0.04, 0.16])
    St_L = np.array([[1e-3], [1e-2]])
    got = local_stokes_number(St_L, np.array([1, 2, 3]))
    assert got.shape == (2, 3)
    np.testing.assert_allclose(got[:, 1] / got[:, 0], 2 ** (2 / 9))


def test_local_K_0_is_K_0_at_the_reference_distance_and_its_definition_elsewhere() -> None:
    a_o = 1.0 * AU  # the reference distance a_o of docs/model.md#nebula
    np.testing.assert_allclose(K_0_local(a_o), K_0(), rtol=1e-14)
    np.testing.assert_allclose(K_0_local(a_o), 110.26, rtol=1e-4)  # docs/model.md#thresholds
    for a_au, F_rho in ((3.0, 1.0), (25.0, 10.0)):
        a = a_au * AU
        by_hand = 3.0 * M_SUN / (4.0 * math.pi * float(gas_density(a, F_rho)) * a**3)
        np.testing.assert_allclose(K_0_local(a, F_rho), by_hand, rtol=1e-14)
    # a denser nebula (F_rho) lowers K_0 in proportion
    np.testing.assert_allclose(K_0_local(3 * AU, 10.0), K_0_local(3 * AU) / 10.0, rtol=1e-14)


@pytest.mark.parametrize("beta", [0.3, 1.0, 4.0, 30.0])
def test_increment_sigma_is_the_spread_of_ln_2m(beta: float) -> None:
    # m ~ Beta(beta, beta); x = ln(2m): its variance by numerical integration of the beta density
    norm = special.beta(beta, beta)

    def moment(k: int) -> float:
        def f(m: float) -> float:
            return math.log(2 * m) ** k * m ** (beta - 1) * (1 - m) ** (beta - 1) / norm

        return integrate.quad(f, 0.0, 0.5, limit=200)[0] + integrate.quad(f, 0.5, 1, limit=200)[0]

    variance = moment(2) - moment(1) ** 2
    assert increment_sigma(beta) == pytest.approx(math.sqrt(variance), rel=1e-7)


def test_increment_sigma_of_the_uniform_multiplier_is_one() -> None:
    # beta = 1: m uniform, -ln m exponential with unit variance
    assert increment_sigma(1.0) == pytest.approx(1.0, rel=1e-14)


def test_default_margin_is_four_decades_in_whole_bins() -> None:
    assert DEFAULT_MARGIN_DECADES == 4.0
    assert default_margin_bins(BinGrid(bins=2000)) == 400  # 0.01 decade bins
    assert default_margin_bins(BinGrid(bins=400)) == 80  # 0.05 decade bins
    # 20 decades in 64 bins: 0.3125 decade per bin, 12.8 bins -> 13 (at least the margin)
    assert default_margin_bins(BinGrid(bins=64)) == 13
    assert default_margin_bins(BinGrid(bins=64, log10_min=-6.0, log10_max=6.0)) == 22


def test_f64_converts_without_copying_a_float64_array() -> None:
    x = np.arange(3, dtype=np.float64)
    assert f64(x) is x
    y = f64([1, 2, 3])
    assert y.dtype == np.float64
    np.testing.assert_array_equal(y, [1.0, 2.0, 3.0])
    assert f64(np.float32(0.1)).dtype == np.float64


def test_group_region_sums_argument_errors() -> None:
    grid = BinGrid(bins=8, log10_min=-2.0, log10_max=2.0)
    one = np.ones(3)
    level = LevelThresholds(one, one, one, one)
    with pytest.raises(ValueError, match="no levels"):
        group_region_sums([], grid, [])
    with pytest.raises(ValueError, match=r"thresholds must be 1-D over combinations, got shape"):
        flat = np.ones((2, 3))
        group_region_sums([], grid, [LevelThresholds(flat, flat, flat, flat)])
    with pytest.raises(ValueError, match="no groups"):
        group_region_sums([], grid, [level])
