"""Error bars in real runs (LocalCluster) and ``cascade compare`` between runs."""

from __future__ import annotations

import json

import numpy as np
import pytest
import xarray as xr

from pipeline.analysis.compare import VERDICTS, CompareError, compare_runs
from pipeline.cli import main
from pipeline.cli.summaries import error_bar_line as _error_bar_line
from pipeline.model.evaluation import evaluate_stokes
from pipeline.model.montecarlo import run_shard, sum_shards
from pipeline.model.uncertainty import SampleGroup
from pipeline.store.reader import RunReader
from pipeline.store.results import ERROR_VARIABLES, store_order
from pipeline.sweep.plan import combination_grid, make_plan
from pipeline.sweep.runner import run_sweep
from pipeline.sweep.spec import parse_spec
from tests.conftest import small_spec_text

#: A rate band wide enough that every admissible peak of these small runs is forming
#: (docs/thresholds.md#forming); their rates lie far outside the default band, and compare
#: counts and judges forming combinations only.
WIDE_BAND = "\n[model]\nrate_band_min = 1e-30\nrate_band_max = 1e30\n"


def mc_text(name: str, seed: int = 7) -> str:
    """The shared small sweep, deep enough and with one low threshold variant so that many
    combinations form planetesimals (in the wide band, :data:`WIDE_BAND`)."""
    text = small_spec_text(name=name, levels=16, prune=8, cascades=200, seed=seed)
    return text.replace(
        'thresholds = ["nominal", "relaxed"]',
        'thresholds = ["relaxed", "low"]\nthreshold_variants = { low = [0.01, 0.01] }',
    )


def exact_text(name: str, St_L: str = "[0.04, 0.01]") -> str:
    lines = [
        ln
        for ln in mc_text(name=name).splitlines()
        if not ln.startswith(("prune_level", "cascades", "shards", "seed"))
    ]
    return "\n".join(lines).replace('"montecarlo"', '"exact"').replace("[0.04, 0.01]", St_L)


SPECS = {
    "mc": mc_text("mc"),
    "exact": exact_text("exact"),
    "mc_grid": mc_text("mc_grid", seed=8).replace("F_rho = [1, 10]", "F_rho = [3, 10]"),
    "mc_rho": mc_text("mc_rho") + "rho_m = 2.0\n",
    "exact_other_St": exact_text("exact_other_St", St_L="[0.02]"),
    "exact_short": exact_text("exact_short").replace("levels = 16", "levels = 10"),
}


@pytest.fixture(scope="module")
def runs(tmp_path_factory, dask_inproc) -> dict:
    d = tmp_path_factory.mktemp("compare")
    out = {}
    for key, text in SPECS.items():
        spec = parse_spec(text + WIDE_BAND)
        report = run_sweep(spec, d / "results", catalog_dir=d / "catalog", client=dask_inproc)
        out[key] = (spec, report.store)
    return out


def compare_cli(capsys, *args: str) -> tuple[int, str, str]:
    code = main(["compare", *args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


# --------------------------------------------------------------------------------------------
# Error variables in runs


def test_error_variables_equal_the_eager_jackknife(runs) -> None:
    spec, store = runs["mc"]
    plan = make_plan(spec)
    combos = combination_grid(spec)
    c = spec.cascade
    assert plan.error_groups == 4  # min(shards, 8)
    ds = xr.open_zarr(store, group="imf")
    for i, st in enumerate(plan.St_L):
        parts = {
            t.key: run_shard(
                t.St_L, c.levels, c.prune_level, t.cascades, plan.grid, t.seed_sequence()
            )
            for t in plan.shards_of(i)
        }
        total = sum_shards(list(parts.values()))
        groups = []
        for members in plan.error_groups_of(i):
            g = sum_shards([parts[t.key] for t in members])
            groups.append(
                SampleGroup(g.n_samples, [(lc.row0, lc.col0, lc.counts) for lc in g.level_counts])
            )
        levels = [(N, total.dense(N) / float(total.n_samples[N - 1])) for N in plan.levels]
        ev = evaluate_stokes(st, levels, plan.grid, combos, sample_groups=groups)
        order = store_order(store, combos)  # the store keeps the nebula axes ascending
        for name in ERROR_VARIABLES:
            expected = getattr(ev, name)
            for axis, index in enumerate(order):
                expected = np.take(expected, index, axis=axis)
            np.testing.assert_array_equal(ds[name].sel(St_L=st).values, expected, name)
    for name, (_, _, units, long_name) in ERROR_VARIABLES.items():
        assert ds[name].attrs["units"] == units and ds[name].attrs["long_name"] == long_name
        assert ds[name].attrs["error_groups"] == 4
    forms = ds.has_admissible_peak.values
    assert forms.any()
    assert (ds.n_region_samples.values[forms] > 0).all()
    assert (ds.n_region_samples.values[~ds.in_budget.values] == -1).all()


def test_exact_runs_have_no_error_variables(runs) -> None:
    _, store = runs["exact"]
    ds = xr.open_zarr(store, group="imf")
    assert not set(ERROR_VARIABLES) & set(ds.variables)
    assert "error_groups" not in RunReader(store).summary()


def test_run_summary_reports_the_error_bars(runs) -> None:
    _, store = runs["mc"]
    s = RunReader(store).summary()
    assert s["error_groups"] == 4
    ds = xr.open_zarr(store, group="imf")
    forms = ds.has_admissible_peak.values
    rel = ds.D_peak_km_stderr.values[forms] / ds.D_peak_km.values[forms]
    assert s["D_peak_rel_stderr"]["median"] == pytest.approx(np.nanmedian(rel))
    assert s["peaks_below_10_samples"] == int((ds.n_region_samples.values[forms] < 10).sum())
    line = _error_bar_line(s)
    assert "jackknife over 4 shard groups" in line
    assert f"{100 * s['D_peak_rel_stderr']['median']:.2g}%" in line
    assert f"{s['peaks_below_10_samples']} of {s['with_admissible_peak']} admissible" in line


def test_error_groups_one_turns_the_estimate_off(tmp_path, dask_inproc) -> None:
    text = small_spec_text(name="nogroups").replace("shards = 4", "shards = 4\nerror_groups = 1")
    spec = parse_spec(text)
    assert spec.spec_hash != parse_spec(small_spec_text(name="nogroups")).spec_hash
    report = run_sweep(spec, tmp_path / "r", catalog_dir=tmp_path / "c", client=dask_inproc)
    ds = xr.open_zarr(report.store, group="imf")
    assert not set(ERROR_VARIABLES) & set(ds.variables)


# --------------------------------------------------------------------------------------------
# cascade compare


def test_compare_a_run_with_itself_agrees_with_zero_differences(runs, capsys) -> None:
    for key in ("mc", "exact"):
        store = str(runs[key][1])
        code, out, _ = compare_cli(capsys, store, store, "--json")
        assert code == 0
        result = json.loads(out)
        assert set(result["verdicts"].values()) == {"agrees"}
        assert len(result["rows"]) == 4  # 2 St_L x 2 thresholds
        for row in result["rows"]:
            assert row["forming_a"] == row["forming_b"]
            assert row["max_abs_dlog10_D_peak"] in (0.0, None)
            assert row["max_abs_dlog10_Mdot_ratio"] in (0.0, None)
            assert row["max_abs_z_D_peak"] in (0.0, None)
            assert row["n_disagree"] == row["n_undersampled"] == 0
        assert any(row["forming_a"] for row in result["rows"])
        code, text, _ = compare_cli(capsys, store, store)
        assert code == 0 and "St_L 0.04: agrees" in text and "St_L 0.01: agrees" in text


def test_compare_montecarlo_with_exact(runs) -> None:
    mc_store, ex_store = runs["mc"][1], runs["exact"][1]
    result = compare_runs(mc_store, ex_store, min_samples=5)
    mc = xr.open_zarr(mc_store, group="imf")
    ex = xr.open_zarr(ex_store, group="imf")
    assert set(result.verdicts.values()) <= set(VERDICTS)
    for row in result.rows:
        sel = {"St_L": row.St_L, "threshold": row.threshold}
        a, b = mc.sel(sel), ex.sel(sel)
        # forming as everywhere (docs/thresholds.md#forming): the stored forming
        both = (a.forming & b.forming).values
        assert row.forming_a == int(a.forming.values.sum())
        assert row.forming_b == int(b.forming.values.sum())
        if both.any():
            d = np.abs(np.log10(a.D_peak_km.values[both]) - np.log10(b.D_peak_km.values[both]))
            assert row.max_abs_dlog10_D_peak == pytest.approx(d.max())
        # deepest level with >= 5 samples in the region of some combination
        ok = (a.region_samples.values[a.in_budget.values] >= 5).any(axis=0)
        expected = int(a.N.values[np.flatnonzero(ok)[-1]]) if ok.any() else 0
        assert row.deepest_resolved_N_a == expected
        assert row.deepest_resolved_N_b is None  # the exact run has no samples
        # the exact run finds forming regions the few Monte-Carlo samples miss
        if row.forming_b > row.forming_a:
            assert row.verdict != "agrees"
    # a threshold of 1e9 samples is never met: nothing is resolved, so nothing disagrees
    strict = compare_runs(mc_store, ex_store, min_samples=10**9)
    assert all(r.n_disagree == 0 and r.resolved_peaks == 0 for r in strict.rows)


def test_compare_aligns_different_nebula_grids_on_the_common_part(runs) -> None:
    result = compare_runs(runs["mc"][1], runs["mc_grid"][1])
    assert result.common["F_rho"] == [10.0]
    assert result.common["alpha"] == [1e-4, 1e-3]
    mc = xr.open_zarr(runs["mc"][1], group="imf").sel(F_rho=[10.0])
    for row in result.rows:
        sel = mc.sel(St_L=row.St_L, threshold=row.threshold)
        assert row.compared == int(sel.in_budget.values.sum())
        assert row.forming_a == int(sel.has_admissible_peak.values.sum())
    # different seeds: the two Monte-Carlo runs differ somewhere
    assert any((r.max_abs_dlog10_D_peak or 0) > 0 for r in result.rows)


def test_compare_refuses_different_physics(runs, capsys) -> None:
    code, out, err = compare_cli(capsys, str(runs["mc"][1]), str(runs["mc_rho"][1]))
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("cascade: error: ")
    assert "nebula.rho_m" in err and "3.0" in err and "2.0" in err
    with pytest.raises(CompareError, match=r"nebula\.rho_m"):
        compare_runs(runs["mc_rho"][1], runs["exact"][1])


def test_compare_refuses_runs_without_common_coordinates(runs, capsys, tmp_path) -> None:
    code, _, err = compare_cli(capsys, str(runs["exact"][1]), str(runs["exact_other_St"][1]))
    assert code == 2 and "share no St_L values" in err and err.count("\n") == 1
    code, _, err = compare_cli(capsys, str(runs["exact"][1]), str(tmp_path / "missing.zarr"))
    assert code == 2 and err.startswith("cascade: error: ") and err.count("\n") == 1


def test_compare_takes_peaks_again_over_the_common_levels(runs) -> None:
    """16 exact levels against the same model's first 10: over N = 1..10 they are the same."""
    result = compare_runs(runs["exact"][1], runs["exact_short"][1])
    assert result.common["N"] == list(range(1, 11))
    assert result.run_a.peaks_over_common_levels
    assert not result.run_b.peaks_over_common_levels
    assert set(result.verdicts.values()) == {"agrees"}
    short = xr.open_zarr(runs["exact_short"][1], group="imf")
    full = xr.open_zarr(runs["exact"][1], group="imf")
    deeper = (full.N_peak > 10).values.sum()
    assert deeper > 0  # without taking the peaks again these would differ
    for row in result.rows:
        sel = short.sel(St_L=row.St_L, threshold=row.threshold)
        assert row.forming_a == row.forming_b == int(sel.has_admissible_peak.values.sum())
        assert (row.max_abs_dlog10_D_peak or 0.0) == 0.0
        assert (row.max_abs_dlog10_Mdot_ratio or 0.0) < 1e-12


def test_report_shows_the_error_bars(runs) -> None:
    from pipeline.figures.report import _error_bars
    from pipeline.store.reader import RunReader

    section = _error_bars(RunReader(runs["mc"][1]))
    assert "Jackknife over 4 groups of shards" in section
    ds = xr.open_zarr(runs["mc"][1], group="imf").sel(St_L=0.04, threshold="low")
    forms = ds.has_admissible_peak.values
    rel = ds.D_peak_km_stderr.values[forms] / ds.D_peak_km.values[forms]
    resolved = int((ds.n_region_samples.values[forms] >= 10).sum())
    row = f"<td>{int(forms.sum())}</td><td>{resolved}</td><td>{100 * np.nanmedian(rel):.2g}%</td>"
    assert row in section
    assert "No Monte-Carlo error estimate" in _error_bars(RunReader(runs["exact"][1]))
