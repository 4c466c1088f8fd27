"""``cascade compare`` without runs: the pure verdicts, the typed result's JSON and its table
(pipeline.analysis.compare, pipeline.analysis.compare_text)."""

from __future__ import annotations

import json

import numpy as np

from pipeline.analysis.compare import (
    VERDICTS,
    CompareSettings,
    Comparison,
    ComparisonRow,
    RunDescription,
    combination_verdicts,
    row_verdict,
    worst_verdict,
)
from pipeline.analysis.compare_text import format_comparison


def test_worst_verdict_orders_the_verdicts() -> None:
    for i, x in enumerate(VERDICTS):
        for j, y in enumerate(VERDICTS):
            assert worst_verdict(x, y) == VERDICTS[max(i, j)]


def test_row_verdict_takes_the_worst_combination() -> None:
    none = np.zeros(3, dtype=bool)
    one = np.array([False, True, False])
    assert row_verdict(none, none) == "agrees"
    assert row_verdict(none, one) == "undersampled"
    assert row_verdict(one, none) == "disagrees"
    assert row_verdict(one, one) == "disagrees"


def test_combination_verdicts_follow_the_rules() -> None:
    # columns: 0 agrees (no difference), 1 disagrees (decisive and out of errors),
    # 2 undersampled (differs, not resolved), 3 within the errors (decisive, not out of them),
    # 4 disagrees (an exact run finds no forming region where the other resolves one)
    differs = np.array([False, True, True, True, True])
    resolved = np.array([True, True, False, True, True])
    decisive = np.array([False, True, False, True, False])
    out_of_errors = np.array([False, True, True, False, False])
    unmatched = np.array([False, False, False, False, True])
    disagree, undersampled = combination_verdicts(
        differs, resolved, decisive, out_of_errors, unmatched
    )
    np.testing.assert_array_equal(disagree, [False, True, False, False, True])
    np.testing.assert_array_equal(undersampled, [False, False, True, False, False])
    # a disagreeing combination is never also undersampled
    _, undersampled = combination_verdicts(
        differs, ~resolved, np.ones(5, dtype=bool), np.ones(5, dtype=bool), unmatched
    )
    assert not undersampled[differs].any()


def _run(store: str, method: str, has_stderr: bool) -> RunDescription:
    mc = method == "montecarlo"
    return RunDescription(
        store=store,
        name=store.removesuffix(".zarr"),
        method=method,
        St_L=1,
        levels=12,
        bins=40,
        has_stderr=has_stderr,
        peaks_over_common_levels=False,
        cascades=200 if mc else None,
        shards=8 if mc else None,
    )


def _row(threshold: str, verdict: str, dlog: float | None) -> ComparisonRow:
    return ComparisonRow(
        St_L=0.04,
        threshold=threshold,
        compared=16,
        forming_a=5,
        forming_b=6,
        forming_both=5,
        max_abs_dlog10_D_peak=dlog,
        max_abs_dlog10_Mdot_ratio=None if dlog is None else float("inf"),
        max_abs_z_D_peak=None,
        max_abs_z_Mdot_ratio=1.25,
        resolved_peaks=4,
        deepest_resolved_N_a=11,
        deepest_resolved_N_b=None,
        n_disagree=int(verdict == "disagrees"),
        n_undersampled=int(verdict == "undersampled"),
        verdict=verdict,
    )


def _comparison() -> Comparison:
    return Comparison(
        run_a=_run("mc.zarr", "montecarlo", True),
        run_b=_run("exact.zarr", "exact", False),
        common={
            "St_L": [0.04],
            "N": [1, 2, 3],
            "alpha": [1e-4],
            "F_rho": [10.0],
            "A_ratio": [3.0],
            "F_beta": [1.0],
            "threshold": ["nominal", "low"],
        },
        settings=CompareSettings(min_samples=10, z_max=3.0, tolerance_dex=0.01),
        notes=("cascade.bins differs (40 vs 80)",),
        rows=(_row("nominal", "agrees", 0.0), _row("low", "undersampled", None)),
        verdicts={"0.04": "undersampled"},
    )


def test_as_dict_is_the_json_of_cascade_compare() -> None:
    d = _comparison().as_dict()
    assert list(d) == ["run_a", "run_b", "common", "settings", "notes", "rows", "verdicts"]
    # Monte-Carlo runs name their sampling; exact runs have no such keys
    assert d["run_a"]["cascades"] == 200 and d["run_a"]["shards"] == 8
    assert "cascades" not in d["run_b"] and "shards" not in d["run_b"]
    assert list(d["run_b"]) == [
        "store", "name", "method", "St_L", "levels", "bins", "has_stderr",
        "peaks_over_common_levels",
    ]  # fmt: skip
    assert d["settings"] == {"min_samples": 10, "z_max": 3.0, "tolerance_dex": 0.01}
    assert d["rows"][1]["threshold"] == "low" and d["rows"][1]["max_abs_dlog10_D_peak"] is None
    assert list(d["rows"][0])[:3] == ["St_L", "threshold", "compared"]
    assert list(d["rows"][0])[-1] == "verdict"
    assert json.loads(json.dumps(d)) == json.loads(json.dumps(d, sort_keys=True))


def test_format_comparison_renders_every_row_and_verdict() -> None:
    text = format_comparison(_comparison())
    lines = text.splitlines()
    assert lines[0] == "A: mc.zarr (montecarlo, 12 levels, 40 bins, 200 cascades per St_L)"
    assert lines[1] == "B: exact.zarr (exact, 12 levels, 40 bins)"
    assert lines[2] == (
        "common: 1 St_L, N 1..3, 1 alpha, 1 F_rho, 1 A_ratio, 1 F_beta, 2 threshold"
    )
    # a run with standard errors: no tolerance clause
    assert lines[3].endswith("disagrees: |z| > 3")
    assert lines[4] == "note: cascade.bins differs (40 vs 80)"
    nominal = next(ln for ln in lines if " nominal " in ln)
    assert nominal.split()[-1] == "agrees" and " inf " in nominal and "1.25" in nominal
    assert "11/-" in nominal and "5/6" in nominal and "4/5" in nominal
    low = next(ln for ln in lines if " low " in ln)
    assert low.split()[-1] == "undersampled"
    assert lines[-1] == "St_L 0.04: undersampled"


def test_format_comparison_names_the_tolerance_without_standard_errors() -> None:
    c = _comparison()
    no_errors = Comparison(
        run_a=_run("a.zarr", "exact", False),
        run_b=_run("b.zarr", "exact", False),
        common=c.common,
        settings=c.settings,
        notes=(),
        rows=c.rows,
        verdicts=c.verdicts,
    )
    assert "(no standard errors: |dlog10| > 0.01)" in format_comparison(no_errors)
