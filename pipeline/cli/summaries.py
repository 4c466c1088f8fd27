"""The run summary's text, printed by ``cascade run`` and ``cascade reevaluate``: the lines on
what forms and on the Monte-Carlo error bars, from :meth:`pipeline.store.reader.RunReader.summary`
(which computes every number; these functions only word them)."""

from __future__ import annotations

from typing import Any


def forming_summary_lines(s: dict[str, Any]) -> list[str]:
    """The run summary's lines on what forms (:meth:`pipeline.store.reader.RunReader.summary`;
    "forming" is a rate in the plausible band, docs/thresholds.md#forming)."""
    lo, hi = s["rate_band"]
    lines = [
        f"  combinations evaluated: {s['combinations_evaluated']} of {s['combinations_total']}"
        f" ({s['outside_mass_budget']} outside the mass budget, {s['excluded_by_restrict']}"
        " excluded by restrict rules)",
        f"  forming planetesimals (Mdot_pa/Mdot_goal in [{lo:g}, {hi:g}]): "
        f"{s['forming_planetesimals']}; {s['with_admissible_peak']} have an IMF peak below the "
        f"mass-loading limit (in the band or not), {s['with_forming_probability']} some chance "
        "of forming at all",
        f"  model choices: {_choices(s['threshold_location'], s['peak_rule'])}"
        " (docs/thresholds.md)",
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


#: The words of each value of the two named choices of the evaluation
#: (:data:`pipeline.model.parameters.CHOICE_PARAMETERS`, docs/thresholds.md).
_THRESHOLD_LOCATION = {
    "local": "thresholds from the nebula at the region's own distance",
    "reference": "thresholds from the nebula at a_o = 1 AU, as HC20 prints them",
}
_PEAK_RULE = {
    "levels": "IMF peak taken among the levels below the mass-loading limit",
    "peak": "IMF peak the global one, kept only when it is below the mass-loading limit",
}


def _choices(threshold_location: str, peak_rule: str) -> str:
    where = _THRESHOLD_LOCATION.get(threshold_location, f"threshold_location {threshold_location}")
    peak = _PEAK_RULE.get(peak_rule, f"peak_rule {peak_rule}")
    return f"{where}; {peak}"


def error_bar_line(s: dict[str, Any]) -> str:
    """The run summary's line on the Monte-Carlo error bars (jackknife over shard groups)."""

    def pct(q: dict[str, Any]) -> str:
        if q["median"] is None:
            return "none could be estimated"
        return f"typically {100 * q['median']:.2g}% (9 in 10 under {100 * q['p90']:.2g}%)"

    text = (
        f"  error bars (jackknife over {s['error_groups']} shard groups): the standard error of "
        f"D_peak is {pct(s['D_peak_rel_stderr'])}, of Mdot_pa/Mdot_goal "
        f"{pct(s['Mdot_ratio_rel_stderr'])}; {s['peaks_below_10_samples']} of "
        f"{s['with_admissible_peak']} admissible peaks rest on fewer than 10 Monte-Carlo samples "
        "in the forming region (rough)"
    )
    if s["peaks_without_stderr"]:
        text += (
            f", {s['peaks_without_stderr']} have no error bar on D_peak (without one of the "
            "shard groups there is no peak: too few samples)"
        )
    return text
