"""The report's summaries of a run (pipeline.analysis.summaries), on the shared figure runs.

Moved from tests/store/test_reader.py with the functions (they were ``RunReader`` methods).
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from pipeline.analysis.summaries import (
    budget_summary,
    smallest_forming,
    smallest_forming_St_L,
    summary_by_St_L_threshold,
)
from pipeline.model import nebula
from pipeline.store.reader import open_reader


def test_smallest_forming_St_L_and_table(figure_runs):
    reader = open_reader(figure_runs["exact"])
    raw = xr.open_zarr(figure_runs["exact"], group="imf").load()
    # forming: an admissible peak whose rate lies in the band [1e-2, 1e2] (computed here)
    ratio = raw["Mdot_ratio"]
    forms = raw["has_admissible_peak"] & (ratio >= 1e-2) & (ratio <= 1e2)
    np.testing.assert_array_equal(raw["forming"].values, forms.values)
    for t, st in smallest_forming_St_L(reader).items():
        by_st = forms.sel(threshold=t).any(["alpha", "F_rho", "A_ratio", "F_beta"])
        expected = [float(s) for s in by_st["St_L"].values if bool(by_st.sel(St_L=s))]
        assert st == (min(expected) if expected else None)
    for row in summary_by_St_L_threshold(reader):
        sub = raw.sel(St_L=row["St_L"], threshold=row["threshold"])
        f = sub["has_admissible_peak"].values
        assert row["admissible_peaks"] == int(f.sum())
        assert row["forming"] == int(forms.sel(St_L=row["St_L"], threshold=row["threshold"]).sum())
        assert row["evaluated"] == int(sub["in_budget"].values.sum())
        ok = forms.sel(St_L=row["St_L"], threshold=row["threshold"]).values
        if ok.any():  # the ranges are those of the forming combinations only
            d = sub["D_peak_km"].values[ok]
            m = sub["Mdot_ratio"].values[ok]
            assert row["D_peak_km"] == (d.min(), d.max())
            assert row["Mdot_ratio"] == (m.min(), m.max())
            assert row["Mdot_ratio"][0] >= 1e-2 and row["Mdot_ratio"][1] <= 1e2
        else:
            assert row["D_peak_km"] is None and row["Mdot_ratio"] is None


def test_budget_summary_separates_the_budget_from_restrict_rules(figure_runs):
    reader = open_reader(figure_runs["exact"])
    b = budget_summary(reader)
    raw = xr.open_zarr(figure_runs["exact"], group="imf")
    in_budget = raw["in_budget"].isel(St_L=0, threshold=0).values
    assert b["combinations"] == in_budget.size and b["evaluated"] == int(in_budget.sum())
    region = nebula.region("inner")
    outside = {
        (f, a)
        for f in (1.0, 10.0)
        for a in (1.0, 3.0, 30.0)
        if not nebula.in_mass_budget(region, f, a)
    }
    assert {(p["F_rho"], p["A_ratio"]) for p in b["outside_budget_pairs"]} == outside
    # alpha x F_beta = 4 combinations per (F_rho, A_ratio) pair
    assert b["outside_budget"] == 4 * len(outside)
    # (F_rho=10, A=30) is outside the budget *and* restricted: counted once, as outside
    restricted_in_budget = [(f, a) for f in (10.0,) for a in (30.0,) if (f, a) not in outside]
    assert b["excluded_by_restrict"] == 4 * len(restricted_in_budget)
    assert b["evaluated"] + b["outside_budget"] + b["excluded_by_restrict"] == b["combinations"]


def test_smallest_forming_counts_the_combinations_at_the_smallest_St_L(figure_runs):
    reader = open_reader(figure_runs["exact"])
    raw = xr.open_zarr(figure_runs["exact"], group="imf").load()
    ratio = raw["Mdot_ratio"]
    forms = raw["has_admissible_peak"] & (ratio >= 1e-2) & (ratio <= 1e2)
    found = smallest_forming(reader)
    assert set(found) == {str(t) for t in raw["threshold"].values}
    for t, s in found.items():
        if s.St_L is None:
            assert not bool(forms.sel(threshold=t).any())
            continue
        at = forms.sel(threshold=t, St_L=s.St_L)
        assert s.count == int(at.sum())
