"""The verdict rules (pipeline.analysis.verdict_rules): docs/paper.md's rules table is the code's,
word for word, and each rule decides as it reads, on synthetic facts either side of its
threshold."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from pipeline.analysis.claim_helpers import DIFFERS, NOT_COMPARABLE, REPRODUCED, Claim
from pipeline.analysis.verdict_rules import (
    FEW_COUNT,
    FEW_SHARE,
    RESOLVED_SAMPLES,
    RULES,
    Exceeds,
    InRange,
    Sign,
    SmallestFacts,
    SmallestStL,
    WithinFactor,
)

DOCS = Path(__file__).resolve().parents[2] / "docs" / "paper.md"
GRID = (0.0001, 0.0025, 0.005, 0.01, 0.02, 0.04, 0.08, 0.16)


def _rules_table() -> dict[str, str]:
    text = DOCS.read_text()
    section = text.split('<a id="rules"></a>', 1)[1].split("<a id=", 1)[0]
    rows = re.findall(r"^\| (C\d+) \| [^|]* \| (.*) \|$", section, flags=re.M)
    return dict(rows)


def test_the_docs_rules_table_is_the_codes_word_for_word():
    table = _rules_table()
    assert list(table) == list(RULES)
    for cid, rule in RULES.items():
        assert table[cid] == rule.text, cid


def _facts(forming: dict[float, int], in_budget: int = 180) -> SmallestFacts:
    return SmallestFacts(GRID, {s: forming.get(s, 0) for s in GRID}, dict.fromkeys(GRID, in_budget))


def test_smallest_St_L_within_one_grid_step_and_few_to_no_below():
    rule = SmallestStL(0.01)
    assert rule.passes(_facts({0.01: 40}))  # the paper's value
    assert rule.passes(_facts({0.02: 40}))  # one step above
    assert not rule.passes(_facts({0.04: 40}))  # two steps above
    # one step below, a few there: passes; one more than "few": fails
    assert rule.passes(_facts({0.005: FEW_COUNT, 0.01: 40}, in_budget=500))
    assert not rule.passes(_facts({0.005: FEW_COUNT + 1, 0.01: 40}, in_budget=500))
    # "few" is a share too: 2 of 50 in-budget combinations is 4 % > 2 %
    assert FEW_SHARE == 0.02
    assert rule.passes(_facts({0.005: 1, 0.01: 40}, in_budget=50))
    assert not rule.passes(_facts({0.005: 2, 0.01: 40}, in_budget=50))
    # two steps below, even one combination: the smallest is then out of the tolerance
    assert not rule.passes(_facts({0.0025: 1, 0.01: 40}))
    assert not rule.passes(_facts({}))  # nothing forms
    assert not SmallestStL(0.03).passes(_facts({0.01: 4}))  # the paper's value is not in the grid


def test_number_and_trend_tests_either_side_of_their_bounds():
    f = WithinFactor(10.0, 2.0)
    assert f.passes(5.0) and f.passes(20.0) and not f.passes(4.99) and not f.passes(20.01)
    assert not f.passes(math.nan) and not f.passes(0.0)
    r = InRange(10.0, 100.0)
    assert r.passes(10.0) and r.passes(100.0) and not r.passes(9.99) and not r.passes(100.1)
    below = InRange(None, 10.0, strict_hi=True)
    assert below.passes(9.99) and not below.passes(10.0)
    assert Sign(1).passes((0.1, 3)) and not Sign(1).passes((-0.1, 3))
    assert not Sign(1).passes((0.1, 0)) and not Sign(-1).passes((0.0, 5))
    e = Exceeds("b")
    assert e.passes((0.2, 0.1)) and not e.passes((0.1, 0.2)) and e.passes((0.1, math.nan))


@pytest.mark.parametrize(
    ("nominal", "verdict"),
    [
        (5.0, REPRODUCED),
        (20.0, REPRODUCED),
        (4.9, DIFFERS),
        (20.5, DIFFERS),
        (None, NOT_COMPARABLE),
    ],
)
def test_a_claims_verdict_follows_its_printed_rule(nominal, verdict):
    """C12 ("about 10 km nominal, about 3 km relaxed") with synthetic facts: the verdict turns
    where the printed rule (a factor 2) says, and a failed check is named first in the reason."""
    claim = Claim("C12", "§3.3.1", "test", "")
    result = claim.ruled("v", {"nominal": nominal, "relaxed": 3.0}, "an explanation")
    assert result.verdict == verdict
    assert result.rule == RULES["C12"].text and "within a factor 2 of 10 km" in result.rule
    if verdict == DIFFERS:
        assert result.reason.startswith("not met: nominal: the smallest forming D_peak")
        assert result.reason.endswith("an explanation")
    if verdict == REPRODUCED:
        assert not result.reason


@pytest.mark.parametrize(
    ("below", "verdict"), [(1, REPRODUCED), (FEW_COUNT, REPRODUCED), (FEW_COUNT + 1, DIFFERS)]
)
def test_c1_few_to_no_is_a_count(below, verdict):
    claim = Claim("C1", "§3.1", "test", "")
    result = claim.ruled("v", {"nominal": _facts({0.005: below, 0.01: 30}, in_budget=500)})
    assert result.verdict == verdict
    assert f"at most {FEW_COUNT} combinations and at most 2 % of its in-budget ones" in result.rule


def test_c15_share_of_the_forming_probability_above_the_limit():
    claim = Claim("C15", "§3.3.2", "test", "")
    assert claim.ruled("v", {"fig9_peak": 2.5, "median_peak": 0.004}).verdict == REPRODUCED
    assert claim.ruled("v", {"fig9_peak": 10.0, "median_peak": 0.004}).verdict == DIFFERS
    assert claim.ruled("v", {"fig9_peak": 2.5, "median_peak": 12.0}).verdict == DIFFERS


def test_hc20_samples_per_level_from_its_table_2():
    """Values HC20 binned per level: cascades 2^min(N, N_p + 1), the largest Table 2 run reaching
    the level (docs/model.md#monte-carlo), typed in from the paper's table."""
    from pipeline.analysis.claim_helpers import hc20_samples

    assert hc20_samples(0.04, 5) == 256e6 * 2**5
    assert hc20_samples(0.04, 30) == 256e6 * 2**11
    assert hc20_samples(0.04, 31) == 50e3 * 2**21  # only the N_max = 60 run reaches it
    # St_L 0.005 also had 160e3 cascades with N_p = 20, but 160e3 2^21 = 3.4e11 is less than
    # 256e6 2^11 = 5.2e11: the first column still gives the most at N = 30
    assert hc20_samples(0.005, 30) == 256e6 * 2**11
    assert hc20_samples(0.0001, 10) == 50e3 * 2**10  # St_L 1e-4: only the N_max = 60 run
    assert math.isnan(hc20_samples(0.0001, 61)) and math.isnan(hc20_samples(0.3, 10))


def test_a_verdict_on_unresolvable_combinations_says_so(figure_runs):
    """The detectability line follows the threshold of the rules table: the most visible
    deciding combination's I_P,peak times HC20's samples, below 10 or not."""
    from pipeline.analysis.claim_helpers import detectability, hc20_samples, smallest_facts
    from pipeline.store.reader import open_reader

    reader = open_reader(figure_runs["exact"])
    found = {t: smallest_facts(reader, t).smallest for t in ("nominal", "relaxed")}
    text, unresolved = detectability(reader, found)
    expected = []
    for t, st in found.items():
        if st is None:
            continue
        peaks = reader.peaks(threshold=t, St_L=st)
        ok = peaks["forming"].values
        n = peaks["N_peak"].values[ok].astype(int)
        ip = peaks["I_P_peak"].values[ok]
        best = max(float(i) * hc20_samples(st, int(k)) for i, k in zip(ip, n, strict=True))
        expected.append(best < RESOLVED_SAMPLES)
        assert f"expects {best:.2g} HC20 samples" in text
    assert unresolved == any(expected)


def test_the_later_claims_rules_either_side_of_their_thresholds():
    claim = Claim("C25", "§3.2", "test", "")
    good = {"r_max": 0.15, "r_min": 0.05, "low_A": (0, 160), "high_A": 64}
    assert claim.ruled("v", good).verdict == REPRODUCED
    assert claim.ruled("v", {**good, "low_A": (4, 160)}).verdict == DIFFERS  # 2.5 % > 2 %
    assert claim.ruled("v", {**good, "r_min": 0.1}).verdict == DIFFERS  # not sub-mm
    assert claim.ruled("v", {**good, "high_A": 0}).verdict == DIFFERS
    c22 = Claim("C22", "§3.1", "test", "")
    assert c22.ruled("v", {"r_ratio": 0.51, "D_min": (3.0, 1.0)}).verdict == REPRODUCED
    assert c22.ruled("v", {"r_ratio": 0.49, "D_min": (3.0, 1.0)}).verdict == DIFFERS
    assert c22.ruled("v", {"r_ratio": 1.0, "D_min": (1.0, 3.0)}).verdict == DIFFERS
    c26 = Claim("C26", "§4", "test", "")
    assert c26.ruled("v", {"p05": 1e-3, "p95": 1e3}).verdict == REPRODUCED
    assert c26.ruled("v", {"p05": 9e-4, "p95": 1e3}).verdict == DIFFERS
