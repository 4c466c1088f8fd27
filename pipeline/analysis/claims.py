"""HC20's claims C1-C19 (docs/paper.md#claims), one function each, checked on the project's runs.

Every function takes :class:`Runs` (the inner and outer sweeps, either may be missing) and returns
a :class:`ClaimResult`: the project's value as text, the paper's value, a verdict
(:data:`REPRODUCED`, :data:`DIFFERS`, :data:`NOT_COMPARABLE`), the rule the verdict follows
(printed on the paper page) and, where the project differs, the reason.

"Forms" everywhere is :func:`pipeline.analysis.forming.forms_in_hc20_sense`. Trends (C3-C5, C9)
are judged on pairs of combinations that differ only in the parameter in question (neighbouring
values of it) and both form: the median change of ``log D_peak`` (or ``log Mdot``) per pair.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import cast

import numpy as np
import xarray as xr

from pipeline.analysis.forming import forms_in_hc20_sense
from pipeline.model import concentration, drag, nebula, thresholds
from pipeline.model.concentration_query import exact_c_marginal
from pipeline.model.constants import KM
from pipeline.model.grid import BinGrid
from pipeline.store.reader import RunReader

log = logging.getLogger(__name__)

REPRODUCED, DIFFERS, NOT_COMPARABLE = "reproduced", "differs", "not comparable"
#: HC20 §3.5 evaluates concentrations at 3 AU with ten times the MMSN gas.
CONCENTRATION_F_RHO = 10.0
#: Table 3's particle radii [cm] and turbulence parameters.
TABLE3_RADII_CM = (0.1, 1.5, 2.6, 11.0)
TABLE3_ALPHA = (1e-4, 3e-3)
#: Table 3 (a): total enhancement (settling x A/A_o = 10) per radius, for the two alpha.
TABLE3A = {0.1: (13.0, 10.0), 1.5: (50.0, 13.0), 2.6: (72.0, 16.0), 11.0: (200.0, 38.0)}
#: Grid of the exact C marginals of the concentration claims (the paper's 2000 bins).
CONCENTRATION_GRID = BinGrid()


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


# ---------------------------------------------------------------- helpers on the stored results


def forming_mask(reader: RunReader, **selectors: object) -> xr.Dataset:
    """The reader's peaks at ``selectors`` with ``ok``: forms in HC20's sense."""
    peaks = reader.peaks(**selectors)
    peaks["ok"] = forms_in_hc20_sense(
        peaks["in_budget"], peaks["forms"], peaks["over_mass_limit"], peaks["Mdot_ratio"]
    )
    return peaks


def smallest_forming_St_L(reader: RunReader, threshold: str, **selectors: object) -> float | None:
    """The smallest ``St_L`` at which any combination forms, or ``None``."""
    if threshold not in reader.axes["threshold"]:
        return None
    ok = forming_mask(reader, threshold=threshold, **selectors)["ok"]
    others = [d for d in ok.dims if d != "St_L"]
    any_ok = ok.any(others) if others else ok
    found = [float(s) for s, v in zip(ok["St_L"].values, any_ok.values, strict=True) if v]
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


def _fmt(x: float | None, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "none"
    return f"{x:.{digits}g}"


def _km(x: float) -> str:
    return "none" if math.isnan(x) else f"{x:.3g} km"


def _missing(claim: str, where: str, statement: str, paper: str, run: str) -> ClaimResult:
    return ClaimResult(
        claim, where, statement, paper, "–", NOT_COMPARABLE, "needs the " + run + " sweep",
        reason=f"the {run} sweep is not among the runs given",
    )  # fmt: skip


def _names(*readers: RunReader | None) -> tuple[str, ...]:
    return tuple(r.name for r in readers if r is not None)


def _smallest_claim(
    claim: str,
    where: str,
    statement: str,
    reader: RunReader,
    expected: dict[str, float],
    **selectors: object,
) -> ClaimResult:
    found = {t: smallest_forming_St_L(reader, t, **selectors) for t in expected}
    ok = all(found[t] is not None and math.isclose(found[t], v) for t, v in expected.items())  # type: ignore[arg-type]
    parts = []
    for t in expected:
        text = f"{t}: {_fmt(found[t])}"
        if found[t] is not None:
            ok_t = forming_mask(reader, threshold=t, St_L=found[t], **selectors)["ok"]
            text += f" ({int(ok_t.sum())} combinations form there)"
        parts.append(text)
    value = ", ".join(parts)
    paper = ", ".join(f"{t}: {_fmt(v)}" for t, v in expected.items())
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
        reason = (
            "the smallest St_L at which some combination forms (inside the budget, trusted peak, "
            "rate within 1e-2..1e2; docs/paper.md#forming) is not the paper's"
            + (": it hangs on " + "; ".join(examples) if examples else "")
            + ". A smallest-St_L statement rests on the few combinations at the edge of the "
            "grid, so a small difference of a threshold or of the rate moves it by a grid step."
        )
    return ClaimResult(
        claim, where, statement, paper, value, REPRODUCED if ok else DIFFERS,
        "the same St_L grid value", reason, _names(reader),
    )  # fmt: skip


# ---------------------------------------------------------------- the claims


def claim_c1(runs: Runs) -> ClaimResult:
    what = "inner, nominal thresholds: the smallest St_L that forms planetesimals"
    if runs.inner is None:
        return _missing("C1", "§3.1, Fig. 5", what, "0.01", "inner")
    return _smallest_claim("C1", "§3.1, Fig. 5", what, runs.inner, {"nominal": 0.01})


def claim_c2(runs: Runs) -> ClaimResult:
    what = "inner, relaxed thresholds: smallest forming St_L 0.005, small bodies (≲ 10 km) there"
    if runs.inner is None:
        return _missing("C2", "§3.1, Fig. 5", what, "0.005; ≲ 10 km", "inner")
    base = _smallest_claim("C2", "§3.1, Fig. 5", what, runs.inner, {"relaxed": 0.005})
    st = smallest_forming_St_L(runs.inner, "relaxed")
    D = (
        forming_values(runs.inner, "D_peak_km", threshold="relaxed", St_L=st)
        if st
        else np.array([])
    )
    median = float(np.median(D)) if len(D) else math.nan
    small = bool(len(D)) and median <= 20.0
    verdict = REPRODUCED if base.verdict == REPRODUCED and small else DIFFERS
    reason = base.reason
    if not small and not reason:
        reason = (
            f"at St_L = {_fmt(st)} the forming peaks have a median D_peak of {_fmt(median)} km; "
            "the size floor set by the ram-pressure threshold depends on F_beta "
            "(docs/paper.md#claims, C12)"
        )
    return ClaimResult(
        "C2", "§3.1, Fig. 5", what, "relaxed: 0.005; ≲ 10 km",
        f"{base.value}; median D_peak there {_fmt(median)} km ({len(D)} forming)", verdict,
        "the same St_L grid value, and median D_peak <= 20 km (a factor 2 on 10 km)", reason,
        _names(runs.inner),
    )  # fmt: skip


def _trend_claim(
    claim: str,
    where: str,
    statement: str,
    paper: str,
    readers: Sequence[RunReader],
    checks: Sequence[tuple[str, str, int]],
) -> ClaimResult:
    """``checks``: (dimension, variable, expected sign of d log variable / step up)."""
    parts, ok = [], True
    for reader in readers:
        for dim, name, sign in checks:
            median, pairs = trend(reader, dim, name)
            good = pairs > 0 and np.sign(median) == sign
            ok &= bool(good)
            label = "D_peak" if name == "D_peak_km" else "Mdot"
            parts.append(
                f"{reader.region.name}: d log {label} per step up in {dim} = {_fmt(median, 2)} "
                f"({pairs} pairs)"
            )
    reason = "" if ok else "the median change over pairs has the other sign (or no pairs form)"
    return ClaimResult(
        claim, where, statement, paper, "; ".join(parts), REPRODUCED if ok else DIFFERS,
        "the sign of the median change of log D_peak (log Mdot) over pairs of combinations that "
        "differ only in that parameter (neighbouring values) and both form",
        reason, _names(*readers),
    )  # fmt: skip


def claim_c3(runs: Runs) -> ClaimResult:
    what = "larger particles (larger St_L) make larger planetesimals"
    if runs.inner is None:
        return _missing("C3", "§3.1", what, "D_peak grows with St_L", "inner")
    return _trend_claim(
        "C3", "§3.1", what, "D_peak grows with St_L", [runs.inner], [("St_L", "D_peak_km", 1)]
    )


def claim_c4(runs: Runs) -> ClaimResult:
    what = "larger alpha: slightly larger planetesimals at a lower production rate"
    if runs.inner is None:
        return _missing("C4", "§3.1, Fig. 3", what, "D up, Mdot down with alpha", "inner")
    return _trend_claim(
        "C4", "§3.1, Fig. 3", what, "D up, Mdot down with alpha", [runs.inner],
        [("alpha", "D_peak_km", 1), ("alpha", "Mdot_ratio", -1)],
    )  # fmt: skip


def claim_c5(runs: Runs) -> ClaimResult:
    what = "smaller F_beta: smaller planetesimals at a higher rate (symbols move up and left)"
    if runs.inner is None:
        return _missing("C5", "§3.1, Figs. 3-8", what, "D down, Mdot up as F_beta falls", "inner")
    return _trend_claim(
        "C5", "§3.1, Figs. 3-8", what, "D down, Mdot up as F_beta falls", [runs.inner],
        [("F_beta", "D_peak_km", 1), ("F_beta", "Mdot_ratio", -1)],
    )  # fmt: skip


def claim_c6(runs: Runs) -> ClaimResult:
    what = "1-10 cm radius particles: IMF peaks of tens of km; 100 km needs about 20 cm"
    paper = "tens of km; about 20 cm for 100 km"
    if runs.inner is None:
        return _missing("C6", "§4", what, paper, "inner")
    peaks = forming_mask(runs.inner)
    ok = peaks["ok"].values
    r = peaks["r_p_cm"].values[ok]
    D = peaks["D_peak_km"].values[ok]
    mid = (r >= 1.0) & (r <= 10.0)
    median_D = float(np.median(D[mid])) if mid.any() else math.nan
    big = (D >= 70.0) & (D <= 150.0)
    median_r = float(np.median(r[big])) if big.any() else math.nan
    good = 10.0 <= median_D < 100.0 and 10.0 <= median_r <= 40.0
    return ClaimResult(
        "C6", "§4", what, paper,
        f"median D_peak for 1-10 cm: {_fmt(median_D)} km ({int(mid.sum())} forming); median "
        f"radius for D_peak 70-150 km: {_fmt(median_r)} cm ({int(big.sum())} forming)",
        REPRODUCED if good else DIFFERS,
        "median D_peak of 1-10 cm particles in 10..100 km, and median radius of 70-150 km peaks "
        "within a factor 2 of 20 cm",
        "" if good else "the medians fall outside those ranges", _names(runs.inner),
    )  # fmt: skip


def claim_c7(runs: Runs) -> ClaimResult:
    what = "outer: the smallest St_L forming at plausible rates, both threshold variants"
    if runs.outer is None:
        return _missing("C7", "§3.2, Fig. 7", what, "0.005 (both)", "outer")
    return _smallest_claim(
        "C7", "§3.2, Fig. 7", what, runs.outer, {"nominal": 0.005, "relaxed": 0.005}
    )


def _large_fraction(reader: RunReader) -> tuple[float, int]:
    D = forming_values(reader, "D_peak_km")
    return (float((D >= 100.0).mean()) if D.size else math.nan), int(D.size)


def claim_c8(runs: Runs) -> ClaimResult:
    what = "outer: many more large planetesimals (≳ 100 km) than in the inner nebula"
    paper = "more ≳ 100 km bodies outer than inner"
    if runs.outer is None or runs.inner is None:
        return _missing("C8", "§3.2, Fig. 6", what, paper, "inner and the outer")
    f_out, n_out = _large_fraction(runs.outer)
    f_in, n_in = _large_fraction(runs.inner)
    good = n_out > 0 and (n_in == 0 or f_out > f_in)
    return ClaimResult(
        "C8", "§3.2, Fig. 6", what, paper,
        f"share of forming peaks with D_peak >= 100 km: outer {_fmt(f_out, 2)} of {n_out}, "
        f"inner {_fmt(f_in, 2)} of {n_in}",
        REPRODUCED if good else DIFFERS, "the outer share larger than the inner share",
        "" if good else "the outer nebula's share of large peaks is not larger",
        _names(runs.inner, runs.outer),
    )  # fmt: skip


def claim_c9(runs: Runs) -> ClaimResult:
    what = "outer: the alpha and F_beta trends of C4 and C5 hold"
    paper = "as C4, C5"
    if runs.outer is None:
        return _missing("C9", "§3.2", what, paper, "outer")
    return _trend_claim(
        "C9", "§3.2", what, paper, [runs.outer],
        [("alpha", "D_peak_km", 1), ("alpha", "Mdot_ratio", -1), ("F_beta", "D_peak_km", 1),
         ("F_beta", "Mdot_ratio", -1)],
    )  # fmt: skip


def claim_c10(runs: Runs) -> ClaimResult:
    what = "outer, F_rho = 0.3: nothing forms with nominal thresholds; relaxed from St_L 0.01"
    paper = "nominal: none; relaxed: smallest St_L 0.01"
    if runs.outer is None:
        return _missing("C10", "§3.2, Fig. 8", what, paper, "outer")
    if 0.3 not in [round(v, 6) for v in runs.outer.axes["F_rho"]]:
        return ClaimResult(
            "C10", "§3.2, Fig. 8", what, paper, "–", NOT_COMPARABLE,
            "needs F_rho = 0.3 in the outer sweep", "the outer run has no F_rho = 0.3",
            _names(runs.outer),
        )  # fmt: skip
    nominal = forming_mask(runs.outer, threshold="nominal", F_rho=0.3)["ok"]
    n_nominal = int(nominal.sum()) if "nominal" in runs.outer.axes["threshold"] else -1
    st = smallest_forming_St_L(runs.outer, "relaxed", F_rho=0.3)
    good = n_nominal == 0 and st is not None and math.isclose(st, 0.01)
    relaxed = runs.outer.peaks(threshold="relaxed", F_rho=0.3)
    n_peaks, n_over = int(relaxed["forms"].sum()), int(relaxed["over_mass_limit"].sum())
    reason = ""
    if not good:
        reason = (
            f"with relaxed thresholds {n_peaks} combinations have an IMF peak, {n_over} of them "
            "above the mass-loading limit (every forming level has Phi > Phi_limit), which the "
            "project does not count as forming (docs/paper.md#forming); HC20 draws such "
            "peaks in Fig. 8"
        )
    return ClaimResult(
        "C10", "§3.2, Fig. 8", what, paper,
        f"nominal: {n_nominal} forming; relaxed: smallest St_L {_fmt(st)} ({n_peaks} peaks, "
        f"{n_over} above the mass-loading limit)",
        REPRODUCED if good else DIFFERS,
        "no nominal combination forms, and the relaxed smallest St_L is the same grid value",
        reason, _names(runs.outer),
    )  # fmt: skip


def claim_c11(runs: Runs) -> ClaimResult:
    what = "outer: mm to few-cm radius particles make 10-100 km planetesimals"
    paper = "10-100 km"
    if runs.outer is None:
        return _missing("C11", "§4", what, paper, "outer")
    peaks = forming_mask(runs.outer)
    ok = peaks["ok"].values
    r, D = peaks["r_p_cm"].values[ok], peaks["D_peak_km"].values[ok]
    pick = (r >= 0.1) & (r <= 5.0)
    median = float(np.median(D[pick])) if pick.any() else math.nan
    good = 10.0 <= median <= 100.0
    return ClaimResult(
        "C11", "§4", what, paper,
        f"median D_peak for 0.1-5 cm: {_fmt(median)} km ({int(pick.sum())} forming)",
        REPRODUCED if good else DIFFERS, "the median within 10..100 km",
        "" if good else "the median lies outside 10..100 km", _names(runs.outer),
    )  # fmt: skip


def claim_c12(runs: Runs) -> ClaimResult:
    what = "the smallest planetesimal: about 10 km (nominal), about 3 km (relaxed)"
    paper = "nominal ~10 km; relaxed ~3 km"
    if runs.inner is None:
        return _missing("C12", "§3.3.1", what, paper, "inner")
    expected = {"nominal": 10.0, "relaxed": 3.0}
    found, at_one = {}, {}
    for t in expected:
        D = forming_values(runs.inner, "D_peak_km", threshold=t)
        found[t] = float(D.min()) if D.size else math.nan
        D1 = forming_values(runs.inner, "D_peak_km", threshold=t, F_beta=1.0) if (
            1.0 in runs.inner.axes["F_beta"]
        ) else np.array([])  # fmt: skip
        at_one[t] = float(D1.min()) if D1.size else math.nan
    good = all(
        math.isfinite(found[t]) and expected[t] / 2 <= found[t] <= expected[t] * 2 for t in expected
    )
    value = "; ".join(
        f"{t}: {_fmt(found[t])} km (F_beta = 1 only: {_km(at_one[t])})" for t in expected
    )
    reason = ""
    if not good:
        reason = (
            "the size floor is set by the ram-pressure threshold Phi_2, which scales with the "
            "headwind (F_beta): the smallest bodies come from the smallest F_beta of the grid, "
            "and the floor at F_beta = 1 is shown beside it (docs/model.md#thresholds)"
        )
    return ClaimResult(
        "C12", "§3.3.1", what, paper, value, REPRODUCED if good else DIFFERS,
        "the smallest forming D_peak within a factor 2 of the paper's", reason,
        _names(runs.inner),
    )  # fmt: skip


def claim_c13(runs: Runs) -> ClaimResult:
    what = "bodies form mostly within 10 to a few 100 km; the largest is a few 100 km"
    paper = "mostly 10-500 km; max a few 100 km"
    readers = [r for r in (runs.inner, runs.outer) if r is not None]
    if not readers:
        return _missing("C13", "§3.3.2", what, paper, "inner or the outer")
    D = np.concatenate([forming_values(r, "D_peak_km") for r in readers])
    share = float(((D >= 10.0) & (D <= 500.0)).mean()) if D.size else math.nan
    largest = float(D.max()) if D.size else math.nan
    good = D.size > 0 and share >= 0.5 and 100.0 <= largest <= 1000.0
    return ClaimResult(
        "C13", "§3.3.2", what, paper,
        f"{_fmt(share, 2)} of {D.size} forming peaks within 10-500 km; largest {_fmt(largest)} km",
        REPRODUCED if good else DIFFERS,
        "at least half within 10-500 km, and the largest within 100-1000 km",
        "" if good else "the share or the largest size lies outside those ranges",
        _names(*readers),
    )  # fmt: skip


def claim_c14(runs: Runs) -> ClaimResult:
    what = (
        "the ram-pressure (Phi_2) and mass-loading (Phi_limit) lines depend only on the nebula, "
        "not on St_L; St_L ≲ 0.005 does not cluster enough above their crossing"
    )
    paper = "independent of St_L; nothing forms for St_L ≲ 0.005 (nominal)"
    if runs.inner is None:
        return _missing("C14", "§3.3.3, Fig. 9", what, paper, "inner")
    reader = runs.inner
    # Phi_2 is evaluated for two St_L the way the IMF evaluation does: it takes no St_L, so the
    # line is the same by construction; the check is that the stored results agree: the
    # smallest forming diameter of a combination does not track the cascade's St_L below the
    # crossing, i.e. nothing forms at the small St_L.
    N = np.arange(1, max(reader.levels) + 1, dtype=np.float64)
    a = reader.region.a_cm
    phi2 = thresholds.ram_pressure_threshold(N, 1e-4, 1.0, 1.0, a, 1.0)
    st_small = [s for s in reader.St_L if s <= 0.0025]
    n_small = 0
    if st_small and "nominal" in reader.axes["threshold"]:
        n_small = int(forming_mask(reader, threshold="nominal")["ok"].sel(St_L=st_small).sum())
    good = bool(np.all(np.isfinite(phi2))) and n_small == 0
    return ClaimResult(
        "C14", "§3.3.3, Fig. 9", what, paper,
        f"Phi_2 takes no St_L (one line for every St_L); {n_small} nominal combinations form at "
        f"St_L <= 0.0025 ({len(st_small)} St_L values)",
        REPRODUCED if good else DIFFERS,
        "nothing forms (nominal) at the St_L of the grid at or below 0.0025",
        "" if good else "some combinations at St_L <= 0.0025 form in the project's runs",
        _names(reader),
    )  # fmt: skip


def claim_c15(runs: Runs) -> ClaimResult:
    what = "the mass-loading limit (red line of Fig. 9) is rarely reached"
    paper = "rarely reached"
    readers = [r for r in (runs.inner, runs.outer) if r is not None]
    if not readers:
        return _missing("C15", "§3.3, Fig. 9", what, paper, "inner or the outer")
    flagged = total = 0
    for r in readers:
        p = r.peaks()
        total += int(p["forms"].sum())
        flagged += int(p["over_mass_limit"].sum())
    share = flagged / total if total else math.nan
    good = total > 0 and share < 0.1
    return ClaimResult(
        "C15", "§3.3, Fig. 9", what, paper,
        f"{flagged} of {total} IMF peaks ({_fmt(100 * share, 2)} %) above the mass-loading limit",
        REPRODUCED if good else DIFFERS, "fewer than 10 % of the peaks above the limit",
        "" if good else "more than 10 % of the peaks are above the mass-loading limit",
        _names(*readers),
    )  # fmt: skip


def stokes_number_of_radius(
    r_cm: float, region: nebula.Region, F_rho: float = CONCENTRATION_F_RHO
) -> float:
    """``St_L = t_s Omega`` of a particle of radius ``r_cm`` (docs/model.md#drag) [-]."""
    a = region.a_cm
    t_s = drag.stopping_time(r_cm, nebula.gas_density(a, F_rho), nebula.temperature(a))
    return float(t_s * nebula.kepler_frequency(a))


def concentration_exceeded(
    St_L: float, alpha: float, ell_km: float, fractions: Sequence[float], region: nebula.Region
) -> np.ndarray:
    """``C`` exceeded by each mass fraction at scale ``ell_km`` (exact marginal, 2000 bins)."""
    L = float(nebula.largest_eddy_scale(region.a_cm, alpha))
    level = int(concentration.level_for_scale(ell_km * KM, L))
    if level < 1:
        return np.ones(len(fractions))
    P_C = exact_c_marginal(St_L, level, CONCENTRATION_GRID)
    return np.asarray(concentration.concentration_exceeded_by(CONCENTRATION_GRID, P_C, fractions))


def claim_c16(runs: Runs) -> ClaimResult:
    what = "concentrations of 10-30 are not uncommon on 100-1000 km scales"
    paper = "C = 10-30 not uncommon"
    region = nebula.region("inner")
    best = 0.0
    for r in TABLE3_RADII_CM:
        st = stokes_number_of_radius(r, region)
        for alpha in TABLE3_ALPHA:
            for ell in (100.0, 1000.0):
                best = max(best, float(concentration_exceeded(st, alpha, ell, [0.01], region)[0]))
    good = best >= 10.0
    return ClaimResult(
        "C16", "§3.5, Fig. 10", what, paper,
        f"largest C exceeded by 1 % of the particles, Table 3 radii and alpha, 100 and 1000 km: "
        f"{_fmt(best)}",
        REPRODUCED if good else DIFFERS,
        "C at F_p(>C) = 1 % reaches 10 for some Table 3 radius, alpha and scale",
        "" if good else "1 % of the particles never see C = 10 at those scales",
    )  # fmt: skip


def claim_c17(runs: Runs) -> ClaimResult:
    what = "at 0.1 cm radius, concentrations never get much above 10"
    paper = "≲ 10"
    region = nebula.region("inner")
    st = stokes_number_of_radius(0.1, region)
    top = max(
        float(concentration_exceeded(st, alpha, ell, [0.01], region)[0])
        for alpha in TABLE3_ALPHA
        for ell in (50.0, 100.0, 500.0, 1000.0)
    )
    good = top <= 20.0
    return ClaimResult(
        "C17", "§3.5, Fig. 10", what, paper,
        f"St_L = {_fmt(st)}: largest C exceeded by 1 % of the particles at 50-1000 km: {_fmt(top)}",
        REPRODUCED if good else DIFFERS, "at most 20 (a factor 2 on 10)",
        "" if good else "0.1 cm particles are concentrated further than the paper says",
    )  # fmt: skip


def claim_c18(runs: Runs) -> ClaimResult:
    what = "Table 3 (a): settling x A/A_o = 10, for four radii and two alpha"
    paper = "; ".join(f"{r:g} cm: {a:g}, {b:g}" for r, (a, b) in TABLE3A.items())
    region = nebula.region("inner")
    got, worst = [], 0.0
    for r, expected in TABLE3A.items():
        st = stokes_number_of_radius(r, region)
        row = []
        for alpha, want in zip(TABLE3_ALPHA, expected, strict=True):
            value = 10.0 * math.sqrt(1.0 + st / alpha)
            row.append(value)
            worst = max(worst, abs(math.log(value / want)))
        got.append(f"{r:g} cm: {row[0]:.2g}, {row[1]:.2g}")
    good = worst <= math.log(1.3)
    return ClaimResult(
        "C18", "§3.5, Table 3a", what, paper, "; ".join(got), REPRODUCED if good else DIFFERS,
        "every entry within 30 % (the paper rounds to two digits)",
        "" if good else f"the worst entry is off by a factor {math.exp(worst):.2g}",
    )  # fmt: skip


def claim_c19(runs: Runs) -> ClaimResult:
    what = (
        "Table 3 (b, c): at 1.5-2.6 cm, C exceeded by 30-50 % of the particles is only 2-6; "
        "by 1 %, 10-80"
    )
    paper = "30-50 %: 2-6; 1 %: 10-80"
    region = nebula.region("inner")
    mid, tail = [], []
    for r in (1.5, 2.6):
        st = stokes_number_of_radius(r, region)
        for alpha in TABLE3_ALPHA:
            for ell in (50.0, 100.0, 500.0, 1000.0):
                c50, c30, c1 = concentration_exceeded(st, alpha, ell, [0.5, 0.3, 0.01], region)
                mid += [float(c50), float(c30)]
                tail.append(float(c1))
    good = min(mid) >= 1.0 and max(mid) <= 12.0 and min(tail) >= 5.0 and max(tail) <= 160.0
    return ClaimResult(
        "C19", "§3.5, Table 3b,c", what, paper,
        f"30-50 %: {_fmt(min(mid), 2)}-{_fmt(max(mid), 2)}; 1 %: {_fmt(min(tail), 2)}-"
        f"{_fmt(max(tail), 2)}",
        REPRODUCED if good else DIFFERS,
        "each range within a factor 2 of the paper's (30-50 %: 1-12; 1 %: 5-160)",
        "" if good else "a range lies outside a factor 2 of the paper's",
    )  # fmt: skip


CLAIMS: tuple[Callable[[Runs], ClaimResult], ...] = (
    claim_c1, claim_c2, claim_c3, claim_c4, claim_c5, claim_c6, claim_c7, claim_c8, claim_c9,
    claim_c10, claim_c11, claim_c12, claim_c13, claim_c14, claim_c15, claim_c16, claim_c17,
    claim_c18, claim_c19,
)  # fmt: skip


def check_claims(runs: Runs) -> list[ClaimResult]:
    """Every claim, in order; a claim whose check raises is reported, not lost."""
    out = []
    for claim in CLAIMS:
        try:
            out.append(claim(runs))
        except (KeyError, ValueError) as err:  # a run without a coordinate the claim needs
            name = claim.__name__.replace("claim_c", "C")
            log.warning("claim %s could not be checked: %s", name, err)
            out.append(
                ClaimResult(
                    name,
                    "",
                    claim.__doc__ or "",
                    "",
                    "–",
                    NOT_COMPARABLE,
                    "",
                    reason=f"could not be checked on these runs: {err}",
                )
            )
    return out
