"""HC20's statements the first list of claims left out, C20-C27 (docs/paper.md#claims), checked on
the paper runs; C28-C29 (Table 3 entry by entry, no run needed) are in
:mod:`pipeline.analysis.concentration_claims`. Each is judged by its rule of
:data:`pipeline.analysis.verdict_rules.RULES`.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np

from pipeline.analysis.claim_helpers import (
    Claim,
    ClaimResult,
    Runs,
    fmt,
    forming_mask,
    forming_values,
    km,
    names,
)
from pipeline.model import constants as const
from pipeline.model import nebula, thresholds
from pipeline.store.reader import RunReader
from pipeline.store.vocabulary import SELECTOR_DIMS, THRESHOLD_DIM

#: HC20 Fig. 2's case: St_L, peak level and peak diameter [km].
FIG2_ST_L, FIG2_N, FIG2_D_KM = 0.04, 18, 29.5


def fig2_combination(reader: RunReader) -> tuple[dict[str, Any], int] | None:
    """The combination closest to HC20's Fig. 2 (claim C20): among the inner nominal combinations
    forming at ``St_L = 0.04``, the peak level nearest 18, then the ``D_peak`` nearest 29.5 km
    (in log); its selectors and the number it was chosen from, or ``None`` (none forms there)."""
    at = [s for s in reader.St_L if math.isclose(s, FIG2_ST_L)]
    if not at or "nominal" not in reader.axes[THRESHOLD_DIM]:
        return None
    rows = reader.forming_combinations(None, threshold="nominal", St_L=at[0])
    rows = rows[rows["forming"]]
    if not len(rows):
        return None
    order = np.lexsort(
        (
            np.abs(np.log(rows["D_peak_km"].to_numpy() / FIG2_D_KM)),
            np.abs(rows["N_peak"].to_numpy() - FIG2_N),
        )
    )
    best = rows.iloc[int(order[0])]
    selectors: dict[str, Any] = {
        d: (str(best[d]) if d == THRESHOLD_DIM else float(best[d])) for d in SELECTOR_DIMS
    }
    return selectors, len(rows)


def claim_c20(runs: Runs) -> ClaimResult:
    claim = Claim(
        "C20", "Fig. 2",
        "Fig. 2's case: inner, St_L = 0.04, the IMF peak at level N = 18, a diameter of 29.5 km "
        "(its nebula parameters are not given in the text)",
        "N = 18, 29.5 km",
    )  # fmt: skip
    reader = runs.inner
    if reader is None:
        return claim.missing("inner")
    found = fig2_combination(reader)
    if found is None:
        return claim.ruled(
            "nothing forms at St_L = 0.04 (nominal)", {"N_peak": math.nan, "D": math.nan}, "",
            names(reader),
        )  # fmt: skip
    selectors, n = found
    peak = reader.peaks(**selectors)
    N, D = float(peak["N_peak"]), float(peak["D_peak_km"])
    label = (
        f"alpha={selectors['alpha']:g} F_rho={selectors['F_rho']:g} "
        f"A/A_o={selectors['A_ratio']:g} F_beta={selectors['F_beta']:g}, nominal"
    )
    return claim.ruled(
        f"the closest of {n} forming combinations at St_L = 0.04: {label}: N = {int(N)}, "
        f"{fmt(D)} km",
        {"N_peak": N, "D": D},
        "no forming combination at St_L = 0.04 peaks like HC20's Fig. 2", names(reader),
    )  # fmt: skip


def _smallest_radius(runs: Runs, threshold: str) -> float:
    assert runs.inner is not None
    r = forming_values(runs.inner, "r_p_cm", threshold=threshold)
    return float(r.min()) if r.size else math.nan


def claim_c21(runs: Runs) -> ClaimResult:
    claim = Claim(
        "C21", "§3.1", "inner nebula: particles of at least cm size are needed", "at least 1 cm"
    )
    if runs.inner is None:
        return claim.missing("inner")
    r_min = _smallest_radius(runs, "nominal")
    return claim.ruled(
        f"nominal: the smallest forming particle radius {fmt(r_min)} cm",
        {"r_min": r_min},
        "smaller particles form in the project's runs (at the small-F_beta edge of the grid, "
        "docs/paper.md#results)",
        names(runs.inner),
    )


def claim_c22(runs: Runs) -> ClaimResult:
    claim = Claim(
        "C22", "§3.1, Fig. 4",
        "relaxing the thresholds by 3 changes the smallest and largest planetesimal size, not "
        "the smallest particle size that forms",
        "same smallest particle; other sizes",
    )  # fmt: skip
    reader = runs.inner
    if reader is None:
        return claim.missing("inner")
    r_nom, r_rel = _smallest_radius(runs, "nominal"), _smallest_radius(runs, "relaxed")
    D = {t: forming_values(reader, "D_peak_km", threshold=t) for t in ("nominal", "relaxed")}
    d_min = {t: float(v.min()) if v.size else math.nan for t, v in D.items()}
    d_max = {t: float(v.max()) if v.size else math.nan for t, v in D.items()}
    return claim.ruled(
        f"smallest forming particle radius: nominal {fmt(r_nom)} cm, relaxed {fmt(r_rel)} cm; "
        f"D_peak nominal {fmt(d_min['nominal'])}-{fmt(d_max['nominal'])} km, relaxed "
        f"{fmt(d_min['relaxed'])}-{fmt(d_max['relaxed'])} km",
        {"r_ratio": r_rel / r_nom, "D_min": (d_min["nominal"], d_min["relaxed"])},
        "relaxing moves the smallest forming particle size by more than a factor 2",
        names(reader),
    )  # fmt: skip


def claim_c23(runs: Runs) -> ClaimResult:
    claim = Claim(
        "C23", "§3.3.1, §3.1",
        "the lower size limit is set by the ram-pressure threshold Phi_2; a smaller beta~ acts "
        "like relaxing Phi_2",
        "floor from Phi_2; falls with F_beta",
    )  # fmt: skip
    reader = runs.inner
    if reader is None:
        return claim.missing("inner")
    floors = []
    for b in sorted(reader.axes["F_beta"]):
        D = forming_values(reader, "D_peak_km", threshold="nominal", F_beta=b)
        floors.append((b, float(D.min()) if D.size else math.nan))
    steps = [
        math.log10(d2 / d1)
        for (_b1, d1), (_b2, d2) in itertools.pairwise(floors)
        if math.isfinite(d1) and math.isfinite(d2)
    ]
    trend = (float(np.median(steps)) if steps else math.nan, len(steps))
    # the smallest forming body: which threshold floors Phi at its peak level
    peaks = forming_mask(reader, threshold="nominal")
    D_all = peaks["D_peak_km"].where(peaks["ok"])
    ratio = math.nan
    where = ""
    if bool(np.isfinite(D_all.values).any()):
        pos = np.unravel_index(int(np.nanargmin(D_all.values)), D_all.shape)
        at = {d: D_all[d].values[i] for d, i in zip(D_all.dims, pos, strict=True)}
        N = float(peaks["N_peak"].values[pos])
        f_1, f_2 = reader.threshold_factors["nominal"]
        params, region = reader.model_parameters, reader.region
        phi1_floor = float(
            thresholds.rotation_threshold_coefficient(
                N, at["F_rho"], region.a_cm, f_1, params=params, law=region.law
            )
            * thresholds.minimum_enstrophy(N)
        )
        phi2 = float(
            thresholds.ram_pressure_threshold(
                N, at["alpha"], at["F_rho"], at["F_beta"], region.a_cm, f_2,
                params=params, law=region.law,
            )
        )  # fmt: skip
        ratio = phi2 / phi1_floor
        where = (
            f"; the smallest body (St_L={float(at['St_L']):g} alpha={float(at['alpha']):g} "
            f"F_rho={float(at['F_rho']):g} A/A_o={float(at['A_ratio']):g} "
            f"F_beta={float(at['F_beta']):g}, N = {int(N)}): Phi_2 = {fmt(phi2)}, "
            f"Phi_1(S_min) = {fmt(phi1_floor)}"
        )
    text = ", ".join(f"F_beta {b:g}: {km(d)}" for b, d in floors)
    return claim.ruled(
        f"nominal smallest forming D_peak by F_beta: {text}{where}",
        {"floor_trend": trend, "phi2_ratio": ratio},
        "the smallest bodies are not floored by the ram-pressure threshold", names(reader),
    )  # fmt: skip


def claim_c24(runs: Runs) -> ClaimResult:
    claim = Claim(
        "C24", "§3.2",
        "outer: the very large planetesimals form mostly where gas and solids enhancement are "
        "large together (e.g. F_rho = 10 and A/A_o = 10)",
        "mostly F_rho and A/A_o both large",
    )  # fmt: skip
    reader = runs.outer
    if reader is None:
        return claim.missing("outer")
    peaks = forming_mask(reader)
    big = peaks["ok"] & (peaks["D_peak_km"] >= 100.0)
    both = big & (peaks["F_rho"] >= 10.0) & (peaks["A_ratio"] >= 10.0)
    product = big & (peaks["F_rho"] * peaks["A_ratio"] >= 30.0)
    n_big = int(big.sum())
    share = int(both.sum()) / n_big if n_big else math.nan
    return claim.ruled(
        f"{int(both.sum())} of {n_big} forming peaks >= 100 km have F_rho >= 10 and A/A_o >= 10 "
        f"({fmt(100 * share, 2)} %); {int(product.sum())} have F_rho x A/A_o >= 30",
        {"share": share}, "the large bodies come mostly from other combinations", names(reader),
    )  # fmt: skip


def claim_c25(runs: Runs) -> ClaimResult:
    claim = Claim(
        "C25", "§3.2, Fig. 8",
        "outer, F_rho = 0.3: the Stokes numbers are particles of sub-mm to 1.5 mm radius; "
        "sizable planetesimals form when A/A_o is 10 or 30",
        "sub-mm to 1.5 mm; A/A_o 10 or 30",
    )  # fmt: skip
    reader = runs.outer
    if reader is None:
        return claim.missing("outer")
    if 0.3 not in [round(v, 6) for v in reader.axes["F_rho"]]:
        return claim.ruled("the outer run has no F_rho = 0.3", {}, "", names(reader))
    # every St_L's radius at F_rho = 0.3 (the radius of a St_L takes no other parameter there)
    from pipeline.model import drag

    region = reader.region
    radii = [
        float(
            drag.particle_radius_from_stokes(
                s, region.a_cm, 0.3, rho_m=reader.rho_m, law=reader.drag_law,
                nebula_law=region.law,
            )
        )
        for s in reader.St_L
    ]  # fmt: skip
    facts: dict[str, object] = {"r_max": max(radii), "r_min": min(radii)}
    value = f"particle radii {fmt(min(radii))}-{fmt(max(radii))} cm"
    if "relaxed" in reader.axes[THRESHOLD_DIM]:
        rel = forming_mask(reader, threshold="relaxed", F_rho=0.3)
        low = rel["A_ratio"] <= 3.0
        n_low = int((rel["ok"] & low).sum())
        budget_low = int((rel["in_budget"] & low).sum())
        n_high = int((rel["ok"] & ~low).sum())
        facts.update({"low_A": (n_low, budget_low), "high_A": n_high})
        value += (
            f"; relaxed forming: {n_low} with A/A_o <= 3 (of {budget_low} in budget), "
            f"{n_high} with A/A_o 10 or 30"
        )
    return claim.ruled(value, facts, "", names(reader))


def claim_c26(runs: Runs) -> ClaimResult:
    claim = Claim(
        "C26", "§4",
        "production rates in Figs. 3-8 span about plus or minus two orders of magnitude around "
        "the goal",
        "1e-2..1e2 of the goal",
    )  # fmt: skip
    readers = [r for r in (runs.inner, runs.outer) if r is not None]
    if not readers:
        return claim.missing("inner or the outer")
    rates = []
    for reader in readers:
        p = reader.peaks()
        # every trusted (admissible) peak, as Figs. 3-8 draw them, whatever its rate
        values = p["Mdot_ratio"].where(p["has_admissible_peak"]).values.ravel()
        rates.append(values[np.isfinite(values) & (values > 0)])
    pooled = np.concatenate(rates)
    if not pooled.size:
        return claim.ruled("no trusted peak", {"p05": math.nan, "p95": math.nan})
    p05, p50, p95 = (float(x) for x in np.percentile(pooled, [5, 50, 95]))
    in_band = float(((pooled >= 1e-2) & (pooled <= 1e2)).mean())
    in_frame = float(((pooled >= 1e-6) & (pooled <= 1e6)).mean())
    return claim.ruled(
        f"{pooled.size} trusted peaks: 5th percentile {p05:.2g}, median {p50:.2g}, 95th "
        f"percentile {p95:.2g} of the goal; {fmt(100 * in_band, 2)} % within 1e-2..1e2, "
        f"{fmt(100 * in_frame, 2)} % within HC20's frame 1e-6..1e6",
        {"p05": p05, "p95": p95},
        "the project's trusted peaks include many combinations whose forming probability is "
        "so small that their rates lie orders of magnitude below the goal, outside the frame of "
        "HC20's Figs. 3-8 (1e-6..1e6, docs/paper.md#figures), where the paper shows none",
        names(*readers),
    )  # fmt: skip


def claim_c27(runs: Runs) -> ClaimResult:
    claim = Claim(
        "C27", "§2.3.2",
        "solids surface density of the budgets: 3.5-180 g/cm^2 at 3 AU (MMSN 3.3), 0.14-26 "
        "g/cm^2 at 25 AU (the lower value the MMSN)",
        "3.5-180 (3.3); 0.14-26",
    )  # fmt: skip
    facts, parts = {}, []
    for name, key in (("inner", "inner"), ("outer", "outer")):
        region = nebula.region(name)
        a, law = region.a_cm, region.law
        mmsn_mass = float(nebula.solids_mass(region.a1_cm, region.a2_cm, law=law)) / const.M_EARTH
        mmsn = float(nebula.solids_surface_density(a, law=law))
        # the surface density scales as the mass (F_rho x A/A_o), so a budget edge's is the
        # MMSN's times its mass over the MMSN's
        lo = mmsn * region.solids_mass_min_earth / mmsn_mass
        hi = mmsn * region.solids_mass_max_earth / mmsn_mass
        facts.update({f"{key}_lo": lo, f"{key}_hi": hi, f"{key}_mmsn": mmsn})
        parts.append(
            f"{a / const.AU:g} AU: {fmt(lo, 2)}-{fmt(hi, 3)} g/cm^2 for "
            f"{region.solids_mass_min_earth:g}-{region.solids_mass_max_earth:g} M_earth "
            f"(MMSN {fmt(mmsn, 3)}, {fmt(mmsn_mass, 3)} M_earth)"
        )
    return claim.ruled(
        "; ".join(parts), facts, "the budgets' surface densities are not the paper's"
    )


__all__ = [
    "FIG2_D_KM",
    "FIG2_N",
    "FIG2_ST_L",
    "claim_c20",
    "claim_c21",
    "claim_c22",
    "claim_c23",
    "claim_c24",
    "claim_c25",
    "claim_c26",
    "claim_c27",
    "fig2_combination",
]
