"""The sweep specification: a TOML file parsed into frozen, validated, typed objects.

A spec names everything that determines a run's result and nothing else (docs/spec.md);
``SweepSpec.canonical_toml()`` renders exactly that part deterministically and its sha256,
``SweepSpec.spec_hash``, is the run's identity. Cluster settings and the free-text description are
carried along but are not part of the identity, because they never change a result.

The keys are documented in ``docs/spec.md``. Physics behind the values: the cascade (levels,
pruning, Monte-Carlo counts, binning) is docs/model.md#levels to #exact-solver and HC20 §2.2 /
Table 2; the nebula parameters are docs/model.md#nebula (HC20 §2.3.1–2.3.2), the parameter grids
docs/model.md#parameter-grids, the threshold factors docs/model.md#thresholds (HC20 §2.3.3), the
drag laws docs/model.md#drag; the optional ``[model]`` table holds the cascade model's own
parameters (:class:`pipeline.model.parameters.ModelParameters`).

Every problem with a spec is reported as one :class:`SpecError` naming the file, the dotted key and
the reason; no ``KeyError``/``TypeError``/``tomllib`` exception escapes :func:`parse_spec` or
:func:`load_spec`.
"""

from __future__ import annotations

import difflib
import hashlib
import math
import os
import re
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, NoReturn

import numpy as np

from pipeline.model import drag, nebula, thresholds
from pipeline.model.combinations import SWEPT_PARAMETERS
from pipeline.model.constants import RHO_PARTICLE
from pipeline.model.grid import BinGrid
from pipeline.model.montecarlo.limits import MAX_LEVELS as MC_MAX_LEVELS
from pipeline.model.montecarlo.limits import MAX_LIVE_LEVEL as MC_MAX_LIVE_LEVEL
from pipeline.model.multipliers import ST_L_MIN
from pipeline.model.parameters import (
    CASCADE_PARAMETERS,
    CHOICE_PARAMETERS,
    DEFAULT_PARAMETERS,
    PARAMETER_NAMES,
    ModelParameterError,
    ModelParameters,
)
from pipeline.model.thresholds import ThresholdVariant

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
    "load_spec",
    "parse_spec",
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
_BARE_KEY_RE = re.compile(r"[A-Za-z0-9_-]+\Z")
# Above this many (alpha, F_rho, A_ratio, F_beta) combinations the "some combination survives the
# restrict rules" check is skipped rather than allocating a huge mask while validating.
_MASK_CHECK_LIMIT = 10_000_000

_TOP_KEYS = ("name", "description", "cascade", "nebula", "model", "cluster")
_CASCADE_KEYS = (
    "method",
    "St_L",
    "levels",
    "prune_level",
    "cascades",
    "shards",
    "seed",
    "error_groups",
    "bins",
    "log10_range",
)
_MONTECARLO_ONLY = ("prune_level", "cascades", "shards", "seed", "error_groups")
_NEBULA_KEYS = (
    "region",
    *SWEPT_PARAMETERS,
    "thresholds",
    "rho_m",
    "drag_law",
    "threshold_variants",
    "restrict",
)
_RESTRICT_KEYS = ("when", "only")
# Where and how to run, read by pipeline.sweep.cluster (which checks their formats).
_CLUSTER_BACKENDS = ("local", "scheduler", "slurm")
_CLUSTER_INT_KEYS = ("workers", "threads_per_worker", "jobs", "cores")
_CLUSTER_STR_KEYS = (
    "scheduler",
    "memory_limit",
    "queue",
    "account",
    "walltime",
    "memory",
    "interface",
    "log_directory",
    "shared_temp_directory",
    "tls_ca_file",
    "tls_cert",
    "tls_key",
)
_CLUSTER_KEYS = ("backend", *_CLUSTER_INT_KEYS, "adapt", *_CLUSTER_STR_KEYS)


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

    ``None`` means "not given here" so CLI flags and the runner's defaults (an embedded
    LocalCluster of 2 workers x 1 thread, docs/spec.md#cluster) can fill it in.
    """

    workers: int | None = None
    threads_per_worker: int | None = None
    scheduler: str | None = None
    memory_limit: str | None = None
    # Backends and SLURM/TLS settings: see pipeline.sweep.cluster and sweeps/README.md.
    backend: str | None = None
    jobs: int | None = None
    adapt: tuple[int, int] | None = None
    queue: str | None = None
    account: str | None = None
    walltime: str | None = None
    cores: int | None = None
    memory: str | None = None
    interface: str | None = None
    log_directory: str | None = None
    shared_temp_directory: str | None = None
    tls_ca_file: str | None = None
    tls_cert: str | None = None
    tls_key: str | None = None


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
        """
        n = self.nebula
        lines = [f"name = {_toml_value(self.name)}", "", "[cascade]"]
        lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in self._cascade_items()]
        restrict = [
            {"when": {r.when_key: r.when_values}, "only": {r.only_key: r.only_values}}
            for r in n.restrict
        ]
        nebula_items: list[tuple[str, Any]] = [
            ("region", n.region),
            *((k, getattr(n, k)) for k in SWEPT_PARAMETERS),
            ("thresholds", n.thresholds),
            ("rho_m", n.rho_m),
            ("drag_law", n.drag_law),
            ("restrict", restrict),
        ]
        lines += ["", "[nebula]"]
        lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in nebula_items]
        # The resolved factors of every selected variant, built-in ones included, so that the
        # identity records the numbers used and not just their names.
        lines += ["", "[nebula.threshold_variants]"]
        lines += [
            f"{_toml_key(name)} = {_toml_value((f1, f2))}" for name, f1, f2 in n.threshold_variants
        ]
        if self.model != DEFAULT_PARAMETERS:
            lines += ["", "[model]"]
            lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in self.model.as_dict().items()]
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
        cascade = [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in self._cascade_items(False)]
        model = [f"{k} = {getattr(self.model, k)!r}" for k in CASCADE_PARAMETERS]
        return hashlib.sha256("\n".join(cascade + model).encode("utf-8")).hexdigest()



def _builtin_factors(name: str) -> tuple[float, float] | None:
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


# --------------------------------------------------------------------------------------------
# Loading and validation
# --------------------------------------------------------------------------------------------


def load_spec(path: str | os.PathLike[str]) -> SweepSpec:
    """Read and validate a sweep spec file; errors are :class:`SpecError` naming ``path``."""
    p = os.fspath(path)
    try:
        with open(p, "rb") as fh:
            raw = fh.read()
    except OSError as exc:
        raise SpecError(p, "<file>", f"cannot read file: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SpecError(p, "<toml>", f"file is not valid UTF-8: {exc}") from None
    return parse_spec(text, path=p)


def parse_spec(text: str, path: str = "<string>") -> SweepSpec:
    """Parse and validate the TOML text of a sweep spec.

    ``path`` only labels error messages and becomes ``SweepSpec.source`` (``None`` for the
    default ``"<string>"``).
    """
    path = str(path)
    try:
        doc = tomllib.loads(text)
    except (ValueError, RecursionError) as exc:  # TOMLDecodeError is a ValueError
        raise SpecError(path, "<toml>", str(exc) or type(exc).__name__) from None
    return _Validator(path).spec(doc, source=None if path == "<string>" else path)


def _type_name(value: object) -> str:
    """Type name for messages: Python's (``str``, ``int``...) but ``table``/``list`` for TOML."""
    if isinstance(value, dict):
        return "table"
    if isinstance(value, list | tuple):
        return "list"
    return type(value).__name__


def _describe(value: object) -> str:
    """Type and (short) value for messages, e.g. ``float 30.0``, ``bool true``, ``table``."""
    if isinstance(value, bool):
        return f"bool {'true' if value else 'false'}"
    if isinstance(value, int | float):
        return f"{type(value).__name__} {value!r}"
    if isinstance(value, str):
        shown = value if len(value) <= 40 else value[:37] + "..."
        return f"str {shown!r}"
    return _type_name(value)


def _fmt_list(values: tuple | list) -> str:
    return "[" + ", ".join(repr(v) for v in values) + "]"


def _key_segment(name: str) -> str:
    return name if _BARE_KEY_RE.match(name) else _toml_string(name)


def _join(parent: str, name: str) -> str:
    seg = _key_segment(name)
    return f"{parent}.{seg}" if parent else seg


class _Validator:
    """Walks the parsed TOML document; every check raises a SpecError bound to ``path``."""

    def __init__(self, path: str) -> None:
        self.path = path

    def fail(self, key: str, reason: str) -> NoReturn:
        raise SpecError(self.path, key, reason)

    # -- generic checks ----------------------------------------------------------------------

    def table(self, value: object, key: str, allowed: tuple[str, ...]) -> dict:
        if not isinstance(value, dict):
            self.fail(key, f"must be a table, got {_describe(value)}")
        for name in value:
            if name not in allowed:
                reason = f"unknown key {name!r} (allowed: {', '.join(allowed)})"
                close = difflib.get_close_matches(name, allowed, n=1)
                if close:
                    reason += f"; did you mean {close[0]!r}?"
                self.fail(_join(key, name), reason)
        return value

    def required(self, table: dict, parent: str, name: str, why: str = "") -> Any:
        if name not in table:
            self.fail(_join(parent, name), "required key missing" + why)
        return table[name]

    def number(self, value: object, key: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(key, f"must be a number, got {_describe(value)}")
        try:
            x = float(value)
        except OverflowError:
            self.fail(key, f"must be finite, got an integer of {len(str(value))} digits")
        if not math.isfinite(x):
            self.fail(key, f"must be finite, got {x!r}")
        return x + 0.0  # -0.0 -> 0.0 so equal values render (and hash) identically

    def integer(self, value: object, key: str, lo: int, hi: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(key, f"must be an integer, got {_describe(value)}")
        if hi is None and value < lo:
            self.fail(key, f"must be >= {lo}, got {value}")
        if hi is not None and not lo <= value <= hi:
            self.fail(key, f"must be between {lo} and {hi}, got {value}")
        return int(value)

    def string(self, value: object, key: str) -> str:
        if not isinstance(value, str):
            self.fail(key, f"must be a string, got {_describe(value)}")
        return value

    def choice(self, value: object, key: str, options: tuple[str, ...]) -> str:
        s = self.string(value, key)
        if s not in options:
            self.fail(key, f"must be one of {', '.join(map(repr, options))}, got {s!r}")
        return s

    def name(self, value: object, key: str) -> str:
        s = self.string(value, key)
        if not NAME_RE.match(s):
            self.fail(key, f"must match [A-Za-z0-9][A-Za-z0-9_.-]*, got {s!r}")
        if len(s) > NAME_MAX_LENGTH:
            self.fail(key, f"must be at most {NAME_MAX_LENGTH} characters, got {len(s)}")
        return s

    def nonempty_list(self, value: object, key: str, what: str) -> list:
        if not isinstance(value, list):
            self.fail(key, f"must be a list of {what}, got {_describe(value)}")
        if not value:
            self.fail(key, f"must be a non-empty list of {what}, got an empty list")
        return value

    def number_list(
        self,
        value: object,
        key: str,
        check: Callable[[float, str], None] | None = None,
    ) -> tuple[float, ...]:
        """A non-empty list of finite numbers without duplicates (duplicates would make two
        identical coordinates along a results dimension)."""
        out: list[float] = []
        first_index: dict[float, int] = {}  # linear time: 1e5 values validate in well under 1 s
        for i, item in enumerate(self.nonempty_list(value, key, "numbers")):
            k = f"{key}[{i}]"
            x = self.number(item, k)
            if check is not None:
                check(x, k)
            if x in first_index:
                self.fail(k, f"duplicate value {x!r} (already at {key}[{first_index[x]}])")
            first_index[x] = i
            out.append(x)
        return tuple(out)

    def positive(self, x: float, key: str) -> None:
        if not x > 0:
            self.fail(key, f"must be > 0, got {x!r}")

    # -- sections ----------------------------------------------------------------------------

    def spec(self, doc: dict, source: str | None) -> SweepSpec:
        self.table(doc, "", _TOP_KEYS)
        name = self.name(self.required(doc, "", "name"), "name")
        description = None
        if "description" in doc:
            description = self.string(doc["description"], "description")
        cascade = self.cascade(self.required(doc, "", "cascade"))
        nebula = self.nebula(self.required(doc, "", "nebula"))
        model = self.model(doc.get("model", {}))
        cluster = self.cluster(doc.get("cluster", {}))
        return SweepSpec(name, description, cascade, nebula, cluster, source, model)

    def cascade(self, value: object) -> CascadeSpec:
        t = self.table(value, "cascade", _CASCADE_KEYS)
        method = self.choice(self.required(t, "cascade", "method"), "cascade.method", METHODS)

        def st_range(x: float, k: str) -> None:
            if not MIN_ST_L <= x <= MAX_ST_L:
                self.fail(
                    k,
                    f"must be in [{MIN_ST_L:g}, {MAX_ST_L:g}] (the multiplier fit's domain, "
                    f"docs/model.md#multipliers), got {x!r}",
                )

        St_L = self.number_list(self.required(t, "cascade", "St_L"), "cascade.St_L", st_range)
        levels = self.integer(
            self.required(t, "cascade", "levels"), "cascade.levels", 1, MAX_LEVELS
        )
        prune_level = cascades = shards = seed = error_groups = None
        if method == "montecarlo":
            prune_level = self.cascade_at_most(t, "prune_level", levels, levels, "levels")
            # Limits of the Monte-Carlo kernel, checked here so a sweep fails before it starts.
            if levels > MC_MAX_LEVELS:
                self.fail(
                    "cascade.levels",
                    f'must be <= {MC_MAX_LEVELS} for method = "montecarlo", got {levels}',
                )
            if min(prune_level, levels) > MC_MAX_LIVE_LEVEL:
                self.fail(
                    "cascade.prune_level",
                    f"must be <= {MC_MAX_LIVE_LEVEL} (at most 2^{MC_MAX_LIVE_LEVEL} live values "
                    f"per cascade), got {prune_level}",
                )
            why = ' (for method = "montecarlo")'
            cascades = self.integer(
                self.required(t, "cascade", "cascades", why), "cascade.cascades", 1
            )
            shards = self.cascade_at_most(t, "shards", DEFAULT_SHARDS, cascades, "cascades")
            seed = self.integer(t.get("seed", DEFAULT_SEED), "cascade.seed", 0)
            error_groups = default_error_groups(shards)
            if "error_groups" in t:
                error_groups = self.integer(t["error_groups"], "cascade.error_groups", 1)
                if error_groups > shards:
                    self.fail(
                        "cascade.error_groups",
                        f"must be <= cascade.shards ({shards}): a group holds whole shards, "
                        f"got {error_groups}",
                    )
        else:
            for k in _MONTECARLO_ONLY:
                if k in t:
                    self.fail(
                        f"cascade.{k}",
                        f'applies only to method = "montecarlo" (cascade.method is {method!r})',
                    )
        bins = self.integer(t.get("bins", DEFAULT_BINS), "cascade.bins", 2, MAX_BINS)
        log10_range = self.log10_range(t.get("log10_range", list(DEFAULT_LOG10_RANGE)))
        return CascadeSpec(
            method=method,
            St_L=St_L,
            levels=levels,
            bins=bins,
            log10_range=log10_range,
            prune_level=prune_level,
            cascades=cascades,
            shards=shards,
            seed=seed,
            error_groups=error_groups,
        )

    def cascade_at_most(self, t: dict, name: str, default: int, bound: int, bound_name: str) -> int:
        """Optional integer ``cascade.<name>`` >= 1 and at most ``cascade.<bound_name>``."""
        if name not in t:
            return default
        key = f"cascade.{name}"
        value = self.integer(t[name], key, 1)
        if value > bound:
            self.fail(key, f"must be <= cascade.{bound_name} ({bound}), got {value}")
        return value

    def log10_range(self, value: object) -> tuple[float, float]:
        key = "cascade.log10_range"
        if not isinstance(value, list):
            self.fail(key, f"must be a list of two numbers [min, max], got {_describe(value)}")
        if len(value) != 2:
            self.fail(key, f"must be a list of two numbers [min, max], got {len(value)} items")
        lo = self.number(value[0], f"{key}[0]")
        hi = self.number(value[1], f"{key}[1]")
        if not hi > lo:
            self.fail(key, f"must be increasing, got [{lo!r}, {hi!r}]")
        if not (lo >= -MAX_ABS_LOG10 and hi <= MAX_ABS_LOG10):
            self.fail(
                key,
                f"must lie within [-{MAX_ABS_LOG10:g}, {MAX_ABS_LOG10:g}] decades (C and S are "
                f"float64), got [{lo!r}, {hi!r}]",
            )
        # Bins are left-closed (docs/model.md#monte-carlo), so log10 = 0 is on the grid iff lo <= 0
        # < hi.
        if not lo <= 0.0 < hi:
            self.fail(
                key,
                f"must contain 0 (C = S = 1 at level 0): need min <= 0 < max, got [{lo!r}, {hi!r}]",
            )
        return (lo, hi)

    def nebula(self, value: object) -> NebulaSpec:
        t = self.table(value, "nebula", _NEBULA_KEYS)
        region = self.choice(self.required(t, "nebula", "region"), "nebula.region", REGION_NAMES)

        def alpha_range(x: float, k: str) -> None:
            if not 0 < x < 1:
                self.fail(k, f"must be in (0, 1), got {x!r}")

        axes = {
            "alpha": self.number_list(
                self.required(t, "nebula", "alpha"), "nebula.alpha", alpha_range
            ),
        }
        for k in SWEPT_PARAMETERS[1:]:
            axes[k] = self.number_list(self.required(t, "nebula", k), f"nebula.{k}", self.positive)
        variants = self.threshold_variants(t.get("threshold_variants", {}))
        selected = self.thresholds(self.required(t, "nebula", "thresholds"), variants)
        rho_m = self.number(t.get("rho_m", DEFAULT_RHO_M), "nebula.rho_m")
        self.positive(rho_m, "nebula.rho_m")
        drag_law = self.choice(t.get("drag_law", DEFAULT_DRAG_LAW), "nebula.drag_law", DRAG_LAWS)
        restrict = self.restrict(t.get("restrict", []), axes)
        nebula = NebulaSpec(
            region=region,
            alpha=axes["alpha"],
            F_rho=axes["F_rho"],
            A_ratio=axes["A_ratio"],
            F_beta=axes["F_beta"],
            threshold_variants=selected,
            rho_m=rho_m,
            drag_law=drag_law,
            restrict=restrict,
        )
        n_comb = math.prod(len(v) for v in axes.values())
        if restrict and n_comb <= _MASK_CHECK_LIMIT and not nebula.allowed_mask().any():
            self.fail(
                "nebula.restrict",
                "the rules exclude every combination of "
                + ", ".join(f"nebula.{k}" for k in SWEPT_PARAMETERS),
            )
        return nebula

    def threshold_variants(self, value: object) -> dict[str, tuple[float, float]]:
        key = "nebula.threshold_variants"
        if not isinstance(value, dict):
            self.fail(key, f"must be a table of name = [f_1, f_2], got {_describe(value)}")
        out = {name: (v.f_1, v.f_2) for name, v in BUILTIN_THRESHOLD_VARIANTS.items()}
        for name, factors in value.items():
            k = _join(key, name)
            if not NAME_RE.match(name) or len(name) > NAME_MAX_LENGTH:
                self.fail(k, f"variant name must match [A-Za-z0-9][A-Za-z0-9_.-]*, got {name!r}")
            if not isinstance(factors, list) or len(factors) != 2:
                got = f"{len(factors)} items" if isinstance(factors, list) else _describe(factors)
                self.fail(k, f"must be a list of two numbers [f_1, f_2], got {got}")
            f1 = self.number(factors[0], f"{k}[0]")
            self.positive(f1, f"{k}[0]")
            f2 = self.number(factors[1], f"{k}[1]")
            self.positive(f2, f"{k}[1]")
            builtin = _builtin_factors(name)
            # Restating a built-in with its own factors is allowed (the canonical form does it);
            # changing it is not, or "nominal" would mean different things in different runs.
            if builtin is not None and builtin != (f1, f2):
                self.fail(
                    k,
                    f"built-in variant {name!r} is fixed at [{builtin[0]!r}, {builtin[1]!r}]; "
                    "choose another name",
                )
            out[name] = (f1, f2)
        return out

    def thresholds(
        self, value: object, variants: dict[str, tuple[float, float]]
    ) -> tuple[ThresholdVariant, ...]:
        key = "nebula.thresholds"
        out: list[ThresholdVariant] = []
        for i, item in enumerate(self.nonempty_list(value, key, "variant names")):
            k = f"{key}[{i}]"
            name = self.string(item, k)
            if name not in variants:
                self.fail(
                    k,
                    f"unknown threshold variant {name!r} (defined: {', '.join(variants)}; "
                    "define others in nebula.threshold_variants)",
                )
            if name in [v[0] for v in out]:
                self.fail(k, f"duplicate variant {name!r}")
            out.append(ThresholdVariant(name, *variants[name]))
        return tuple(out)

    def restrict(
        self, value: object, axes: dict[str, tuple[float, ...]]
    ) -> tuple[Restriction, ...]:
        key = "nebula.restrict"
        if not isinstance(value, list):
            self.fail(
                key,
                f"must be a list of tables (write [[nebula.restrict]]), got {_describe(value)}",
            )
        rules: list[Restriction] = []
        for i, item in enumerate(value):
            k = f"{key}[{i}]"
            t = self.table(item, k, _RESTRICT_KEYS)
            when_key, when_values = self.restrict_side(
                self.required(t, k, "when"), f"{k}.when", axes
            )
            only_key, only_values = self.restrict_side(
                self.required(t, k, "only"), f"{k}.only", axes
            )
            if only_key == when_key:
                self.fail(
                    f"{k}.only.{only_key}",
                    f"must name a different parameter than {k}.when ({when_key})",
                )
            rule = Restriction(when_key, when_values, only_key, only_values)
            if rule in rules:
                self.fail(k, f"same rule as {key}[{rules.index(rule)}]")
            rules.append(rule)
        # The rules are a conjunction, so their order carries no meaning: sort for the identity.
        rules.sort(
            key=lambda r: (
                SWEPT_PARAMETERS.index(r.when_key),
                r.when_values,
                SWEPT_PARAMETERS.index(r.only_key),
                r.only_values,
            )
        )
        return tuple(rules)

    def restrict_side(
        self, value: object, key: str, axes: dict[str, tuple[float, ...]]
    ) -> tuple[str, tuple[float, ...]]:
        t = self.table(value, key, SWEPT_PARAMETERS)
        if len(t) != 1:
            got = "none" if not t else f"{len(t)} ({', '.join(t)})"
            self.fail(
                key,
                f"must name exactly one parameter of {', '.join(SWEPT_PARAMETERS)}, got {got}",
            )
        ((param, raw),) = t.items()
        k = _join(key, param)
        swept = axes[param]
        swept_set = set(swept)

        def in_swept(x: float, kk: str) -> None:
            if x not in swept_set:
                self.fail(kk, f"value {x!r} is not in nebula.{param} {_fmt_list(swept)}")

        values = self.number_list(raw, k, in_swept)
        return param, tuple(sorted(values))

    def model(self, value: object) -> ModelParameters:
        """The ``[model]`` table: every key optional, docs/model.md's value where absent."""
        t = self.table(value, "model", PARAMETER_NAMES)
        values: dict[str, Any] = {
            k: (
                self.choice(v, f"model.{k}", CHOICE_PARAMETERS[k])
                if k in CHOICE_PARAMETERS
                else self.number(v, f"model.{k}")
            )
            for k, v in t.items()
        }
        try:
            return ModelParameters(**values)
        except ModelParameterError as err:
            self.fail(f"model.{err.key}", err.reason)

    def cluster(self, value: object) -> ClusterSpec:
        t = self.table(value, "cluster", _CLUSTER_KEYS)
        out: dict[str, Any] = {}
        for k in _CLUSTER_INT_KEYS:
            if k in t:
                out[k] = self.integer(t[k], f"cluster.{k}", 1)
        if "backend" in t:
            out["backend"] = self.choice(t["backend"], "cluster.backend", _CLUSTER_BACKENDS)
        if "adapt" in t:
            raw = t["adapt"]
            if not isinstance(raw, list) or len(raw) != 2:
                self.fail("cluster.adapt", f"must be [MIN, MAX], got {_describe(raw)}")
            lo = self.integer(raw[0], "cluster.adapt[0]", 0)
            hi = self.integer(raw[1], "cluster.adapt[1]", max(lo, 1))
            out["adapt"] = (lo, hi)
        for k in _CLUSTER_STR_KEYS:
            if k in t:
                s = self.string(t[k], f"cluster.{k}")
                if not s.strip():
                    self.fail(f"cluster.{k}", "must be a non-empty string")
                out[k] = s
        return ClusterSpec(**out)


# --------------------------------------------------------------------------------------------
# A tiny TOML serializer for the canonical form (no dependency; only what the spec needs)
# --------------------------------------------------------------------------------------------


def _toml_string(s: str) -> str:
    """TOML basic string; escapes quote, backslash and the control characters TOML forbids."""
    out = ['"']
    for ch in s:
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _toml_key(name: str) -> str:
    return _key_segment(name)


def _toml_value(value: object) -> str:
    """Render a str, bool, int, finite float, list/tuple or dict (as an inline table)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"canonical TOML holds only finite floats, got {value!r}")
        return repr(value)  # shortest string that round-trips; always valid TOML (1.0, 1e-05)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        if not value:
            return "{}"
        items = ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items())
        return "{ " + items + " }"
    raise TypeError(f"cannot render {type(value).__name__} as TOML")
