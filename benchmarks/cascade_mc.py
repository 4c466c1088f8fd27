"""Benchmark of the Monte-Carlo shard kernel (pipeline.model.montecarlo, docs/model.md#monte-carlo).

Prints ONE JSON object on stdout:

* ``samples_per_s``: binned samples per second of ``run_shard`` on one core at 2000 x 2000 bins,
  ``N_max = 30``, ``N_p = 10``, warm (the JIT compile is done by a small warm-up run first);
  the median over ``--repeats`` runs (``samples_per_s_best`` is the fastest run);
* ``reference_samples_per_s``: the plain-numpy reference kernel (``rng.beta`` draws +
  ``np.bincount`` on flat bin indices over the occupied span, ``reference_shard_numpy``,
  vectorised over ~2^21 values per call) in the same process, same configuration, fewer
  cascades; ``ratio`` = kernel / reference;
* ``cpu_samples_per_s``, ``reference_cpu_samples_per_s``, ``cpu_ratio``: the same runs timed by
  this thread's CPU time (``time.thread_time``) instead of the wall clock, so that time the
  process spent waiting for a core on a loaded machine is not counted (both kernels are
  single-threaded; numpy's reference runs in this thread too); ``load_average`` is
  ``os.getloadavg()`` at the start and at the end;
* ``peak_rss_gb_levels60``: peak resident memory (``ru_maxrss`` of a fresh subprocess, so it
  includes the interpreter, numpy, scipy and numba) of one shard at 2000 x 2000 bins,
  ``N_max = 60``, ``N_p = 20``, ``--cascades60`` cascades; ``baseline_rss_gb`` is the same
  subprocess's RSS after imports only; ``result_nbytes`` is that shard's ``ShardResult.nbytes``.

Run: ``.venv/bin/python benchmarks/cascade_mc.py`` (``--quick`` for a smoke run).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time

import numpy as np

from pipeline.model.grid import BinGrid
from pipeline.model.montecarlo import run_shard
from pipeline.model.montecarlo.reference import reference_shard_numpy

# Peak RSS of a fresh process: VmHWM from /proc (reset by exec, unlike ru_maxrss, which Linux
# carries over from the forking parent), ru_maxrss where /proc is missing.
_RSS_CHILD = r"""
import json, resource, sys, time
import numpy as np
from pipeline.model.grid import BinGrid
from pipeline.model.montecarlo import run_shard

def hwm_kb():
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss

st, cascades, bins = float(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
run_shard(st, 2, 1, 1, BinGrid(16), np.random.SeedSequence(0))  # load the compiled kernel
base = hwm_kb()
t = time.perf_counter()
r = run_shard(st, 60, 20, cascades, BinGrid(bins), np.random.SeedSequence(2020))
dt = time.perf_counter() - t
peak = hwm_kb()
print(json.dumps({"base_kb": base, "peak_kb": peak, "nbytes": r.nbytes, "seconds": dt,
                  "samples": int(r.n_samples.sum()),
                  "largest_box": max(int(lc.counts.size) for lc in r.level_counts)}))
"""


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--st-l", type=float, default=0.04)
    p.add_argument("--bins", type=int, default=2000)
    p.add_argument("--cascades", type=int, default=3000)
    p.add_argument("--ref-cascades", type=int, default=500)
    p.add_argument("--cascades60", type=int, default=4)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--quick", action="store_true", help="tiny sizes, for a smoke test")
    a = p.parse_args()
    if a.quick:
        a.cascades, a.ref_cascades, a.cascades60, a.repeats = 100, 20, 1, 1

    # the memory measurement first, in a fresh subprocess, before this process grows
    child = subprocess.run(
        [sys.executable, "-c", _RSS_CHILD, str(a.st_l), str(a.cascades60), str(a.bins)],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    mem = json.loads(child.stdout)

    grid = BinGrid(a.bins)
    levels, prune = 30, 10
    # warm-up: compile (or load the cached) kernel and build the quantile tables
    run_shard(a.st_l, levels, prune, 2, grid, np.random.SeedSequence(1))

    load_start = os.getloadavg()
    rates, cpu_rates = [], []
    for k in range(a.repeats):
        t, c = time.perf_counter(), time.thread_time()
        seed = np.random.SeedSequence(7, spawn_key=(k,))
        r = run_shard(a.st_l, levels, prune, a.cascades, grid, seed)
        dt, dc = time.perf_counter() - t, time.thread_time() - c
        rates.append(int(r.n_samples.sum()) / dt)
        cpu_rates.append(int(r.n_samples.sum()) / dc)
    nbytes30 = r.nbytes

    rng = np.random.default_rng(3)
    t, c = time.perf_counter(), time.thread_time()
    ref = reference_shard_numpy(a.st_l, levels, prune, a.ref_cascades, grid, rng)
    dt_ref, dc_ref = time.perf_counter() - t, time.thread_time() - c
    ref_rate = int(ref.n_samples.sum()) / dt_ref
    ref_cpu_rate = int(ref.n_samples.sum()) / dc_ref
    del ref

    rate = statistics.median(rates)
    out = {
        "bins": a.bins,
        "levels": levels,
        "prune_level": prune,
        "St_L": a.st_l,
        "cascades": a.cascades,
        "samples_per_run": int(r.n_samples.sum()),
        "repeats": a.repeats,
        "samples_per_s": rate,
        "samples_per_s_best": max(rates),
        "reference_cascades": a.ref_cascades,
        "reference_samples_per_s": ref_rate,
        "ratio": rate / ref_rate,
        "cpu_samples_per_s": statistics.median(cpu_rates),
        "reference_cpu_samples_per_s": ref_cpu_rate,
        "cpu_ratio": statistics.median(cpu_rates) / ref_cpu_rate,
        "goal_ratio": 8.0,
        "load_average": [load_start, os.getloadavg()],
        "result_nbytes_levels30": nbytes30,
        "levels60": {
            "levels": 60,
            "prune_level": 20,
            "cascades": a.cascades60,
            "samples": mem["samples"],
            "seconds": mem["seconds"],
            "largest_box_bins": mem["largest_box"],
        },
        "peak_rss_gb_levels60": mem["peak_kb"] * 1024 / 1e9,
        "baseline_rss_gb": mem["base_kb"] * 1024 / 1e9,
        "result_nbytes": mem["nbytes"],
        "python": platform.python_version(),
        "machine": platform.machine(),
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
