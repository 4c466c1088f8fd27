"""The run reader: the one place that knows the store layout (counts vs probability, masks)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
import zarr

from pipeline.store import run_store, zarr_io
from pipeline.store.reader import RunReadError, open_reader

METHODS = ("montecarlo", "exact")


def raw_plane(store: Path, St_L: float, n_index: int) -> np.ndarray:
    """The plane straight from zarr, at the position of the ``St_L`` label in the stored
    (ascending) coordinate (what the layout documents)."""
    st_index = zarr_io.st_l_position(store, "cascade", St_L)
    root = zarr.open_group(str(store), mode="r", use_consolidated=False)
    if "counts" in root["cascade"]:
        counts = np.asarray(root["cascade/counts"][st_index, n_index], dtype=np.float64)
        return counts / float(root["cascade/n_samples"][st_index, n_index])
    return np.asarray(root["cascade/probability"][st_index, n_index], dtype=np.float64)


@pytest.mark.parametrize("method", METHODS)
def test_plane_is_the_per_bin_probability_of_either_method(figure_runs, method):
    reader = open_reader(figure_runs[method])
    assert reader.method == method
    plane = reader.probability_plane(0.01, 7)
    assert plane.dims == ("log10_C", "log10_S")
    assert float(plane["St_L"]) == 0.01 and int(plane["N"]) == 7
    np.testing.assert_array_equal(plane.values, raw_plane(figure_runs[method], 0.01, 6))
    # the whole plane is one level's distribution: it sums to the probability on the grid
    assert 0.99 < float(plane.sum()) <= 1.0 + 1e-12


def _corrupt_all_chunks_but(store: Path, variable: str, keep: tuple[int, int]) -> int:
    chunk_root = store / "cascade" / variable / "c"
    n = 0
    for path in chunk_root.rglob("*"):
        if path.is_file():
            key = tuple(int(p) for p in path.relative_to(chunk_root).parts[:2])
            if key != keep:
                path.write_bytes(b"not a zstd frame")
                n += 1
    return n


@pytest.mark.parametrize("method", METHODS)
def test_plane_reads_only_its_own_chunks(figure_runs, method, tmp_path):
    copy = tmp_path / "run.zarr"
    shutil.copytree(figure_runs[method], copy)
    variable = "counts" if method == "montecarlo" else "probability"
    expected = raw_plane(copy, 0.04, 4)
    position = zarr_io.st_l_position(copy, "cascade", 0.04)
    assert _corrupt_all_chunks_but(copy, variable, (position, 4)) > 10
    reader = open_reader(copy)
    np.testing.assert_array_equal(reader.probability_plane(0.04, 5).values, expected)
    with pytest.raises(Exception):  # noqa: B017 - any decoding error proves the corruption bites
        reader.probability_plane(0.04, 6).values  # noqa: B018


@pytest.mark.parametrize("method", METHODS)
def test_c_marginals_sum_out_S_level_by_level(figure_runs, method):
    reader = open_reader(figure_runs[method])
    m = reader.c_marginals(0.04)
    assert m.dims == ("N", "log10_C") and list(m["N"].values) == list(range(1, 13))
    for k in (0, 5, 11):
        np.testing.assert_allclose(
            m.isel(N=k).values, raw_plane(figure_runs[method], 0.04, k).sum(axis=1), rtol=1e-12
        )


def test_samples_per_level(figure_runs):
    mc = open_reader(figure_runs["montecarlo"]).samples_per_level()
    raw = xr.open_zarr(figure_runs["montecarlo"], group="cascade")["n_samples"].values
    np.testing.assert_array_equal(mc.values, raw)
    # levels below the prune level double; from it on the live population stays 2^N_p
    assert mc.sel(St_L=0.04, N=2) == 2 * mc.sel(St_L=0.04, N=1)
    assert mc.sel(St_L=0.04, N=12) == mc.sel(St_L=0.04, N=9)
    assert open_reader(figure_runs["exact"]).samples_per_level() is None


@pytest.mark.parametrize("method", METHODS)
def test_peaks_are_masked_where_nothing_forms(figure_runs, method):
    reader = open_reader(figure_runs[method])
    raw = xr.open_zarr(figure_runs[method], group="imf").load()
    peaks = reader.peaks()
    forms = raw["has_admissible_peak"].values
    assert (peaks["forms"].values == forms).all()
    d = peaks["D_peak_km"].values
    assert np.isnan(d[~forms]).all() and np.isfinite(d[forms]).all()
    n_peak = peaks["N_peak"].values
    assert np.isnan(n_peak[raw["N_peak"].values == -1]).all()
    np.testing.assert_array_equal(n_peak[forms], raw["N_peak"].values[forms])


@pytest.mark.parametrize("method", METHODS)
def test_forming_combinations_in_an_Mdot_range(figure_runs, method):
    reader = open_reader(figure_runs[method])
    raw = xr.open_zarr(figure_runs[method], group="imf").load()
    lo, hi = 1e-2, 1e2
    rows = reader.forming_combinations(mdot_ratio=(lo, hi))
    ratio = raw["Mdot_ratio"].values
    expected = raw["has_admissible_peak"].values & (ratio >= lo) & (ratio <= hi)
    assert len(rows) == int(expected.sum())
    assert ((rows["Mdot_ratio"] >= lo) & (rows["Mdot_ratio"] <= hi)).all()
    for _, row in rows.iterrows():
        sel = {d: row[d] for d in ("St_L", "alpha", "F_rho", "A_ratio", "F_beta", "threshold")}
        assert bool(raw["has_admissible_peak"].sel(sel))
        assert float(raw["D_peak_km"].sel(sel)) == row["D_peak_km"]
        assert int(raw["N_peak"].sel(sel)) == row["N_peak"]
    one = reader.forming_combinations(St_L=0.01, threshold="relaxed")
    assert set(one["St_L"]) <= {0.01} and set(one["threshold"]) <= {"relaxed"}
    n = raw["has_admissible_peak"].sel(St_L=0.01, threshold="relaxed").values.sum()
    assert len(one) == int(n)


def test_open_reader_errors_name_the_run(figure_runs, tmp_path):
    with pytest.raises(RunReadError, match="no run store at that path and no run of that name"):
        open_reader(tmp_path / "missing.zarr", catalog_dir=tmp_path)
    (tmp_path / "plain").mkdir()
    with pytest.raises(RunReadError, match="not a run store"):
        open_reader(tmp_path / "plain")
    copy = tmp_path / "partial.zarr"
    shutil.copytree(figure_runs["exact"], copy)
    zarr_io.open_root(copy)["imf"].attrs["complete_St_L"] = [0.04]  # 0.01 not evaluated
    run_store.set_status(copy, "interrupted")
    with pytest.raises(RunReadError, match=r"not complete \(status 'interrupted'.*1 of 2"):
        open_reader(copy)
    assert not open_reader(copy, require_complete=False).is_complete


def test_combination_carries_the_spec_threshold_factors(figure_runs):
    reader = open_reader(figure_runs["exact"])
    c = reader.combination(
        St_L=0.04, alpha=1e-3, F_rho=10.0, A_ratio=3.0, F_beta=0.1, threshold="relaxed"
    )
    assert (c.f_1, c.f_2) == pytest.approx((1 / 3, 1 / 3))
    assert c.region.name == "inner"
    with pytest.raises(RunReadError, match=r"alpha = 0.002 is not in run .*0.0001, 0.001"):
        reader.combination(
            St_L=0.04, alpha=2e-3, F_rho=10.0, A_ratio=3.0, F_beta=0.1, threshold="relaxed"
        )
