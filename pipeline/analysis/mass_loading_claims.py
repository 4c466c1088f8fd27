"""Claim C15 in HC20's sense (docs/paper.md#rules): at a given scale the forming probability piles
up towards the unclustered line, and the mass-loading line (``Phi = Phi_limit``, Fig. 9's red
line) is rarely reached.

The fact is the share of ``I_P`` whose mass loading exceeds ``Phi_limit``, level by level: on the
Fig. 9 case (the combination the ``diameter`` figure draws) and at the peak level of every
forming combination. It needs the region integral above the limit, which the stored results do
not hold: :func:`pipeline.analysis.reevaluation.reevaluate_in_memory` computes it from the cube
(the paper command hands it over in :class:`~pipeline.analysis.claim_helpers.Runs`).

Beside it, as its own line, the count of combinations whose every forming level lies above the
limit *because the thresholds put it there*: where the smallest mass loading the thresholds let
form at the first forming level, ``max(f_1 K_0, Phi_2)`` (``Phi_1(S_min) = f_1 K_0``), already
exceeds ``Phi_limit``.
"""

from __future__ import annotations

import math

import numpy as np
import xarray as xr

from pipeline.analysis.claim_helpers import Claim, ClaimResult, Runs, fmt, names
from pipeline.model import thresholds
from pipeline.store.reader import RunReader
from pipeline.store.vocabulary import LEVEL_DIM, THRESHOLD_DIM


def above_limit_of(runs: Runs, role: str, reader: RunReader) -> xr.DataArray:
    """The per-level part of ``I_P`` above the limit of ``reader``'s run: handed over in
    ``runs.above_limit`` or computed now from its cube under its own model parameters."""
    if runs.above_limit is not None and role in runs.above_limit:
        return runs.above_limit[role]
    from pipeline.analysis.reevaluation import ABOVE_LIMIT, reevaluate_in_memory

    (again,) = reevaluate_in_memory(reader, [reader.model_parameters])
    return again.results[ABOVE_LIMIT]


def shares_at_peak(reader: RunReader, above: xr.DataArray) -> np.ndarray:
    """The share of ``I_P`` above the limit at the peak level of every forming combination."""
    peaks = reader.peaks()
    ok = peaks["forming"]
    if not bool(ok.any()):
        return np.array([])
    first = int(min(reader.levels))
    level = peaks["N_peak"].where(ok).fillna(first).astype(int)
    I_P = reader.results()["I_P"].sel({LEVEL_DIM: level}).load()
    part = above.sel({LEVEL_DIM: level})
    share = (part / I_P).where(ok & (I_P > 0)).values
    return share[np.isfinite(share)]


def forced_by_thresholds(reader: RunReader) -> tuple[int, int, int]:
    """``(forced, over, with_probability)``: combinations where ``max(f_1 K_0, Phi_2) >
    Phi_limit`` at the first level with ``I_P > 0``; of them, those whose IMF peak lies only
    above the limit (``over_mass_limit``); and the combinations with any forming probability."""
    params = reader.model_parameters
    region = reader.region
    I_P = reader.results()["I_P"].load()
    positive = (I_P > 0).any(LEVEL_DIM)
    first = I_P[LEVEL_DIM].values[(I_P > 0).argmax(LEVEL_DIM).values]
    first_N = xr.DataArray(first, dims=positive.dims, coords=positive.coords)
    factors = reader.threshold_factors
    names_t = [str(t) for t in I_P[THRESHOLD_DIM].values]
    f_1 = xr.DataArray([factors[t][0] for t in names_t], dims=THRESHOLD_DIM)
    f_2 = xr.DataArray([factors[t][1] for t in names_t], dims=THRESHOLD_DIM)
    alpha, F_rho, F_beta, f1, f2 = (
        np.asarray(x.broadcast_like(first_N).values, dtype=np.float64)
        for x in (I_P["alpha"], I_P["F_rho"], I_P["F_beta"], f_1, f_2)
    )
    N = first_N.values.astype(np.float64)
    a, law = region.a_cm, region.law
    phi1_floor = thresholds.rotation_threshold_coefficient(
        N, F_rho, a, f1, params=params, law=law
    ) * thresholds.minimum_enstrophy(N)
    phi2 = thresholds.ram_pressure_threshold(N, alpha, F_rho, F_beta, a, f2, params=params, law=law)
    floor = np.maximum(phi1_floor, phi2)
    has = positive.values
    forced = has & (floor > params.phi_limit)
    over = reader.peaks()["over_mass_limit"].transpose(*positive.dims).values.astype(bool)
    return int((forced & over).sum()), int(over.sum()), int(has.sum())


def claim_c15(runs: Runs) -> ClaimResult:
    claim = Claim(
        "C15", "§3.3.2, Fig. 9",
        "at a given scale the forming probability is larger towards the unclustered line; the "
        "mass-loading limit (red line of Fig. 9) is rarely reached",
        "rarely reached",
    )  # fmt: skip
    readers = [(role, r) for role, r in (("inner", runs.inner), ("outer", runs.outer)) if r]
    if not readers:
        return claim.missing("inner or the outer")
    facts: dict[str, object] = {"fig9_peak": None, "median_peak": None}
    parts, beside = [], []
    shares = []
    for role, reader in readers:
        above = above_limit_of(runs, role, reader)
        shares.append(shares_at_peak(reader, above))
        if role == "inner":
            parts.append(_fig9_case(reader, above, facts))
    pooled = np.concatenate(shares) if shares else np.array([])
    if pooled.size:
        median = float(np.median(pooled))
        facts["median_peak"] = 100 * median  # per cent, as the rule states it
        parts.append(
            f"over the {pooled.size} forming combinations: median share at the peak level "
            f"{fmt(100 * median, 2)} %, {int((pooled > 0.5).sum())} with more than half above"
        )
    for role, reader in readers:
        forced, over, positive = forced_by_thresholds(reader)
        beside.append(
            f"{role}: {over} of {positive} combinations with forming probability have it only "
            f"above the limit; {forced} of them are forced there by the thresholds "
            "(max(f_1 K_0, Phi_2) > Phi_limit at the first forming level: HC20 would call them "
            "forming nothing)"
        )
    result = claim.ruled(
        "; ".join(p for p in parts if p), facts,
        "the mass-loading line carries a large share of the forming probability",
        names(*(r for _, r in readers)),
    )  # fmt: skip
    from dataclasses import replace

    return replace(result, beside=tuple(beside))


def _fig9_case(reader: RunReader, above: xr.DataArray, facts: dict[str, object]) -> str:
    """The Fig. 9 case's shares by level (the ``diameter`` figure's default combination)."""
    from pipeline.analysis.default_case import preferred_labels

    preferred = preferred_labels(reader, {})
    if preferred is None:
        return "Fig. 9 case: no evaluated combination"
    combination = reader.combination(**preferred[0])
    sel = combination.selectors()
    I_P = reader.results()["I_P"].sel(sel).load()
    part = above.sel(sel)
    share = (part / I_P).where(I_P > 0)
    curve = reader.peaks(**sel)
    levels = [int(n) for n in I_P[LEVEL_DIM].values]
    values = [float(v) for v in share.values]
    # the levels where the share stays below 0.1 % (0 for shallow levels, which no clump above
    # the limit reaches), then the peak level's share and the largest share down to the peak
    finite = [(n, v) for n, v in zip(levels, values, strict=True) if math.isfinite(v)]
    small_to = None
    for n, v in finite:
        if v >= 1e-3:
            break
        small_to = n
    text = f"Fig. 9 case ({combination.label()}): share of I_P above Phi_limit"
    if small_to is not None:
        text += f" below 0.1 % for N <= {small_to}"
    if math.isfinite(float(curve["N_peak"])):
        N_peak = int(curve["N_peak"])
        at = float(share.sel({LEVEL_DIM: N_peak}))
        facts["fig9_peak"] = 100 * at if math.isfinite(at) else None
        text += f"; {fmt(100 * at, 2)} % at the peak level N = {N_peak}"
        deeper = [v for n, v in finite if n > N_peak]
        if deeper:
            text += f" (deeper levels, beyond the peak: up to {fmt(100 * max(deeper), 3)} %)"
    return text


__all__ = ["above_limit_of", "claim_c15", "forced_by_thresholds", "shares_at_peak"]
