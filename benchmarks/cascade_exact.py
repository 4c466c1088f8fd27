"""Benchmark of the exact one-point solver (pipeline.model.exact, docs/model.md#exact-solver).

The paper workload: the 8 St_L of docs/model.md#parameter-grids x 60 levels at 2000 x 2000 bins over
[-10, 10], on 2 worker processes (``concurrent.futures.ProcessPoolExecutor``, spawned, one St_L per
task, longest first). Each task streams the levels and drops them after a checksum, so memory is the
solver's working arrays plus one level.

Prints ONE JSON object on stdout:

* ``wall_s``: wall time of the whole workload, including process start-up and loading the
  cached numba kernels (goal <= 180 s on 2 cores);
* ``peak_memory_gb``: sum over the processes involved (the 2 workers and this parent) of each
  one's peak resident set (``VmHWM``; ``ru_maxrss`` where /proc is missing), goal <= 4 GB;
  ``peak_memory_gb_per_process`` lists them;
* ``max_probability_error``: max over St_L and levels of
  ``|sum(P_N) + off_grid + truncated - 1|`` (probability bookkeeping, docs/model.md#exact-solver);
* ``max_mean_error``: max of ``|E[C] - 1|`` and ``|E[S] - 1|`` over the whole extended lattice
  (bins at their centres); ``max_mean_error_on_grid`` the same for ``sum_i P_i 10^centre`` on the
  grid only, which also misses what fell off the grid (``max_off_grid``: S drifts below 1e-10
  by level 60, and those cells carry C);
* ``per_St_L``: seconds, worker pid and the worst errors per St_L.

Run: ``.venv/bin/python benchmarks/cascade_exact.py`` (``--quick`` for 2 St_L x 20 levels at
500 bins).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import platform
import resource
import sys
import time
from concurrent.futures import ProcessPoolExecutor

PAPER_ST_L = (0.16, 0.08, 0.04, 0.02, 0.01, 0.005, 0.0025, 0.0001)
# Rough relative cost (measured) so that the longest tasks start first.
_COST_ORDER = (0.005, 0.01, 0.02, 0.0025, 0.04, 0.08, 0.0001, 0.16)


def _peak_rss_gb() -> float:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024**2
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2


def _run_one(St_L: float, levels: int, bins: int, lo: float, hi: float) -> dict[str, object]:
    """One St_L: stream all levels, keep only checksums."""
    import numpy as np

    from pipeline.model.exact import exact_levels
    from pipeline.model.grid import BinGrid

    grid = BinGrid(bins, lo, hi)
    c = np.power(10.0, grid.centers)
    t0 = time.perf_counter()
    worst = {"prob": 0.0, "mean": 0.0, "mean_grid": 0.0, "off": 0.0, "trunc": 0.0}
    for lev in exact_levels(St_L, levels, grid):
        p = lev.probability
        total = float(p.sum()) + lev.off_grid + lev.truncated
        worst["prob"] = max(worst["prob"], abs(total - 1.0))
        worst["mean"] = max(worst["mean"], float(np.abs(lev.mean - 1.0).max()))
        m_grid = (float(p.sum(axis=1) @ c), float(p.sum(axis=0) @ c))
        worst["mean_grid"] = max(worst["mean_grid"], *(abs(m - 1.0) for m in m_grid))
        worst["off"] = max(worst["off"], lev.off_grid)
        worst["trunc"] = max(worst["trunc"], lev.truncated)
        del p, lev
    return {
        "St_L": St_L,
        "seconds": time.perf_counter() - t0,
        "pid": os.getpid(),
        "peak_rss_gb": _peak_rss_gb(),
        **{f"max_{k}_error" if k in ("prob", "mean", "mean_grid") else f"max_{k}": v
           for k, v in worst.items()},
    }  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="2 St_L x 20 levels at 500 bins")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    if args.quick:
        st_l, levels, bins = (0.04, 0.16), 20, 500
    else:
        st_l, levels, bins = PAPER_ST_L, 60, 2000
    order = sorted(st_l, key=lambda s: _COST_ORDER.index(s) if s in _COST_ORDER else -1)
    # One thread per process for every library that might start a pool.
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
        os.environ[var] = "1"
    ctx = multiprocessing.get_context("spawn")
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers, mp_context=ctx) as pool:
        futures = [pool.submit(_run_one, s, levels, bins, -10.0, 10.0) for s in order]
        results = [f.result() for f in futures]
    wall = time.perf_counter() - t0

    per_pid: dict[int, float] = {}
    for r in results:
        pid = int(r["pid"])
        per_pid[pid] = max(per_pid.get(pid, 0.0), float(r["peak_rss_gb"]))
    parent = _peak_rss_gb()
    children_max = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024**2
    out = {
        "benchmark": "cascade_exact",
        "wall_s": round(wall, 2),
        "peak_memory_gb": round(sum(per_pid.values()) + parent, 3),
        "peak_memory_gb_per_process": {
            **{f"worker_{pid}": round(v, 3) for pid, v in sorted(per_pid.items())},
            "parent": round(parent, 3),
        },
        "ru_maxrss_children_max_gb": round(children_max, 3),
        "max_probability_error": max(float(r["max_prob_error"]) for r in results),
        "max_mean_error": max(float(r["max_mean_error"]) for r in results),
        "max_mean_error_on_grid": max(float(r["max_mean_grid_error"]) for r in results),
        "max_off_grid": max(float(r["max_off"]) for r in results),
        "max_truncated": max(float(r["max_trunc"]) for r in results),
        "goals": {"wall_s": 180.0, "peak_memory_gb": 4.0},
        "config": {
            "St_L": list(st_l),
            "levels": levels,
            "bins": bins,
            "log10_range": [-10.0, 10.0],
            "workers": args.workers,
            "cpu_count": os.cpu_count(),
            "python": sys.version.split()[0],
            "machine": platform.machine(),
        },
        "per_St_L": sorted(
            (
                {
                    "St_L": r["St_L"],
                    "seconds": round(float(r["seconds"]), 2),
                    "pid": r["pid"],
                    "max_probability_error": r["max_prob_error"],
                    "max_mean_error": r["max_mean_error"],
                    "max_mean_error_on_grid": r["max_mean_grid_error"],
                    "max_off_grid": r["max_off"],
                }
                for r in results
            ),
            key=lambda d: -float(d["St_L"]),
        ),
    }
    out["meets_goals"] = out["wall_s"] <= 180.0 and out["peak_memory_gb"] <= 4.0
    print(json.dumps(out))


if __name__ == "__main__":
    main()
