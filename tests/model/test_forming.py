"""What "forming planetesimals" means (pipeline.model.forming, docs/thresholds.md#forming)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.model.forming import HANDFUL, forming_facts, is_forming, smallest_forming
from pipeline.model.parameters import ModelParameterError, ModelParameters

nan = np.nan


def test_three_facts_each_imply_the_one_before() -> None:
    prob = np.array([False, True, True, True, True, True, True])
    peak = np.array([True, False, True, True, True, True, True])  # [0]: no probability
    ratio = np.array([1.0, 1.0, 1e-3, 1e-2, 1.0, 1e2, 1e3])
    f = forming_facts(prob, peak, ratio)
    np.testing.assert_array_equal(f.has_forming_probability, prob)
    np.testing.assert_array_equal(f.has_admissible_peak, [0, 0, 1, 1, 1, 1, 1])
    # the band [1e-2, 1e2] includes its limits
    np.testing.assert_array_equal(f.rate_in_band, [0, 0, 0, 1, 1, 1, 0])
    np.testing.assert_array_equal(f.forming, f.rate_in_band)
    np.testing.assert_array_equal(is_forming(peak & prob, ratio), f.rate_in_band)


def test_nan_rates_and_other_bands() -> None:
    peak = np.ones(3, dtype=bool)
    ratio = np.array([nan, 0.5, 5.0])
    np.testing.assert_array_equal(is_forming(peak, ratio), [False, True, True])
    np.testing.assert_array_equal(is_forming(peak, ratio, (1.0, 10.0)), [False, False, True])
    with pytest.raises(ValueError, match="0 < min < max"):
        is_forming(peak, ratio, (1.0, 1.0))


def test_rate_band_is_a_validated_model_parameter() -> None:
    assert ModelParameters().rate_band == (1e-2, 1e2)
    with pytest.raises(ModelParameterError, match="rate_band_max"):
        ModelParameters(rate_band_min=10.0, rate_band_max=1.0)
    with pytest.raises(ModelParameterError, match="rate_band_min"):
        ModelParameters(rate_band_min=0.0)


def test_smallest_forming_counts_and_rates() -> None:
    St_L = np.array([0.04, 0.01, 0.02])  # not sorted: the smallest is found by value
    forming = np.zeros((3, 4), dtype=bool)
    ratio = np.full((3, 4), 5.0)
    forming[0] = True
    forming[2, :2] = True
    ratio[2, :2] = [0.03, 0.014]
    s = smallest_forming(St_L, forming, ratio)
    assert s.St_L == 0.02 and s.count == 2 and s.Mdot_ratio == (0.014, 0.03)
    assert s.handful and HANDFUL >= 2
    forming[1] = True  # now 0.01 forms with four combinations
    s = smallest_forming(St_L, forming, ratio)
    assert s.St_L == 0.01 and s.count == 4
    none = smallest_forming(St_L, np.zeros((3, 4), dtype=bool), ratio)
    assert none.St_L is None and none.count == 0 and not none.handful


def test_run_summary_counts_what_forms(figure_runs) -> None:
    """The run summary: forming is a rate in the band; restrict exclusions are counted apart
    from the mass budget (both computed here from the stored variables and the budget)."""
    import xarray as xr

    from pipeline.cli.summaries import forming_summary_lines as _forming_summary_lines
    from pipeline.model import nebula
    from pipeline.store.reader import RunReader

    store = figure_runs["exact"]
    s = RunReader(store).summary()
    ds = xr.open_zarr(store, group="imf").load()
    ratio = ds["Mdot_ratio"]
    in_band = ds["has_admissible_peak"] & (ratio >= 1e-2) & (ratio <= 1e2)
    assert s["forming_planetesimals"] == int(in_band.sum()) == int(ds["forming"].sum())
    assert s["with_admissible_peak"] == int(ds["has_admissible_peak"].sum())
    assert s["with_forming_probability"] == int((ds["I_P"] > 0).any("N").sum())
    F, A = xr.broadcast(ds["F_rho"], ds["A_ratio"], ds["in_budget"])[:2]
    dims = ds["in_budget"].dims
    budget = nebula.in_mass_budget(
        nebula.region("inner"), F.transpose(*dims).values, A.transpose(*dims).values
    )
    assert s["outside_mass_budget"] == int((~budget).sum())
    excluded = int((budget & ~ds["in_budget"].values).sum())
    assert s["excluded_by_restrict"] == excluded
    # the reader's bookkeeping (per St_L and variant) says the same
    from pipeline.analysis.summaries import budget_summary
    from pipeline.store.reader import open_reader

    b = budget_summary(open_reader(store))
    assert excluded == b["excluded_by_restrict"] * ds.sizes["St_L"] * ds.sizes["threshold"]
    assert (
        s["combinations_evaluated"] + s["outside_mass_budget"] + s["excluded_by_restrict"]
        == s["combinations_total"]
    )
    text = "\n".join(_forming_summary_lines(s))
    assert f"forming planetesimals (Mdot_pa/Mdot_goal in [0.01, 100]): {int(in_band.sum())}" in text
    assert "excluded by restrict rules" in text and "smallest forming St_L (nominal)" in text
