"""The human table of ``cascade compare``: :func:`format_comparison` of a
:class:`~pipeline.analysis.comparison.Comparison` (its JSON is :meth:`Comparison.as_dict`)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pipeline.store.vocabulary import COMBINATION_DIMS, LEVEL_DIM, ST_L_DIM

if TYPE_CHECKING:
    from pipeline.analysis.comparison import Comparison, RunDescription

__all__ = ["format_comparison"]


def _number(x: float | None, fmt: str = ".3g") -> str:
    if x is None:
        return "-"
    if math.isinf(x):
        return "inf"
    return format(x, fmt)


def _level(x: int | None) -> str:
    return "-" if x is None else str(x)


def _run_line(label: str, run: RunDescription) -> str:
    return (
        f"{label}: {run.store} ({run.method}, {run.levels} levels, {run.bins} bins"
        + (f", {run.cascades} cascades per St_L" if run.cascades is not None else "")
        + ")"
    )


def format_comparison(result: Comparison) -> str:
    """The human table of :func:`~pipeline.analysis.compare.compare_runs`' result."""
    ra, rb, s = result.run_a, result.run_b, result.settings
    common = result.common
    lines = [
        _run_line("A", ra),
        _run_line("B", rb),
        f"common: {len(common[ST_L_DIM])} St_L, N {common[LEVEL_DIM][0]}.."
        f"{common[LEVEL_DIM][-1]}, "
        + ", ".join(f"{len(common[d])} {d}" for d in COMBINATION_DIMS),
        f"resolved: >= {s.min_samples} samples in the forming region at the peak; "
        f"disagrees: |z| > {s.z_max:g}"
        + ("" if (ra.has_stderr or rb.has_stderr)
           else f" (no standard errors: |dlog10| > {s.tolerance_dex:g})"),
    ]  # fmt: skip
    lines += [f"note: {n}" for n in result.notes]
    header = (
        f"{'St_L':>8} {'threshold':<10} {'forming A/B':>11} {'dlog10 D':>9} {'dlog10 Mdot':>11}"
        f" {'|z| D':>6} {'|z| Mdot':>8} {'resolved':>9} {'deepest N A/B':>13}  verdict"
    )
    lines += ["", header]
    for r in result.rows:
        lines.append(
            f"{r.St_L:>8g} {r.threshold:<10} "
            f"{str(r.forming_a) + '/' + str(r.forming_b):>11} "
            f"{_number(r.max_abs_dlog10_D_peak):>9} {_number(r.max_abs_dlog10_Mdot_ratio):>11} "
            f"{_number(r.max_abs_z_D_peak, '.2f'):>6} "
            f"{_number(r.max_abs_z_Mdot_ratio, '.2f'):>8} "
            f"{str(r.resolved_peaks) + '/' + str(r.forming_both):>9} "
            f"{_level(r.deepest_resolved_N_a) + '/' + _level(r.deepest_resolved_N_b):>13}  "
            f"{r.verdict}"
        )
    lines.append("")
    lines += [f"St_L {st}: {v}" for st, v in result.verdicts.items()]
    return "\n".join(lines)
