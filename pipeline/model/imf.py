"""Planetesimal IMF: clump masses and sizes, the IMF peak over levels, production rates.

docs/model.md#imf (HC20 §2.4). The region integrals ``I_P`` and ``Phibar`` of each level, which
all of these start from, are :mod:`pipeline.model.region_integrals`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from pipeline.model.parameters import CHOICE_PARAMETERS, DEFAULT_PARAMETERS

__all__ = [
    "PEAK_RULES",
    "ImfPeak",
    "clump_mass",
    "formation_time",
    "imf_peak",
    "layer_F_beta",
    "planetesimal_diameter",
    "planetesimal_mass",
    "production_layer_height",
    "production_rate",
]


# --------------------------------------------------------------------------------------------
# Clump mass and planetesimal size (docs/model.md#imf)
# --------------------------------------------------------------------------------------------


def clump_mass(Phibar: ArrayLike, rho_g: ArrayLike, l_cm: ArrayLike) -> np.ndarray:
    """Clump mass ``M = Phibar rho_g l^3`` [g] (docs/model.md#imf, HC20 §2.4).

    ``Phibar`` [-] mean mass loading of the stable clumps, ``rho_g`` [g cm^-3] gas density,
    ``l_cm`` [cm] clump size ``l_N``.
    """
    Phibar = np.asarray(Phibar, dtype=np.float64)
    return Phibar * np.asarray(rho_g, dtype=np.float64) * np.asarray(l_cm, dtype=np.float64) ** 3


def planetesimal_diameter(M: ArrayLike, rho_s: ArrayLike = DEFAULT_PARAMETERS.rho_s) -> np.ndarray:
    """Diameter of a sphere of mass ``M`` [g] and density ``rho_s`` [g cm^-3]:
    ``D = (6 M / (pi rho_s))^(1/3)`` [cm] (docs/model.md#imf). ``rho_s`` is a model parameter
    (:class:`pipeline.model.parameters.ModelParameters`); the default is docs/model.md's 2."""
    M = np.asarray(M, dtype=np.float64)
    return np.cbrt(6.0 * M / (np.pi * np.asarray(rho_s, dtype=np.float64)))


def planetesimal_mass(D: ArrayLike, rho_s: ArrayLike = DEFAULT_PARAMETERS.rho_s) -> np.ndarray:
    """Mass of a sphere of diameter ``D`` [cm] and density ``rho_s`` [g cm^-3]:
    ``M = pi rho_s D^3 / 6`` [g]; inverse of :func:`planetesimal_diameter`."""
    D = np.asarray(D, dtype=np.float64)
    return np.pi * np.asarray(rho_s, dtype=np.float64) * D**3 / 6.0


# --------------------------------------------------------------------------------------------
# IMF peak (docs/model.md#imf)
# --------------------------------------------------------------------------------------------


PEAK_RULES = ("levels", "peak")
"""How the mass-loading limit selects the IMF peak (docs/thresholds.md#peak-rule)."""


@dataclass(frozen=True, eq=False)
class ImfPeak:
    """The IMF peak per combination (arrays of the leading shape of the inputs).

    index : int64, level index of the *admissible* peak along the last input axis (the peak the
        rule keeps, with ``Phibar <= phi_limit``), -1 when there is none.
    I_P_peak, Phibar_peak : ``I_P`` and ``Phibar`` at the admissible peak [-] (NaN without one).
    over_mass_limit : True when some level has ``I_P > 0`` but the rule admits no peak: the
        combination forms clumps only beyond the mass-loading limit (an extrapolation).
    unrestricted_index : level index of the largest ``I_P > 0`` over all levels, whatever its
        ``Phibar`` (-1 when no level has ``I_P > 0``): the peak without the limit, kept so that
        the extrapolations can be looked at (flagged by ``over_mass_limit``).
    """

    index: np.ndarray
    I_P_peak: np.ndarray
    Phibar_peak: np.ndarray
    over_mass_limit: np.ndarray
    unrestricted_index: np.ndarray


def imf_peak(
    I_P: ArrayLike,
    Phibar: ArrayLike,
    phi_limit: float = DEFAULT_PARAMETERS.phi_limit,
    rule: str = DEFAULT_PARAMETERS.peak_rule,
) -> ImfPeak:
    """Peak of the IMF over levels (docs/thresholds.md#peak-rule, HC20 §2.4).

    ``I_P`` and ``Phibar`` have shape ``(..., n_levels)``; the last axis is the level (its
    position, not necessarily ``N`` itself). HC20 "disregard a posteriori results with Phibar
    larger than this mass-loading limit"; the two readings of that sentence are the rules:

    - ``"levels"``: drop the levels with ``Phibar > phi_limit``; the peak is the remaining level
      with ``I_P > 0`` and the largest ``I_P``.
    - ``"peak"``: the peak is the level with the largest ``I_P > 0`` over all levels; it is
      dropped (no admissible peak) when its ``Phibar > phi_limit``.

    A NaN ``I_P`` counts as not positive, a NaN ``Phibar`` as over the limit. Ties in ``I_P`` go
    to the shallowest level (smallest index along the last axis). The unrestricted peak (the
    ``"peak"`` rule's candidate) is returned as ``unrestricted_index`` under either rule.
    """
    if rule not in PEAK_RULES:
        raise ValueError(
            f"peak_rule must be one of {', '.join(map(repr, PEAK_RULES))}, got {rule!r}"
        )
    I_P = np.asarray(I_P, dtype=np.float64)
    Phibar = np.asarray(Phibar, dtype=np.float64)
    if I_P.shape != Phibar.shape:
        raise ValueError(f"I_P and Phibar shapes differ: {I_P.shape} vs {Phibar.shape}")
    if I_P.ndim == 0 or I_P.shape[-1] == 0:
        raise ValueError("I_P needs a non-empty last (level) axis")
    positive = I_P > 0.0  # False for NaN
    admissible = Phibar <= phi_limit  # False for NaN Phibar
    any_p = positive.any(axis=-1)
    # np.argmax returns the first maximum: ties go to the shallowest level.
    idx_p = np.argmax(np.where(positive, I_P, -np.inf), axis=-1)
    unrestricted = np.where(any_p, idx_p, -1).astype(np.int64)
    if rule == "levels":
        qualifies = positive & admissible
        idx_q = np.argmax(np.where(qualifies, I_P, -np.inf), axis=-1)
        index = np.where(qualifies.any(axis=-1), idx_q, -1).astype(np.int64)
    else:
        at_peak = np.take_along_axis(admissible, np.maximum(unrestricted, 0)[..., None], -1)[..., 0]
        index = np.where(any_p & at_peak, unrestricted, -1).astype(np.int64)
    safe = np.maximum(index, 0)[..., None]
    I_peak = np.take_along_axis(I_P, safe, axis=-1)[..., 0]
    Phi_peak = np.take_along_axis(Phibar, safe, axis=-1)[..., 0]
    I_peak = np.where(index >= 0, I_peak, np.nan)
    Phi_peak = np.where(index >= 0, Phi_peak, np.nan)
    over = any_p & (index < 0)
    return ImfPeak(
        index=index,
        I_P_peak=I_peak,
        Phibar_peak=Phi_peak,
        over_mass_limit=np.asarray(over),
        unrestricted_index=unrestricted,
    )


# --------------------------------------------------------------------------------------------
# Production rate (docs/model.md#imf, HC20 §2.4)
# --------------------------------------------------------------------------------------------


def production_layer_height(h_d: ArrayLike, H: ArrayLike, beta_tilde: ArrayLike) -> np.ndarray:
    """Thickness of the planetesimal-producing layer ``h = min(h_d, H sqrt(beta~))`` [cm].

    ``h_d`` [cm] settled particle layer, ``H`` [cm] gas scale height, ``beta_tilde`` [-] the
    pressure-gradient parameter (docs/model.md#nebula, #imf; HC20 §2.4).
    """
    h_d = np.asarray(h_d, dtype=np.float64)
    H = np.asarray(H, dtype=np.float64)
    return np.minimum(h_d, H * np.sqrt(np.asarray(beta_tilde, dtype=np.float64)))


def layer_F_beta(F_beta: ArrayLike, layer_beta: str = DEFAULT_PARAMETERS.layer_beta) -> np.ndarray:
    """The headwind factor the ``beta~ = F_beta (H/a)^2`` of the producing layer carries [-]
    (docs/model.md#layer-thickness): ``F_beta`` itself (``"F_beta"``) or 1 (``"unscaled"``).

    HC20 §2.4 write ``h = min(h_d, H sqrt(beta~))`` without saying whether this ``beta~`` is the
    varied one of the thresholds; the ``[model]`` key ``layer_beta`` chooses (shape of
    ``F_beta`` either way).
    """
    F = np.asarray(F_beta, dtype=np.float64)
    if layer_beta == "F_beta":
        return F
    if layer_beta == "unscaled":
        return np.ones_like(F)
    allowed = ", ".join(map(repr, CHOICE_PARAMETERS["layer_beta"]))
    raise ValueError(f"layer_beta must be one of {allowed}, got {layer_beta!r}")


#: ``T_pa / tau_L`` of each convention of the ``[model]`` key ``T_pa``.
_T_PA_FACTORS: dict[str, float] = {"inverse_omega": 1.0, "orbit": 2.0 * np.pi}


def formation_time(tau_L: ArrayLike, T_pa: str = DEFAULT_PARAMETERS.T_pa) -> np.ndarray:
    """Clump formation time ``T_pa`` of the production rate [s] (docs/model.md#formation-time).

    ``tau_L = 1/Omega`` [s] is the large-eddy time; ``"inverse_omega"`` returns it unchanged
    (the time ``St_L`` is defined with), ``"orbit"`` one orbit ``2 pi tau_L = 2 pi/Omega``
    (HC20 §2.4 say only that ``T_pa`` is "close to the orbit period").
    """
    if T_pa not in _T_PA_FACTORS:
        raise ValueError(f"T_pa must be one of {', '.join(map(repr, _T_PA_FACTORS))}, got {T_pa!r}")
    # (x * 1.0 is x: the default leaves every rate bit-identical)
    return np.asarray(tau_L, dtype=np.float64) * _T_PA_FACTORS[T_pa]


def production_rate(
    a1_cm: ArrayLike,
    a2_cm: ArrayLike,
    h: ArrayLike,
    rho_g: ArrayLike,
    I_P_peak: ArrayLike,
    Phibar_peak: ArrayLike,
    T_pa: ArrayLike,
) -> np.ndarray:
    """Planetesimal mass production rate in the annulus (HC20 §2.4, docs/model.md#imf) [g s^-1].

    ``Mdot_pa = 2 pi (a2^2 - a1^2) h rho_g I_P,peak Phibar_peak / T_pa`` with the annulus
    ``[a1_cm, a2_cm]`` [cm], layer height ``h`` [cm], gas density ``rho_g`` [g cm^-3], peak
    ``I_P`` and ``Phibar`` [-], and the clump formation time ``T_pa`` [s] (:func:`formation_time`:
    ``tau_L = 1/Omega`` by default).
    """
    a1 = np.asarray(a1_cm, dtype=np.float64)
    a2 = np.asarray(a2_cm, dtype=np.float64)
    volume = 2.0 * np.pi * (a2**2 - a1**2) * np.asarray(h, dtype=np.float64)  # layer [cm^3]
    mass_rate = (
        volume
        * np.asarray(rho_g, dtype=np.float64)
        * np.asarray(I_P_peak, dtype=np.float64)
        * np.asarray(Phibar_peak, dtype=np.float64)
    )
    return mass_rate / np.asarray(T_pa, dtype=np.float64)
