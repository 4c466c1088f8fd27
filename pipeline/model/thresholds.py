"""Planetesimal-formation thresholds at cascade level ``N`` (docs/model.md#thresholds, HC20 §2.3.3).

A clump of level ``N`` with mass loading ``Phi`` and normalised enstrophy ``S`` can form a
planetesimal where ``Phi >= Phi_1(S)`` (rotation / self-gravity binding), ``Phi >= Phi_2`` (ram
pressure of the headwind) and ``S >= S_min`` (global shear). The thresholds come from Cuzzi, Hogan &
Bottke (2010) as restated by HC20 §2.3.3. Where their nebula quantities are taken is the model
parameter ``threshold_location`` (docs/thresholds.md#threshold-location):

- ``"local"`` (default): ``K_0 = 3 M_sun / (4 pi rho_g(a) a^3)`` and the headwind factor
  ``a beta~(a) / H(a)`` at the region's evaluation distance ``a``, no further location factor;
- ``"reference"``: as printed in docs/model.md#thresholds, ``rho_go``, ``H(a_o)`` and
  ``beta~(a_o)`` at ``a_o = 1 AU`` (same ``F_rho`` and ``F_beta``) times the printed factors
  ``(a/a_o)^(p-3/2)`` (``Phi_1``) and ``(a/a_o)^((p-3/2)/2)`` (``Phi_2``).

With ``T ∝ a^(-q)`` the two differ by ``(a/a_o)^(-q/2)`` in ``Phi_1`` and ``(a/a_o)^((2-3q)/4)`` in
``Phi_2`` (``q = 1/2``: ``a^(-1/4)`` and ``a^(1/8)``); both are 1 at ``a = a_o``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from pipeline.model.arrays import f64 as _f64
from pipeline.model.constants import KM
from pipeline.model.nebula import (
    HC20_LAW,
    NebulaLaw,
    gas_density,
    pressure_gradient_parameter,
    scale_height,
)
from pipeline.model.parameters import DEFAULT_PARAMETERS, ModelParameters
from pipeline.model.registry import by_name, lookup


class ThresholdVariant(NamedTuple):
    """A named pair of factors ``(f_1, f_2)`` multiplying Phi_1 and Phi_2
    (docs/model.md#parameter-grids, #thresholds).

    The results' ``threshold`` dimension is labelled by ``name``.
    """

    name: str
    f_1: float
    f_2: float


THRESHOLD_VARIANTS: Mapping[str, ThresholdVariant] = by_name(
    ThresholdVariant("nominal", 1.0, 1.0),
    ThresholdVariant("relaxed", 1.0 / 3.0, 1.0 / 3.0),
)
"""The built-in threshold variants by name; a sweep may define others under new names."""


def threshold_factors(name: str) -> tuple[float, float]:
    """``(f_1, f_2)`` of the built-in variant ``name``; ``ValueError`` naming the choices."""
    variant = lookup(THRESHOLD_VARIANTS, name, "threshold variant")
    return (variant.f_1, variant.f_2)


def K_0(F_rho: ArrayLike = 1.0, *, law: NebulaLaw = HC20_LAW) -> np.ndarray:
    """``K_0 = 3 M_star / (4 pi rho_go a_o^3)`` with ``rho_go = rho_g(a_o, F_rho)`` [-].

    docs/model.md#thresholds (HC20 §2.3.3): the ratio of the star's mean density inside ``a_o``
    to the gas density there; 110.26 for ``F_rho = 1`` in HC20's nebula (``law``).
    """
    a_o = law.a_o_cm
    rho_go = gas_density(a_o, F_rho, law=law)
    return 3.0 * law.M_star_g / (4.0 * np.pi * rho_go * a_o**3)


def K_0_local(a_cm: ArrayLike, F_rho: ArrayLike = 1.0, *, law: NebulaLaw = HC20_LAW) -> np.ndarray:
    """``K_0(a) = 3 M_star / (4 pi rho_g(a) a^3)`` [-]: the star's mean density inside ``a`` over
    the gas density at ``a`` (docs/thresholds.md#threshold-location); ``K_0(a_o)`` is
    :func:`K_0`."""
    a = _f64(a_cm)
    return 3.0 * law.M_star_g / (4.0 * np.pi * gas_density(a, F_rho, law=law) * a**3)


def _check_location(location: str) -> None:
    if location not in ("local", "reference"):
        raise ValueError(f"threshold_location must be 'local' or 'reference', got {location!r}")


def rotation_threshold_coefficient(
    N: ArrayLike,
    F_rho: ArrayLike,
    a_cm: ArrayLike,
    f_1: ArrayLike = 1.0,
    *,
    params: ModelParameters = DEFAULT_PARAMETERS,
    law: NebulaLaw = HC20_LAW,
) -> np.ndarray:
    """``Phi_1 / S = phi1_factor f_1 2^(4N/9) K`` [-] (docs/model.md#thresholds, HC20 §2.3.3).

    ``K = K_0(a)`` with ``params.threshold_location == "local"``, ``K = K_0(a_o) (a/a_o)^(p-3/2)``
    with ``"reference"`` (the formula as printed, ``a_o`` and ``p`` those of ``law``);
    ``phi1_factor`` from ``params`` (1 by default).
    """
    _check_location(params.threshold_location)
    N = _f64(N)
    if params.threshold_location == "local":
        k = K_0_local(a_cm, F_rho, law=law)
    else:
        k = K_0(F_rho, law=law) * np.power(_f64(a_cm) / law.a_o_cm, law.p - 1.5)
    return params.phi1_factor * _f64(f_1) * np.power(2.0, 4.0 * N / 9.0) * k


def rotation_threshold(
    N: ArrayLike,
    S: ArrayLike,
    F_rho: ArrayLike,
    a_cm: ArrayLike,
    f_1: ArrayLike = 1.0,
    *,
    params: ModelParameters = DEFAULT_PARAMETERS,
    law: NebulaLaw = HC20_LAW,
) -> np.ndarray:
    """Rotation / binding threshold ``Phi_1 = (Phi_1/S) S`` at enstrophy ``S`` [-]
    (docs/model.md#thresholds)."""
    return rotation_threshold_coefficient(N, F_rho, a_cm, f_1, params=params, law=law) * _f64(S)


def minimum_enstrophy(N: ArrayLike) -> np.ndarray:
    """Global-shear limit ``S_min = 2^(-4N/9)`` [-] (docs/model.md#thresholds, HC20 §2.3.3)."""
    return np.power(2.0, -4.0 * _f64(N) / 9.0)


def ram_pressure_threshold(
    N: ArrayLike,
    alpha: ArrayLike,
    F_rho: ArrayLike,
    F_beta: ArrayLike,
    a_cm: ArrayLike,
    f_2: ArrayLike = 1.0,
    *,
    params: ModelParameters = DEFAULT_PARAMETERS,
    law: NebulaLaw = HC20_LAW,
) -> np.ndarray:
    """Ram-pressure threshold ``Phi_2`` [-] (docs/model.md#thresholds, HC20 §2.3.3).

    ``"reference"`` (as printed): ``Phi_2 = f_2 2^(N/3) (a_o beta~(a_o) / H(a_o)) (2 K_0 /
    (alpha We*))^(1/2) (a/a_o)^((p-3/2)/2)`` with ``beta~(a_o)``, ``H(a_o)``, ``K_0`` at ``a_o``
    (1 AU in HC20's ``law``) and the given ``F_rho``, ``F_beta``. ``"local"``: ``Phi_2 = f_2
    2^(N/3) (a beta~(a) / H(a)) (2 K_0(a) / (alpha We*))^(1/2)``, everything at ``a``. ``We* =
    params.We_star``; every nebula quantity from ``law``.
    """
    _check_location(params.threshold_location)
    N = _f64(N)
    if params.threshold_location == "local":
        a = _f64(a_cm)
        headwind = a * pressure_gradient_parameter(a, F_beta, law=law) / scale_height(a, law=law)
        k = K_0_local(a, F_rho, law=law)
        location = 1.0
    else:
        a_o = law.a_o_cm
        headwind = (
            a_o * pressure_gradient_parameter(a_o, F_beta, law=law) / scale_height(a_o, law=law)
        )
        k = K_0(F_rho, law=law)
        location = np.power(_f64(a_cm) / a_o, (law.p - 1.5) / 2.0)
    return (
        _f64(f_2)
        * np.power(2.0, N / 3.0)
        * headwind
        * np.sqrt(2.0 * k / (_f64(alpha) * params.We_star))
        * location
    )


def minimum_planetesimal_diameter_km(
    a_cm: ArrayLike,
    F_rho: ArrayLike,
    F_beta: ArrayLike,
    f_2: ArrayLike = 1.0,
    *,
    params: ModelParameters = DEFAULT_PARAMETERS,
    law: NebulaLaw = HC20_LAW,
) -> np.ndarray:
    """The analytic size floor ``D_min`` [km] (docs/thresholds.md#size-floor, HC20 §3.3).

    A forming clump of level ``N`` has ``Phibar >= Phi_2(N)`` (ram pressure) and, to be
    admissible, ``Phibar <= phi_limit``. ``Phi_2 = f_2 (L / l_N) X`` with ``X = Phi_2 / f_2`` at
    ``N = 0`` (``2^(N/3) = L / l_N``), so admissible scales have ``l_N >= l* = f_2 L X /
    phi_limit`` and masses ``M = Phibar rho_g l_N^3 >= Phi_2 rho_g l_N^3 >= phi_limit rho_g
    l*^3``: ``D_min = (6 phi_limit rho_g / (pi rho_s))^(1/3) l*``. ``L X = H (a beta~/H)
    (2 K_0 / We*)^(1/2)`` does not depend on ``alpha`` (nor does anything here on ``A/A_o`` or
    ``St_L``); ``D_min ∝ f_2 F_beta F_rho^(-1/6)``. Continuous in ``N``: the discrete levels give
    diameters at or above it.
    """
    a = _f64(a_cm)
    alpha = 1.0  # cancels: L ∝ alpha^(1/2), Phi_2 ∝ alpha^(-1/2)
    X = ram_pressure_threshold(0, alpha, F_rho, F_beta, a, 1.0, params=params, law=law)
    L = scale_height(a, law=law) * np.sqrt(alpha)
    l_star = _f64(f_2) * L * X / params.phi_limit
    rho_g = gas_density(a, F_rho, law=law)
    mass = params.phi_limit * rho_g * l_star**3
    return np.cbrt(6.0 * mass / (np.pi * params.rho_s)) / KM
