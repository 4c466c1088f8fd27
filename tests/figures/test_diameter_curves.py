"""The diameter figure's arithmetic (pipeline.figures.diameter): the diameter of a clump
``D = (6 Phi rho_g l^3 / (pi rho_s))^(1/3)`` (docs/model.md#imf) and the vertical range rule of
the module, checked against values worked by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.figures.diameter import diameter_km, diameter_range_km
from pipeline.model.parameters import DEFAULT_PARAMETERS


def test_diameter_of_a_clump_by_hand() -> None:
    # Phi = 1, rho_g = 1e-9 g/cm^3, l = 1e7 cm (100 km), rho_s = 1 g/cm^3:
    # D^3 = 6e-9 * 1e21 / pi cm^3 = 1.9099e12 cm^3 -> D = 12407.0 cm = 0.124070 km
    got = diameter_km(np.array([1.0]), 1e-9, np.array([1e7]), rho_s=1.0)
    assert got[0] == pytest.approx((6e12 / math.pi) ** (1 / 3) / 1e5, rel=1e-12)
    assert got[0] == pytest.approx(0.124070, rel=1e-5)


def test_diameter_scales_with_size_and_the_cube_root_of_mass_loading() -> None:
    l_cm = np.array([1e5, 1e6, 1e7])
    rho_s = DEFAULT_PARAMETERS.rho_s
    D = diameter_km(np.full(3, 8.0), 1e-9, l_cm, rho_s)
    np.testing.assert_allclose(D[1:] / D[:-1], 10.0, rtol=1e-12)  # D proportional to l
    loaded = diameter_km(np.full(3, 64.0), 1e-9, l_cm, rho_s)
    np.testing.assert_allclose(loaded / D, 2.0, rtol=1e-12)  # (64 / 8)^(1/3)
    denser = diameter_km(np.full(3, 8.0), 1e-9, l_cm, rho_s=8 * rho_s)
    np.testing.assert_allclose(D / denser, 2.0, rtol=1e-12)  # rho_s^(-1/3)


def curves(d_min: list[float], d_max: list[float], d_unclustered: list[float]) -> dict:
    return {
        "D_min_km": np.array(d_min),
        "D_max_km": np.array(d_max),
        "D_unclustered_km": np.array(d_unclustered),
    }


def test_range_is_half_the_smallest_to_twice_the_largest() -> None:
    # smallest of D_min and D_unclustered 4 km -> 2 km; largest of D_max and D_min 300 -> 600
    assert diameter_range_km(curves([10.0, 20.0], [100.0, 300.0], [4.0, 8.0])) == (2.0, 600.0)
    # NaN levels (no threshold there) are ignored
    got = diameter_range_km(curves([np.nan, 20.0], [100.0, np.nan], [4.0, np.nan]))
    assert got == (2.0, 200.0)


def test_range_is_clipped_to_a_tenth_of_a_km_and_ten_thousand_km() -> None:
    assert diameter_range_km(curves([0.05], [1e5], [0.01])) == (0.1, 1e4)
    # the top is at least 10 km, even for tiny planetesimals
    assert diameter_range_km(curves([0.4], [1.0], [0.3])) == (0.15, 10.0)
