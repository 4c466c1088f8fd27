"""Power-law nebula, the particle layer and the regions' mass budget (docs/model.md#nebula,
#mass-budget).

HC20 §2.3.1–2.3.2. The nebula is a minimum-mass-solar-nebula-like power law scaled by ``F_rho``
(gas surface density), ``A/A_o`` (solids-to-gas ratio) and ``F_beta`` (headwind). All functions
broadcast over numpy arrays; distances are heliocentric radii ``a_cm`` in cm unless a name says
``_au``. CGS throughout.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from pipeline.model.arrays import f64 as _f64
from pipeline.model.constants import (
    A_O,
    A_REF_AU,
    AU,
    GAMMA_ADIABATIC,
    K_B,
    M_EARTH,
    M_H2,
    M_SUN,
    P_SIGMA,
    Q_TEMPERATURE,
    SIGMA_O,
    T_NEB,
    T_O,
    G,
)
from pipeline.model.registry import by_name, lookup

A_REF_CM = A_REF_AU * AU  # reference distance a_o [cm]


def surface_density(a_cm: ArrayLike, F_rho: ArrayLike = 1.0) -> np.ndarray:
    """Gas surface density ``sigma = F_rho 1700 (a/a_o)^(-p)``, ``p = 3/2`` [g cm^-2]
    (docs/model.md#nebula)."""
    return _f64(F_rho) * SIGMA_O * np.power(_f64(a_cm) / A_REF_CM, -P_SIGMA)


def temperature(a_cm: ArrayLike) -> np.ndarray:
    """Midplane temperature ``T = 300 K (a/a_o)^(-q)``, ``q = 1/2`` [K] (docs/model.md#nebula)."""
    return T_O * np.power(_f64(a_cm) / A_REF_CM, -Q_TEMPERATURE)


def sound_speed(T: ArrayLike) -> np.ndarray:
    """Sound speed ``c = sqrt(gamma k_B T / m_H2)`` [cm s^-1] (docs/model.md#nebula,
    HC20 §2.3.1)."""
    return np.sqrt(GAMMA_ADIABATIC * K_B * _f64(T) / M_H2)


def kepler_frequency(a_cm: ArrayLike) -> np.ndarray:
    """Keplerian angular frequency ``Omega = sqrt(G M_sun / a^3)`` [s^-1] (docs/model.md#nebula)."""
    return np.sqrt(G * M_SUN / np.power(_f64(a_cm), 3))


def scale_height(a_cm: ArrayLike) -> np.ndarray:
    """Gas pressure scale height ``H = c / Omega`` [cm] (docs/model.md#nebula)."""
    return sound_speed(temperature(a_cm)) / kepler_frequency(a_cm)


def gas_density(a_cm: ArrayLike, F_rho: ArrayLike = 1.0) -> np.ndarray:
    """Midplane gas density ``rho_g = sigma / (2 H)`` [g cm^-3] (docs/model.md#nebula).

    The ``1/(2H)`` (not ``1/(sqrt(2 pi) H)``) is the convention of HC20 §2.3.1 that
    docs/model.md#nebula records.
    """
    return surface_density(a_cm, F_rho) / (2.0 * scale_height(a_cm))


def pressure_gradient_parameter(a_cm: ArrayLike, F_beta: ArrayLike = 1.0) -> np.ndarray:
    """Headwind (pressure-gradient) parameter ``beta~ = F_beta (H/a)^2`` [-]
    (docs/model.md#nebula)."""
    a = _f64(a_cm)
    return _f64(F_beta) * np.square(scale_height(a) / a)


def largest_eddy_scale(a_cm: ArrayLike, alpha: ArrayLike) -> np.ndarray:
    """Largest turbulent eddy ``L = H alpha^(1/2)`` [cm] (docs/model.md#nebula)."""
    return scale_height(a_cm) * np.sqrt(_f64(alpha))


def large_eddy_time(a_cm: ArrayLike) -> np.ndarray:
    """Large-eddy turnover time ``tau_L = 1/Omega`` [s], so ``St_L = t_s Omega``
    (docs/model.md#nebula)."""
    return 1.0 / kepler_frequency(a_cm)


def particle_layer_thickness(a_cm: ArrayLike, St_L: ArrayLike, alpha: ArrayLike) -> np.ndarray:
    """Settled particle-layer thickness ``h_d = H / sqrt(1 + St_L/alpha)`` [cm]
    (docs/model.md#nebula)."""
    return scale_height(a_cm) / np.sqrt(1.0 + _f64(St_L) / _f64(alpha))


def mean_mass_loading(St_L: ArrayLike, alpha: ArrayLike, A_ratio: ArrayLike = 1.0) -> np.ndarray:
    """Mean midplane mass loading ``<Phi> = A_o (A/A_o) H / h_d`` [-] (docs/model.md#nebula).

    ``H/h_d = sqrt(1 + St_L/alpha)`` does not depend on the location, so neither does ``<Phi>``.
    """
    return A_O * _f64(A_ratio) * np.sqrt(1.0 + _f64(St_L) / _f64(alpha))


def solids_surface_density(
    a_cm: ArrayLike, F_rho: ArrayLike = 1.0, A_ratio: ArrayLike = 1.0
) -> np.ndarray:
    """Solids surface density ``A sigma = A_o (A/A_o) sigma(a)`` [g cm^-2]
    (docs/model.md#mass-budget)."""
    return A_O * _f64(A_ratio) * surface_density(a_cm, F_rho)


def solids_mass(
    a1_cm: ArrayLike, a2_cm: ArrayLike, F_rho: ArrayLike = 1.0, A_ratio: ArrayLike = 1.0
) -> np.ndarray:
    """Solids mass in the annulus ``a1..a2``: ``integral 2 pi a A sigma(a) da`` [g]
    (docs/model.md#mass-budget).

    Analytic for the power law ``sigma ∝ a^(-p)``: ``2 pi A sigma_o a_o^p (a2^(2-p) - a1^(2-p))
    / (2-p)`` (and the logarithm for ``p = 2``, kept so a change of ``p`` stays correct).
    """
    a1 = _f64(a1_cm) / A_REF_CM
    a2 = _f64(a2_cm) / A_REF_CM
    prefactor = 2.0 * np.pi * A_O * _f64(A_ratio) * _f64(F_rho) * SIGMA_O * A_REF_CM**2
    e = 2.0 - P_SIGMA
    shape = np.log(a2 / a1) if e == 0.0 else (np.power(a2, e) - np.power(a1, e)) / e
    return prefactor * shape


@dataclass(frozen=True)
class Region:
    """A nebula region of docs/model.md#mass-budget (HC20 §2.3.2, §3).

    ``a_au`` is where thresholds and the IMF are evaluated, ``a1_au..a2_au`` the annulus whose
    solids mass must lie in ``[solids_mass_min_earth, solids_mass_max_earth]`` M_earth
    (inclusive), and ``M_goal_earth`` the planetesimal mass to be formed within ``T_neb``.
    """

    name: str
    a_au: float
    a1_au: float
    a2_au: float
    solids_mass_min_earth: float
    solids_mass_max_earth: float
    M_goal_earth: float

    @property
    def a_cm(self) -> float:
        """Evaluation distance [cm]."""
        return self.a_au * AU

    @property
    def a1_cm(self) -> float:
        """Inner annulus edge [cm]."""
        return self.a1_au * AU

    @property
    def a2_cm(self) -> float:
        """Outer annulus edge [cm]."""
        return self.a2_au * AU

    @property
    def M_goal_g(self) -> float:
        """Goal planetesimal mass [g]."""
        return self.M_goal_earth * M_EARTH


REGIONS: Mapping[str, Region] = by_name(
    Region("inner", 3.0, 2.0, 4.0, 5.0, 250.0, 2.0),
    Region("outer", 25.0, 16.0, 30.0, 10.0, 2000.0, 40.0),
)
"""The nebula regions by name (the spec's ``nebula.region`` choices)."""


def region(name: str) -> Region:
    """The region called ``name`` (``"inner"`` or ``"outer"``); ``ValueError`` otherwise."""
    return lookup(REGIONS, name, "region")


def in_mass_budget(region: Region, F_rho: ArrayLike, A_ratio: ArrayLike) -> np.ndarray:
    """Whether the annulus solids mass lies within the region's budget, limits inclusive.

    docs/model.md#mass-budget: only these ``(F_rho, A/A_o)`` combinations are evaluated. Compared in
    Earth masses, the unit the limits are given in. Returns a boolean array (0-d for scalars).
    """
    mass_earth = solids_mass(region.a1_cm, region.a2_cm, F_rho, A_ratio) / M_EARTH
    return np.asarray(
        (mass_earth >= region.solids_mass_min_earth) & (mass_earth <= region.solids_mass_max_earth)
    )


def goal_production_rate(M_goal_g: ArrayLike, T_neb: ArrayLike = T_NEB) -> np.ndarray:
    """Required mean production rate ``Mdot_goal = M_goal / T_neb`` [g s^-1]
    (docs/model.md#mass-budget, #imf).

    ``M_goal_g`` [g] the planetesimal mass to be made, ``T_neb`` [s] the nebula lifetime.
    """
    return np.asarray(M_goal_g, dtype=np.float64) / np.asarray(T_neb, dtype=np.float64)
