"""``cascade validate``'s cost estimate: samples, CPU time, store size, memory, and the warnings
when a run will not fit the machine."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from pipeline.model.montecarlo import expected_samples_per_level
from pipeline.sweep import cost
from pipeline.sweep.spec import load_spec, parse_spec
from tests.conftest import small_spec_text

ROOT = Path(__file__).resolve().parents[2]


def test_samples_match_the_sampler_and_scale_with_cascades() -> None:
    spec = parse_spec(small_spec_text(levels=12, prune=5, cascades=40))
    per_level = expected_samples_per_level(12, 5, 40)
    assert cost.samples_per_sweep(spec) == 2 * int(per_level.sum())
    double = cost.estimate_cost(parse_spec(small_spec_text(levels=12, prune=5, cascades=80)))
    single = cost.estimate_cost(spec)
    assert double.samples == 2 * single.samples
    np.testing.assert_allclose(double.cpu_s["cascade"], 2 * single.cpu_s["cascade"])
    assert single.cpu_s["cascade"] == single.samples / cost.MEASURED_SAMPLES_PER_CORE_S
    assert single.store_bytes_expected is None  # Monte-Carlo: only the bound


def test_monte_carlo_bound_holds_the_counts_at_their_stored_dtype(tmp_path: Path) -> None:
    # The counts are uint64 (8 B/bin): a bound at 4 B/bin was half the cube. The dtype is read
    # from the cube template itself, so a change of it breaks this test, not the bound.
    import xarray as xr

    from pipeline.model.grid import BinGrid
    from pipeline.store.cube import create_cube

    spec = parse_spec(small_spec_text(levels=12, prune=5, cascades=40))
    c = spec.cascade
    grid = BinGrid(bins=c.bins, log10_min=c.log10_range[0], log10_max=c.log10_range[1])
    create_cube(tmp_path / "cube.zarr", "montecarlo", c.St_L, list(range(1, c.levels + 1)), grid)
    counts = xr.open_zarr(tmp_path / "cube.zarr", group="cascade", consolidated=False)["counts"]
    assert counts.shape == (len(c.St_L), c.levels, c.bins, c.bins)
    est = cost.estimate_cost(spec)
    imf_bytes = est.store_bytes_max - counts.nbytes
    assert imf_bytes > 0
    # the cube beyond the counts is small: the per-level bookkeeping
    assert est.store_bytes_max < counts.nbytes * 2


def test_paper_inner_estimate_matches_its_reference_store_size() -> None:
    est = cost.estimate_cost(load_spec(ROOT / "sweeps" / "paper-inner.toml"))
    assert est.samples == 0 and est.largest_task == "exact"
    # the cube alone is 8 x 60 x 2000^2 float32
    assert est.store_bytes_max >= 8 * 60 * 2000**2 * 4
    # benchmarks/results/paper_inner.json: the measured store; the estimate keeps the imf
    # group at its uncompressed size, so it may be above it, by little, never below
    measured = json.loads((ROOT / "benchmarks" / "results" / "paper_inner.json").read_text())
    assert 1.0 <= est.store_bytes_expected / measured["store_bytes"] < 1.15


def test_fit_warnings_name_memory_and_disk() -> None:
    spec = load_spec(ROOT / "sweeps" / "paper-inner.toml")
    est = cost.estimate_cost(spec)
    ok = cost.fit_warnings(est, spec, "results", memory_bytes=64e9, disk_free_bytes=10**13)
    assert ok == []
    tight = cost.fit_warnings(est, spec, "results", memory_bytes=0.5e9, disk_free_bytes=0.5e9)
    assert len(tight) == 2
    assert tight[0].startswith("memory:") and "2 workers sharing 0.5 GB" in tight[0]
    assert tight[1].startswith("disk:") and "0.5 GB free under results" in tight[1]
    # more threads per worker need more memory per worker
    assert cost.estimate_cost(spec, threads_per_worker=2).worker_peak_bytes > est.worker_peak_bytes


def test_validate_prints_the_cost_without_loading_numba(tmp_path: Path) -> None:
    code = (
        "import sys; from pipeline.cli import main; "
        f"rc = main(['validate', {str(ROOT / 'sweeps' / 'quickstart.toml')!r}, '--store', "
        f"{str(tmp_path)!r}]); assert 'numba' not in sys.modules; sys.exit(rc)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    text = out.stdout
    expected = cost.describe(cost.estimate_cost(load_spec(ROOT / "sweeps" / "quickstart.toml")))
    assert expected[0] == "  cost: 1.72e+09 Monte-Carlo samples"  # 2 x 20000 x 43006
    assert text.splitlines()[-len(expected) :] == expected  # and no warning after them
