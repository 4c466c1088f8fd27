"""The run summary's text, printed by ``cascade run`` and ``cascade reevaluate``: the lines on
what forms and on the Monte-Carlo error bars, from :func:`pipeline.store.results.summarize`
(which computes every number; these functions only word them)."""

from __future__ import annotations

from typing import Any


def forming_summary_lines(s: dict[str, Any]) -> list[str]:
    """The run summary's lines on what forms (:func:`pipeline.store.results.summarize`; "forming"
    is a rate in the plausible band, docs/thresholds.md#forming)."""
    lo, hi = s["rate_band"]
    lines = [
        f"  combinations evaluated: {s['combinations_evaluated']} of {s['combinations_total']}"
        f" ({s['outside_mass_budget']} outside the mass budget, {s['excluded_by_restrict']}"
        " excluded by restrict rules)",
        f"  forming planetesimals (Mdot_pa/Mdot_goal in [{lo:g}, {hi:g}]): "
        f"{s['forming_planetesimals']}; with an admissible IMF peak: {s['with_admissible_peak']};"
        f" with some forming probability: {s['with_forming_probability']}"
        f" (thresholds {s['threshold_location']}, peak rule {s['peak_rule']})",
    ]
    for t, sm in s["smallest_forming_St_L"].items():
        if sm["St_L"] is None:
            lines.append(f"  smallest forming St_L ({t}): none forms")
            continue
        text = f"  smallest forming St_L ({t}): {sm['St_L']:g}, {sm['count']} combination(s)"
        if sm["Mdot_ratio"] is not None:
            rates = ", ".join(f"{r:.2g}" for r in sm["Mdot_ratio"])
            text += f" at Mdot_pa/Mdot_goal {rates} (a handful: check them before quoting it)"
        lines.append(text)
    return lines


def error_bar_line(s: dict[str, Any]) -> str:
    """The run summary's line on the Monte-Carlo error bars (jackknife over shard groups)."""

    def pct(q: dict[str, Any]) -> str:
        if q["median"] is None:
            return "-"
        return f"{100 * q['median']:.2g}% (90th percentile {100 * q['p90']:.2g}%)"

    return (
        f"  error bars (jackknife over {s['error_groups']} shard groups): relative SE of D_peak "
        f"{pct(s['D_peak_rel_stderr'])}, of Mdot_ratio {pct(s['Mdot_ratio_rel_stderr'])}; "
        f"{s['peaks_below_10_samples']} of {s['with_admissible_peak']} admissible peaks "
        f"rest on < 10 samples in the region, {s['peaks_without_stderr']} have no D_peak SE"
    )
