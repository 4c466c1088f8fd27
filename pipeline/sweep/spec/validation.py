"""The sweep spec's validation: TOML text in, a frozen :class:`~pipeline.sweep.spec.SweepSpec` out.

Every problem with a spec is reported as one :class:`~pipeline.sweep.spec.SpecError` naming the
file, the dotted key and the reason; no ``KeyError``/``TypeError``/``tomllib`` exception escapes
:func:`parse_spec` or :func:`load_spec`. The ``[cluster]`` table is typed here from the schema
(:data:`pipeline.sweep.cluster_settings.SETTINGS`); its values' formats (a walltime, a memory
size, an address) are checked by the schema's validators when the settings are resolved, so
that they name the layer a bad value came from.
"""

from __future__ import annotations

import math
import os
import stat
import tomllib
from dataclasses import replace
from typing import Any

import numpy as np

from pipeline.model import nebula as nebula_model
from pipeline.model import radial as radial_model
from pipeline.model.combinations import SWEPT_PARAMETERS
from pipeline.model.montecarlo.limits import MAX_LEVELS as MC_MAX_LEVELS
from pipeline.model.montecarlo.limits import MAX_LIVE_LEVEL as MC_MAX_LIVE_LEVEL
from pipeline.model.parameters import (
    CHOICE_PARAMETERS,
    PARAMETER_NAMES,
    ModelParameterError,
    ModelParameters,
)
from pipeline.model.radial import DEFAULT_ST_L_PER_DECADE, RadialRule
from pipeline.model.thresholds import ThresholdVariant
from pipeline.sweep.cluster_settings import BACKENDS, SPEC_KEYS, setting
from pipeline.sweep.cluster_values import ADAPT_LOWEST_MIN, adapt_lowest_max
from pipeline.sweep.spec.checks import Checks, describe, format_list, join_key
from pipeline.sweep.spec.prescan import (
    MAX_KEY_CHARS,
    MAX_KEY_PARTS,
    MAX_KEYS,
    TomlShapeError,
    check_toml_shape,
)
from pipeline.sweep.spec.types import (
    BUILTIN_THRESHOLD_VARIANTS,
    DEFAULT_BINS,
    DEFAULT_DRAG_LAW,
    DEFAULT_LOG10_RANGE,
    DEFAULT_RHO_M,
    DEFAULT_SEED,
    DEFAULT_SHARDS,
    DRAG_LAWS,
    MAX_ABS_LOG10,
    MAX_BINS,
    MAX_LEVELS,
    MAX_ST_L,
    METHODS,
    MIN_ST_L,
    NAME_MAX_LENGTH,
    NAME_RE,
    REGION_NAMES,
    CascadeSpec,
    ClusterSpec,
    NebulaSpec,
    Restriction,
    SpecError,
    SweepSpec,
    builtin_factors,
    default_error_groups,
)

__all__ = ["load_spec", "parse_spec"]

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
    *nebula_model.LAW_KEYS,
    "threshold_variants",
    "restrict",
    "radial",
)
_RADIAL_KEYS = (
    "a_au",
    "solids_mass_min_earth_per_au2",
    "solids_mass_max_earth_per_au2",
    "M_goal_earth_per_au2",
    "r_p_cm",
    "St_L_per_decade",
)
_MAX_ST_L_PER_DECADE = 100
_REGION_KEYS = tuple(nebula_model.REGION_KEYS)
_RESTRICT_KEYS = ("when", "only")


#: The largest spec file read (4 MiB): a spec is a few kB (a 100000-value St_L list, which
#: validates in linear time, is 1.3 MB); the bound keeps a mistaken
#: argument (a data file, a log) from being read whole into memory (docs/spec.md#limits).
MAX_SPEC_BYTES = 4 << 20


def load_spec(path: str | os.PathLike[str]) -> SweepSpec:
    """Read and validate a sweep spec file; errors are :class:`SpecError` naming ``path``.

    Only a regular file of at most :data:`MAX_SPEC_BYTES` is read: a FIFO, a device such as
    ``/dev/zero`` or a directory is refused before anything is read from it.
    """
    p = os.fspath(path)
    try:
        # O_NONBLOCK: opening a FIFO would otherwise wait for a writer, for ever
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as exc:
        raise SpecError(p, "<file>", f"cannot read file: {exc.strerror or exc}") from None
    except ValueError:  # a NUL in the path: no file system has such a name
        raise SpecError(p, "<file>", "a path cannot contain a NUL character") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise SpecError(p, "<file>", f"not a regular file ({_file_kind(info.st_mode)})")
        if info.st_size > MAX_SPEC_BYTES:
            raise SpecError(
                p,
                "<file>",
                f"{info.st_size} bytes; a spec file is at most {MAX_SPEC_BYTES} bytes (4 MiB)",
            )
        os.set_blocking(fd, True)
        with os.fdopen(fd, "rb") as fh:
            fd = -1  # closed with fh
            raw = fh.read(MAX_SPEC_BYTES + 1)  # a file that grew since: still bounded
    except OSError as exc:
        raise SpecError(p, "<file>", f"cannot read file: {exc.strerror or exc}") from None
    finally:
        if fd >= 0:
            os.close(fd)
    if len(raw) > MAX_SPEC_BYTES:
        raise SpecError(p, "<file>", f"a spec file is at most {MAX_SPEC_BYTES} bytes (4 MiB)")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SpecError(p, "<toml>", f"file is not valid UTF-8: {exc}") from None
    return parse_spec(text, path=p)


def _file_kind(mode: int) -> str:
    kinds = (
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    )
    return next((name for test, name in kinds if test(mode)), "not a plain file")


def parse_spec(text: str, path: str = "<string>") -> SweepSpec:
    """Parse and validate the TOML text of a sweep spec.

    ``path`` only labels error messages and becomes ``SweepSpec.source`` (``None`` for the
    default ``"<string>"``).
    """
    path = str(path)
    try:
        # bounds first: tomllib's time grows with the square of a dotted key's parts
        check_toml_shape(text)
    except TomlShapeError as exc:
        raise SpecError(
            path,
            "<toml>",
            f"{exc}; a spec's keys are at most {MAX_KEY_PARTS} dotted parts and "
            f"{MAX_KEY_CHARS} characters, {MAX_KEYS} in all (docs/spec.md#limits)",
        ) from None
    try:
        doc = tomllib.loads(text)
    except (ValueError, RecursionError) as exc:  # TOMLDecodeError is a ValueError
        raise SpecError(path, "<toml>", str(exc) or type(exc).__name__) from None
    return _Validator(path).spec(doc, source=None if path == "<string>" else path)


class _Validator(Checks):
    """Walks the parsed TOML document, table by table."""

    def spec(self, doc: dict[str, Any], source: str | None) -> SweepSpec:
        self.table(doc, "", _TOP_KEYS)
        name = self.name(self.required(doc, "", "name"), "name")
        description = None
        if "description" in doc:
            description = self.string(doc["description"], "description")
        raw_nebula = doc.get("nebula")
        raw_radial = raw_nebula.get("radial") if isinstance(raw_nebula, dict) else None
        by_radius = isinstance(raw_radial, dict) and "r_p_cm" in raw_radial
        cascade = self.cascade(self.required(doc, "", "cascade"), by_radius)
        nebula = self.nebula(self.required(doc, "", "nebula"))
        if nebula.radial is not None and nebula.radial.r_p_cm is not None:
            cascade = replace(cascade, St_L=self.radius_stokes(nebula))
        model = self.model(doc.get("model", {}))
        cluster = self.cluster(doc.get("cluster", {}))
        return SweepSpec(name, description, cascade, nebula, cluster, source, model)

    def cascade(self, value: object, by_radius: bool = False) -> CascadeSpec:
        """The ``[cascade]`` table; with ``by_radius`` (``nebula.radial.r_p_cm`` given) without
        ``St_L``, which then follows from the radii (:meth:`radius_stokes`)."""
        t = self.table(value, "cascade", _CASCADE_KEYS)
        method = self.choice(self.required(t, "cascade", "method"), "cascade.method", METHODS)

        def st_range(x: float, k: str) -> None:
            if not MIN_ST_L <= x <= MAX_ST_L:
                self.fail(
                    k,
                    f"must be in [{MIN_ST_L:g}, {MAX_ST_L:g}] (the multiplier fit's domain, "
                    f"docs/model.md#multipliers), got {x!r}",
                )

        St_L: tuple[float, ...] = ()
        if by_radius:
            if "St_L" in t:
                self.fail(
                    "cascade.St_L",
                    "give either cascade.St_L or nebula.radial.r_p_cm (particles by radius), "
                    "not both",
                )
        else:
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

    def cascade_at_most(
        self, t: dict[str, Any], name: str, default: int, bound: int, bound_name: str
    ) -> int:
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
            self.fail(key, f"must be a list of two numbers [min, max], got {describe(value)}")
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
        law = self.law(t)
        region, region_values = self.region(self.required(t, "nebula", "region"), law)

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
        radial = self.radial(t["radial"]) if "radial" in t else None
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
            region_values=region_values,
            law=law,
            radial=radial,
        )
        n_comb = math.prod(len(v) for v in axes.values())
        if restrict and n_comb <= _MASK_CHECK_LIMIT and not nebula.allowed_mask().any():
            self.fail(
                "nebula.restrict",
                "the rules exclude every combination of "
                + ", ".join(f"nebula.{k}" for k in SWEPT_PARAMETERS),
            )
        return nebula

    def radial(self, value: object) -> RadialRule:
        """The ``[nebula.radial]`` table (docs/spec.md#radial): distances ascending, unique,
        finite > 0; optional budget (>= 0, min <= max) and goal (> 0) per unit ring area;
        optional particle radii (ascending, unique, finite > 0) and their St_L grid."""
        key = "nebula.radial"
        t = self.table(value, key, _RADIAL_KEYS)
        a_au = self.ascending_positive(self.required(t, key, "a_au"), f"{key}.a_au")
        optional: dict[str, float | None] = {}
        for k in _RADIAL_KEYS[1:4]:
            optional[k] = None
            if k in t:
                x = self.number(t[k], f"{key}.{k}")
                if k == "M_goal_earth_per_au2":
                    self.positive(x, f"{key}.{k}")
                elif not x >= 0.0:
                    self.fail(f"{key}.{k}", f"must be >= 0, got {x!r}")
                optional[k] = x
        lo, hi = (
            optional["solids_mass_min_earth_per_au2"],
            optional["solids_mass_max_earth_per_au2"],
        )
        if lo is not None and hi is not None and not lo <= hi:
            self.fail(
                f"{key}.solids_mass_max_earth_per_au2",
                f"must be >= solids_mass_min_earth_per_au2 = {lo!r}, got {hi!r}",
            )
        r_p_cm = None
        per_decade = DEFAULT_ST_L_PER_DECADE
        if "r_p_cm" in t:
            r_p_cm = self.ascending_positive(t["r_p_cm"], f"{key}.r_p_cm")
            if "St_L_per_decade" in t:
                per_decade = self.integer(
                    t["St_L_per_decade"], f"{key}.St_L_per_decade", 1, _MAX_ST_L_PER_DECADE
                )
        elif "St_L_per_decade" in t:
            self.fail(f"{key}.St_L_per_decade", "applies only with nebula.radial.r_p_cm")
        return RadialRule(
            a_au,
            optional["solids_mass_min_earth_per_au2"],
            optional["solids_mass_max_earth_per_au2"],
            optional["M_goal_earth_per_au2"],
            r_p_cm,
            per_decade,
        )

    def ascending_positive(self, value: object, key: str) -> tuple[float, ...]:
        """A non-empty list of finite numbers > 0, strictly ascending."""
        values = self.number_list(value, key, self.positive)
        for i in range(1, len(values)):
            if not values[i] > values[i - 1]:
                self.fail(
                    f"{key}[{i}]",
                    f"must be ascending: {values[i]!r} follows {values[i - 1]!r}",
                )
        return values

    def radius_stokes(self, n: NebulaSpec) -> tuple[float, ...]:
        """The cubes' ``St_L`` of particles given by radius (docs/model.md#radial-rule): each
        radius's ``St_L`` at every distance and ``F_rho`` must lie in the multiplier fit's
        domain (one line naming the radius and the distance otherwise)."""
        assert n.radial is not None and n.radial.r_p_cm is not None
        rule = n.radial
        radii = n.radial.r_p_cm
        st = radial_model.particle_stokes(radii, rule.a_au, n.F_rho, n.rho_m, n.drag_law, n.law)
        bad = np.argwhere(~((st >= MIN_ST_L) & (st <= MAX_ST_L)))
        if bad.size:
            i, j, f = (int(x) for x in bad[0])
            self.fail(
                f"nebula.radial.r_p_cm[{i}]",
                f"radius {radii[i]!r} cm at a = {rule.a_au[j]!r} AU (F_rho = "
                f"{n.F_rho[f]!r}) has St_L = {float(st[i, j, f]):.3g}, outside "
                f"[{MIN_ST_L:g}, {MAX_ST_L:g}] (the multiplier fit's domain, "
                "docs/model.md#multipliers)",
            )
        return radial_model.cube_stokes(st, rule.St_L_per_decade)

    def law(self, t: dict[str, Any]) -> nebula_model.NebulaLaw:
        """The nebula law's keys of ``[nebula]`` (docs/spec.md#nebula-law), HC20's where absent:
        each a finite number > 0."""
        values: dict[str, float] = {}
        for k in nebula_model.LAW_KEYS:
            if k in t:
                values[k] = self.number(t[k], f"nebula.{k}")
                self.positive(values[k], f"nebula.{k}")
        return nebula_model.NebulaLaw(**values)

    def region(
        self, value: object, law: nebula_model.NebulaLaw
    ) -> tuple[str, tuple[float, ...] | None]:
        """``nebula.region``: a preset's name, or a table defining the region
        (docs/spec.md#region). Returns the name (``"custom"`` for a table) and the table's
        values in :data:`~pipeline.model.nebula.REGION_KEYS` order (``None`` for a preset); a
        table equal to a preset is that preset (**Decision**, docs/model.md#mass-budget)."""
        key = "nebula.region"
        if isinstance(value, str):
            if value not in REGION_NAMES:
                self.fail(
                    key,
                    f"must be one of {', '.join(map(repr, REGION_NAMES))} or a table "
                    f"[nebula.region] with {', '.join(_REGION_KEYS)}, got {value!r}",
                )
            return value, None
        if not isinstance(value, dict):
            self.fail(
                key,
                f"must be a preset name ({', '.join(map(repr, REGION_NAMES))}) or a table, "
                f"got {describe(value)}",
            )
        t = self.table(value, key, _REGION_KEYS)
        values = {k: self.number(self.required(t, key, k), f"{key}.{k}") for k in _REGION_KEYS}
        try:
            region = nebula_model.explicit_region(values, law)
        except ValueError as err:
            sub, _, reason = str(err).partition(": ")
            self.fail(f"{key}.{sub}", reason)
        preset = region.preset_name()
        if preset is not None:
            return preset, None
        return region.name, tuple(values[k] for k in _REGION_KEYS)

    def threshold_variants(self, value: object) -> dict[str, tuple[float, float]]:
        key = "nebula.threshold_variants"
        if not isinstance(value, dict):
            self.fail(key, f"must be a table of name = [f_1, f_2], got {describe(value)}")
        out = {name: (v.f_1, v.f_2) for name, v in BUILTIN_THRESHOLD_VARIANTS.items()}
        for name, factors in value.items():
            k = join_key(key, name)
            if not NAME_RE.match(name) or len(name) > NAME_MAX_LENGTH:
                self.fail(k, f"variant name must match [A-Za-z0-9][A-Za-z0-9_.-]*, got {name!r}")
            if not isinstance(factors, list) or len(factors) != 2:
                got = f"{len(factors)} items" if isinstance(factors, list) else describe(factors)
                self.fail(k, f"must be a list of two numbers [f_1, f_2], got {got}")
            f1 = self.number(factors[0], f"{k}[0]")
            self.positive(f1, f"{k}[0]")
            f2 = self.number(factors[1], f"{k}[1]")
            self.positive(f2, f"{k}[1]")
            builtin = builtin_factors(name)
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
                f"must be a list of tables (write [[nebula.restrict]]), got {describe(value)}",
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
        k = join_key(key, param)
        swept = axes[param]
        swept_set = set(swept)

        def in_swept(x: float, kk: str) -> None:
            if x not in swept_set:
                self.fail(kk, f"value {x!r} is not in nebula.{param} {format_list(swept)}")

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
        """The ``[cluster]`` table, each key typed as its setting's ``spec_type`` says."""
        t = self.table(value, "cluster", SPEC_KEYS)
        given: list[tuple[str, Any]] = []
        for name in SPEC_KEYS:
            if name not in t:
                continue
            raw, key = t[name], f"cluster.{name}"
            kind = setting(name).spec_type
            if kind == "integer":
                given.append((name, self.integer(raw, key, 1)))
            elif kind == "backend":
                given.append((name, self.choice(raw, key, BACKENDS)))
            elif kind == "adapt":
                if not isinstance(raw, list) or len(raw) != 2:
                    self.fail(key, f"must be [MIN, MAX], got {describe(raw)}")
                lo = self.integer(raw[0], f"{key}[0]", ADAPT_LOWEST_MIN)
                hi = self.integer(raw[1], f"{key}[1]", adapt_lowest_max(lo))
                given.append((name, (lo, hi)))
            else:
                s = self.string(raw, key)
                if not s.strip():
                    self.fail(key, "must be a non-empty string")
                given.append((name, s))
        return ClusterSpec(tuple(given))
