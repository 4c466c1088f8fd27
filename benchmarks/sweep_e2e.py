"""End-to-end sweep benchmarks (issue 4 goals). Prints one JSON object on stdout.

    python benchmarks/sweep_e2e.py demo          # sweeps/quickstart.toml on 2 workers
    python benchmarks/sweep_e2e.py paper-inner   # sweeps/paper-inner.toml end to end + evaluate
    python benchmarks/sweep_e2e.py scaling       # one Monte-Carlo sweep on 1 and on 2 workers

Every run goes to a fresh temporary store. Peak memory is each worker process's peak RSS.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.store import cube, results, zarr_io  # noqa: E402
from pipeline.sweep.runner import dask_client, run_sweep  # noqa: E402
from pipeline.sweep.spec import load_spec, parse_spec  # noqa: E402


def _peak_rss_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2


def _spin(n: int) -> float:
    t = time.perf_counter()
    x = 0
    for i in range(n):
        x += i * i % 7
    return time.perf_counter() - t


def machine_speedup(n: int = 10_000_000) -> float:
    """How much faster this machine does two equal CPU-bound jobs in 2 processes than in 1.

    The baseline for the sweep's speedup: on a machine whose 2 vCPUs share one physical core the
    answer is ~1.0 and no code can scale past it.
    """
    from multiprocessing import get_context

    # best of three for each: the machine is shared and a single timing is easily disturbed
    serial = 2 * min(_spin(n) for _ in range(3))
    with get_context("spawn").Pool(2) as pool:
        pool.map(_spin, [1000, 1000])  # start both processes first
        parallel = min(max(pool.map(_spin, [n, n])) for _ in range(3))  # timed in-process
    return serial / parallel


def timed_run(spec, workers: int, store_dir: Path) -> dict:
    with dask_client(None, workers, 1, None) as client:
        client.run(lambda: None)
        t0 = time.perf_counter()
        report = run_sweep(spec, store_dir, catalog_dir=store_dir / "catalog", client=client)
        wall = time.perf_counter() - t0
        out = {"wall_s": wall, "store": str(report.store), "shards": report.shards_executed}
        if results.has_error_variables(report.store):
            # a Monte-Carlo error estimate needs the shard files, gone once the run is complete:
            # the evaluate stage cannot be re-run alone (benchmarks/error_bars.py times it)
            out["peak_rss_gb_per_worker"] = sorted(client.run(_peak_rss_gb).values())
            return out
        # evaluate stage alone: forget the imf completion flags and resume (cube is complete)
        flags = zarr_io.open_array(report.store, f"{results.GROUP}/complete")
        flags[:] = np.zeros(flags.shape, dtype=bool)
        t1 = time.perf_counter()
        again = run_sweep(spec, store_dir, catalog_dir=store_dir / "catalog", client=client)
        out["evaluate_wall_s"] = time.perf_counter() - t1
        assert again.cascade_tasks == 0 and again.evaluate_tasks == len(spec.cascade.St_L)
        rss = client.run(_peak_rss_gb)
        out["peak_rss_gb_per_worker"] = sorted(rss.values())
        assert zarr_io.completed(report.store, cube.GROUP).all()
    return out


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("what", choices=("demo", "paper-inner", "scaling"))
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        if args.what == "demo":
            spec = load_spec(ROOT / "sweeps" / "quickstart.toml")
            out = {"benchmark": "demo", **timed_run(spec, 2, d)}
        elif args.what == "paper-inner":
            spec = load_spec(ROOT / "sweeps" / "paper-inner.toml")
            out = {"benchmark": "paper-inner", **timed_run(spec, 2, d)}
        else:
            # the quickstart's Monte-Carlo sweep, in 16 shards per St_L for an even split
            text = (ROOT / "sweeps" / "quickstart.toml").read_text()
            text = text.replace("shards = 8 ", "shards = 16")
            spec = parse_spec(text)
            one = timed_run(spec, 1, d / "one")
            two = timed_run(spec, 2, d / "two")
            machine = machine_speedup()
            out = {
                "benchmark": "scaling",
                "machine_speedup_2_processes": machine,
                "cascades_per_St_L": spec.cascade.cascades,
                "wall_s_1_worker": one["wall_s"],
                "wall_s_2_workers": two["wall_s"],
                "speedup": one["wall_s"] / two["wall_s"],
                "speedup_relative_to_machine": one["wall_s"] / two["wall_s"] / machine,
            }
        out.pop("store", None)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
