"""The verdict rule of every HC20 claim (docs/paper.md#rules): one :class:`Rule` per claim, stated
with the tolerance of the claim's own words and applied exactly as stated.

A rule is a list of :class:`Check` objects, each a test of one named *fact* (a number, a pair of
numbers, a trend, or the forming counts per ``St_L`` of :class:`SmallestFacts`). A claim function
of :mod:`pipeline.analysis.claims` computes the facts from the runs and asks its rule for the
verdict (:meth:`Rule.judge`); the page prints :attr:`Rule.text` in the claim's row, and
docs/paper.md's rules table holds the same text (a test compares them), so the table, the code and
the page cannot drift apart. Rules know nothing about runs: a test can hand a rule synthetic facts
on either side of its threshold.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from pipeline.model.forming import HANDFUL

#: "Few to no" (HC20 §3.1: "few to no planetesimals form for St_L ≲ 0.01"): at most this many
#: forming combinations at one St_L ...
FEW_COUNT = HANDFUL
#: ... and at most this share of that St_L's in-budget combinations (of one threshold variant).
FEW_SHARE = 0.02
#: "One grid step" (docs/paper.md#verdicts): a smallest St_L may differ from the paper's by this
#: many steps of the sweep's St_L grid.
GRID_STEPS = 1
#: A verdict rests on combinations HC20 could not have resolved when their expected number of
#: Monte-Carlo samples in the forming region at the peak level (HC20 Table 2's cascades) is below
#: this (docs/paper.md#detectability).
RESOLVED_SAMPLES = 10.0


class Test(Protocol):
    """A test of one fact: its wording and its outcome."""

    def text(self) -> str: ...

    def passes(self, fact: Any) -> bool: ...


def _num(x: float) -> str:
    return f"{x:g}"


def _finite(x: Any) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(float(x))


@dataclass(frozen=True)
class WithinFactor:
    """``target / factor <= fact <= target * factor``."""

    target: float
    factor: float
    unit: str = ""

    def text(self) -> str:
        return f"within a factor {_num(self.factor)} of {_num(self.target)}{self.unit}"

    def passes(self, fact: Any) -> bool:
        if not _finite(fact) or fact <= 0:
            return False
        return abs(math.log(float(fact) / self.target)) <= math.log(self.factor) * (1 + 1e-12)


@dataclass(frozen=True)
class InRange:
    """``lo <= fact <= hi`` (``None``: no bound on that side); ``strict_hi``: ``fact < hi``."""

    lo: float | None
    hi: float | None
    unit: str = ""
    strict_hi: bool = False

    def text(self) -> str:
        if self.lo is None and self.hi is not None:
            return f"{'below' if self.strict_hi else 'at most'} {_num(self.hi)}{self.unit}"
        if self.hi is None and self.lo is not None:
            return f"at least {_num(self.lo)}{self.unit}"
        assert self.lo is not None and self.hi is not None
        return f"within {_num(self.lo)}..{_num(self.hi)}{self.unit}"

    def passes(self, fact: Any) -> bool:
        if not _finite(fact):
            return False
        x = float(fact)
        if self.lo is not None and x < self.lo:
            return False
        above = self.hi is not None and (x >= self.hi if self.strict_hi else x > self.hi)
        return not above


@dataclass(frozen=True)
class Sign:
    """A trend: the fact is ``(median step, pairs)``; at least one pair and the median's sign."""

    sign: int

    def text(self) -> str:
        return "median step " + (
            "positive" if self.sign > 0 else "negative"
        ) + " (at least one pair)"  # fmt: skip

    def passes(self, fact: Any) -> bool:
        median, pairs = fact
        return int(pairs) > 0 and _finite(median) and math.copysign(1.0, median) == self.sign and (
            median != 0
        )  # fmt: skip


@dataclass(frozen=True)
class Exceeds:
    """The fact is ``(a, b)``: ``a > b`` (a NaN ``b``, nothing to compare with, passes when
    ``a`` is a number); ``other`` names ``b``."""

    other: str

    def text(self) -> str:
        return f"larger than {self.other}"

    def passes(self, fact: Any) -> bool:
        a, b = fact
        return _finite(a) and (not _finite(b) or float(a) > float(b))


@dataclass(frozen=True)
class FewToNo:
    """ "Few to no": the fact is ``(count, in_budget)``; at most ``few`` and at most ``share`` of
    ``in_budget``."""

    few: int = FEW_COUNT
    share: float = FEW_SHARE

    def text(self) -> str:
        return (
            f"few to no (at most {self.few} and at most {_num(100 * self.share)} % of the "
            "in-budget ones)"
        )

    def passes(self, fact: Any) -> bool:
        count, in_budget = fact
        return int(count) <= self.few and int(count) <= self.share * int(in_budget)


@dataclass(frozen=True)
class SmallestFacts:
    """The forming combinations of one threshold variant per ``St_L`` of the sweep's grid."""

    grid: tuple[float, ...]  # the run's St_L, ascending
    forming: Mapping[float, int]  # forming combinations per St_L
    in_budget: Mapping[float, int]  # in-budget (evaluated) combinations per St_L

    @property
    def smallest(self) -> float | None:
        found = [s for s in self.grid if self.forming.get(s, 0) > 0]
        return min(found) if found else None


@dataclass(frozen=True)
class SmallestStL:
    """A smallest-forming-``St_L`` statement: the project's smallest forming ``St_L`` within
    ``steps`` grid steps of the paper's ``value``, and "few to no" forming below ``value``: at
    each grid ``St_L`` below it at most ``few`` combinations and at most ``share`` of its
    in-budget combinations (docs/paper.md#rules)."""

    value: float
    steps: int = GRID_STEPS
    few: int = FEW_COUNT
    share: float = FEW_SHARE

    def text(self) -> str:
        return (
            f"within {self.steps} grid step of {_num(self.value)}, and few to no forming below "
            f"{_num(self.value)} (at each St_L at most {self.few} combinations and at most "
            f"{_num(100 * self.share)} % of its in-budget ones)"
        )

    def position(self, grid: Sequence[float], St_L: float) -> int | None:
        for k, s in enumerate(grid):
            if math.isclose(s, St_L, rel_tol=1e-9):
                return k
        return None

    def few_below(self, facts: SmallestFacts) -> bool:
        """Few to no forming at every grid ``St_L`` below the paper's value."""
        for s in facts.grid:
            if s < self.value * (1 - 1e-9):
                n = facts.forming.get(s, 0)
                if n > self.few or n > self.share * facts.in_budget.get(s, 0):
                    return False
        return True

    def passes(self, fact: Any) -> bool:
        facts: SmallestFacts = fact
        smallest = facts.smallest
        want = self.position(facts.grid, self.value)
        if smallest is None or want is None:
            return False
        got = self.position(facts.grid, smallest)
        assert got is not None
        return abs(got - want) <= self.steps and self.few_below(facts)


@dataclass(frozen=True)
class Check:
    """One test of one fact: ``fact`` names it in the facts mapping, ``label`` in words."""

    fact: str
    label: str
    test: Test

    def text(self) -> str:
        return f"{self.label} {self.test.text()}".strip()


@dataclass(frozen=True)
class Judgement:
    """A rule applied to facts: the verdict and which checks failed."""

    good: bool
    comparable: bool
    failed: tuple[str, ...] = field(default_factory=tuple)  # texts of the failed checks


@dataclass(frozen=True)
class Rule:
    """A claim's verdict rule: every check must pass (docs/paper.md#rules)."""

    checks: tuple[Check, ...]
    note: str = ""  # said after the checks (e.g. which scale a table entry uses)

    @property
    def text(self) -> str:
        out = "; and ".join(c.text() for c in self.checks)
        return f"{out} ({self.note})" if self.note else out

    def judge(self, facts: Mapping[str, Any]) -> Judgement:
        """Apply every check to ``facts`` (a missing fact makes the claim not comparable)."""
        missing = [c.fact for c in self.checks if c.fact not in facts or facts[c.fact] is None]
        if missing:
            return Judgement(False, False, tuple(missing))
        failed = tuple(c.text() for c in self.checks if not c.test.passes(facts[c.fact]))
        return Judgement(not failed, True, failed)


def _smallest(variant: str, value: float) -> Check:
    return Check(variant, f"{variant}: the smallest forming St_L", SmallestStL(value))


def _trend(dim: str, name: str, sign: int, region: str = "") -> Check:
    label = "D_peak" if name == "D_peak_km" else "Mdot"
    where = f"{region}: " if region else ""
    return Check(f"{region}{dim}:{name}", f"{where}log {label} per step up in {dim}:", Sign(sign))


KM, CM = " km", " cm"

#: Every claim's rule, by claim id (docs/paper.md#rules lists the same texts).
RULES: dict[str, Rule] = {
    "C1": Rule((_smallest("nominal", 0.01),)),
    "C2": Rule(
        (
            _smallest("relaxed", 0.005),
            Check("median_D", "the median D_peak at that St_L", InRange(None, 20.0, " km")),
        ),
        note="≲ 10 km read as at most a factor 2 above 10 km",
    ),
    "C3": Rule((_trend("St_L", "D_peak_km", 1),)),
    "C4": Rule((_trend("alpha", "D_peak_km", 1), _trend("alpha", "Mdot_ratio", -1))),
    "C5": Rule((_trend("F_beta", "D_peak_km", 1), _trend("F_beta", "Mdot_ratio", -1))),
    "C6": Rule(
        (
            Check("median_D", "the median D_peak of 1-10 cm particles", InRange(10.0, 100.0, KM)),
            Check("median_r", "the median radius of 70-150 km peaks", WithinFactor(20.0, 2.0, CM)),
        )
    ),
    "C7": Rule((_smallest("nominal", 0.005), _smallest("relaxed", 0.005))),
    "C8": Rule(
        (Check("shares", "the outer share of forming peaks >= 100 km", Exceeds("the inner one")),)
    ),
    "C9": Rule(
        (
            _trend("alpha", "D_peak_km", 1),
            _trend("alpha", "Mdot_ratio", -1),
            _trend("F_beta", "D_peak_km", 1),
            _trend("F_beta", "Mdot_ratio", -1),
        )
    ),
    "C10": Rule(
        (
            Check(
                "nominal_count", "nominal: the number of forming combinations", InRange(None, 0.0)
            ),
            _smallest("relaxed", 0.01),
        )
    ),
    "C11": Rule(
        (Check("median_D", "the median D_peak of 0.1-5 cm particles", InRange(10.0, 100.0, " km")),)
    ),
    "C12": Rule(
        (
            Check("nominal", "nominal: the smallest forming D_peak", WithinFactor(10.0, 2.0, KM)),
            Check("relaxed", "relaxed: the smallest forming D_peak", WithinFactor(3.0, 2.0, KM)),
        )
    ),
    "C13": Rule(
        (
            Check("share", "the share of forming peaks within 10-500 km", InRange(0.5, None)),
            Check("largest", "the largest forming D_peak", InRange(100.0, 1000.0, " km")),
        )
    ),
    "C14": Rule(
        (
            Check(
                "small_count",
                "nominal: the number of forming combinations at St_L <= 0.0025",
                InRange(None, 0.0),
            ),
        )
    ),
    "C15": Rule(
        (
            Check(
                "fig9_peak",
                "Fig. 9 case: the share of I_P above Phi_limit at the peak level",
                InRange(None, 10.0, " %", strict_hi=True),
            ),
            Check(
                "median_peak",
                "over all forming combinations: the median share of I_P above "
                "Phi_limit at the peak level",
                InRange(None, 10.0, " %", strict_hi=True),
            ),
        )
    ),
    "C16": Rule(
        (
            Check(
                "best",
                "the largest C exceeded by 1 % of the particles (Table 3 radii and alpha, "
                "100 and 1000 km)",
                InRange(10.0, None),
            ),
        )
    ),
    "C17": Rule(
        (
            Check(
                "top", "at 0.1 cm, the largest C exceeded by 1 % at 50-1000 km", InRange(None, 20.0)
            ),
        ),
        note="a factor 2 on 10",
    ),
    "C18": Rule(
        (Check("worst", "the worst entry's ratio to the paper's", WithinFactor(1.0, 1.3)),),
        note="the paper rounds to two digits",
    ),
    "C19": Rule(
        (
            Check("mid_lo", "30-50 %: the smallest C", InRange(1.0, None)),
            Check("mid_hi", "30-50 %: the largest C", InRange(None, 12.0)),
            Check("tail_lo", "1 %: the smallest C", InRange(5.0, None)),
            Check("tail_hi", "1 %: the largest C", InRange(None, 160.0)),
        ),
        note="each range within a factor 2 of the paper's 2-6 and 10-80",
    ),
    "C20": Rule(
        (
            Check("N_peak", "the closest combination's peak level", InRange(18.0, 18.0)),
            Check("D", "its D_peak", WithinFactor(29.5, 2.0, KM)),
        ),
        note="the closest: among the inner nominal forming combinations at St_L = 0.04, the peak "
        "level nearest 18, then the D_peak nearest 29.5 km",
    ),
    "C21": Rule(
        (
            Check(
                "r_min",
                "inner, nominal: the smallest forming particle radius",
                InRange(0.5, None, CM),
            ),
        ),
        note="at least cm size read as a factor 2 on 1 cm",
    ),
    "C22": Rule(
        (
            Check(
                "r_ratio",
                "inner: the smallest forming particle radius, relaxed over nominal,",
                WithinFactor(1.0, 2.0),
            ),
            Check(
                "D_min",
                "the nominal smallest forming D_peak",
                Exceeds("the relaxed one (relaxing changes the size)"),
            ),
        )
    ),
    "C23": Rule(
        (
            Check(
                "floor_trend",
                "inner, nominal: log of the smallest forming D_peak per step up in F_beta:",
                Sign(1),
            ),
            Check(
                "phi2_ratio",
                "at the smallest forming body's peak level, Phi_2 / Phi_1(S_min)",
                InRange(1.0, None),
            ),
        )
    ),
    "C24": Rule(
        (
            Check(
                "share",
                "outer: the share of forming peaks >= 100 km with F_rho >= 10 and A/A_o >= 10",
                InRange(0.5, None),
            ),
        ),
        note="mostly: at least half",
    ),
    "C25": Rule(
        (
            Check(
                "r_max",
                "outer, F_rho = 0.3: the largest particle radius of the St_L grid",
                WithinFactor(0.15, 2.0, CM),
            ),
            Check("r_min", "the smallest", InRange(None, 0.1, CM, strict_hi=True)),
            Check("low_A", "relaxed: forming combinations with A/A_o <= 3", FewToNo()),
            Check(
                "high_A", "relaxed: forming combinations with A/A_o 10 or 30", InRange(1.0, None)
            ),
        )
    ),
    "C26": Rule(
        (
            Check(
                "p05",
                "the 5th percentile of Mdot_pa/Mdot_goal over every trusted peak of both runs",
                WithinFactor(1e-2, 10.0),
            ),
            Check("p95", "the 95th percentile", WithinFactor(1e2, 10.0)),
        ),
        note="about two orders of magnitude either side of the goal, about read as a factor 10",
    ),
    "C27": Rule(
        tuple(
            Check(key, label, WithinFactor(value, 1.3, " g/cm^2"))
            for key, label, value in (
                ("inner_lo", "3 AU, 5 M_earth budget:", 3.5),
                ("inner_hi", "3 AU, 250 M_earth:", 180.0),
                ("inner_mmsn", "3 AU, MMSN:", 3.3),
                ("outer_lo", "25 AU, 10 M_earth:", 0.14),
                ("outer_hi", "25 AU, 2000 M_earth:", 26.0),
                ("outer_mmsn", "25 AU, MMSN:", 0.14),
            )
        ),
        note="the solids surface density A sigma; a factor 1.3 for the paper's rounding, as C18",
    ),
    "C28": Rule(
        (
            Check(
                "outside",
                "of the 48 TC entries of Table 3 (b, c), those more than a factor 1.1 outside the "
                "project's values at the two ends of their scale range",
                InRange(None, 0.0),
            ),
        ),
        note="a factor 1.1 for the paper's two-digit rounding and Monte-Carlo noise; every entry "
        "with the project's beside it on the page",
    ),
    "C29": Rule(
        tuple(
            Check(key, label, WithinFactor(value, 2.0))
            for key, label, value in (
                ("total50_lo", "1.5-2.6 cm, 50 %: the smallest total", 30.0),
                ("total50_hi", "the largest", 240.0),
                ("total30_lo", "30 %: the smallest total", 60.0),
                ("total30_hi", "the largest", 500.0),
                ("total1_lo", "1 %: the smallest total", 1000.0),
                ("total1_hi", "the largest", 3000.0),
                ("tc1_lo", "1 %: the smallest TC factor", 10.0),
                ("tc1_hi", "the largest", 80.0),
            )
        ),
        note="totals: settling x 10 x TC; both scale ranges at both ends, both alpha",
    ),
}


def rule_table_rows() -> list[tuple[str, str]]:
    """``(claim id, rule text)`` of every claim, in order (docs/paper.md#rules)."""
    return [(cid, rule.text) for cid, rule in RULES.items()]


__all__ = [
    "FEW_COUNT",
    "FEW_SHARE",
    "GRID_STEPS",
    "RESOLVED_SAMPLES",
    "RULES",
    "Check",
    "Exceeds",
    "FewToNo",
    "InRange",
    "Judgement",
    "Rule",
    "Sign",
    "SmallestFacts",
    "SmallestStL",
    "WithinFactor",
    "rule_table_rows",
]
