"""HC20 §3.5's claims C16-C19 (docs/paper.md#claims): concentration statistics and Table 3,
computed from the exact one-point C marginal (docs/model.md#concentration); they need no run."""

from __future__ import annotations

import math
from collections.abc import Sequence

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
