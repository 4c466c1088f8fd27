"""HC20's claims C1-C19 (pipeline.analysis.claims) and the definition of "forming", on the small
deterministic fixture runs and on HC20's own numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest
import xarray as xr

from pipeline.analysis import claims
from pipeline.analysis.claim_helpers import Claim, smallest_claim
from pipeline.analysis.claims import (
    DIFFERS,
    NOT_COMPARABLE,
    REPRODUCED,
    Runs,
    check_claims,
    smallest_forming_St_L,
    trend,
)
from pipeline.analysis.verdict_rules import FEW_COUNT, FEW_SHARE, Check, Rule, SmallestStL
from pipeline.model.forming import is_forming
from pipeline.store.reader import open_reader

VERDICTS = {REPRODUCED, DIFFERS, NOT_COMPARABLE}


def _raw_forming(store) -> xr.Dataset:
    """HC20's "forming" computed here from the stored variables, independently of the code."""
    raw = xr.open_zarr(store, group="imf").load()
    M = raw["Mdot_ratio"]
    raw["ok"] = (
        raw["in_budget"].astype(bool)
        & raw["has_admissible_peak"].astype(bool)
        & ~raw["over_mass_limit"].astype(bool)
        & (M >= 1e-2)
        & (M <= 1e2)
    )
    return raw


def test_forming_needs_budget_a_trusted_peak_and_a_plausible_rate():
    # one column per case: all good; outside budget; no peak; over the limit; rate too low;
    # rate too high; on both edges of the band; NaN rate
    in_budget = np.array([1, 0, 1, 1, 1, 1, 1, 1, 1], dtype=bool)
    has_peak = np.array([1, 1, 0, 1, 1, 1, 1, 1, 1], dtype=bool)
    over = np.array([0, 0, 0, 1, 0, 0, 0, 0, 0], dtype=bool)
    rate = np.array([1.0, 1.0, 1.0, 1.0, 9e-3, 1.1e2, 1e-2, 1e2, np.nan])
    # the reader's admissible peak is in the budget, with a peak, not over the limit
    got = is_forming(in_budget & has_peak & ~over, rate)
    np.testing.assert_array_equal(got, [True, False, False, False, False, False, True, True, False])


@pytest.mark.parametrize("method", ["exact", "montecarlo"])
def test_smallest_forming_St_L_matches_the_stored_variables(figure_runs, method):
    reader = open_reader(figure_runs[method])
    raw = _raw_forming(figure_runs[method])
    for t in ("nominal", "relaxed"):
        ok = raw["ok"].sel(threshold=t)
        forming = [float(s) for s in raw["St_L"].values if bool(ok.sel(St_L=s).any())]
        expected = min(forming) if forming else None
        assert smallest_forming_St_L(reader, t) == expected
    assert smallest_forming_St_L(reader, "no-such-variant") is None


def test_trend_is_the_median_step_over_pairs_that_both_form(figure_runs):
    reader = open_reader(figure_runs["exact"])
    raw = _raw_forming(figure_runs["exact"])
    # alpha has two values here: every pair is (1e-4, 1e-3) with all else equal
    D = np.log10(raw["D_peak_km"].where(raw["ok"]))
    lo, hi = D.sel(alpha=1e-4).values, D.sel(alpha=1e-3).values
    steps = (hi - lo)[np.isfinite(hi - lo)]
    median, pairs = trend(reader, "alpha", "D_peak_km")
    assert pairs == steps.size > 0
    assert median == pytest.approx(float(np.median(steps)))


def test_every_claim_has_a_verdict_and_a_reason_where_it_differs(figure_runs):
    runs = Runs(inner=open_reader(figure_runs["exact"]))
    results = check_claims(runs)
    assert [r.id for r in results] == [f"C{i}" for i in range(1, 30)]
    for r in results:
        assert r.verdict in VERDICTS, r
        assert r.rule or r.verdict == NOT_COMPARABLE, r
        if r.verdict != REPRODUCED:
            assert r.reason, r
        assert r.where.startswith(("§", "Fig")), r
    by_id = {r.id: r for r in results}
    # no outer run: the outer-nebula claims cannot be compared, and say so
    for cid in ("C7", "C8", "C9", "C10", "C11", "C24", "C25"):
        assert by_id[cid].verdict == NOT_COMPARABLE and "outer" in by_id[cid].reason


def test_smallest_St_L_claim_follows_the_runs_value(figure_runs):
    """The verdict is computed, not fixed: the same run against the value it has reproduces,
    against another grid value differs (with a reason)."""
    reader = open_reader(figure_runs["exact"])
    found = smallest_forming_St_L(reader, "relaxed")
    assert found is not None
    claim = Claim("Cx", "§3.1", "test", "")
    same = smallest_claim(claim, reader, {"relaxed": found})
    other = 0.04 if not math.isclose(found, 0.04) else 0.01
    # the fixture's grid has two St_L: the default tolerance (one grid step) accepts either, a
    # rule of zero steps only the run's own value
    exact = Rule((Check("relaxed", "relaxed: the smallest forming St_L", SmallestStL(other, 0)),))
    not_same = smallest_claim(claim, reader, {"relaxed": other}, rule=exact)
    one_step = smallest_claim(claim, reader, {"relaxed": other})
    assert same.verdict == REPRODUCED and not same.reason
    assert not_same.verdict == DIFFERS and "forming" in not_same.reason
    assert not_same.reason.startswith("not met: relaxed: the smallest forming St_L within 0 grid")
    assert "within 1 grid step" in one_step.rule
    # one step apart is within the tolerance; below the paper's value only "few to no" may form,
    # counted here from the stored variables
    raw = _raw_forming(figure_runs["exact"]).sel(threshold="relaxed")
    below = [s for s in reader.St_L if s < other]
    few = all(
        int(raw["ok"].sel(St_L=s).sum())
        <= min(FEW_COUNT, FEW_SHARE * int(raw["in_budget"].sel(St_L=s).sum()))
        for s in below
    )
    assert (one_step.verdict == REPRODUCED) == few
    assert f"relaxed: {found:.3g}" in same.value


def test_table_3a_settling_reproduces_the_papers_numbers():
    """C18 against HC20 Table 3 (a), whose numbers are typed in from the paper (an independent
    source): every entry within 30 %."""
    result = claims.claim_c18(Runs())
    assert result.verdict == REPRODUCED, result.value
    for r, (a, b) in claims.TABLE3A.items():
        assert f"{r:g} cm:" in result.paper and f"{a:g}, {b:g}" in result.paper


def test_concentration_claims_need_no_run_and_c17_bounds_small_particles():
    runs = Runs()
    c16, c17 = claims.claim_c16(runs), claims.claim_c17(runs)
    assert c16.verdict in VERDICTS and c17.verdict in VERDICTS
    # 0.1 cm particles at 3 AU, F_rho = 10: a Stokes number far below the cascade's clustering
    # range, so C exceeded by 1 % is modest (the paper: never much above 10)
    st = claims.stokes_number_of_radius(0.1, claims.nebula.region("inner"))
    assert 1e-5 < st < 1e-3
    value = float(c17.value.rsplit(": ", 1)[1])
    assert 1.0 <= value <= 20.0


def test_a_smallest_St_L_above_the_papers_says_what_happens_at_the_papers_value(figure_runs):
    """When the project's smallest forming St_L is above the paper's, the reason counts, at the
    paper's St_L, the trusted peaks (and their best rate) and the peaks only above the limit,
    as the stored variables give them."""
    reader = open_reader(figure_runs["exact"])
    raw = _raw_forming(figure_runs["exact"])
    smallest = min(reader.St_L)
    cases = [
        (t, {"F_beta": b})
        for t in ("nominal", "relaxed")
        for b in reader.axes["F_beta"]
        if (found := smallest_forming_St_L(reader, t, F_beta=b)) is not None and found > smallest
    ]
    assert cases  # the fixture has such a slice (what forms at St_L 0.04 but not at 0.01)
    for t, selectors in cases:
        exact = Rule((Check(t, f"{t}: smallest", SmallestStL(smallest, 0)),))
        result = smallest_claim(
            Claim("Cx", "§3.1", "test", ""), reader, {t: smallest}, rule=exact, **selectors
        )
        assert result.verdict == DIFFERS
        at = raw.sel(threshold=t, St_L=smallest, **selectors)
        trusted = at["in_budget"].astype(bool) & at["has_admissible_peak"].astype(bool)
        assert not bool((trusted & at["ok"]).any())  # nothing forms there
        over = at["in_budget"].astype(bool) & at["over_mass_limit"].astype(bool) & ~trusted
        assert (
            f"at {t} St_L={smallest:g}, {int(trusted.sum())} combinations have a trusted peak"
            in result.reason
        )
        assert f"and {int(over.sum())} have their IMF peak only above the mass-loading limit" in (
            result.reason
        )
        if int(trusted.sum()):
            top = float(at["Mdot_ratio"].where(trusted).max())
            assert f"the highest rate {top:.2g} (outside 1e-2..1e2)" in result.reason


def test_fig2_case_is_the_forming_combination_closest_to_hc20s_peak(figure_runs):
    """C20 names the combination it compares: among the nominal forming ones at St_L = 0.04,
    the peak level nearest HC20's 18, then the diameter nearest 29.5 km (from the stored
    variables here)."""
    reader = open_reader(figure_runs["exact"])
    raw = _raw_forming(figure_runs["exact"]).sel(St_L=0.04, threshold="nominal")
    N = raw["N_peak"].where(raw["ok"]).values.ravel()
    D = raw["D_peak_km"].where(raw["ok"]).values.ravel()
    keep = np.isfinite(N)
    assert keep.any()
    best = np.lexsort((np.abs(np.log(D[keep] / 29.5)), np.abs(N[keep] - 18)))[0]
    result = claims.claim_c20(Runs(inner=reader))
    assert f"N = {int(N[keep][best])}, {D[keep][best]:.3g} km" in result.value
    assert result.verdict == (
        REPRODUCED if N[keep][best] == 18 and 29.5 / 2 <= D[keep][best] <= 59 else DIFFERS
    )


def test_budget_surface_densities_against_the_model_check_values():
    """C27: the MMSN's solids surface density is docs/model.md's check value (3.272 g/cm^2 at
    3 AU, 0.136 at 25 AU), and a budget edge's scales with its mass; HC20's numbers are typed in
    from the paper (3.5-180 and 0.14-26 g/cm^2)."""
    result = claims.claim_c27(Runs())
    assert "MMSN 3.27," in result.value and "MMSN 0.136," in result.value
    assert result.verdict == REPRODUCED, result.reason


def test_table_3bc_has_every_entry_with_the_projects_values_beside_it():
    from pipeline.analysis.concentration_claims import TABLE3_TOLERANCE, TABLE3A, table3_entries

    entries = table3_entries()
    assert len(entries) == 48
    keys = {(e.scales_km, e.r_cm, e.fraction, e.alpha) for e in entries}
    assert len(keys) == 48
    for e in entries:
        lo, hi = min(e.project), max(e.project)
        assert e.agrees == (lo / TABLE3_TOLERANCE <= e.paper <= hi * TABLE3_TOLERANCE)
        # the total is Table 3 (a)'s settling x 10 (C18: within 30 % of HC20's) times TC
        a = TABLE3A[e.r_cm][claims.TABLE3_ALPHA.index(e.alpha)]
        assert abs(math.log(e.settling_x10 / a)) <= math.log(1.3)
        assert e.project_total == pytest.approx(tuple(e.settling_x10 * c for c in e.project))
    result = claims.claim_c28(Runs())
    n_ok = sum(e.agrees for e in entries)
    assert result.value.startswith(f"{n_ok} of 48 entries")
    assert result.verdict == (REPRODUCED if n_ok == 48 else DIFFERS)
