"""End-to-end runs on a real LocalCluster, each compared with the same computation done eagerly."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from pipeline.model.evaluation import evaluate_stokes
from pipeline.model.montecarlo import run_shard, sum_shards
from pipeline.store import catalog, quantize
from pipeline.store.run_store import RunStoreError
from pipeline.sweep.plan import make_plan
from pipeline.sweep.runner import run_sweep
from pipeline.sweep.spec import parse_spec
from pipeline.sweep.tasks import execute
from pipeline.sweep.workspace import Workspace, store_paths
from tests.conftest import small_spec_text

IMF_VARS = ("I_P", "Phibar", "D_km", "D_peak_km", "N_peak", "Mdot_ratio", "in_budget")


def eager_counts(spec) -> tuple[np.ndarray, np.ndarray]:
    """Counts (St_L, N, bins, bins) and n_samples computed in this process, no Dask, no store."""
    plan = make_plan(spec)
    counts, n = [], []
    for i in range(len(plan.St_L)):
        parts = [
            run_shard(
                t.St_L,
                spec.cascade.levels,
                spec.cascade.prune_level,
                t.cascades,
                plan.grid,
                t.seed_sequence(),
            )
            for t in plan.shards_of(i)
        ]
        total = sum_shards(parts)
        counts.append(np.stack([total.dense(N) for N in plan.levels]))
        n.append(total.n_samples)
    return np.stack(counts), np.stack(n)


def eager_imf(spec, probabilities) -> list:
    """evaluate_stokes per St_L on in-memory probabilities [(N, P), ...] per St_L."""
    plan = make_plan(spec)
    return [
        evaluate_stokes(st, probabilities[i], plan.grid, plan.combinations)
        for i, st in enumerate(plan.St_L)
    ]


def tree_digest(path: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(path.rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(path)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def in_spec_order(ds: xr.Dataset, spec) -> xr.Dataset:
    """``ds`` selected by label in the spec's order (the store keeps numeric axes ascending)."""
    n = spec.nebula
    return ds.sel(
        St_L=list(spec.cascade.St_L),
        alpha=list(n.alpha),
        F_rho=list(n.F_rho),
        A_ratio=list(n.A_ratio),
        F_beta=list(n.F_beta),
        threshold=[v.name for v in n.threshold_variants],
    )


def assert_imf_equal(store: Path, spec, evaluations: list) -> None:
    ds = in_spec_order(xr.open_zarr(store, group="imf"), spec)
    for i, ev in enumerate(evaluations):
        for name in IMF_VARS:
            np.testing.assert_array_equal(ds[name].isel(St_L=i).values, getattr(ev, name))


@pytest.fixture(scope="module")
def mc_spec():
    return parse_spec(small_spec_text(name="mc"))


@pytest.fixture(scope="module")
def mc_eager(mc_spec):
    return eager_counts(mc_spec)


@pytest.fixture(scope="module")
def mc_run(tmp_path_factory, mc_spec, dask_client):
    d = tmp_path_factory.mktemp("mc")
    report = run_sweep(mc_spec, d / "results", catalog_dir=d / "catalog", client=dask_client)
    return d, report


def test_montecarlo_run_equals_eager(mc_spec, mc_eager, mc_run) -> None:
    d, report = mc_run
    counts, n_samples = mc_eager
    ds = xr.open_zarr(report.store, group="cascade")
    assert list(ds.St_L.values) == sorted(mc_spec.cascade.St_L) != list(mc_spec.cascade.St_L)
    ds = ds.sel(St_L=list(mc_spec.cascade.St_L))  # the eager arrays are in the spec's order
    np.testing.assert_array_equal(ds.counts.values, counts)
    np.testing.assert_array_equal(ds.n_samples.values, n_samples)
    assert sorted(ds.attrs["complete_St_L"]) == sorted(mc_spec.cascade.St_L)
    assert report.shards_executed == report.shards_total == 8
    probs = [
        [(N, counts[i, k] / n_samples[i, k]) for k, N in enumerate(ds.N.values)]
        for i in range(counts.shape[0])
    ]
    assert_imf_equal(report.store, mc_spec, eager_imf(mc_spec, probs))
    # the run is registered, the work files are gone, provenance is stamped
    entry = catalog.read_entry("mc", d / "catalog")
    assert entry.status == "complete" and entry.spec_hash == mc_spec.spec_hash
    assert not store_paths(mc_spec, d / "results")[1].exists()
    root = xr.open_datatree(report.store, engine="zarr")
    assert root.attrs["spec_hash"] == mc_spec.spec_hash
    assert root.attrs["status"] == "complete"
    assert parse_spec(root.attrs["spec"]).spec_hash == mc_spec.spec_hash


def test_rerun_recomputes_nothing(mc_spec, mc_run, dask_client) -> None:
    d, report = mc_run
    before = tree_digest(report.store / "cascade")
    again = run_sweep(mc_spec, d / "results", catalog_dir=d / "catalog", client=dask_client)
    assert again.shards_executed == 0 and again.cascade_tasks == 0 and again.evaluate_tasks == 0
    assert tree_digest(report.store / "cascade") == before


def test_one_worker_gives_identical_counts(tmp_path, mc_spec, mc_eager) -> None:
    from distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=1,
            threads_per_worker=1,
            processes=False,
            dashboard_address="127.0.0.1:0",
            worker_dashboard_address="127.0.0.1:0",  # loopback only, as every test server
        ) as cluster,
        Client(cluster) as client,
    ):
        report = run_sweep(mc_spec, tmp_path / "r", catalog_dir=tmp_path / "c", client=client)
    ds = xr.open_zarr(report.store, group="cascade").sel(St_L=list(mc_spec.cascade.St_L))
    np.testing.assert_array_equal(ds.counts.values, mc_eager[0])


def test_resume_runs_only_missing_shards(tmp_path, mc_spec, mc_eager, dask_client) -> None:
    plan = make_plan(mc_spec)
    _, work = store_paths(mc_spec, tmp_path / "r")
    ws = Workspace("unused", str(work), mc_spec.spec_hash)
    # An earlier attempt finished three shards before it was stopped.
    for t in plan.shard_tasks[:3]:
        assert execute(t, ws).ran
    report = run_sweep(mc_spec, tmp_path / "r", catalog_dir=tmp_path / "c", client=dask_client)
    assert report.shards_found_on_disk == 3
    assert report.shards_executed == len(plan.shard_tasks) - 3
    ds = xr.open_zarr(report.store, group="cascade").sel(St_L=list(mc_spec.cascade.St_L))
    np.testing.assert_array_equal(ds.counts.values, mc_eager[0])


def test_different_spec_under_same_name_is_refused(mc_spec, mc_run, dask_client) -> None:
    d, report = mc_run
    before = tree_digest(report.store)
    other = parse_spec(small_spec_text(name="mc", cascades=41))
    with pytest.raises(RunStoreError, match="different spec"):
        run_sweep(other, d / "results", catalog_dir=d / "catalog", client=dask_client)
    # same name in another store directory: the catalog still refuses it
    with pytest.raises(RunStoreError, match="different spec"):
        run_sweep(other, d / "elsewhere", catalog_dir=d / "catalog", client=dask_client)
    assert tree_digest(report.store) == before
    assert not (d / "elsewhere" / "mc.zarr").exists()


def test_exact_run_equals_eager(tmp_path, dask_client) -> None:
    from tests.exact_helpers import exact_level_probabilities

    text = small_spec_text(name="ex")
    lines = [
        ln
        for ln in text.splitlines()
        if not ln.startswith(("prune_level", "cascades", "shards", "seed"))
    ]
    spec = parse_spec("\n".join(lines).replace('"montecarlo"', '"exact"'))
    report = run_sweep(spec, tmp_path / "r", catalog_dir=tmp_path / "c", client=dask_client)
    plan = make_plan(spec)
    ds = xr.open_zarr(report.store, group="cascade")
    assert ds.probability.dtype == np.float32
    probs, stored_probs = [], []
    for st in plan.St_L:
        levels = list(exact_level_probabilities(st, spec.cascade.levels, plan.grid))
        exact64 = np.stack([p for _, p in levels])
        stored = ds.probability.sel(St_L=st).values
        # the solver values through the cube's encoding, nothing else
        for k in range(len(levels)):
            np.testing.assert_array_equal(stored[k], quantize.quantize_plane(exact64[k]))
            assert quantize.worst_suffix_error(exact64[k], stored[k]) <= quantize.SUFFIX_TOLERANCE
        kept = stored > 0
        assert (exact64[kept] > 0).all()
        assert np.abs(stored[kept] / exact64[kept] - 1.0).max() <= 2.0**-quantize.CELL_BITS
        # stored_mass is the float64 sum of exactly the stored values
        mass = ds.stored_mass.sel(St_L=st).values
        np.testing.assert_allclose(mass, stored.astype(np.float64).sum(axis=(1, 2)), rtol=1e-12)
        # the documented relation: stored_mass + off_grid = 1 within the encoding's tolerance
        off_grid = ds.off_grid_probability.sel(St_L=st).values
        assert np.abs(mass - exact64.sum(axis=(1, 2))).max() <= quantize.SUFFIX_TOLERANCE
        assert np.abs(mass + off_grid - 1.0).max() <= quantize.SUFFIX_TOLERANCE
        probs.append(levels)
        stored_probs.append(
            [(N, p.astype(np.float64)) for (N, _), p in zip(levels, stored, strict=True)]
        )
    # the stored imf is exactly a re-evaluation of the stored cube ...
    assert_imf_equal(report.store, spec, eager_imf(spec, stored_probs))
    # ... and within 1e-6 relative of the evaluation of the float64 solver output
    imf = in_spec_order(xr.open_zarr(report.store, group="imf"), spec)
    for i, ev in enumerate(eager_imf(spec, probs)):
        for name in IMF_VARS:
            want = np.asarray(getattr(ev, name))
            got = imf[name].isel(St_L=i).values
            if want.dtype.kind == "f":
                np.testing.assert_allclose(got, want, rtol=1e-6, atol=0.0, equal_nan=True)
            else:
                np.testing.assert_array_equal(got, want)


def test_exact_task_hands_its_evaluation_to_the_evaluate_task(tmp_path, monkeypatch) -> None:
    """The evaluate task of a St_L just solved takes the exact task's evaluation of the planes
    it stored instead of reading the cube back; the imf is bit-identical to reading it."""
    from pipeline.store import cube
    from pipeline.sweep.plan import EvaluateTask, ExactTask
    from pipeline.sweep.workspace import prepare_store

    lines = [
        ln
        for ln in small_spec_text(name="hand").splitlines()
        if not ln.startswith(("prune_level", "cascades", "shards", "seed"))
    ]
    spec = parse_spec("\n".join(lines).replace('"montecarlo"', '"exact"'))
    plan = make_plan(spec)
    store, work = store_paths(spec, tmp_path / "r")
    prepare_store(plan, store, None)
    ws = Workspace(str(store), str(work), spec.spec_hash)
    solve = next(t for t in plan.tasks if isinstance(t, ExactTask))
    evaluate = next(
        t for t in plan.tasks if isinstance(t, EvaluateTask) and t.cascade == solve.name
    )
    outcome = execute(solve, ws)
    assert outcome.evaluation is not None

    def no_reads(*args, **kwargs):
        raise AssertionError("the evaluate task read the cube")

    with monkeypatch.context() as m:
        m.setattr(cube, "level_probabilities", no_reads)
        execute(evaluate, ws, outcome)
    imf = xr.open_zarr(store, group="imf").sel(St_L=solve.St_L)
    handed = {name: imf[name].values.copy() for name in IMF_VARS}
    execute(evaluate, ws)  # no outcome (as on resume): reads the cube
    imf = xr.open_zarr(store, group="imf").sel(St_L=solve.St_L)
    for name in IMF_VARS:
        np.testing.assert_array_equal(imf[name].values, handed[name])
    assert (handed["I_P"] > 0).any()


def test_results_open_lazily_without_pipeline(mc_run) -> None:
    _, report = mc_run
    code = textwrap.dedent(f"""
        import sys, warnings
        warnings.simplefilter("error")
        import xarray as xr
        ds = xr.open_zarr({str(report.store)!r}, group="imf")
        assert "pipeline" not in sys.modules
        assert type(ds.D_peak_km.data).__module__.startswith("dask"), type(ds.D_peak_km.data)
        assert ds.D_peak_km.dims == ("St_L", "alpha", "F_rho", "A_ratio", "F_beta", "threshold")
        assert ds.I_P.dims[-1] == "N"
        cube = xr.open_zarr({str(report.store)!r}, group="cascade")
        for group in (ds, cube):
            for name, var in group.variables.items():
                assert "long_name" in var.attrs, name
                assert "description" in var.attrs, name
                flags = "flag_values" in var.attrs
                assert "units" in var.attrs or flags or var.dtype.kind in "bOTU", name
        sel = ds.D_peak_km.sel(alpha=1e-3, F_rho=10, threshold="nominal").values
        tree = xr.open_datatree({str(report.store)!r}, engine="zarr")
        assert set(tree.children) == {{"cascade", "imf", "integrity"}}
        print(sel.shape)
    """)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd="/", env=env, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "(2, 2, 2)"


def test_open_run_by_name_and_path(mc_run) -> None:
    import pipeline

    d, report = mc_run
    by_name = pipeline.open_run("mc", catalog_dir=str(d / "catalog"))
    by_path = pipeline.open_run(str(report.store))
    assert by_name["imf"].ds.D_peak_km.shape == by_path["imf"].ds.D_peak_km.shape
    assert by_name.attrs["spec_hash"] == by_path.attrs["spec_hash"]


def test_shard_files_of_another_spec_are_never_reused(tmp_path, mc_spec, dask_client) -> None:
    other = parse_spec(small_spec_text(name="mc", seed=8))
    plan = make_plan(other)
    _, work = store_paths(other, tmp_path / "r")
    t = plan.shard_tasks[0]
    execute(t, Workspace("unused", str(work), other.spec_hash))
    stale = work / f"{t.key.name}.npz"
    before = stale.read_bytes()
    with pytest.raises(RunStoreError, match="another spec"):
        run_sweep(mc_spec, tmp_path / "r", catalog_dir=tmp_path / "c", client=dask_client)
    assert stale.read_bytes() == before
