"""Radial sweeps: the region at each distance, and the cubes particles given by radius need
(docs/model.md#radial-rule, docs/regions.md#radial).

A radial sweep evaluates one cube per ``St_L`` at a list of distances ``a_au``. Each distance
gets its own region by one rule (**Decision**, docs/model.md#radial-rule): the ring of HC20's
inner region scaled to the distance, ``a_in = 2a/3``, ``a_out = 4a/3`` (2-4 AU around 3 AU);
a solids-mass budget and a goal mass only where the spec gives them per unit ring area. A
particle given by its radius has another ``St_L`` at every distance and ``F_rho``; its cube is
the one of the nearest point of a log-spaced ``St_L`` grid (:func:`snap_stokes`). Numba-free,
so validating a spec stays light.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from pipeline.model import drag, nebula
from pipeline.model.constants import AU

#: The region name a radial evaluation's regions carry.
RADIAL_REGION_NAME = "radial"

#: Default points per decade of the ``St_L`` grid radii are snapped to (docs/model.md#radial-rule).
DEFAULT_ST_L_PER_DECADE = 8

#: Solids-mass "budget" of a radial region without one: every combination is evaluated. The
#: largest finite float, because :class:`pipeline.model.nebula.Region` checks its limits finite.
NO_BUDGET_MAX_EARTH = sys.float_info.max

#: The goal mass a region of a radial sweep without a goal rule is evaluated with. It is never
#: stored: the results' ``Mdot_ratio`` is NaN there and ``rate_in_band`` False
#: (:func:`pipeline.sweep.radial.evaluate_distance`).
PLACEHOLDER_GOAL_EARTH = 1.0


@dataclass(frozen=True, slots=True)
class RadialRule:
    """The ``[nebula.radial]`` table (docs/spec.md#radial): the distances [AU] (ascending,
    unique, finite > 0), optional budget and goal per unit ring area [M_earth AU^-2], and
    optional particle radii ``r_p_cm`` [cm] instead of the cascade's ``St_L`` (then snapped
    to ``St_L_per_decade`` points per decade)."""

    a_au: tuple[float, ...]
    solids_mass_min_earth_per_au2: float | None = None
    solids_mass_max_earth_per_au2: float | None = None
    M_goal_earth_per_au2: float | None = None
    r_p_cm: tuple[float, ...] | None = None
    St_L_per_decade: int = DEFAULT_ST_L_PER_DECADE

    @property
    def has_goal(self) -> bool:
        """Whether the spec gives a goal rule (else ``Mdot_ratio`` is undefined)."""
        return self.M_goal_earth_per_au2 is not None


def ring_au(a_au: float) -> tuple[float, float]:
    """The ring ``(a_in, a_out) = (2a/3, 4a/3)`` [AU] of ``a_au`` (docs/model.md#radial-rule).

    Written ``a*2/3`` (not ``a*(2/3)``) so that 3 AU gives exactly 2.0 and 4.0, HC20's inner
    annulus."""
    a = float(a_au)
    return a * 2.0 / 3.0, a * 4.0 / 3.0


def ring_area_au2(a_au: float) -> float:
    """Area ``pi (a_out^2 - a_in^2)`` [AU^2] of the ring of ``a_au``."""
    a_in, a_out = ring_au(a_au)
    return math.pi * (a_out * a_out - a_in * a_in)


def region_at(
    a_au: float, rule: RadialRule, law: nebula.NebulaLaw = nebula.HC20_LAW
) -> nebula.Region:
    """The region a radial sweep evaluates at ``a_au`` (docs/model.md#radial-rule): the ring
    :func:`ring_au`, the budget ``[min, max] x area`` (no limits where not given), the goal
    ``M_goal_earth_per_au2 x area`` (a placeholder where not given, never stored)."""
    a_in, a_out = ring_au(a_au)
    area = ring_area_au2(a_au)
    lo = rule.solids_mass_min_earth_per_au2
    hi = rule.solids_mass_max_earth_per_au2
    goal = rule.M_goal_earth_per_au2
    return nebula.Region(
        RADIAL_REGION_NAME,
        float(a_au),
        a_in,
        a_out,
        0.0 if lo is None else lo * area,
        NO_BUDGET_MAX_EARTH if hi is None else hi * area,
        PLACEHOLDER_GOAL_EARTH if goal is None else goal * area,
        law,
    )


def snap_stokes(St_L: ArrayLike, per_decade: int) -> np.ndarray:
    """The nearest point ``10^(k/per_decade)`` (nearest in log) of each ``St_L`` [-].

    The grid's points are computed from their integer ``k`` alone, so two sweeps that snap to
    the same point use the same float and can share its cube."""
    k = np.rint(per_decade * np.log10(np.asarray(St_L, dtype=np.float64)))
    return grid_stokes(k, per_decade)


def grid_stokes(k: ArrayLike, per_decade: int) -> np.ndarray:
    """``10^(k/per_decade)`` of integer grid indices ``k``; ``10^(k/n)`` evaluated as
    ``10**(k/n)`` in float64 (the one formula, so equal ``k`` give equal bits)."""
    return np.power(10.0, np.asarray(k, dtype=np.float64) / float(per_decade))


def particle_stokes(
    r_p_cm: ArrayLike,
    a_au: ArrayLike,
    F_rho: ArrayLike,
    rho_m: float,
    drag_law: str,
    law: nebula.NebulaLaw = nebula.HC20_LAW,
) -> np.ndarray:
    """``St_L[r, a, F_rho]`` of every radius at every distance and ``F_rho`` (docs/model.md#drag):
    an array of shape ``(len(r_p_cm), len(a_au), len(F_rho))``."""
    r = np.asarray(r_p_cm, dtype=np.float64)[:, None, None]
    a = np.asarray(a_au, dtype=np.float64)[None, :, None] * AU
    f = np.asarray(F_rho, dtype=np.float64)[None, None, :]
    return np.asarray(
        drag.stokes_number_of_radius(r, a, f, rho_m, drag_law, nebula_law=law), dtype=np.float64
    )


def cube_stokes(St_L_particle: ArrayLike, per_decade: int) -> tuple[float, ...]:
    """The ``St_L`` of the cubes a sweep of particles given by radius solves: every grid point
    from the lowest to the highest snapped one, descending (the paper sweeps' order).

    Every point of the span, not only those hit, so that a sweep with other distances or radii
    inside the same span has the same cubes (the same cube identity) and copies them
    (docs/spec.md#cube-reuse)."""
    k = np.rint(per_decade * np.log10(np.asarray(St_L_particle, dtype=np.float64)))
    ks = np.arange(int(k.max()), int(k.min()) - 1, -1)
    return tuple(float(x) for x in grid_stokes(ks, per_decade))
