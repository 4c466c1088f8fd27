"""``cascade concentration``: the concentration C exceeded by given fractions of the particles
at one scale (docs/model.md#concentration)."""

from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING

from pipeline.cli.errors import UsageError

if TYPE_CHECKING:
    from pipeline.cli.subcommands import Subcommands

MAX_CONCENTRATION_BINS = 20000  # the spec's cascade.bins limit; the query's cost grows with it


def add_parser(sub: Subcommands) -> None:
    """Register ``concentration``."""
    k = sub.add_parser(
        "concentration",
        help="concentration C exceeded by given fractions of the particles "
        "(docs/model.md#concentration)",
        description="The particle concentration factor C = Phi/<Phi> exceeded by each given "
        "mass fraction of the particles at one spatial scale, from the exact one-point "
        "distribution of the cascade (docs/model.md#concentration).",
    )
    k.add_argument(
        "--St-L",
        dest="St_L",
        type=float,
        required=True,
        metavar="ST_L",
        help="Stokes number of the particles at the largest eddy scale L, St_L = t_s Omega "
        "(dimensionless, in (0, 10]); sets the particle size",
    )
    k.add_argument(
        "--alpha",
        type=float,
        required=True,
        help="turbulence parameter alpha of the nebula (dimensionless, in (0, 1)); the largest "
        "eddy is L = H alpha^(1/2)",
    )
    k.add_argument(
        "--region",
        choices=("inner", "outer"),
        required=True,
        help="nebula region: inner (asteroids, 3 AU) or outer (TNOs, 25 AU) "
        "(docs/model.md#mass-budget)",
    )
    k.add_argument(
        "--a-au",
        type=float,
        default=None,
        metavar="AU",
        help="heliocentric distance in AU (default: the region's, 3 or 25)",
    )
    k.add_argument(
        "--ell-km",
        type=float,
        required=True,
        metavar="KM",
        help="spatial scale l in km; mapped to the nearest cascade level N = round(3 log2(L/l)), "
        "and at most L",
    )
    k.add_argument(
        "--fractions",
        required=True,
        metavar="F[,F...]",
        help="mass fractions F of the particles, comma-separated, each in (0, 1), e.g. "
        "0.5,0.3,0.01",
    )
    k.add_argument(
        "--bins",
        type=int,
        default=2000,
        help="bins of the log10 C grid over [-10, 10] (default: 2000, i.e. 0.01 decade)",
    )
    k.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    k.set_defaults(func=cmd_concentration)


def _parse_fractions(text: str) -> list[float]:
    """``--fractions``: each a number in (0, 1)."""
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise UsageError(f"--fractions: not a comma-separated list of numbers: {text!r}") from None
    if not values:
        raise UsageError("--fractions: give at least one fraction")
    bad = [v for v in values if not 0.0 < v < 1.0]
    if bad:
        raise UsageError(f"--fractions: each fraction must lie in (0, 1), got {bad[0]}")
    return values


def cmd_concentration(args: argparse.Namespace) -> int:
    """Print the concentrations at one scale (:mod:`pipeline.model.concentration_query`)."""
    from pipeline.model.concentration_query import concentration_at_scale

    fractions = _parse_fractions(args.fractions)
    if not 2 <= args.bins <= MAX_CONCENTRATION_BINS:
        raise UsageError(f"--bins: must be between 2 and {MAX_CONCENTRATION_BINS}, got {args.bins}")
    try:
        out = concentration_at_scale(
            St_L=args.St_L,
            alpha=args.alpha,
            region=args.region,
            a_au=args.a_au,
            ell_km=args.ell_km,
            fractions=fractions,
            bins=args.bins,
        )
    except ValueError as err:
        raise UsageError(str(err)) from None
    if args.json:
        print(json.dumps(out))
        return 0
    print(
        f"St_L = {out['St_L']:g}, alpha = {out['alpha']:g}, a = {out['a_au']:g} AU: "
        f"level N = {out['level']} (l = {out['ell_km']:.4g} km; L = {out['L_km']:.4g} km)"
    )
    for f, c in zip(out["fractions"], out["C"], strict=True):
        print(f"  a fraction {f:g} of the particles sits where C > {c:.4g}")
    print(
        f"  settling factor H/h_d = {out['settling_factor']:.4g}; total enhancement over cosmic "
        "= C x H/h_d x A/A_o"
    )
    return 0
