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
    assert [r.id for r in results] == [f"C{i}" for i in range(1, 20)]
    for r in results:
        assert r.verdict in VERDICTS, r
        assert r.rule or r.verdict == NOT_COMPARABLE, r
        if r.verdict != REPRODUCED:
            assert r.reason, r
        assert r.where.startswith(("§", "Fig")), r
    by_id = {r.id: r for r in results}
    # no outer run: the outer-nebula claims cannot be compared, and say so
    for cid in ("C7", "C8", "C9", "C10", "C11"):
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
    not_same = smallest_claim(claim, reader, {"relaxed": other})
    assert same.verdict == REPRODUCED and not same.reason
    assert not_same.verdict == DIFFERS and "forming" in not_same.reason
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
        result = smallest_claim(Claim("Cx", "§3.1", "test", ""), reader, {t: smallest}, **selectors)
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
