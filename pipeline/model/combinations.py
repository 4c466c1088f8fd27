"""The grid of nebula combinations a sweep evaluates, and the one definition of its axes.

The results dataset has one dimension per swept nebula parameter and one for the threshold
variant (docs/README.md#data-flow). Their names, order, units and long names are defined here only
(:data:`COMBINATION_AXES`); the spec's canonical form, the evaluation and the results template
all read them from here. Numba-free, so validating a spec stays light.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from pipeline.model import constants as const
from pipeline.model import nebula
from pipeline.model.drag import DEFAULT_DRAG_LAW
from pipeline.model.thresholds import ThresholdVariant


@dataclass(frozen=True)
class Axis:
    """One dimension of the combination grid: its name, a short long name (an automatic axis
    label), a description with the detail, and units (``None`` for labels without a unit, such
    as threshold variant names)."""

    name: str
    long_name: str
    description: str
    units: str | None = "1"

    @property
    def attrs(self) -> dict[str, str]:
        """CF attributes of the coordinate."""
        out = {"long_name": self.long_name, "description": self.description}
        if self.units is not None:
            out = {"units": self.units, **out}
        return out


NEBULA_AXES: tuple[Axis, ...] = (
    Axis("alpha", "alpha", "turbulence parameter alpha (docs/model.md#nebula)"),
    Axis(
        "F_rho",
        "F_rho",
        "gas surface-density factor: sigma_g = F_rho 1700 g cm-2 (a/AU)^-3/2 "
        "(docs/model.md#nebula)",
    ),
    Axis("A_ratio", "A/A_o", "solids-to-gas ratio A over A_o = 0.01 (docs/model.md#nebula)"),
    Axis("F_beta", "F_beta", "headwind (pressure-gradient) factor (docs/model.md#nebula)"),
)
"""The swept numeric nebula parameters (docs/model.md#parameter-grids), in results-dimension
order."""

THRESHOLD_AXIS = Axis(
    "threshold",
    "threshold variant",
    "name of the threshold variant; its factors are the coordinates f_1 and f_2 "
    "(docs/model.md#thresholds)",
    units=None,
)
"""The threshold variants (docs/model.md#thresholds); always the last combination dimension."""

THRESHOLD_FACTORS: tuple[Axis, ...] = (
    Axis(
        "f_1", "f_1", "factor multiplying the rotation threshold Phi_1 (docs/model.md#thresholds)"
    ),
    Axis(
        "f_2",
        "f_2",
        "factor multiplying the ram-pressure threshold Phi_2 (docs/model.md#thresholds)",
    ),
)
"""The factors of each threshold variant: coordinates along the ``threshold`` dimension."""

COMBINATION_AXES: tuple[Axis, ...] = (*NEBULA_AXES, THRESHOLD_AXIS)
SWEPT_PARAMETERS: tuple[str, ...] = tuple(a.name for a in NEBULA_AXES)
#: The dimensions of one combination: the swept nebula parameters, then the threshold variant.
COMBINATION_DIMS: tuple[str, ...] = tuple(a.name for a in COMBINATION_AXES)


@dataclass(frozen=True)
class CombinationGrid:
    """The swept nebula parameters of one region (docs/model.md#parameter-grids) and what they are
    evaluated with.

    ``thresholds`` are the selected variants in order. ``allowed`` optionally masks combinations
    the sweep excludes (shape of the full grid); combinations outside the mass budget
    (docs/model.md#mass-budget) are excluded as well. The model parameters the combinations are
    evaluated with (the mass-loading limit among them) are not part of the grid: they come
    separately, as a
    :class:`pipeline.model.parameters.ModelParameters`.
    """

    region: nebula.Region
    alpha: tuple[float, ...]
    F_rho: tuple[float, ...]
    A_ratio: tuple[float, ...]
    F_beta: tuple[float, ...]
    thresholds: tuple[ThresholdVariant, ...]
    rho_m: float = const.RHO_PARTICLE
    drag_law: str = DEFAULT_DRAG_LAW
    # Not compared: arrays have no truth value, and the mask follows from the sweep's rules.
    allowed: np.ndarray | None = field(default=None, compare=False)

    def axis_values(self, name: str) -> tuple[float | str, ...]:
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
        """``{name: (dim, values, attrs)}``: every combination dimension in order, then the
        threshold factors ``f_1``, ``f_2`` along ``threshold``.

        Numeric dimensions are ascending whatever order the spec lists them in (the evaluation
        keeps the spec's order; the results writer places each value by its label); threshold
        variants keep the spec's order (they are names, not numbers).
        """
        out = {}
        for axis in COMBINATION_AXES:
            values = self.axis_values(axis.name)
            array = (
                np.array(list(values), dtype=object)
                if axis is THRESHOLD_AXIS
                else np.sort(np.asarray(values, dtype=np.float64))
            )
            out[axis.name] = (axis.name, array, axis.attrs)
        for k, axis in enumerate(THRESHOLD_FACTORS):
            factors = np.asarray([v[1 + k] for v in self.thresholds], dtype=np.float64)
            out[axis.name] = (THRESHOLD_AXIS.name, factors, axis.attrs)
        return out

    def mesh(self) -> dict[str, np.ndarray]:
        """Each parameter broadcast to the full combination shape (``f_1``, ``f_2``: the factors
        of each combination's threshold variant)."""
        f = np.asarray([(v.f_1, v.f_2) for v in self.thresholds], dtype=np.float64).reshape(-1, 2)
        *swept, variant = np.meshgrid(
            *(np.asarray(getattr(self, k), dtype=np.float64) for k in SWEPT_PARAMETERS),
            np.arange(len(self.thresholds)),
            indexing="ij",
        )
        # meshgrid is typed as returning float arrays; the variant index is an integer grid
        t = np.asarray(variant, dtype=np.intp)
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
        """The region's goal production rate [g/s] (docs/model.md#mass-budget, #imf)."""
        return float(nebula.goal_production_rate(self.region.M_goal_g))

    def attrs(self) -> dict[str, object]:
        """What every combination shares, as results attributes (units in the names).

        A region the spec defined itself adds its whole definition (``region_<key>`` for every
        key of :data:`pipeline.model.nebula.REGION_KEYS`) and a law other than HC20's adds
        ``nebula_<key>`` for every key of :data:`pipeline.model.nebula.LAW_KEYS`; a preset
        region in HC20's law writes neither, so its results are what they were before regions
        and laws could be chosen (:func:`region_of_attrs` reads both back).
        """
        r = self.region
        out: dict[str, object] = {
            "region": r.name,
            "a_au": r.a_au,
            "annulus_au": [r.a1_au, r.a2_au],
            "Mdot_goal_g_per_s": self.Mdot_goal,
            "drag_law": self.drag_law,
            "rho_m_g_per_cm3": self.rho_m,
        }
        if r.name not in nebula.REGIONS:
            out |= {f"{REGION_ATTR_PREFIX}{k}": v for k, v in r.definition().items()}
        if r.law != nebula.HC20_LAW:
            out |= {f"{LAW_ATTR_PREFIX}{k}": v for k, v in r.law.as_dict().items()}
        return out


#: Prefixes of the results attributes of a region the spec defined and of a non-HC20 law.
REGION_ATTR_PREFIX = "region_"
LAW_ATTR_PREFIX = "nebula_"


def region_of_attrs(attrs: Mapping[str, Any]) -> nebula.Region:
    """The region (law included) a results group records (:meth:`CombinationGrid.attrs`): a
    preset by its name unless ``region_<key>`` attributes define it, in HC20's law unless
    ``nebula_<key>`` attributes give another. Stores written before regions and laws could be
    chosen hold neither, and read as the preset they name."""
    law_values = {
        k: float(attrs[f"{LAW_ATTR_PREFIX}{k}"])
        for k in nebula.LAW_KEYS
        if f"{LAW_ATTR_PREFIX}{k}" in attrs
    }
    law = nebula.NebulaLaw(**law_values) if law_values else nebula.HC20_LAW
    name = str(attrs["region"])
    if f"{REGION_ATTR_PREFIX}{next(iter(nebula.REGION_KEYS))}" not in attrs:
        return replace(nebula.region(name), law=law)
    values = {k: float(attrs[f"{REGION_ATTR_PREFIX}{k}"]) for k in nebula.REGION_KEYS}
    return nebula.explicit_region(values, law, name)
