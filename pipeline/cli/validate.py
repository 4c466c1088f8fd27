"""``cascade validate SPEC``: check a sweep spec and summarise it, with its cost estimate."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from pipeline.cli.cluster_options import _check_resources

if TYPE_CHECKING:
    from pipeline.cli.subcommands import Subcommands
    from pipeline.model.nebula import NebulaLaw, Region
    from pipeline.model.parameters import ModelParameters
    from pipeline.sweep.spec import SweepSpec


def add_parser(sub: Subcommands) -> None:
    """Register ``validate``."""
    v = sub.add_parser(
        "validate",
        help="check a sweep spec",
        description="Check a sweep spec and summarise it; errors are one line naming the file, "
        "the key and the reason (exit 2). Keys: docs/spec.md.",
    )
    v.add_argument("spec", help="sweep spec, a TOML file (docs/spec.md)")
    v.add_argument(
        "--store",
        default="results",
        metavar="DIR",
        help="directory the run would go to, for the free-disk check (default: results)",
    )
    v.set_defaults(func=cmd_validate)


def cmd_validate(args: argparse.Namespace) -> int:
    """Check ``args.spec`` and print its summary and cost estimate."""
    from pathlib import Path

    from pipeline.cli.errors import EXIT_ENVIRONMENT, fail
    from pipeline.sweep.plan import budget_counts
    from pipeline.sweep.spec import load_spec

    spec = load_spec(args.spec)
    store_dir = Path(args.store)
    if store_dir.exists() and not store_dir.is_dir():  # as `cascade run` refuses it
        return fail(f"--store {store_dir}: is a file, not a directory", EXIT_ENVIRONMENT)
    settings = _check_resources(spec, None)
    c, n = spec.cascade, spec.nebula
    combos = n.combination_count
    print(f"{args.spec}: ok — sweep {spec.name!r}, spec hash {spec.spec_hash[:12]}")
    print(
        f"  cascade: {c.method}, {len(c.St_L)} St_L, levels 1..{c.levels}, "
        f"{c.bins}x{c.bins} bins over log10 [{c.log10_range[0]}, {c.log10_range[1]}]"
    )
    if c.method == "montecarlo":
        print(
            f"  {c.cascades} cascades per St_L in {c.shards} shards, prune level {c.prune_level},"
            f" seed {c.seed}"
        )
    inside, evaluated = budget_counts(spec)
    rules = f", {evaluated} of those allowed by the restrict rules" if n.restrict else ""
    print(
        f"  nebula: region {n.region}, {combos} combinations per St_L, {inside} inside the mass "
        f"budget{rules} (evaluated: {evaluated} per St_L)"
    )
    print(f"    {_region_summary(n.region_model)}")
    print(f"    nebula law: {_law_summary(n.region_model.law)}")
    if n.radial is not None:
        for line in _radial_summary(spec):
            print(line)
    print(f"  model: {_model_summary(spec.model)}")
    from pipeline.sweep.cost import describe, estimate_cost, fit_warnings

    cost = estimate_cost(spec, settings=settings)
    for line in describe(cost):
        print(line)
    for warning in fit_warnings(cost, spec, args.store, settings=settings):
        print(f"  warning: {warning}")
    return 0


def _radial_summary(spec: SweepSpec) -> list[str]:
    """The ``[nebula.radial]`` lines: distances, particles, the cubes they need, the goal."""
    import numpy as np

    from pipeline.sweep import radial

    rule = spec.nebula.radial
    assert rule is not None
    a = ", ".join(f"{x:g}" for x in rule.a_au)
    lines = [f"  radial: {len(rule.a_au)} distance(s) [{a}] AU, ring a*2/3..a*4/3 each"]
    if rule.r_p_cm is not None:
        r = ", ".join(f"{x:g}" for x in rule.r_p_cm)
        own, cubes = radial.particle_cubes(spec)
        lines.append(
            f"    particles by radius [{r}] cm: St_L {own.min():.3g} .. {own.max():.3g} over the "
            f"distances and F_rho, snapped to {rule.St_L_per_decade} per decade: the sweep "
            f"needs {len(spec.cascade.St_L)} cubes ({np.unique(cubes).size} of them hit)"
        )
    lines.append(f"    {radial.cube_reads(spec)} cube reads in the radial evaluation")
    goal = (
        f"M_goal {rule.M_goal_earth_per_au2:g} M_earth per AU^2 of ring"
        if rule.has_goal
        else "no goal rule: Mdot_ratio undefined (NaN), rates and formation times stored"
    )
    lo, hi = rule.solids_mass_min_earth_per_au2, rule.solids_mass_max_earth_per_au2
    budget = (
        "no solids-mass budget"
        if lo is None and hi is None
        else f"budget {lo or 0:g}..{'inf' if hi is None else format(hi, 'g')} M_earth per AU^2"
    )
    lines.append(f"    {budget}; {goal}")
    return lines


def _model_summary(params: ModelParameters) -> str:
    """``default parameters`` or the ``[model]`` values that differ, e.g. ``We_star = 3.0``."""
    from pipeline.model.parameters import DEFAULT_PARAMETERS

    changed = params.differences(DEFAULT_PARAMETERS)
    if not changed:
        return "default parameters"
    values = ", ".join(f"{k} = {getattr(params, k)!r}" for k in changed)
    return f"{values} (others at their defaults)"


def _region_summary(region: Region) -> str:
    """``evaluated at 3 AU, annulus 2-4 AU, 5-250 M_earth of solids, M_goal 2 M_earth``."""
    return (
        f"evaluated at {region.a_au:g} AU, annulus {region.a1_au:g}-{region.a2_au:g} AU, "
        f"{region.solids_mass_min_earth:g}-{region.solids_mass_max_earth:g} M_earth of solids, "
        f"M_goal {region.M_goal_earth:g} M_earth"
    )


def _law_summary(law: NebulaLaw) -> str:
    """``HC20's`` or every constant of another law."""
    from pipeline.model.nebula import HC20_LAW

    if law == HC20_LAW:
        return "HC20's (docs/model.md#nebula)"
    return ", ".join(f"{k} = {v!r}" for k, v in law.as_dict().items())
