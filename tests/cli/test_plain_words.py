"""The run summary in plain words and `cascade validate`'s in-budget count (issue 38, item 7)."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

from pipeline.cli.summaries import error_bar_line, forming_summary_lines
from pipeline.model import nebula
from pipeline.sweep.spec import load_spec
from tests.cli_helpers import in_process

ROOT = Path(__file__).resolve().parents[2]

JARGON = ("thresholds local", "peak rule", "SE of", "no D_peak SE", "< 10 samples")


def _summary(**changes: object) -> dict[str, object]:
    s: dict[str, object] = {
        "rate_band": [0.01, 100.0],
        "combinations_evaluated": 84,
        "combinations_total": 108,
        "outside_mass_budget": 24,
        "excluded_by_restrict": 0,
        "forming_planetesimals": 20,
        "with_admissible_peak": 35,
        "with_forming_probability": 60,
        "threshold_location": "local",
        "peak_rule": "levels",
        "smallest_forming_St_L": {},
        "error_groups": 8,
        "D_peak_rel_stderr": {"median": 0.16, "p90": 0.32},
        "Mdot_ratio_rel_stderr": {"median": 0.31, "p90": 0.81},
        "peaks_below_10_samples": 13,
        "peaks_without_stderr": 3,
    }
    s.update(changes)
    return s


def test_the_summary_says_what_its_choices_and_counts_mean() -> None:
    text = "\n".join([*forming_summary_lines(_summary()), error_bar_line(_summary())])
    for jargon in JARGON:
        assert jargon not in text, jargon
    assert "35 have an IMF peak below the mass-loading limit" in text
    assert "60 some chance of forming at all" in text
    assert "thresholds from the nebula at the region's own distance" in text
    assert "IMF peak taken among the levels below the mass-loading limit" in text
    assert "16% (9 in 10 under 32%)" in text
    assert "13 of 35 admissible peaks rest on fewer than 10 Monte-Carlo samples" in text
    assert "3 have no error bar on D_peak (without one of the shard groups there is no peak" in text
    other = "\n".join(forming_summary_lines(_summary(threshold_location="reference",
                                                     peak_rule="peak")))  # fmt: skip
    assert "at a_o = 1 AU, as HC20 prints them" in other
    assert "the global one, kept only when it is below the mass-loading limit" in other
    # nothing to say about peaks without an error bar when there are none
    assert "no error bar" not in error_bar_line(_summary(peaks_without_stderr=0))


def _count(spec_path: Path) -> tuple[int, int]:
    """In the budget and evaluated, counted one combination at a time (not with the grid)."""
    n = load_spec(spec_path).nebula
    region = nebula.region(n.region)
    inside = evaluated = 0
    for alpha, F_rho, A_ratio, F_beta in itertools.product(n.alpha, n.F_rho, n.A_ratio, n.F_beta):
        if bool(np.asarray(nebula.in_mass_budget(region, F_rho, A_ratio))):
            inside += len(n.threshold_variants)
            combination = {"alpha": alpha, "F_rho": F_rho, "A_ratio": A_ratio, "F_beta": F_beta}
            evaluated += len(n.threshold_variants) * n.allows(combination)
    return inside, evaluated


def test_validate_prints_the_in_budget_count(capsys, tmp_path) -> None:
    quick = ROOT / "sweeps" / "quickstart.toml"
    inside, evaluated = _count(quick)
    assert 0 < inside < load_spec(quick).nebula.combination_count and evaluated == inside
    out = in_process(["validate", str(quick)], capsys)
    assert out.returncode == 0, out.stderr
    assert f", {inside} inside the mass budget (evaluated: {inside} per St_L)" in out.stdout
    # restrict rules: the budget first, then what the rules allow of it
    rule = "\n[[nebula.restrict]]\nwhen = { A_ratio = [3] }\nonly = { F_rho = [1] }\n"
    spec = quick.read_text() + rule
    restricted = tmp_path / "restricted.toml"
    restricted.write_text(spec)
    inside, evaluated = _count(restricted)
    assert evaluated < inside
    out = in_process(["validate", str(restricted)], capsys)
    assert out.returncode == 0, out.stderr
    assert (
        f"{inside} inside the mass budget, {evaluated} of those allowed by the restrict rules "
        f"(evaluated: {evaluated} per St_L)"
    ) in out.stdout
