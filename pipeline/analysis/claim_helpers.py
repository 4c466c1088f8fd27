"""What every claim of :mod:`pipeline.analysis.claims` shares: the result type, the verdicts and
the helpers that read forming combinations and judge a claim.

"Forms" everywhere is the reader's ``forming`` (:mod:`pipeline.model.forming`,
docs/thresholds.md#forming: an admissible peak with a rate in the run's plausible band).
Trends are judged on
pairs of combinations that differ only in the parameter in question (neighbouring values of it)
and both form: the median change of ``log D_peak`` (or ``log Mdot``) per pair.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import cast

import numpy as np
import xarray as xr

from pipeline.analysis.verdict_rules import (
    RESOLVED_SAMPLES,
    RULES,
    Check,
    Rule,
    SmallestFacts,
    SmallestStL,
)
from pipeline.store.reader import RunReader
from pipeline.store.vocabulary import ST_L_DIM

REPRODUCED, DIFFERS, NOT_COMPARABLE = "reproduced", "differs", "not comparable"


@dataclass(frozen=True)
class Runs:
    """The runs the claims are checked on (``None``: not available).

    ``above_limit`` (by role, ``"inner"``/``"outer"``): the part of each level's ``I_P`` above
    the mass-loading limit, dims of the results' ``I_P`` (:mod:`pipeline.analysis.reevaluation`);
    computed from the run's cube when not given (C15 needs it).
    """

    inner: RunReader | None = None
    outer: RunReader | None = None
    above_limit: Mapping[str, xr.DataArray] | None = None


@dataclass(frozen=True)
class ClaimResult:
    """One claim checked: what HC20 says, what the project gives, and the verdict."""

    id: str
    where: str  # HC20 section / figure
    statement: str  # the claim, in our words
    paper: str  # HC20's value
    value: str  # the project's value
    verdict: str
    rule: str  # how the verdict is decided
    reason: str = ""  # why it differs, or why it cannot be compared
    runs: tuple[str, ...] = field(default_factory=tuple)
    # smallest-St_L claims: the expected HC20 Monte-Carlo samples of the deciding combinations,
    # and whether the verdict rests on combinations HC20 could not resolve (docs/paper.md#rules)
    detectability: str = ""
    unresolved: bool = False
    beside: tuple[str, ...] = ()  # facts reported in the row, each on its own line, not judged


@dataclass(frozen=True)
class Claim:
    """What a claim says before it is checked: its id, HC20's section, the statement in our
    words and HC20's value; :meth:`ruled` and :meth:`missing` make its :class:`ClaimResult`."""

    id: str
    where: str
    statement: str
    paper: str

    def result(
        self, value: str, verdict: str, rule: str, reason: str = "", runs: tuple[str, ...] = ()
    ) -> ClaimResult:
        """The checked claim with its verdict as given."""
        return ClaimResult(
            self.id, self.where, self.statement, self.paper, value, verdict, rule, reason, runs
        )

    def ruled(
        self,
        value: str,
        facts: Mapping[str, object],
        reason: str = "",
        runs: tuple[str, ...] = (),
        rule: Rule | None = None,
    ) -> ClaimResult:
        """The verdict of the claim's rule (:data:`pipeline.analysis.verdict_rules.RULES`, or
        ``rule``) applied to ``facts``: reproduced when every check passes; otherwise differs,
        the failed checks first in the reason; not comparable when a fact is missing."""
        rule = rule or RULES[self.id]
        judged = rule.judge(facts)
        if not judged.comparable:
            return self.result(
                value, NOT_COMPARABLE, rule.text,
                f"no value for {', '.join(judged.failed)} on these runs", runs,
            )  # fmt: skip
        if judged.good:
            return self.result(value, REPRODUCED, rule.text, "", runs)
        failed = "not met: " + "; ".join(judged.failed) + "."
        return self.result(value, DIFFERS, rule.text, f"{failed} {reason}".strip(), runs)

    def missing(self, run: str) -> ClaimResult:
        """Not comparable: the ``run`` sweep is not among the runs given."""
        return self.result(
            "–", NOT_COMPARABLE, "needs the " + run + " sweep",
            reason=f"the {run} sweep is not among the runs given",
        )  # fmt: skip


# ---------------------------------------------------------------- helpers on the stored results


def forming_mask(reader: RunReader, **selectors: object) -> xr.Dataset:
    """The reader's peaks at ``selectors`` with ``ok``: ``forming`` (docs/thresholds.md#forming)."""
    peaks = reader.peaks(**selectors)
    peaks["ok"] = peaks["forming"]
    return peaks


def smallest_forming_St_L(reader: RunReader, threshold: str, **selectors: object) -> float | None:
    """The smallest ``St_L`` at which any combination forms, or ``None``."""
    if threshold not in reader.axes["threshold"]:
        return None
    ok = forming_mask(reader, threshold=threshold, **selectors)["ok"]
    others = [d for d in ok.dims if d != ST_L_DIM]
    any_ok = ok.any(others) if others else ok
    found = [float(s) for s, v in zip(ok[ST_L_DIM].values, any_ok.values, strict=True) if v]
    return min(found) if found else None


def forming_values(reader: RunReader, name: str, **selectors: object) -> np.ndarray:
    """``name`` (e.g. ``D_peak_km``) of every combination that forms, flat."""
    peaks = forming_mask(reader, **selectors)
    values = peaks[name].where(peaks["ok"]).values.ravel()
    return values[np.isfinite(values)]


def trend(reader: RunReader, dim: str, name: str, **selectors: object) -> tuple[float, int]:
    """Median change of ``log10 name`` per step up in ``dim`` over pairs of neighbouring values
    that both form (all other parameters equal), and the number of pairs (0: none)."""
    peaks = forming_mask(reader, **selectors)
    if dim not in peaks.dims or peaks.sizes[dim] < 2:
        return math.nan, 0
    peaks = peaks.sortby(dim)
    value = cast(xr.DataArray, np.log10(peaks[name].where(peaks["ok"])))
    steps = value.diff(dim, label="upper")
    finite = steps.values[np.isfinite(steps.values)]
    if not finite.size:
        return math.nan, 0
    return float(np.median(finite)), int(finite.size)


def fmt(x: float | None, digits: int = 3) -> str:
    """A value as the page prints it (``none`` for a missing or NaN one)."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "none"
    return f"{x:.{digits}g}"


def km(x: float) -> str:
    """A diameter [km] as the page prints it (``none`` for NaN)."""
    return "none" if math.isnan(x) else f"{x:.3g} km"


def names(*readers: RunReader | None) -> tuple[str, ...]:
    """The names of the runs a claim was checked on."""
    return tuple(r.name for r in readers if r is not None)


def smallest_facts(reader: RunReader, threshold: str, **selectors: object) -> SmallestFacts | None:
    """The forming and in-budget counts per ``St_L`` of one threshold variant (``None``: the
    run has no such variant)."""
    if threshold not in reader.axes["threshold"]:
        return None
    peaks = forming_mask(reader, threshold=threshold, **selectors)
    others = [d for d in peaks["ok"].dims if d != ST_L_DIM]
    forming = peaks["ok"].sum(others) if others else peaks["ok"].astype(int)
    budget = peaks["in_budget"].sum(others) if others else peaks["in_budget"].astype(int)
    st = [float(v) for v in peaks[ST_L_DIM].values]
    return SmallestFacts(
        tuple(sorted(st)),
        {s: int(n) for s, n in zip(st, forming.values, strict=True)},
        {s: int(n) for s, n in zip(st, budget.values, strict=True)},
    )


#: HC20 Table 2: ``(St_L values, N_max, N_p, cascades)`` of each Monte-Carlo run
#: (docs/model.md#monte-carlo).
HC20_TABLE2: tuple[tuple[tuple[float, ...], int, int, float], ...] = (
    ((0.16, 0.08, 0.04, 0.02, 0.01, 0.005, 0.0025), 30, 10, 256e6),
    ((0.005, 0.0025), 30, 20, 160e3),
    ((0.16, 0.08, 0.04, 0.02, 0.01, 0.005, 0.0025, 0.0001), 60, 20, 50e3),
)


def hc20_samples(St_L: float, N: int) -> float:
    """Values HC20 binned at level ``N`` for ``St_L``: the largest of its Table 2 runs that
    reach ``N``, ``cascades 2^min(N, N_p + 1)`` (the pruning of docs/model.md#monte-carlo);
    NaN for a ``St_L`` Table 2 does not have."""
    best = math.nan
    for values, n_max, n_p, cascades in HC20_TABLE2:
        if n_max >= N and any(math.isclose(St_L, v) for v in values):
            n = cascades * 2.0 ** min(N, n_p + 1)
            best = n if math.isnan(best) else max(best, n)
    return best


def expected_hc20_samples(
    reader: RunReader, threshold: str, St_L: float, **selectors: object
) -> list[tuple[str, float]]:
    """The forming combinations of ``threshold`` at ``St_L``, each with its expected number of
    HC20 Monte-Carlo samples in the forming region at its peak level, ``I_P,peak`` times
    :func:`hc20_samples`, largest first (``(label, expected samples)``)."""
    rows = reader.forming_combinations(None, threshold=threshold, St_L=St_L, **selectors)
    rows = rows[rows["forming"] & ~rows["over_mass_limit"]]
    out = []
    for r in rows.itertuples():
        label = (
            f"alpha={r.alpha:g} F_rho={r.F_rho:g} A/A_o={r.A_ratio:g} F_beta={r.F_beta:g} "
            f"(Mdot ratio {r.Mdot_ratio:.2g}, I_P,peak {r.I_P_peak:.2g} at N={int(r.N_peak)})"
        )
        out.append((label, float(r.I_P_peak) * hc20_samples(St_L, int(r.N_peak))))
    return sorted(out, key=lambda x: -x[1] if math.isfinite(x[1]) else math.inf)


def detectability(
    reader: RunReader, found: Mapping[str, float | None], **selectors: object
) -> tuple[str, bool]:
    """The page's detectability line of a smallest-``St_L`` claim: per variant, the deciding
    combinations (those forming at the project's smallest forming ``St_L``), the most
    HC20-visible of them and its expected samples; and whether every variant's deciding
    combinations fall below :data:`~pipeline.analysis.verdict_rules.RESOLVED_SAMPLES` for some
    variant (the verdict then rests on what HC20 could not have resolved)."""
    parts, unresolved = [], False
    for t, st in found.items():
        if st is None:
            parts.append(f"{t}: nothing forms")
            continue
        rows = expected_hc20_samples(reader, t, st, **selectors)
        if not rows:
            continue
        label, best = rows[0]
        below = math.isfinite(best) and best < RESOLVED_SAMPLES
        unresolved |= below
        parts.append(
            f"{t} St_L={st:g}: {len(rows)} deciding combination(s); the most visible, {label}, "
            f"expects {best:.2g} HC20 samples in its forming region at the peak"
            + (f" (< {RESOLVED_SAMPLES:g}: below what HC20 could resolve)" if below else "")
        )
    return "; ".join(parts), unresolved


def smallest_claim(
    claim: Claim,
    reader: RunReader,
    expected: dict[str, float],
    rule: Rule | None = None,
    **selectors: object,
) -> ClaimResult:
    """A "smallest forming ``St_L``" claim judged by its rule (the claim's rule of
    :data:`~pipeline.analysis.verdict_rules.RULES`, or ``rule``; for an id without one, one
    :class:`~pipeline.analysis.verdict_rules.SmallestStL` check per variant of ``expected``):
    within one grid step of the paper's value, few to no forming below it."""
    if rule is None:
        rule = RULES.get(claim.id) or Rule(
            tuple(
                Check(t, f"{t}: the smallest forming St_L", SmallestStL(v))
                for t, v in expected.items()
            )
        )
    facts = {t: smallest_facts(reader, t, **selectors) for t in expected}
    found = {t: (f.smallest if f is not None else None) for t, f in facts.items()}
    parts = []
    for t in expected:
        text = f"{t}: {fmt(found[t])}"
        f = facts[t]
        if f is not None and found[t] is not None:
            st = found[t]
            assert st is not None
            text += f" ({f.forming[st]} of {f.in_budget[st]} in-budget combinations form there)"
        parts.append(text)
    value = ", ".join(parts)
    paper = ", ".join(f"{t}: {fmt(v)}" for t, v in expected.items())
    examples = []
    for t in expected:
        st = found[t]
        if st is not None and not math.isclose(st, expected[t]):
            rows = reader.forming_combinations(
                mdot_ratio=(1e-2, 1e2), threshold=t, St_L=st, **selectors
            )
            rows = rows[~rows["over_mass_limit"]]
            examples += [
                f"{t} St_L={r.St_L:g} alpha={r.alpha:g} F_rho={r.F_rho:g} "
                f"A/A_o={r.A_ratio:g} F_beta={r.F_beta:g} (Mdot ratio {r.Mdot_ratio:.2g})"
                for r in rows.head(2).itertuples()
            ]
    missed = [
        _why_none_forms(reader, t, expected[t], **selectors)
        for t in expected
        if found[t] is None or found[t] > expected[t]  # type: ignore[operator]
    ]
    reason = ""
    if examples or any(missed):
        reason = (
            "the project's smallest forming St_L (inside the budget, trusted peak, rate within "
            "1e-2..1e2; docs/paper.md#forming) is not the paper's"
            + (": it hangs on " + "; ".join(examples) if examples else "")
            + "".join(f"; {m}" for m in missed if m)
            + ". A smallest-St_L statement rests on the few combinations at the edge of the "
            "grid, so a small difference of a threshold or of the rate moves it by a grid step."
        )
    result = replace(claim, paper=paper).ruled(value, facts, reason, names(reader), rule)
    text, unresolved = detectability(reader, found, **selectors)
    if result.verdict == REPRODUCED:  # the explanation is said where the verdict differs only
        result = replace(result, reason="")
    return replace(result, detectability=text, unresolved=unresolved)


def _why_none_forms(reader: RunReader, threshold: str, St_L: float, **selectors: object) -> str:
    """Why nothing forms (``threshold``) at the paper's ``St_L``: how many combinations there
    have a trusted peak and their highest rate, and how many have peaks only above the
    mass-loading limit (since evaluation version 2 those have no peak; docs/thresholds.md);
    ``""`` when ``St_L`` is not in the run's grid."""
    at = [s for s in reader.St_L if math.isclose(s, St_L)]
    if not at or threshold not in reader.axes["threshold"]:
        return ""
    peaks = forming_mask(reader, threshold=threshold, St_L=at[0], **selectors)
    trusted = peaks["forms"] & peaks["in_budget"]
    rates = peaks["Mdot_ratio"].where(trusted).values
    rates = rates[np.isfinite(rates)]
    top = f", the highest rate {float(rates.max()):.2g}" if rates.size else ""
    n_over = int(peaks["over_mass_limit"].sum())
    return (
        f"at {threshold} St_L={St_L:g}, {int(trusted.sum())} combinations have a trusted peak"
        f"{top} (outside 1e-2..1e2), and {n_over} have their IMF peak only above the "
        "mass-loading limit (not counted; docs/thresholds.md#peak-rule)"
    )


def trend_claim(
    claim: Claim, readers: Sequence[RunReader], checks: Sequence[tuple[str, str, int]]
) -> ClaimResult:
    """A trend claim; ``checks``: (dimension, variable, expected sign of d log variable / step
    up). The facts are the median steps and pair counts (keys ``"dim:variable"``), judged by the
    claim's rule (pairs of combinations that differ only in that parameter, neighbouring values,
    both forming); one reader (the claims check each region on its own)."""
    parts, facts = [], {}
    for reader in readers:
        for dim, name, _sign in checks:
            median, pairs = trend(reader, dim, name)
            facts[f"{dim}:{name}"] = (median, pairs)
            label = "D_peak" if name == "D_peak_km" else "Mdot"
            parts.append(
                f"{reader.region.name}: d log {label} per step up in {dim} = {fmt(median, 2)} "
                f"({pairs} pairs)"
            )
    return claim.ruled(
        "; ".join(parts), facts,
        "the median change over pairs has the other sign (or no pairs form)", names(*readers),
    )  # fmt: skip
