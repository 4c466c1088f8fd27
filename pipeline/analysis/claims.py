"""HC20's claims C1-C29 (docs/paper.md#claims), one function each, checked on the project's runs.

Every function takes :class:`Runs` (the inner and outer sweeps, either may be missing) and returns
a :class:`ClaimResult`: the project's value as text, the paper's value, a verdict
(:data:`REPRODUCED`, :data:`DIFFERS`, :data:`NOT_COMPARABLE`), the rule the verdict follows
(printed on the paper page) and, where the project differs, the reason.

C1-C14 (the sweeps) are here; C15 in :mod:`pipeline.analysis.mass_loading_claims`; C20-C27 (the
statements the first list left out) in :mod:`pipeline.analysis.statement_claims`; C16-C19 and
C28-C29 (§3.5's concentrations, no run needed) in :mod:`pipeline.analysis.concentration_claims`;
the result type, the verdicts and the helpers they share in
:mod:`pipeline.analysis.claim_helpers`; the rule of every verdict in
:mod:`pipeline.analysis.verdict_rules`.

"Forms" everywhere is the reader's ``forming`` (:mod:`pipeline.model.forming`,
docs/thresholds.md#forming: an admissible peak with a rate in the run's plausible band).
Trends (C3-C5, C9)
are judged on pairs of combinations that differ only in the parameter in question (neighbouring
values of it) and both form: the median change of ``log D_peak`` (or ``log Mdot``) per pair.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from pipeline.analysis.claim_helpers import (
    DIFFERS,
    NOT_COMPARABLE,
    REPRODUCED,
    Claim,
    ClaimResult,
    Runs,
    fmt,
    forming_mask,
    forming_values,
    km,
    names,
    smallest_claim,
    smallest_facts,
    smallest_forming_St_L,
    trend,
    trend_claim,
)
from pipeline.analysis.concentration_claims import (
    CONCENTRATION_F_RHO,
    CONCENTRATION_GRID,
    TABLE3_ALPHA,
    TABLE3_RADII_CM,
    TABLE3A,
    claim_c16,
    claim_c17,
    claim_c18,
    claim_c19,
    claim_c28,
    claim_c29,
    concentration_exceeded,
    stokes_number_of_radius,
)
from pipeline.analysis.mass_loading_claims import claim_c15
from pipeline.analysis.statement_claims import (
    claim_c20,
    claim_c21,
    claim_c22,
    claim_c23,
    claim_c24,
    claim_c25,
    claim_c26,
    claim_c27,
)
from pipeline.model import nebula, thresholds
from pipeline.store.reader import RunReader
from pipeline.store.vocabulary import ST_L_DIM

log = logging.getLogger(__name__)


def claim_c1(runs: Runs) -> ClaimResult:
    claim = Claim(
        "C1", "§3.1, Fig. 5",
        "inner, nominal thresholds: the smallest St_L that forms planetesimals",
        "0.01",
    )  # fmt: skip
    if runs.inner is None:
        return claim.missing("inner")
    return smallest_claim(claim, runs.inner, {"nominal": 0.01})


def claim_c2(runs: Runs) -> ClaimResult:
    claim = Claim(
        "C2", "§3.1, Fig. 5",
        "inner, relaxed thresholds: smallest forming St_L 0.005, small bodies (≲ 10 km) there",
        "0.005; ≲ 10 km",
    )  # fmt: skip
    if runs.inner is None:
        return claim.missing("inner")
    base = smallest_claim(claim, runs.inner, {"relaxed": 0.005})
    st = smallest_forming_St_L(runs.inner, "relaxed")
    D = (
        forming_values(runs.inner, "D_peak_km", threshold="relaxed", St_L=st)
        if st
        else np.array([])
    )
    median = float(np.median(D)) if len(D) else math.nan
    small = bool(len(D)) and median <= 20.0  # (for the explanation; the rule decides)
    reason = base.reason
    if not small:
        reason += (
            f" At St_L = {fmt(st)} the forming peaks have a median D_peak of {fmt(median)} km; "
            "the size floor set by the ram-pressure threshold depends on F_beta "
            "(docs/paper.md#claims, C12)."
        )
    facts = {"relaxed": smallest_facts(runs.inner, "relaxed"), "median_D": median}
    result = Claim(claim.id, claim.where, claim.statement, "relaxed: 0.005; ≲ 10 km").ruled(
        f"{base.value}; median D_peak there {fmt(median)} km ({len(D)} forming)", facts,
        reason.strip(), names(runs.inner),
    )  # fmt: skip
    if result.verdict == REPRODUCED:
        result = replace(result, reason="")
    return replace(result, detectability=base.detectability, unresolved=base.unresolved)


def claim_c3(runs: Runs) -> ClaimResult:
    claim = Claim(
        "C3", "§3.1", "larger particles (larger St_L) make larger planetesimals",
        "D_peak grows with St_L",
    )  # fmt: skip
    if runs.inner is None:
        return claim.missing("inner")
    return trend_claim(claim, [runs.inner], [(ST_L_DIM, "D_peak_km", 1)])


def claim_c4(runs: Runs) -> ClaimResult:
    claim = Claim(
        "C4", "§3.1, Fig. 3",
        "larger alpha: slightly larger planetesimals at a lower production rate",
        "D up, Mdot down with alpha",
    )  # fmt: skip
    if runs.inner is None:
        return claim.missing("inner")
    return trend_claim(
        claim, [runs.inner], [("alpha", "D_peak_km", 1), ("alpha", "Mdot_ratio", -1)]
    )


def claim_c5(runs: Runs) -> ClaimResult:
    claim = Claim(
        "C5", "§3.1, Figs. 3-8",
        "smaller F_beta: smaller planetesimals at a higher rate (symbols move up and left)",
        "D down, Mdot up as F_beta falls",
    )  # fmt: skip
    if runs.inner is None:
        return claim.missing("inner")
    return trend_claim(
        claim, [runs.inner], [("F_beta", "D_peak_km", 1), ("F_beta", "Mdot_ratio", -1)]
    )


def claim_c6(runs: Runs) -> ClaimResult:
    claim = Claim(
        "C6", "§4", "1-10 cm radius particles: IMF peaks of tens of km; 100 km needs about 20 cm",
        "tens of km; about 20 cm for 100 km",
    )  # fmt: skip
    if runs.inner is None:
        return claim.missing("inner")
    peaks = forming_mask(runs.inner)
    ok = peaks["ok"].values
    r = peaks["r_p_cm"].values[ok]
    D = peaks["D_peak_km"].values[ok]
    mid = (r >= 1.0) & (r <= 10.0)
    median_D = float(np.median(D[mid])) if mid.any() else math.nan
    big = (D >= 70.0) & (D <= 150.0)
    median_r = float(np.median(r[big])) if big.any() else math.nan
    return claim.ruled(
        f"median D_peak for 1-10 cm: {fmt(median_D)} km ({int(mid.sum())} forming); median "
        f"radius for D_peak 70-150 km: {fmt(median_r)} cm ({int(big.sum())} forming)",
        {"median_D": median_D, "median_r": median_r}, "", names(runs.inner),
    )  # fmt: skip


def claim_c7(runs: Runs) -> ClaimResult:
    claim = Claim(
        "C7", "§3.2, Fig. 7",
        "outer: the smallest St_L forming at plausible rates, both threshold variants",
        "0.005 (both)",
    )  # fmt: skip
    if runs.outer is None:
        return claim.missing("outer")
    return smallest_claim(claim, runs.outer, {"nominal": 0.005, "relaxed": 0.005})


def _large_fraction(reader: RunReader) -> tuple[float, int]:
    D = forming_values(reader, "D_peak_km")
    return (float((D >= 100.0).mean()) if D.size else math.nan), int(D.size)


def claim_c8(runs: Runs) -> ClaimResult:
    claim = Claim(
        "C8", "§3.2, Fig. 6",
        "outer: many more large planetesimals (≳ 100 km) than in the inner nebula",
        "more ≳ 100 km bodies outer than inner",
    )  # fmt: skip
    if runs.outer is None or runs.inner is None:
        return claim.missing("inner and the outer")
    f_out, n_out = _large_fraction(runs.outer)
    f_in, n_in = _large_fraction(runs.inner)
    return claim.ruled(
        f"share of forming peaks with D_peak >= 100 km: outer {fmt(f_out, 2)} of {n_out}, "
        f"inner {fmt(f_in, 2)} of {n_in}",
        {"shares": (f_out, f_in)}, "the outer nebula's share of large peaks is not larger",
        names(runs.inner, runs.outer),
    )  # fmt: skip


def claim_c9(runs: Runs) -> ClaimResult:
    claim = Claim("C9", "§3.2", "outer: the alpha and F_beta trends of C4 and C5 hold", "as C4, C5")
    if runs.outer is None:
        return claim.missing("outer")
    return trend_claim(
        claim, [runs.outer],
        [("alpha", "D_peak_km", 1), ("alpha", "Mdot_ratio", -1), ("F_beta", "D_peak_km", 1),
         ("F_beta", "Mdot_ratio", -1)],
    )  # fmt: skip


def claim_c10(runs: Runs) -> ClaimResult:
    claim = Claim(
        "C10", "§3.2, Fig. 8",
        "outer, F_rho = 0.3: nothing forms with nominal thresholds; relaxed from St_L 0.01",
        "nominal: none; relaxed: smallest St_L 0.01",
    )  # fmt: skip
    if runs.outer is None:
        return claim.missing("outer")
    if 0.3 not in [round(v, 6) for v in runs.outer.axes["F_rho"]]:
        return claim.result(
            "–", NOT_COMPARABLE, "needs F_rho = 0.3 in the outer sweep",
            "the outer run has no F_rho = 0.3", names(runs.outer),
        )  # fmt: skip
    nominal = forming_mask(runs.outer, threshold="nominal", F_rho=0.3)["ok"]
    n_nominal = int(nominal.sum()) if "nominal" in runs.outer.axes["threshold"] else -1
    st = smallest_forming_St_L(runs.outer, "relaxed", F_rho=0.3)
    relaxed = runs.outer.peaks(threshold="relaxed", F_rho=0.3)
    # an IMF peak: a trusted one (forms) or one only above the mass-loading limit; the reader
    # keeps the two apart (since evaluation version 2 the latter is not a peak at all)
    n_over = int(relaxed["over_mass_limit"].sum())
    n_peaks = int(relaxed["forms"].sum()) + n_over
    facts = {
        "nominal_count": n_nominal if n_nominal >= 0 else None,
        "relaxed": smallest_facts(runs.outer, "relaxed", F_rho=0.3),
    }
    return claim.ruled(
        f"nominal: {n_nominal} forming; relaxed: smallest St_L {fmt(st)} ({n_peaks} peaks, "
        f"{n_over} above the mass-loading limit)",
        facts,
        f"with relaxed thresholds {n_peaks} combinations have an IMF peak, {n_over} of them "
        "above the mass-loading limit (every forming level has Phi > Phi_limit), which the "
        "project does not count as forming (docs/paper.md#forming); HC20 draws such "
        "peaks in Fig. 8",
        names(runs.outer),
    )  # fmt: skip


def claim_c11(runs: Runs) -> ClaimResult:
    claim = Claim(
        "C11", "§4", "outer: mm to few-cm radius particles make 10-100 km planetesimals",
        "10-100 km",
    )  # fmt: skip
    if runs.outer is None:
        return claim.missing("outer")
    peaks = forming_mask(runs.outer)
    ok = peaks["ok"].values
    r, D = peaks["r_p_cm"].values[ok], peaks["D_peak_km"].values[ok]
    pick = (r >= 0.1) & (r <= 5.0)
    median = float(np.median(D[pick])) if pick.any() else math.nan
    return claim.ruled(
        f"median D_peak for 0.1-5 cm: {fmt(median)} km ({int(pick.sum())} forming)",
        {"median_D": median}, "", names(runs.outer),
    )  # fmt: skip


def claim_c12(runs: Runs) -> ClaimResult:
    claim = Claim(
        "C12", "§3.3.1", "the smallest planetesimal: about 10 km (nominal), about 3 km (relaxed)",
        "nominal ~10 km; relaxed ~3 km",
    )  # fmt: skip
    if runs.inner is None:
        return claim.missing("inner")
    expected = {"nominal": 10.0, "relaxed": 3.0}
    found, at_one = {}, {}
    for t in expected:
        D = forming_values(runs.inner, "D_peak_km", threshold=t)
        found[t] = float(D.min()) if D.size else math.nan
        D1 = forming_values(runs.inner, "D_peak_km", threshold=t, F_beta=1.0) if (
            1.0 in runs.inner.axes["F_beta"]
        ) else np.array([])  # fmt: skip
        at_one[t] = float(D1.min()) if D1.size else math.nan
    return claim.ruled(
        "; ".join(f"{t}: {fmt(found[t])} km (F_beta = 1 only: {km(at_one[t])})" for t in expected),
        found,
        "the size floor is set by the ram-pressure threshold Phi_2, which scales with the "
        "headwind (F_beta): the smallest bodies come from the smallest F_beta of the grid, "
        "and the floor at F_beta = 1 is shown beside it (docs/model.md#thresholds)",
        names(runs.inner),
    )  # fmt: skip


def claim_c13(runs: Runs) -> ClaimResult:
    claim = Claim(
        "C13", "§3.3.2",
        "bodies form mostly within 10 to a few 100 km; the largest is a few 100 km",
        "mostly 10-500 km; max a few 100 km",
    )  # fmt: skip
    readers = [r for r in (runs.inner, runs.outer) if r is not None]
    if not readers:
        return claim.missing("inner or the outer")
    D = np.concatenate([forming_values(r, "D_peak_km") for r in readers])
    share = float(((D >= 10.0) & (D <= 500.0)).mean()) if D.size else math.nan
    largest = float(D.max()) if D.size else math.nan
    return claim.ruled(
        f"{fmt(share, 2)} of {D.size} forming peaks within 10-500 km; largest {fmt(largest)} km",
        {"share": share, "largest": largest}, "", names(*readers),
    )  # fmt: skip


def claim_c14(runs: Runs) -> ClaimResult:
    claim = Claim(
        "C14", "§3.3.3, Fig. 9",
        "the ram-pressure (Phi_2) and mass-loading (Phi_limit) lines depend only on the nebula, "
        "not on St_L; St_L ≲ 0.005 does not cluster enough above their crossing",
        "independent of St_L; nothing forms for St_L ≲ 0.005 (nominal)",
    )  # fmt: skip
    if runs.inner is None:
        return claim.missing("inner")
    reader = runs.inner
    # Phi_2 is evaluated for two St_L the way the IMF evaluation does: it takes no St_L, so the
    # line is the same by construction; the check is that the stored results agree: the
    # smallest forming diameter of a combination does not track the cascade's St_L below the
    # crossing, i.e. nothing forms at the small St_L.
    N = np.arange(1, max(reader.levels) + 1, dtype=np.float64)
    a = reader.region.a_cm
    phi2 = thresholds.ram_pressure_threshold(
        N, 1e-4, 1.0, 1.0, a, 1.0, params=reader.model_parameters
    )
    st_small = [s for s in reader.St_L if s <= 0.0025]
    n_small = 0
    if st_small and "nominal" in reader.axes["threshold"]:
        n_small = int(forming_mask(reader, threshold="nominal")["ok"].sel(St_L=st_small).sum())
    return claim.ruled(
        f"Phi_2 takes no St_L (one line for every St_L); {n_small} nominal combinations form at "
        f"St_L <= 0.0025 ({len(st_small)} St_L values)",
        {"small_count": n_small if bool(np.all(np.isfinite(phi2))) else None},
        "some combinations at St_L <= 0.0025 form in the project's runs", names(reader),
    )  # fmt: skip


CLAIMS: tuple[Callable[[Runs], ClaimResult], ...] = (
    claim_c1, claim_c2, claim_c3, claim_c4, claim_c5, claim_c6, claim_c7, claim_c8, claim_c9,
    claim_c10, claim_c11, claim_c12, claim_c13, claim_c14, claim_c15, claim_c16, claim_c17,
    claim_c18, claim_c19, claim_c20, claim_c21, claim_c22, claim_c23, claim_c24, claim_c25,
    claim_c26, claim_c27, claim_c28, claim_c29,
)  # fmt: skip


#: The claims that need no run (§3.5's concentration statistics): the same whatever the runs'
#: model choices (docs/paper.md#choices leaves them out).
RUN_FREE_CLAIMS: tuple[Callable[[Runs], ClaimResult], ...] = (
    claim_c16, claim_c17, claim_c18, claim_c19, claim_c27, claim_c28, claim_c29,
)  # fmt: skip


def check_claims(
    runs: Runs, claims: Sequence[Callable[[Runs], ClaimResult]] | None = None
) -> list[ClaimResult]:
    """Every claim (or those of ``claims``), in order; a claim whose check raises is reported,
    not lost."""
    out = []
    for claim in CLAIMS if claims is None else claims:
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


__all__ = [
    "CLAIMS",
    "CONCENTRATION_F_RHO",
    "CONCENTRATION_GRID",
    "DIFFERS",
    "NOT_COMPARABLE",
    "REPRODUCED",
    "RUN_FREE_CLAIMS",
    "TABLE3A",
    "TABLE3_ALPHA",
    "TABLE3_RADII_CM",
    "ClaimResult",
    "Runs",
    "check_claims",
    "concentration_exceeded",
    "forming_mask",
    "forming_values",
    "nebula",
    "smallest_forming_St_L",
    "stokes_number_of_radius",
    "trend",
]
