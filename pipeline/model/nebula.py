"""Power-law nebula, the particle layer and the regions' mass budget (docs/model.md#nebula,
#mass-budget).

HC20 §2.3.1–2.3.2. The nebula is a minimum-mass-solar-nebula-like power law scaled by ``F_rho``
(gas surface density), ``A/A_o`` (solids-to-gas ratio) and ``F_beta`` (headwind). The law's own
constants (``sigma_o``, ``p``, ``T_o``, ``q``, the star's mass and ``a_o``) are a
:class:`NebulaLaw`, HC20's by default (:data:`HC20_LAW`); every function that depends on them
takes it as the keyword ``law``. All functions broadcast over numpy arrays; distances are
heliocentric radii ``a_cm`` in cm unless a name says ``_au``. CGS throughout.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from types import MappingProxyType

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

A_REF_CM = A_REF_AU * AU  # reference distance a_o of HC20's law [cm]


@dataclass(frozen=True, slots=True)
class NebulaLaw:
    """The constants of the power-law nebula (docs/model.md#nebula, HC20 §2.3.1).

    ``sigma(a) = F_rho sigma_o (a/a_o)^(-p)``, ``T(a) = T_o (a/a_o)^(-q)``, ``Omega = sqrt(G
    M_star / a^3)``. Units in the names: ``sigma_o_g_cm2`` [g cm^-2] the gas surface density at
    ``a_o`` for ``F_rho = 1``, ``T_o_K`` [K] the temperature at ``a_o``, ``M_star_msun`` [M_sun]
    the star's mass, ``a_o_au`` [AU] the reference distance; ``p`` and ``q`` [-] the power-law
    indices. The defaults are HC20's (1700, 3/2, 300, 1/2, 1, 1). Every value must be finite and
    > 0 (``ValueError`` naming the field otherwise); ``p = 2`` is allowed (the annulus mass is
    then a logarithm, :func:`solids_mass`).
    """

    sigma_o_g_cm2: float = SIGMA_O
    p: float = P_SIGMA
    T_o_K: float = T_O
    q: float = Q_TEMPERATURE
    M_star_msun: float = 1.0
    a_o_au: float = A_REF_AU

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{f.name}: must be a number, got {value!r}")
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{f.name}: must be finite and > 0, got {value!r}")
            # floats, so that the canonical spec and the store attributes render them alike
            object.__setattr__(self, f.name, float(value))

    @property
    def a_o_cm(self) -> float:
        """Reference distance ``a_o`` [cm]."""
        return self.a_o_au * AU

    @property
    def M_star_g(self) -> float:
        """The star's mass [g]."""
        return self.M_star_msun * M_SUN

    def as_dict(self) -> dict[str, float]:
        """``{name: value}`` in field order (the law's ``[nebula]`` keys of a sweep spec)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


HC20_LAW = NebulaLaw()
"""HC20's nebula law (docs/model.md#nebula): what every function uses unless given another."""

#: The law's field names, in order: the ``[nebula]`` keys of a spec and the store's
#: ``nebula_<name>`` attributes.
LAW_KEYS: tuple[str, ...] = tuple(f.name for f in fields(NebulaLaw))


def surface_density(
    a_cm: ArrayLike, F_rho: ArrayLike = 1.0, *, law: NebulaLaw = HC20_LAW
) -> np.ndarray:
    """Gas surface density ``sigma = F_rho sigma_o (a/a_o)^(-p)`` [g cm^-2]; HC20: ``sigma_o =
    1700``, ``p = 3/2`` (docs/model.md#nebula)."""
    return _f64(F_rho) * law.sigma_o_g_cm2 * np.power(_f64(a_cm) / law.a_o_cm, -law.p)


def temperature(a_cm: ArrayLike, *, law: NebulaLaw = HC20_LAW) -> np.ndarray:
    """Midplane temperature ``T = T_o (a/a_o)^(-q)`` [K]; HC20: ``T_o = 300 K``, ``q = 1/2``
    (docs/model.md#nebula)."""
    return law.T_o_K * np.power(_f64(a_cm) / law.a_o_cm, -law.q)


def sound_speed(T: ArrayLike) -> np.ndarray:
    """Sound speed ``c = sqrt(gamma k_B T / m_H2)`` [cm s^-1] (docs/model.md#nebula,
    HC20 §2.3.1)."""
    return np.sqrt(GAMMA_ADIABATIC * K_B * _f64(T) / M_H2)


def kepler_frequency(a_cm: ArrayLike, *, law: NebulaLaw = HC20_LAW) -> np.ndarray:
    """Keplerian angular frequency ``Omega = sqrt(G M_star / a^3)`` [s^-1]; HC20: ``M_star =
    M_sun`` (docs/model.md#nebula)."""
    return np.sqrt(G * law.M_star_g / np.power(_f64(a_cm), 3))


def scale_height(a_cm: ArrayLike, *, law: NebulaLaw = HC20_LAW) -> np.ndarray:
    """Gas pressure scale height ``H = c / Omega`` [cm] (docs/model.md#nebula)."""
    return sound_speed(temperature(a_cm, law=law)) / kepler_frequency(a_cm, law=law)


def gas_density(
    a_cm: ArrayLike, F_rho: ArrayLike = 1.0, *, law: NebulaLaw = HC20_LAW
) -> np.ndarray:
    """Midplane gas density ``rho_g = sigma / (2 H)`` [g cm^-3] (docs/model.md#nebula).

    The ``1/(2H)`` (not ``1/(sqrt(2 pi) H)``) is the convention of HC20 §2.3.1 that
    docs/model.md#nebula records.
    """
    return surface_density(a_cm, F_rho, law=law) / (2.0 * scale_height(a_cm, law=law))


def pressure_gradient_parameter(
    a_cm: ArrayLike, F_beta: ArrayLike = 1.0, *, law: NebulaLaw = HC20_LAW
) -> np.ndarray:
    """Headwind (pressure-gradient) parameter ``beta~ = F_beta (H/a)^2`` [-]
    (docs/model.md#nebula)."""
    a = _f64(a_cm)
    return _f64(F_beta) * np.square(scale_height(a, law=law) / a)


def largest_eddy_scale(
    a_cm: ArrayLike, alpha: ArrayLike, *, law: NebulaLaw = HC20_LAW
) -> np.ndarray:
    """Largest turbulent eddy ``L = H alpha^(1/2)`` [cm] (docs/model.md#nebula)."""
    return scale_height(a_cm, law=law) * np.sqrt(_f64(alpha))


def large_eddy_time(a_cm: ArrayLike, *, law: NebulaLaw = HC20_LAW) -> np.ndarray:
    """Large-eddy turnover time ``tau_L = 1/Omega`` [s], so ``St_L = t_s Omega``
    (docs/model.md#nebula)."""
    return 1.0 / kepler_frequency(a_cm, law=law)


def particle_layer_thickness(
    a_cm: ArrayLike, St_L: ArrayLike, alpha: ArrayLike, *, law: NebulaLaw = HC20_LAW
) -> np.ndarray:
    """Settled particle-layer thickness ``h_d = H / sqrt(1 + St_L/alpha)`` [cm]
    (docs/model.md#nebula)."""
    return scale_height(a_cm, law=law) / np.sqrt(1.0 + _f64(St_L) / _f64(alpha))


def mean_mass_loading(St_L: ArrayLike, alpha: ArrayLike, A_ratio: ArrayLike = 1.0) -> np.ndarray:
    """Mean midplane mass loading ``<Phi> = A_o (A/A_o) H / h_d`` [-] (docs/model.md#nebula).

    ``H/h_d = sqrt(1 + St_L/alpha)`` does not depend on the location, so neither does ``<Phi>``.
    """
    return A_O * _f64(A_ratio) * np.sqrt(1.0 + _f64(St_L) / _f64(alpha))


def solids_surface_density(
    a_cm: ArrayLike,
    F_rho: ArrayLike = 1.0,
    A_ratio: ArrayLike = 1.0,
    *,
    law: NebulaLaw = HC20_LAW,
) -> np.ndarray:
    """Solids surface density ``A sigma = A_o (A/A_o) sigma(a)`` [g cm^-2]
    (docs/model.md#mass-budget)."""
    return A_O * _f64(A_ratio) * surface_density(a_cm, F_rho, law=law)


def solids_mass(
    a1_cm: ArrayLike,
    a2_cm: ArrayLike,
    F_rho: ArrayLike = 1.0,
    A_ratio: ArrayLike = 1.0,
    *,
    law: NebulaLaw = HC20_LAW,
) -> np.ndarray:
    """Solids mass in the annulus ``a1..a2``: ``integral 2 pi a A sigma(a) da`` [g]
    (docs/model.md#mass-budget).

    Analytic for the power law ``sigma ∝ a^(-p)``: ``2 pi A sigma_o a_o^p (a2^(2-p) - a1^(2-p))
    / (2-p)``, and ``2 pi A sigma_o a_o^2 ln(a2/a1)`` for ``p = 2`` (where the general form is
    0/0; docs/model.md#mass-budget).
    """
    a1 = _f64(a1_cm) / law.a_o_cm
    a2 = _f64(a2_cm) / law.a_o_cm
    prefactor = 2.0 * np.pi * A_O * _f64(A_ratio) * _f64(F_rho) * law.sigma_o_g_cm2 * law.a_o_cm**2
    e = 2.0 - law.p
    shape = np.log(a2 / a1) if e == 0.0 else (np.power(a2, e) - np.power(a1, e)) / e
    return prefactor * shape


#: The name of a region a spec defines itself (``[nebula.region]``) rather than by preset.
CUSTOM_REGION_NAME = "custom"

#: The keys of an explicit region (the spec's ``[nebula.region]`` table and the store's
#: ``region_<key>`` attributes) -> the :class:`Region` field each sets, in canonical order.
REGION_KEYS: Mapping[str, str] = MappingProxyType(
    {
        "a_au": "a_au",
        "a_in_au": "a1_au",
        "a_out_au": "a2_au",
        "solids_mass_min_earth": "solids_mass_min_earth",
        "solids_mass_max_earth": "solids_mass_max_earth",
        "M_goal_earth": "M_goal_earth",
    }
)


@dataclass(frozen=True)
class Region:
    """A nebula region of docs/model.md#mass-budget (HC20 §2.3.2, §3).

    ``a_au`` is where thresholds and the IMF are evaluated, ``a1_au..a2_au`` the annulus whose
    solids mass must lie in ``[solids_mass_min_earth, solids_mass_max_earth]`` M_earth
    (inclusive), and ``M_goal_earth`` the planetesimal mass to be formed within ``T_neb``.
    ``law`` is the nebula the region lies in (HC20's by default): the region's solids mass, and
    everything evaluated at ``a_au``, follow it.

    Checked on construction (``ValueError`` naming the key of :data:`REGION_KEYS`): every value
    finite, distances and ``M_goal_earth`` > 0, ``a1_au < a2_au``, ``a1_au <= a_au <= a2_au``
    (the annulus contains the evaluation distance), ``0 <= solids_mass_min_earth <=
    solids_mass_max_earth``.
    """

    name: str
    a_au: float
    a1_au: float
    a2_au: float
    solids_mass_min_earth: float
    solids_mass_max_earth: float
    M_goal_earth: float
    law: NebulaLaw = field(default=HC20_LAW)

    def __post_init__(self) -> None:
        for key, name in REGION_KEYS.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{key}: must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"{key}: must be finite, got {value!r}")
            object.__setattr__(self, name, float(value))
        for key in ("a_au", "a_in_au", "a_out_au", "M_goal_earth"):
            value = getattr(self, REGION_KEYS[key])
            if not value > 0.0:
                raise ValueError(f"{key}: must be > 0, got {value!r}")
        if not self.a1_au < self.a2_au:
            raise ValueError(
                f"a_out_au: must be > a_in_au = {self.a1_au!r} (the annulus a_in_au..a_out_au), "
                f"got {self.a2_au!r}"
            )
        if not self.a1_au <= self.a_au <= self.a2_au:
            raise ValueError(
                f"a_au: must lie in the annulus [{self.a1_au!r}, {self.a2_au!r}] AU "
                f"(a_in_au..a_out_au), got {self.a_au!r}"
            )
        if not self.solids_mass_min_earth >= 0.0:
            raise ValueError(
                f"solids_mass_min_earth: must be >= 0, got {self.solids_mass_min_earth!r}"
            )
        if not self.solids_mass_max_earth >= self.solids_mass_min_earth:
            raise ValueError(
                f"solids_mass_max_earth: must be >= solids_mass_min_earth = "
                f"{self.solids_mass_min_earth!r}, got {self.solids_mass_max_earth!r}"
            )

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

    def definition(self) -> dict[str, float]:
        """``{key: value}`` of :data:`REGION_KEYS`: the region without its name and law."""
        return {key: getattr(self, name) for key, name in REGION_KEYS.items()}

    def preset_name(self) -> str | None:
        """The name of the preset of :data:`REGIONS` this region's definition equals exactly
        (whatever its own name and law), ``None`` if there is none."""
        mine = self.definition()
        for preset in REGIONS.values():
            if preset.definition() == mine:
                return preset.name
        return None


def explicit_region(
    values: Mapping[str, float], law: NebulaLaw = HC20_LAW, name: str = CUSTOM_REGION_NAME
) -> Region:
    """The region of an explicit definition ``{key: value}`` over every key of
    :data:`REGION_KEYS` (``ValueError`` naming the key otherwise, or from :class:`Region`)."""
    missing = [k for k in REGION_KEYS if k not in values]
    if missing:
        raise ValueError(f"{missing[0]}: required key missing")
    unknown = [k for k in values if k not in REGION_KEYS]
    if unknown:
        raise ValueError(f"{unknown[0]}: unknown key (allowed: {', '.join(REGION_KEYS)})")
    fields_ = {REGION_KEYS[k]: values[k] for k in REGION_KEYS}
    return Region(name=name, law=law, **fields_)


REGIONS: Mapping[str, Region] = by_name(
    Region("inner", 3.0, 2.0, 4.0, 5.0, 250.0, 2.0),
    Region("outer", 25.0, 16.0, 30.0, 10.0, 2000.0, 40.0),
)
"""The nebula regions by name (the spec's ``nebula.region`` presets), in HC20's nebula."""


def region(name: str) -> Region:
    """The region called ``name`` (``"inner"`` or ``"outer"``); ``ValueError`` otherwise."""
    return lookup(REGIONS, name, "region")


def in_mass_budget(region: Region, F_rho: ArrayLike, A_ratio: ArrayLike) -> np.ndarray:
    """Whether the annulus solids mass lies within the region's budget, limits inclusive.

    docs/model.md#mass-budget: only these ``(F_rho, A/A_o)`` combinations are evaluated. Compared in
    Earth masses, the unit the limits are given in; the mass is that of the region's ``law``.
    Returns a boolean array (0-d for scalars).
    """
    mass_earth = solids_mass(region.a1_cm, region.a2_cm, F_rho, A_ratio, law=region.law) / M_EARTH
    return np.asarray(
        (mass_earth >= region.solids_mass_min_earth) & (mass_earth <= region.solids_mass_max_earth)
    )


def goal_production_rate(M_goal_g: ArrayLike, T_neb: ArrayLike = T_NEB) -> np.ndarray:
    """Required mean production rate ``Mdot_goal = M_goal / T_neb`` [g s^-1]
    (docs/model.md#mass-budget, #imf).

    ``M_goal_g`` [g] the planetesimal mass to be made, ``T_neb`` [s] the nebula lifetime.
    """
    return np.asarray(M_goal_g, dtype=np.float64) / np.asarray(T_neb, dtype=np.float64)
