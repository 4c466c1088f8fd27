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
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import cast

import numpy as np
import xarray as xr

from pipeline.store.reader import RunReader
from pipeline.store.vocabulary import ST_L_DIM

REPRODUCED, DIFFERS, NOT_COMPARABLE = "reproduced", "differs", "not comparable"


@dataclass(frozen=True)
class Runs:
    """The runs the claims are checked on (``None``: not available)."""

    inner: RunReader | None = None
    outer: RunReader | None = None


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


@dataclass(frozen=True)
class Claim:
    """What a claim says before it is checked: its id, HC20's section, the statement in our
    words and HC20's value; :meth:`judged` and :meth:`missing` make its :class:`ClaimResult`."""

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

    def judged(
        self, value: str, good: bool, rule: str, reason: str, runs: tuple[str, ...] = ()
    ) -> ClaimResult:
        """Reproduced when ``good``; otherwise differs, for ``reason`` (dropped when good)."""
        return self.result(
            value, REPRODUCED if good else DIFFERS, rule, "" if good else reason, runs
        )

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


def smallest_claim(
    claim: Claim, reader: RunReader, expected: dict[str, float], **selectors: object
) -> ClaimResult:
    """A "smallest forming ``St_L``" claim: reproduced when every threshold variant of
    ``expected`` has the same smallest forming grid value as the paper."""
    found = {t: smallest_forming_St_L(reader, t, **selectors) for t in expected}
    ok = all(found[t] is not None and math.isclose(found[t], v) for t, v in expected.items())  # type: ignore[arg-type]
    parts = []
    for t in expected:
        text = f"{t}: {fmt(found[t])}"
        if found[t] is not None:
            ok_t = forming_mask(reader, threshold=t, St_L=found[t], **selectors)["ok"]
            text += f" ({int(ok_t.sum())} combinations form there)"
        parts.append(text)
    value = ", ".join(parts)
    paper = ", ".join(f"{t}: {fmt(v)}" for t, v in expected.items())
    reason = ""
    if not ok:
        examples = []
        for t in expected:
            if found[t] is not None and not math.isclose(found[t], expected[t]):  # type: ignore[arg-type]
                rows = reader.forming_combinations(
                    mdot_ratio=(1e-2, 1e2), threshold=t, St_L=found[t], **selectors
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
        reason = (
            "the smallest St_L at which some combination forms (inside the budget, trusted peak, "
            "rate within 1e-2..1e2; docs/paper.md#forming) is not the paper's"
            + (": it hangs on " + "; ".join(examples) if examples else "")
            + "".join(f"; {m}" for m in missed if m)
            + ". A smallest-St_L statement rests on the few combinations at the edge of the "
            "grid, so a small difference of a threshold or of the rate moves it by a grid step."
        )
    return replace(claim, paper=paper).result(
        value, REPRODUCED if ok else DIFFERS, "the same St_L grid value", reason, names(reader)
    )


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
    up), all of which must hold in every reader."""
    parts, ok = [], True
    for reader in readers:
        for dim, name, sign in checks:
            median, pairs = trend(reader, dim, name)
            good = pairs > 0 and np.sign(median) == sign
            ok &= bool(good)
            label = "D_peak" if name == "D_peak_km" else "Mdot"
            parts.append(
                f"{reader.region.name}: d log {label} per step up in {dim} = {fmt(median, 2)} "
                f"({pairs} pairs)"
            )
    return claim.judged(
        "; ".join(parts), ok,
        "the sign of the median change of log D_peak (log Mdot) over pairs of combinations that "
        "differ only in that parameter (neighbouring values) and both form",
        "the median change over pairs has the other sign (or no pairs form)", names(*readers),
    )  # fmt: skip
