"""The grid of nebula combinations a sweep evaluates, and the one definition of its axes.

The results dataset has one dimension per swept nebula parameter and one for the threshold
variant (DESIGN.md, data flow). Their names, order, units and long names are defined here only
(:data:`COMBINATION_AXES`); the spec's canonical form, the evaluation and the results template
all read them from here. Numba-free, so validating a spec stays light.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pipeline.model import constants as const
from pipeline.model import nebula
from pipeline.model.drag import DEFAULT_DRAG_LAW
from pipeline.model.thresholds import ThresholdVariant


@dataclass(frozen=True)
class Axis:
    """One dimension of the combination grid: its name, long name and units (``None`` for
    labels without a unit, such as threshold variant names)."""

    name: str
    long_name: str
    units: str | None = "1"

    @property
    def attrs(self) -> dict[str, str]:
        """CF attributes of the coordinate."""
        out = {"long_name": self.long_name}
        if self.units is not None:
            out = {"units": self.units, **out}
        return out


NEBULA_AXES: tuple[Axis, ...] = (
    Axis("alpha", "turbulence parameter alpha"),
    Axis("F_rho", "gas density factor F_rho"),
    Axis("A_ratio", "solids-to-gas ratio A/A_o"),
    Axis("F_beta", "headwind factor F_beta"),
)
"""The swept numeric nebula parameters (MODEL.md §6.2), in results-dimension order."""

THRESHOLD_AXIS = Axis("threshold", "threshold variant", units=None)
"""The threshold variants (MODEL.md §7); always the last combination dimension."""

COMBINATION_AXES: tuple[Axis, ...] = (*NEBULA_AXES, THRESHOLD_AXIS)
SWEPT_PARAMETERS: tuple[str, ...] = tuple(a.name for a in NEBULA_AXES)
COMBINATION_DIMS: tuple[str, ...] = tuple(a.name for a in COMBINATION_AXES)


@dataclass(frozen=True)
class CombinationGrid:
    """The swept nebula parameters of one region (MODEL.md §6.2) and what they are evaluated with.

    ``thresholds`` are the selected variants in order. ``allowed`` optionally masks combinations
    the sweep excludes (shape of the full grid); combinations outside the mass budget
    (MODEL.md §6.1) are excluded as well. ``phi_limit`` is the mass-loading limit of a trusted
    IMF peak (MODEL.md §8).
    """

    region: nebula.Region
    alpha: tuple[float, ...]
    F_rho: tuple[float, ...]
    A_ratio: tuple[float, ...]
    F_beta: tuple[float, ...]
    thresholds: tuple[ThresholdVariant, ...]
    rho_m: float = const.RHO_PARTICLE
    drag_law: str = DEFAULT_DRAG_LAW
    phi_limit: float = const.PHI_LIMIT
    # Not compared: arrays have no truth value, and the mask follows from the sweep's rules.
    allowed: np.ndarray | None = field(default=None, compare=False)

    def axis_values(self, name: str) -> tuple:
        """Coordinate values of the dimension ``name`` (floats, or variant names)."""
        if name == THRESHOLD_AXIS.name:
            return tuple(v.name for v in self.thresholds)
        if name not in SWEPT_PARAMETERS:
            raise ValueError(f"unknown combination dimension {name!r}")
        return tuple(getattr(self, name))

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(self.axis_values(d)) for d in COMBINATION_DIMS)

    def coords(self) -> dict[str, tuple[str, np.ndarray, dict[str, str]]]:
        """``{dim: (dim, values, attrs)}`` for every combination dimension, in order."""
        out = {}
        for axis in COMBINATION_AXES:
            values = self.axis_values(axis.name)
            array = (
                np.array(list(values), dtype=object)
                if axis is THRESHOLD_AXIS
                else np.asarray(values, dtype=np.float64)
            )
            out[axis.name] = (axis.name, array, axis.attrs)
        return out

    def mesh(self) -> dict[str, np.ndarray]:
        """Each parameter broadcast to the full combination shape (``f_1``, ``f_2``: the factors
        of each combination's threshold variant)."""
        f = np.asarray([(v.f_1, v.f_2) for v in self.thresholds], dtype=np.float64).reshape(-1, 2)
        *swept, t = np.meshgrid(
            *(np.asarray(getattr(self, k), dtype=np.float64) for k in SWEPT_PARAMETERS),
            np.arange(len(self.thresholds)),
            indexing="ij",
        )
        return {**dict(zip(SWEPT_PARAMETERS, swept, strict=True)), "f_1": f[t, 0], "f_2": f[t, 1]}

    def in_budget(self) -> np.ndarray:
        """Combinations inside the region's solids-mass budget (and allowed by the sweep)."""
        m = self.mesh()
        ok = np.asarray(nebula.in_mass_budget(self.region, m["F_rho"], m["A_ratio"]), dtype=bool)
        if self.allowed is not None:
            ok &= np.asarray(self.allowed, dtype=bool)
        return ok

    @property
    def Mdot_goal(self) -> float:
        """The region's goal production rate [g/s] (MODEL.md §6.1, §8)."""
        return float(nebula.goal_production_rate(self.region.M_goal_g))

    def attrs(self) -> dict[str, object]:
        """What every combination shares, as results attributes (units in the names)."""
        r = self.region
        return {
            "region": r.name,
            "a_au": r.a_au,
            "annulus_au": [r.a1_au, r.a2_au],
            "phi_limit": self.phi_limit,
            "Mdot_goal_g_per_s": self.Mdot_goal,
            "drag_law": self.drag_law,
            "rho_m_g_per_cm3": self.rho_m,
        }
