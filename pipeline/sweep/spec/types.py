"""The sweep spec's types: frozen, typed objects, their constants and the one error type.

A spec names everything that determines a run's result and nothing else (docs/spec.md);
``SweepSpec.canonical_toml()`` renders exactly that part deterministically (with the serializer
of :mod:`pipeline.sweep.spec.canonical`) and its sha256, ``SweepSpec.spec_hash``, is the run's
identity. Cluster settings and the free-text description are carried along but are not part of
the identity, because they never change a result.

The keys are documented in ``docs/spec.md``. Physics behind the values: the cascade (levels,
pruning, Monte-Carlo counts, binning) is docs/model.md#levels to #exact-solver and HC20 §2.2 /
Table 2; the nebula parameters are docs/model.md#nebula (HC20 §2.3.1–2.3.2), the parameter grids
docs/model.md#parameter-grids, the threshold factors docs/model.md#thresholds (HC20 §2.3.3), the
drag laws docs/model.md#drag; the optional ``[model]`` table holds the cascade model's own
parameters (:class:`pipeline.model.parameters.ModelParameters`); the ``[cluster]`` keys are
those of :mod:`pipeline.sweep.cluster_settings`.
"""

from __future__ import annotations

import hashlib
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from pipeline.model import drag, nebula, thresholds
from pipeline.model.combinations import SWEPT_PARAMETERS
from pipeline.model.constants import RHO_PARTICLE
from pipeline.model.grid import BinGrid
from pipeline.model.multipliers import ST_L_MIN
from pipeline.model.parameters import (
    CASCADE_PARAMETERS,
    DEFAULT_PARAMETERS,
    IDENTITY_WHEN_SET,
    ModelParameters,
)
from pipeline.model.radial import RadialRule
from pipeline.model.thresholds import ThresholdVariant
from pipeline.sweep.cluster_settings import SPEC_KEYS as CLUSTER_KEYS
from pipeline.sweep.spec.canonical import toml_key, toml_value

__all__ = [
    "BUILTIN_THRESHOLD_VARIANTS",
    "DRAG_LAWS",
    "METHODS",
    "REGION_NAMES",
    "SWEPT_PARAMETERS",
    "CascadeSpec",
    "ClusterSpec",
    "NebulaSpec",
    "Restriction",
    "SpecError",
    "SweepSpec",
    "default_error_groups",
]

METHODS = ("montecarlo", "exact")
"""Cascade engines: the Monte-Carlo cascade (docs/model.md#monte-carlo) or the exact one-point
solver (docs/model.md#exact-solver)."""

# The choices below are the model's registries, named here for the validator and the tests.
REGION_NAMES: tuple[str, ...] = tuple(nebula.REGIONS)
"""Nebula regions of docs/model.md#mass-budget (:data:`pipeline.model.nebula.REGIONS`)."""

DRAG_LAWS: tuple[str, ...] = tuple(drag.DRAG_LAWS)
"""Particle drag laws of docs/model.md#drag (:data:`pipeline.model.drag.DRAG_LAWS`)."""

BUILTIN_THRESHOLD_VARIANTS: Mapping[str, ThresholdVariant] = thresholds.THRESHOLD_VARIANTS
"""Built-in threshold variants (docs/model.md#parameter-grids, #thresholds;
:data:`pipeline.model.thresholds`)."""

MAX_LEVELS = 100
MAX_BINS = 20000
MAX_ST_L = 10.0
MIN_ST_L = ST_L_MIN
MAX_ABS_LOG10 = 300.0  # C and S are float64: 10^±308 is the end of the representable range
DEFAULT_BINS = 2000  # docs/model.md#monte-carlo: 2000 x 2000 bins over 20 decades
DEFAULT_LOG10_RANGE = (-10.0, 10.0)
DEFAULT_SHARDS = 1
DEFAULT_SEED = 0
DEFAULT_MAX_ERROR_GROUPS = 8
"""Default number of shard groups for the Monte-Carlo error estimate: ``min(shards, 8)``.

Cost grows with the number of groups (one pass over each group's counts per level) while the
jackknife's own precision grows slowly (its relative error is about ``1/sqrt(2 (G - 1))``:
27% at G = 8, 19% at G = 16); eight keeps the estimate within the sweep's 25% time budget.
"""
DEFAULT_RHO_M = float(RHO_PARTICLE)  # g/cm^3, docs/model.md#drag
DEFAULT_DRAG_LAW = drag.DEFAULT_DRAG_LAW

NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*\Z")
NAME_MAX_LENGTH = 128  # names become file and store names


class SpecError(ValueError):
    """A sweep spec is invalid: ``str(err) == f"{path}: {key}: {reason}"`` on one line.

    ``path`` is the file (or ``"<string>"``), ``key`` the dotted key such as
    ``"cascade.prune_level"`` or ``"nebula.restrict[0].when.A_ratio"`` (``"<toml>"`` for syntax
    errors, ``"<file>"`` when the file cannot be read), ``reason`` a human-readable sentence.
    """

    def __init__(self, path: str, key: str, reason: str) -> None:
        # args carry the three fields so the exception pickles (e.g. across Dask workers)
        super().__init__(path, key, reason)
        self.path = str(path)
        self.key = str(key)
        self.reason = " ".join(str(reason).split())  # one line, whatever the parser said

    def __str__(self) -> str:
        return f"{self.path}: {self.key}: {self.reason}"


# --------------------------------------------------------------------------------------------
# Spec objects
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class CascadeSpec:
    """The ``[cascade]`` table: which cascade is computed and how it is binned (docs/model.md#levels
    to #exact-solver).

    ``St_L`` are the large-eddy Stokes numbers [-] in the given order; ``levels`` is N_max.
    ``prune_level`` (N_p), ``cascades`` and ``shards`` (both per St_L) and ``seed`` apply to the
    Monte-Carlo method only (HC20 §2.2, Table 2) and are ``None`` for ``method == "exact"``;
    so is ``error_groups``, the number ``G`` of shard groups of the jackknife error estimate
    (``1``: no estimate; default :func:`default_error_groups`).
    ``bins`` per axis over ``log10_range`` [decades] of both log10 C and log10 S
    (docs/model.md#monte-carlo).
    """

    method: str
    St_L: tuple[float, ...]
    levels: int
    bins: int
    log10_range: tuple[float, float]
    prune_level: int | None = None
    cascades: int | None = None
    shards: int | None = None
    seed: int | None = None
    error_groups: int | None = None

    @property
    def grid(self) -> BinGrid:
        """The binning grid shared by the log10 C and log10 S axes (docs/model.md#monte-carlo)."""
        return BinGrid(self.bins, self.log10_range[0], self.log10_range[1])


@dataclass(frozen=True, slots=True)
class Restriction:
    """A combination whose ``when_key`` takes one of ``when_values`` is evaluated only if its
    ``only_key`` takes one of ``only_values`` (docs/model.md#parameter-grids: A/A_o = 30 only with
    F_rho = 0.3).

    Keys are names from ``SWEPT_PARAMETERS``; values are stored sorted (their order carries no
    meaning), as floats.
    """

    when_key: str
    when_values: tuple[float, ...]
    only_key: str
    only_values: tuple[float, ...]

    def allows(self, combination: Mapping[str, float]) -> bool:
        """Whether a combination (a mapping with at least the two keys) passes this rule."""
        return (
            combination[self.when_key] not in self.when_values
            or combination[self.only_key] in self.only_values
        )


@dataclass(frozen=True, slots=True)
class NebulaSpec:
    """The ``[nebula]`` table: the swept nebula parameters (docs/model.md#nebula, HC20 §2.3).

    ``alpha`` (turbulence), ``F_rho`` (gas density factor), ``A_ratio`` (A/A_o) and ``F_beta``
    (headwind factor) are the swept axes [-]; ``threshold_variants`` holds the selected threshold
    variants, in the order selected, as ``(name, f_1, f_2)`` (docs/model.md#thresholds). ``rho_m``
    is the particle material density [g/cm^3] and ``drag_law`` one of ``DRAG_LAWS``
    (docs/model.md#drag). ``restrict`` are rules that all must pass for a combination to be
    evaluated.

    ``region`` names a preset of :data:`REGION_NAMES`, or is ``"custom"`` for a region the spec
    defines itself: then ``region_values`` holds its definition, the values of
    :data:`pipeline.model.nebula.REGION_KEYS` in that order (``None`` for a preset). ``law`` is
    the nebula law (docs/model.md#nebula), HC20's unless the spec sets its keys.
    :attr:`region_model` is the region the evaluation uses, law included. ``radial`` (the
    ``[nebula.radial]`` table) adds a list of distances evaluated with the rule of
    docs/model.md#radial-rule, beside the region.
    """

    region: str
    alpha: tuple[float, ...]
    F_rho: tuple[float, ...]
    A_ratio: tuple[float, ...]
    F_beta: tuple[float, ...]
    threshold_variants: tuple[ThresholdVariant, ...]
    rho_m: float = DEFAULT_RHO_M
    drag_law: str = DEFAULT_DRAG_LAW
    restrict: tuple[Restriction, ...] = ()
    region_values: tuple[float, ...] | None = None
    law: nebula.NebulaLaw = nebula.HC20_LAW
    # the ``[nebula.radial]`` table (docs/spec.md#radial): None for a one-region sweep
    radial: RadialRule | None = None

    @property
    def region_model(self) -> nebula.Region:
        """The region evaluated (a preset or the spec's own definition) in the spec's law."""
        if self.region_values is None:
            return replace(nebula.region(self.region), law=self.law)
        values = dict(zip(nebula.REGION_KEYS, self.region_values, strict=True))
        return nebula.explicit_region(values, self.law, self.region)

    @property
    def thresholds(self) -> tuple[str, ...]:
        """Names of the selected threshold variants, in order."""
        return tuple(name for name, _, _ in self.threshold_variants)

    @property
    def combination_count(self) -> int:
        """Nebula combinations per St_L, threshold variants included (before the budget)."""
        return math.prod(len(getattr(self, k)) for k in SWEPT_PARAMETERS) * len(
            self.threshold_variants
        )

    def allows(self, combination: Mapping[str, float]) -> bool:
        """Whether a combination ``{"alpha": .., "F_rho": .., ...}`` passes every restrict rule."""
        return all(rule.allows(combination) for rule in self.restrict)

    def allowed_mask(self) -> np.ndarray:
        """Boolean array over ``(alpha, F_rho, A_ratio, F_beta)``: True where evaluated.

        Thresholds never appear in a rule, so the mask is the same for every threshold variant.
        """
        axes = [np.asarray(getattr(self, k), dtype=np.float64) for k in SWEPT_PARAMETERS]
        mask = np.ones(tuple(a.size for a in axes), dtype=bool)
        for rule in self.restrict:
            mask &= ~_axis_isin(axes, rule.when_key, rule.when_values) | _axis_isin(
                axes, rule.only_key, rule.only_values
            )
        return mask


@dataclass(frozen=True, slots=True)
class ClusterSpec:
    """The optional ``[cluster]`` table. Not part of the identity: it never changes a result.

    Its keys are the settings of :data:`pipeline.sweep.cluster_settings.SETTINGS` that a spec may
    set; each reads as an attribute (``spec.cluster.workers``), ``None`` meaning "not given here"
    so that CLI flags, Dask's configuration and the defaults (an embedded LocalCluster of 2
    workers x 1 thread, docs/spec.md#cluster) can fill it in. ``given`` holds the keys the table
    set, validated, in the schema's order.
    """

    given: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        unknown = [k for k, _ in self.given if k not in CLUSTER_KEYS]
        if unknown:
            raise ValueError(f"not [cluster] keys: {unknown}")

    def __getattr__(self, name: str) -> Any:
        # Only for the schema's keys (and never for `given` itself, which a half-built object
        # being unpickled may not have yet).
        if name not in CLUSTER_KEYS:
            raise AttributeError(name)
        return dict(self.given).get(name)


@dataclass(frozen=True, slots=True)
class SweepSpec:
    """A validated sweep. Equality compares the identity only (name, cascade, nebula, model):
    ``description``, ``cluster`` and ``source`` (the file it was read from, or ``None``) are
    excluded, exactly as they are excluded from :meth:`canonical_toml` and :attr:`spec_hash`.
    ``model`` holds the ``[model]`` table's parameters, docs/model.md's defaults where not given.
    """

    name: str
    description: str | None = field(compare=False)
    cascade: CascadeSpec
    nebula: NebulaSpec
    cluster: ClusterSpec = field(default_factory=ClusterSpec, compare=False)
    source: str | None = field(default=None, compare=False)
    model: ModelParameters = DEFAULT_PARAMETERS

    def canonical_toml(self) -> str:
        """Deterministic TOML of everything that determines the result, defaults filled in.

        Fixed key order, floats via ``repr`` (round trip exactly), restrict rules sorted; no
        description and no cluster table. ``parse_spec(s.canonical_toml()) == s``.

        The ``[model]`` table is written, with every parameter, only when some parameter differs
        from its default: a spec without ``[model]`` (or one restating the defaults, like
        ``rho_m = 3.0`` restates a default) keeps the identity it had before the table existed.
        The keys of :data:`pipeline.model.parameters.IDENTITY_WHEN_SET` (``T_pa``,
        ``layer_beta``), added later, are written only when they differ from their default, so
        a table written before them keeps its identity too.
        The nebula law's keys follow the same rule (all six, after ``drag_law``, only when the
        law is not HC20's); a region the spec defines itself is written as an inline table
        ``region = { a_au = .., .. }`` (one equal to a preset was already replaced by the
        preset's name when the spec was read, docs/spec.md#region).
        """
        n = self.nebula
        lines = [f"name = {toml_value(self.name)}", "", "[cascade]"]
        # particles given by radius: the cubes' St_L follow from [nebula.radial], so the
        # canonical text names the radii, not the St_L derived from them (cube_identity does)
        derived = n.radial is not None and n.radial.r_p_cm is not None
        lines += [
            f"{toml_key(k)} = {toml_value(v)}"
            for k, v in self._cascade_items()
            if not (derived and k == "St_L")
        ]
        restrict = [
            {"when": {r.when_key: r.when_values}, "only": {r.only_key: r.only_values}}
            for r in n.restrict
        ]
        region: str | dict[str, float] = n.region
        if n.region_values is not None:
            region = dict(zip(nebula.REGION_KEYS, n.region_values, strict=True))
        law = list(n.law.as_dict().items()) if n.law != nebula.HC20_LAW else []
        nebula_items: list[tuple[str, Any]] = [
            ("region", region),
            *((k, getattr(n, k)) for k in SWEPT_PARAMETERS),
            ("thresholds", n.thresholds),
            ("rho_m", n.rho_m),
            ("drag_law", n.drag_law),
            *law,
            ("restrict", restrict),
        ]
        lines += ["", "[nebula]"]
        lines += [f"{toml_key(k)} = {toml_value(v)}" for k, v in nebula_items]
        # The resolved factors of every selected variant, built-in ones included, so that the
        # identity records the numbers used and not just their names.
        lines += ["", "[nebula.threshold_variants]"]
        lines += [
            f"{toml_key(name)} = {toml_value((f1, f2))}" for name, f1, f2 in n.threshold_variants
        ]
        if n.radial is not None:
            lines += ["", "[nebula.radial]"]
            lines += [f"{toml_key(k)} = {toml_value(v)}" for k, v in _radial_items(n.radial)]
        if self.model != DEFAULT_PARAMETERS:
            lines += ["", "[model]"]
            lines += [
                f"{toml_key(k)} = {toml_value(v)}"
                for k, v in self.model.as_dict().items()
                # the later keys only when set, so older non-default tables keep their hash
                if k not in IDENTITY_WHEN_SET or v != getattr(DEFAULT_PARAMETERS, k)
            ]
        return "\n".join(lines) + "\n"

    def _cascade_items(self, with_error_groups: bool = True) -> list[tuple[str, Any]]:
        """The canonical ``[cascade]`` table as ``(key, value)`` pairs, in their fixed order."""
        c = self.cascade
        items: list[tuple[str, Any]] = [
            ("method", c.method),
            ("St_L", c.St_L),
            ("levels", c.levels),
        ]
        if c.method == "montecarlo":
            items += [
                ("prune_level", c.prune_level),
                ("cascades", c.cascades),
                ("shards", c.shards),
                ("seed", c.seed),
            ]
            # Only a non-default G is written, so specs without the key keep their identity.
            if with_error_groups and c.error_groups != default_error_groups(c.shards):
                items.append(("error_groups", c.error_groups))
        return [*items, ("bins", c.bins), ("log10_range", c.log10_range)]

    @property
    def spec_hash(self) -> str:
        """sha256 hex digest of :meth:`canonical_toml` (UTF-8): the run's identity."""
        return hashlib.sha256(self.canonical_toml().encode("utf-8")).hexdigest()

    @property
    def cube_identity(self) -> str:
        """sha256 hex digest of what determines the cube alone: the canonical ``[cascade]``
        table (without ``error_groups``, which only the evaluation uses) and the model
        parameters the engines use (``CASCADE_PARAMETERS``). Two specs with the same cube
        identity have bit-identical cubes under the same engine version, whatever their name,
        nebula grid or evaluation parameters (We*, phi_limit, rho_s, phi1_factor)."""
        cascade = [f"{toml_key(k)} = {toml_value(v)}" for k, v in self._cascade_items(False)]
        model = [f"{k} = {getattr(self.model, k)!r}" for k in CASCADE_PARAMETERS]
        return hashlib.sha256("\n".join(cascade + model).encode("utf-8")).hexdigest()


def _radial_items(rule: RadialRule) -> list[tuple[str, Any]]:
    """The canonical ``[nebula.radial]`` table: the distances, then each optional key only
    when given (``St_L_per_decade`` only with ``r_p_cm``, which it applies to)."""
    items: list[tuple[str, Any]] = [("a_au", rule.a_au)]
    for k in (
        "solids_mass_min_earth_per_au2",
        "solids_mass_max_earth_per_au2",
        "M_goal_earth_per_au2",
    ):
        if getattr(rule, k) is not None:
            items.append((k, getattr(rule, k)))
    if rule.r_p_cm is not None:
        items += [("r_p_cm", rule.r_p_cm), ("St_L_per_decade", rule.St_L_per_decade)]
    return items


def builtin_factors(name: str) -> tuple[float, float] | None:
    """``(f_1, f_2)`` of the built-in variant ``name``, ``None`` if it is not built in."""
    v = BUILTIN_THRESHOLD_VARIANTS.get(name)
    return None if v is None else (v.f_1, v.f_2)


def default_error_groups(shards: int | None) -> int:
    """``G`` when a Monte-Carlo spec does not set ``cascade.error_groups``: ``min(shards, 8)``."""
    return min(int(shards or 1), DEFAULT_MAX_ERROR_GROUPS)


def _axis_isin(axes: list[np.ndarray], key: str, values: tuple[float, ...]) -> np.ndarray:
    """``isin`` on one swept axis, shaped to broadcast over the 4-D combination grid."""
    i = SWEPT_PARAMETERS.index(key)
    shape = [1] * len(axes)
    shape[i] = axes[i].size
    return np.isin(axes[i], np.asarray(values, dtype=np.float64)).reshape(shape)
