"""HC20 §3.5's claims C16-C19, C28 and C29 (docs/paper.md#claims): concentration statistics and
Table 3, computed from the exact one-point C marginal (docs/model.md#concentration); they need no
run."""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.analysis.claim_helpers import Claim, ClaimResult, Runs, fmt
from pipeline.model import concentration, drag, nebula
from pipeline.model.concentration_query import exact_c_marginal
from pipeline.model.constants import KM
from pipeline.model.grid import BinGrid

#: HC20 §3.5 evaluates concentrations at 3 AU with ten times the MMSN gas.
CONCENTRATION_F_RHO = 10.0
#: Table 3's particle radii [cm] and turbulence parameters.
TABLE3_RADII_CM = (0.1, 1.5, 2.6, 11.0)
TABLE3_ALPHA = (1e-4, 3e-3)
#: Table 3 (a): total enhancement (settling x A/A_o = 10) per radius, for the two alpha.
TABLE3A = {0.1: (13.0, 10.0), 1.5: (50.0, 13.0), 2.6: (72.0, 16.0), 11.0: (200.0, 38.0)}
#: Grid of the exact C marginals of the concentration claims (the paper's 2000 bins).
CONCENTRATION_GRID = BinGrid()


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
    claim = Claim(
        "C16", "§3.5, Fig. 10", "concentrations of 10-30 are not uncommon on 100-1000 km scales",
        "C = 10-30 not uncommon",
    )  # fmt: skip
    region = nebula.region("inner")
    best = 0.0
    for r in TABLE3_RADII_CM:
        st = stokes_number_of_radius(r, region)
        for alpha in TABLE3_ALPHA:
            for ell in (100.0, 1000.0):
                best = max(best, float(concentration_exceeded(st, alpha, ell, [0.01], region)[0]))
    return claim.ruled(
        f"largest C exceeded by 1 % of the particles, Table 3 radii and alpha, 100 and 1000 km: "
        f"{fmt(best)}",
        {"best": best}, "1 % of the particles never see C = 10 at those scales",
    )  # fmt: skip


def claim_c17(runs: Runs) -> ClaimResult:
    claim = Claim(
        "C17", "§3.5, Fig. 10", "at 0.1 cm radius, concentrations never get much above 10", "≲ 10"
    )
    region = nebula.region("inner")
    st = stokes_number_of_radius(0.1, region)
    top = max(
        float(concentration_exceeded(st, alpha, ell, [0.01], region)[0])
        for alpha in TABLE3_ALPHA
        for ell in (50.0, 100.0, 500.0, 1000.0)
    )
    return claim.ruled(
        f"St_L = {fmt(st)}: largest C exceeded by 1 % of the particles at 50-1000 km: {fmt(top)}",
        {"top": top}, "0.1 cm particles are concentrated further than the paper says",
    )  # fmt: skip


def claim_c18(runs: Runs) -> ClaimResult:
    claim = Claim(
        "C18", "§3.5, Table 3a", "Table 3 (a): settling x A/A_o = 10, for four radii and two alpha",
        "; ".join(f"{r:g} cm: {a:g}, {b:g}" for r, (a, b) in TABLE3A.items()),
    )  # fmt: skip
    region = nebula.region("inner")
    got, worst = [], 1.0  # the entry whose ratio to the paper's is furthest from 1
    for r, expected in TABLE3A.items():
        st = stokes_number_of_radius(r, region)
        row = []
        for alpha, want in zip(TABLE3_ALPHA, expected, strict=True):
            value = 10.0 * math.sqrt(1.0 + st / alpha)
            row.append(value)
            if abs(math.log(value / want)) > abs(math.log(worst)):
                worst = value / want
        got.append(f"{r:g} cm: {row[0]:.2g}, {row[1]:.2g}")
    return claim.ruled(
        "; ".join(got), {"worst": worst}, f"the worst entry is off by a factor {worst:.2g}"
    )


def claim_c19(runs: Runs) -> ClaimResult:
    claim = Claim(
        "C19", "§3.5, Table 3b,c",
        "Table 3 (b, c): at 1.5-2.6 cm, C exceeded by 30-50 % of the particles is only 2-6; "
        "by 1 %, 10-80",
        "30-50 %: 2-6; 1 %: 10-80",
    )  # fmt: skip
    region = nebula.region("inner")
    mid, tail = [], []
    for r in (1.5, 2.6):
        st = stokes_number_of_radius(r, region)
        for alpha in TABLE3_ALPHA:
            for ell in (50.0, 100.0, 500.0, 1000.0):
                c50, c30, c1 = concentration_exceeded(st, alpha, ell, [0.5, 0.3, 0.01], region)
                mid += [float(c50), float(c30)]
                tail.append(float(c1))
    return claim.ruled(
        f"30-50 %: {fmt(min(mid), 2)}-{fmt(max(mid), 2)}; 1 %: {fmt(min(tail), 2)}-"
        f"{fmt(max(tail), 2)}",
        {"mid_lo": min(mid), "mid_hi": max(mid), "tail_lo": min(tail), "tail_hi": max(tail)},
        "a range lies outside a factor 2 of the paper's",
    )  # fmt: skip


#: Table 3 (b, c)'s scale ranges [km] and mass fractions ``F_p(>C)``.
TABLE3_SCALES_KM = ((500.0, 1000.0), (50.0, 100.0))
TABLE3_FRACTIONS = (0.5, 0.3, 0.01)
#: Table 3 (b, c): the TC factor ``C`` at each fraction of :data:`TABLE3_FRACTIONS`, for alpha
#: 1e-4 and 3e-3 in turn, by (scale range, radius [cm]); HC20's values, two digits.
TABLE3_TC: dict[tuple[tuple[float, float], float], tuple[float, ...]] = {
    ((500.0, 1000.0), 0.1): (1.0, 1.1, 1.1, 1.2, 1.5, 2.0),
    ((500.0, 1000.0), 1.5): (1.4, 2.5, 2.1, 4.6, 7.3, 32.0),
    ((500.0, 1000.0), 2.6): (1.9, 3.1, 3.3, 6.2, 17.0, 56.0),
    ((500.0, 1000.0), 11.0): (2.6, 2.6, 4.9, 5.1, 37.0, 41.0),
    ((50.0, 100.0), 0.1): (1.1, 1.2, 1.3, 1.7, 2.2, 4.5),
    ((50.0, 100.0), 1.5): (2.9, 3.5, 5.7, 7.4, 47.0, 80.0),
    ((50.0, 100.0), 2.6): (3.3, 3.6, 6.8, 7.5, 69.0, 83.0),
    ((50.0, 100.0), 11.0): (2.7, 2.7, 5.1, 5.1, 41.0, 42.0),
}
#: Table 3 (b, c)'s totals (settling x radial factor 10 x TC), same layout; the 11 cm alpha =
#: 1e-4 values are printed red in the paper (suspect: over 100 from drift plus incipient
#: streaming instability).
TABLE3_TOTAL: dict[tuple[tuple[float, float], float], tuple[float, ...]] = {
    ((500.0, 1000.0), 0.1): (13.0, 11.0, 15.0, 12.0, 20.0, 20.0),
    ((500.0, 1000.0), 1.5): (72.0, 33.0, 110.0, 61.0, 360.0, 430.0),
    ((500.0, 1000.0), 2.6): (140.0, 51.0, 240.0, 100.0, 1200.0, 910.0),
    ((500.0, 1000.0), 11.0): (510.0, 99.0, 980.0, 190.0, 7400.0, 1600.0),
    ((50.0, 100.0), 0.1): (14.0, 12.0, 17.0, 17.0, 29.0, 46.0),
    ((50.0, 100.0), 1.5): (140.0, 47.0, 290.0, 100.0, 2400.0, 1100.0),
    ((50.0, 100.0), 2.6): (240.0, 58.0, 490.0, 120.0, 4900.0, 1400.0),
    ((50.0, 100.0), 11.0): (530.0, 100.0, 1000.0, 190.0, 8200.0, 1600.0),
}
#: How far (a factor) a Table 3 (b, c) entry may lie outside the project's values at the two
#: ends of its scale range (docs/paper.md#rules, C28).
TABLE3_TOLERANCE = 1.1


@dataclass(frozen=True)
class Table3Entry:
    """One Table 3 (b, c) entry and the project's values beside it."""

    scales_km: tuple[float, float]  # the scale range
    r_cm: float  # particle radius
    fraction: float  # F_p(>C)
    alpha: float
    paper: float  # HC20's TC factor
    project: tuple[float, float]  # the project's TC factor at the two ends of the scale range
    settling_x10: float  # settling factor x the radial factor 10 (Table 3 a)
    paper_total: float  # HC20's total
    project_total: tuple[float, float]  # the project's totals at the two ends
    agrees: bool  # within TABLE3_TOLERANCE of the project's range over the two ends
    off: float  # the factor by which HC20's value lies outside that range (1: inside)


def table3_entries() -> list[Table3Entry]:
    """:func:`table3_entries_at` the inner region (3 AU), computed once per process."""
    return list(_table3_inner())


@functools.cache
def _table3_inner() -> tuple[Table3Entry, ...]:
    return tuple(table3_entries_at(nebula.region("inner")))


def table3_entries_at(region: nebula.Region) -> list[Table3Entry]:
    """Every Table 3 (b, c) entry with the project's value beside it: one dict per entry
    (scale range, radius, fraction, alpha, HC20's TC factor and total, the project's TC
    factor at each end of the scale range and its total, and whether the entry agrees: within
    :data:`TABLE3_TOLERANCE` of the project's range over the two ends). The total is the
    settling factor times the radial factor 10 times TC (Table 3 a times TC); HC20 does not say
    which scale inside each range it used, so both ends are given."""
    out: list[Table3Entry] = []
    for (scales, r), values in TABLE3_TC.items():
        st = stokes_number_of_radius(r, region)
        for j, fraction in enumerate(TABLE3_FRACTIONS):
            for k, alpha in enumerate(TABLE3_ALPHA):
                paper = values[2 * j + k]
                ends = [
                    float(concentration_exceeded(st, alpha, ell, [fraction], region)[0])
                    for ell in scales
                ]
                settling = 10.0 * math.sqrt(1.0 + st / alpha)
                lo, hi = min(ends), max(ends)
                agrees = lo / TABLE3_TOLERANCE <= paper <= hi * TABLE3_TOLERANCE
                # the factor by which the paper's value lies outside the project's range (1: in)
                off = max(lo / paper, paper / hi, 1.0)
                out.append(
                    Table3Entry(
                        scales, r, fraction, alpha, paper, (ends[0], ends[1]), settling,
                        TABLE3_TOTAL[(scales, r)][2 * j + k],
                        (settling * ends[0], settling * ends[1]), agrees, off,
                    )
                )  # fmt: skip
    return out


def claim_c28(runs: Runs) -> ClaimResult:
    claim = Claim(
        "C28", "§3.5, Table 3b,c",
        "Table 3 (b, c) entry by entry: the TC factor C at F_p(>C) = 50 %, 30 %, 1 %, four radii, "
        "two alpha, scales 500-1000 km and 50-100 km (48 values)",
        "48 values (the page lists them)",
    )  # fmt: skip
    entries = table3_entries()
    outside = [e for e in entries if not e.agrees]
    worst = max(entries, key=lambda e: e.off)
    inside = sum(e.off == 1.0 for e in entries)
    return claim.ruled(
        f"{len(entries) - len(outside)} of {len(entries)} entries within a factor "
        f"{TABLE3_TOLERANCE:g} of the project's values at the ends of their scale range "
        f"({inside} between them); the furthest, {worst.r_cm:g} cm, alpha {worst.alpha:g}, "
        f"{100 * worst.fraction:g} %, {worst.scales_km[0]:g}-{worst.scales_km[1]:g} km: HC20 "
        f"{worst.paper:g}, project {fmt(worst.project[0], 2)}-{fmt(worst.project[1], 2)} "
        f"(a factor {worst.off:.3g} outside)",
        {"outside": len(outside)},
        "entries outside: "
        + "; ".join(f"{e.r_cm:g} cm alpha {e.alpha:g} {100 * e.fraction:g} %" for e in outside),
    )


def claim_c29(runs: Runs) -> ClaimResult:
    claim = Claim(
        "C29", "§3.5, Table 3 caption",
        "at 1.5-2.6 cm and F_p 30-50 % TC gives only 2-6x, totals 30-240x (50 %) and 60-500x "
        "(30 %); at 1 %, totals 1000-3000x and TC 10-80x",
        "totals 30-240, 60-500, 1000-3000; TC at 1 % 10-80",
    )  # fmt: skip
    entries = [e for e in table3_entries() if e.r_cm in (1.5, 2.6)]

    def span(total: bool, fraction: float) -> tuple[float, float]:
        values = [
            v
            for e in entries
            if e.fraction == fraction
            for v in (e.project_total if total else e.project)
        ]
        return min(values), max(values)

    t50, t30, t1 = (span(True, f) for f in TABLE3_FRACTIONS)
    c1 = span(False, 0.01)
    facts = {
        "total50_lo": t50[0], "total50_hi": t50[1], "total30_lo": t30[0], "total30_hi": t30[1],
        "total1_lo": t1[0], "total1_hi": t1[1], "tc1_lo": c1[0], "tc1_hi": c1[1],
    }  # fmt: skip
    return claim.ruled(
        f"totals 50 %: {fmt(t50[0], 2)}-{fmt(t50[1], 2)}; 30 %: {fmt(t30[0], 2)}-"
        f"{fmt(t30[1], 2)}; 1 %: {fmt(t1[0], 2)}-{fmt(t1[1], 2)}; TC at 1 %: {fmt(c1[0], 2)}-"
        f"{fmt(c1[1], 2)}",
        facts,
        "a range's end lies outside a factor 2 of the caption's; the caption's ranges are not "
        "those of HC20's own Table 3 (b, c): its totals at 1 % for 1.5 cm on 500-1000 km are 360 "
        "and 430, below the caption's 1000 (C28 lists every entry)",
    )  # fmt: skip
