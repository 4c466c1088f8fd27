"""Gas drag: stopping time of a solid sphere and its inverse, the particle radius
(docs/model.md#drag).

HC20 §2.3.1 gives the particle size that goes with a Stokes number ``St_L = t_s Omega``. Two drag
laws are offered, registered by name in :data:`DRAG_LAWS` (each with its stopping time and the
inverse); the spec accepts exactly the names registered there:

``"epstein-stokes"`` (default, **Decision** of docs/model.md#drag)
    ``t_s = rho_m r / (rho_g v_th) (1 + 4 r / (9 lambda))``: Epstein for ``r << lambda`` with a
    continuous transition to the Stokes regime ``4 rho_m r^2 / (9 rho_g v_th lambda)`` around
    ``r = 9 lambda / 4``. Strictly increasing in ``r``; inverted analytically (a quadratic).

``"estrada2016"`` (what HC20 used: Estrada et al. 2016 Eqs. 70, 80)
    Epstein ``rho_m r / (rho_g v_th)`` for ``r < 9 lambda/4`` and Stokes ``2 rho_m r^2 / (9 eta)``
    for ``r >= 9 lambda/4`` with the generalised Sutherland viscosity of H2. The two branches do
    not meet at the transition: the kinetic viscosity ``rho_g v_th lambda / 2`` that would make
    them continuous exceeds the Sutherland ``eta`` at every temperature with the constants of
    docs/model.md, so ``t_s`` *jumps up* at ``r* = 9 lambda/4`` and a band of stopping times
    ``(t_E(r*), t_S(r*))`` is reached by no radius (see :func:`estrada2016_gap`).

    **Decision** (gap): :func:`particle_radius` returns the generalised inverse
    ``r(t) = inf{r : t_s(r) >= t}``, i.e. the transition radius ``r*`` for every ``t`` in the gap.
    It is monotone and continuous in ``t`` and exact wherever an inverse exists, so the round trip
    ``r -> t_s -> r`` is the identity for every radius. Callers that must flag gap values can
    test ``t`` against :func:`estrada2016_gap`. Should other constants ever make the jump go down
    (two radii for one ``t``), the same rule picks the smaller (Epstein) radius.

CGS throughout; everything broadcasts over numpy arrays.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from pipeline.model.arrays import f64 as _f64
from pipeline.model.constants import K_B, M_H2, RHO_PARTICLE, SIGMA_H2
from pipeline.model.nebula import HC20_LAW, NebulaLaw, gas_density, kepler_frequency, temperature
from pipeline.model.registry import by_name, lookup

# Generalised Sutherland law for H2 (docs/model.md#drag): eta_ref at T_ref, Sutherland constant C.
ETA_REF = 8.76e-5  # [g cm^-1 s^-1]
T_REF_SUTHERLAND = 293.85  # [K]
C_SUTHERLAND = 72.0  # [K]

# The Epstein/Stokes transition radius in units of the mean free path (docs/model.md#drag).
TRANSITION_OVER_LAMBDA = 9.0 / 4.0


def thermal_speed(T: ArrayLike) -> np.ndarray:
    """Mean thermal speed ``v_th = sqrt(8 k_B T / (pi m_H2))`` [cm s^-1] (docs/model.md#drag)."""
    return np.sqrt(8.0 * K_B * _f64(T) / (np.pi * M_H2))


def mean_free_path(rho_g: ArrayLike) -> np.ndarray:
    """Gas mean free path ``lambda = m_H2 / (rho_g sigma_H2)`` [cm] (docs/model.md#drag)."""
    return M_H2 / (_f64(rho_g) * SIGMA_H2)


def gas_viscosity(T: ArrayLike) -> np.ndarray:
    """Dynamic viscosity of H2, generalised Sutherland form (docs/model.md#drag) [g cm^-1 s^-1].

    ``eta = 8.76e-5 (293.85 + 72) / (T + 72) (T / 293.85)^(3/2)``.
    """
    T = _f64(T)
    return (
        ETA_REF
        * (T_REF_SUTHERLAND + C_SUTHERLAND)
        / (T + C_SUTHERLAND)
        * np.power(T / T_REF_SUTHERLAND, 1.5)
    )


def _epstein_coefficient(rho_g: ArrayLike, T: ArrayLike, rho_m: ArrayLike) -> np.ndarray:
    """``k = rho_m / (rho_g v_th)``, so that the Epstein stopping time is ``k r`` [s cm^-1]."""
    return _f64(rho_m) / (_f64(rho_g) * thermal_speed(T))


# ---------------------------------------------------------------- the laws
# Each law: stopping time t_s(r) [s] and its (generalised) inverse r(t_s) [cm], both taking float64
# arrays (r or t_s, rho_g, T, rho_m) and broadcasting.


def _epstein_stokes_time(
    r: np.ndarray, rho_g: np.ndarray, T: np.ndarray, rho_m: np.ndarray
) -> np.ndarray:
    k = _epstein_coefficient(rho_g, T, rho_m)
    lam = mean_free_path(rho_g)
    return k * r * (1.0 + 4.0 * r / (9.0 * lam))


def _epstein_stokes_radius(
    t: np.ndarray, rho_g: np.ndarray, T: np.ndarray, rho_m: np.ndarray
) -> np.ndarray:
    r_epstein = t / _epstein_coefficient(rho_g, T, rho_m)
    lam = mean_free_path(rho_g)
    # b r^2 + r - t/k = 0 with b = 4/(9 lambda); the positive root in the cancellation-free
    # form 2c / (1 + sqrt(1 + 4 b c)), exact from the Epstein to the deep Stokes regime.
    b = 4.0 / (9.0 * lam)
    return 2.0 * r_epstein / (1.0 + np.sqrt(1.0 + 4.0 * b * r_epstein))


def _sutherland_stokes_time(r: np.ndarray, T: np.ndarray, rho_m: np.ndarray) -> np.ndarray:
    """Stokes-regime ``t_s = 2 rho_m r^2 / (9 eta)`` with the Sutherland viscosity [s]."""
    return 2.0 * rho_m * r * r / (9.0 * gas_viscosity(T))


def _estrada2016_time(
    r: np.ndarray, rho_g: np.ndarray, T: np.ndarray, rho_m: np.ndarray
) -> np.ndarray:
    k = _epstein_coefficient(rho_g, T, rho_m)
    lam = mean_free_path(rho_g)
    stokes = _sutherland_stokes_time(r, T, rho_m)
    return np.where(r < TRANSITION_OVER_LAMBDA * lam, k * r, stokes)


def _estrada2016_radius(
    t: np.ndarray, rho_g: np.ndarray, T: np.ndarray, rho_m: np.ndarray
) -> np.ndarray:
    r_epstein = t / _epstein_coefficient(rho_g, T, rho_m)
    r_star = TRANSITION_OVER_LAMBDA * mean_free_path(rho_g)
    r_stokes = np.sqrt(9.0 * gas_viscosity(T) * t / (2.0 * rho_m))
    # Generalised inverse inf{r : t_s(r) >= t}: the Epstein root if it lies on its branch,
    # otherwise the Stokes root, but never below r* (that is the gap).
    return np.where(r_epstein < r_star, r_epstein, np.maximum(r_stokes, r_star))


_LawFunction = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class DragLaw:
    """A drag law: ``stopping_time(r, rho_g, T, rho_m)`` [s] and its inverse
    ``particle_radius(t_s, rho_g, T, rho_m)`` [cm] (docs/model.md#drag; module docstring)."""

    name: str
    stopping_time: _LawFunction
    particle_radius: _LawFunction


DRAG_LAWS: Mapping[str, DragLaw] = by_name(
    DragLaw("epstein-stokes", _epstein_stokes_time, _epstein_stokes_radius),
    DragLaw("estrada2016", _estrada2016_time, _estrada2016_radius),
)
"""Registry of the drag laws by name (the spec's ``nebula.drag_law`` choices)."""

DEFAULT_DRAG_LAW = "epstein-stokes"  # **Decision** of docs/model.md#drag


def drag_law(name: str) -> DragLaw:
    """The registered law ``name``; ``ValueError`` naming the choices otherwise."""
    return lookup(DRAG_LAWS, name, "drag law")


# ---------------------------------------------------------------- public functions


def stopping_time(
    r: ArrayLike,
    rho_g: ArrayLike,
    T: ArrayLike,
    rho_m: ArrayLike = RHO_PARTICLE,
    law: str = DEFAULT_DRAG_LAW,
) -> np.ndarray:
    """Stopping time ``t_s`` [s] of a sphere of radius ``r`` [cm] (docs/model.md#drag).

    ``rho_g`` gas density [g cm^-3], ``T`` gas temperature [K], ``rho_m`` material density
    [g cm^-3]; ``law`` a name in :data:`DRAG_LAWS` (see the module docstring).
    """
    return drag_law(law).stopping_time(_f64(r), _f64(rho_g), _f64(T), _f64(rho_m))


def estrada2016_gap(
    rho_g: ArrayLike, T: ArrayLike, rho_m: ArrayLike = RHO_PARTICLE
) -> tuple[np.ndarray, np.ndarray]:
    """Stopping times ``(t_E(r*), t_S(r*))`` [s] on both sides of the estrada2016 transition.

    ``r* = 9 lambda/4``. When ``t_E < t_S`` (always, with the constants of docs/model.md#constants)
    no radius has a stopping time strictly inside that interval; :func:`particle_radius` maps such
    times to ``r*``. Useful for flagging results that fall into the gap.
    """
    r_star = TRANSITION_OVER_LAMBDA * mean_free_path(rho_g)
    t_epstein = _epstein_coefficient(rho_g, T, rho_m) * r_star
    t_stokes = _sutherland_stokes_time(r_star, _f64(T), _f64(rho_m))
    return t_epstein, t_stokes


def particle_radius(
    t_s: ArrayLike,
    rho_g: ArrayLike,
    T: ArrayLike,
    rho_m: ArrayLike = RHO_PARTICLE,
    law: str = DEFAULT_DRAG_LAW,
) -> np.ndarray:
    """Radius ``r`` [cm] of the particle with stopping time ``t_s`` [s], inverting
    :func:`stopping_time` analytically for either law (docs/model.md#drag).

    ``t_s = 0`` gives 0, negative or NaN ``t_s`` give NaN. For ``"estrada2016"`` a ``t_s`` in the
    transition gap gives the transition radius ``9 lambda/4`` (module docstring, **Decision**).
    """
    inverse = drag_law(law).particle_radius
    t = _f64(t_s)
    t = np.where(t >= 0.0, t, np.nan)  # no radius has a negative stopping time
    return inverse(t, _f64(rho_g), _f64(T), _f64(rho_m))


def particle_radius_from_stokes(
    St_L: ArrayLike,
    a_cm: ArrayLike,
    F_rho: ArrayLike = 1.0,
    rho_m: ArrayLike = RHO_PARTICLE,
    law: str = DEFAULT_DRAG_LAW,
    *,
    nebula_law: NebulaLaw = HC20_LAW,
) -> np.ndarray:
    """Radius ``r_p`` [cm] of particles with Stokes number ``St_L`` at distance ``a_cm`` [cm].

    docs/model.md#drag: ``t_s = St_L / Omega(a)`` with the local midplane ``rho_g(a, F_rho)`` and
    ``T(a)`` of the nebula of docs/model.md#nebula (``nebula_law``, HC20's by default; ``law`` is
    the drag law).
    """
    t_s = _f64(St_L) / kepler_frequency(a_cm, law=nebula_law)
    rho_g = gas_density(a_cm, F_rho, law=nebula_law)
    return particle_radius(t_s, rho_g, temperature(a_cm, law=nebula_law), rho_m, law)


def stokes_number_of_radius(
    r_cm: ArrayLike,
    a_cm: ArrayLike,
    F_rho: ArrayLike = 1.0,
    rho_m: ArrayLike = RHO_PARTICLE,
    law: str = DEFAULT_DRAG_LAW,
    *,
    nebula_law: NebulaLaw = HC20_LAW,
) -> np.ndarray:
    """Large-eddy Stokes number ``St_L = t_s(r) Omega(a)`` [-] of a particle of radius ``r_cm``
    [cm] at distance ``a_cm`` [cm] (docs/model.md#drag): the inverse of
    :func:`particle_radius_from_stokes`, with the local ``rho_g(a, F_rho)`` and ``T(a)`` of
    ``nebula_law`` and the drag law ``law``."""
    rho_g = gas_density(a_cm, F_rho, law=nebula_law)
    t_s = stopping_time(r_cm, rho_g, temperature(a_cm, law=nebula_law), rho_m, law)
    return t_s * kepler_frequency(a_cm, law=nebula_law)
