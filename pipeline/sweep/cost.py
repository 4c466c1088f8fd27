"""What a sweep will cost before it runs: samples, CPU time, store size, memory per worker.

``cascade validate`` prints :func:`estimate_cost` and the warnings of :func:`fit_warnings`.
Arithmetic on the spec only (no plan, no numba, nothing allocated). The rates are measurements,
not guesses: they are read from :mod:`pipeline.sweep.measured`, which benchmarks/readme_table.py
generates from the benchmarks' saved JSON (docs/benchmarks.md, the 2-core development machine),
so ``validate``, the sweeps' comments and the documentation state the same numbers. An estimate
is only as good as that machine is like yours: the CPU time is core-seconds at those rates, and
a loaded machine takes longer.

* CPU time. Monte-Carlo: samples at the kernel's rate measured at the nearer of two prune
  levels (:func:`pipeline.sweep.limits.mc_samples_per_core_s`, benchmarks/cascade_mc.py).
  Exact: core-seconds per bin and level,
  :data:`EXACT_CORE_S_PER_BIN_LEVEL` to solve plus :data:`EXACT_WRITE_CORE_S_PER_BIN_LEVEL` to
  store. Evaluation: per (combination, level),
  :data:`EVALUATE_CORE_S_PER_COMBINATION_LEVEL`.
* Store size. The uncompressed size of every array is an upper bound; exact cubes compressed to
  :data:`EXACT_STORED_FRACTION` of it in paper-inner. Monte-Carlo counts compress by how sparse
  they are (the quickstart cube is 1.8 % of its uncompressed size), so only the bound is given.
* Memory per worker. The interpreter with the package and Dask loaded
  (:data:`WORKER_BASELINE_BYTES`) plus the largest task, times the threads of a worker.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from pipeline.sweep import measured
from pipeline.sweep.limits import (
    MEASURED_SAMPLES_PER_CORE_S as MEASURED_SAMPLES_PER_CORE_S,  # re-exported: validate's rate
)
from pipeline.sweep.limits import (
    machine_memory,
    mc_samples_per_core_s,
    samples_per_sweep,
)
from pipeline.sweep.spec import SweepSpec

EXACT_CORE_S_PER_BIN_LEVEL = measured.EXACT_CORE_S_PER_BIN_LEVEL
EXACT_WRITE_CORE_S_PER_BIN_LEVEL = measured.EXACT_WRITE_CORE_S_PER_BIN_LEVEL
EVALUATE_CORE_S_PER_COMBINATION_LEVEL = measured.EVALUATE_CORE_S_PER_COMBINATION_LEVEL
EXACT_STORED_FRACTION = measured.EXACT_STORED_FRACTION

WORKER_BASELINE_BYTES = 224e6
"""Peak RSS of a Python process after importing the package's engines, dask.distributed,
xarray and zarr (``resource.getrusage``)."""

MC_SHARD_BYTES_PER_BIN_LEVEL = (measured.MC_SHARD_PEAK_BYTES - WORKER_BASELINE_BYTES) / (
    measured.MC_SHARD_BINS**2 * measured.MC_SHARD_LEVELS
)
"""One Monte-Carlo shard's peak memory beyond the baseline, per bin and level."""

EXACT_BYTES_PER_BIN = (measured.EXACT_WORKER_PEAK_BYTES - WORKER_BASELINE_BYTES) / (
    measured.EXACT_WORKER_BINS**2
)
"""An exact worker's peak memory beyond the baseline, per bin of one plane."""

# Per-level float64 outputs of the evaluation (I_P, Phibar, M_g, D_km) and as many temporaries.
_EVALUATE_BYTES_PER_COMBINATION_LEVEL = 8 * 8
_IMF_PER_LEVEL_VARIABLES = 4
_IMF_SCALAR_VARIABLES = 19  # 18 peak, fact and flag variables + peak_state, 8 bytes or less


@dataclass(frozen=True)
class CostEstimate:
    samples: int  # Monte-Carlo values generated (0 for the exact method)
    cpu_s: dict[str, float]  # core-seconds per stage ("cascade", "evaluate")
    store_bytes_max: int  # uncompressed size of every array
    store_bytes_expected: int | None  # on disk, where a measured compression applies
    worker_peak_bytes: int  # one worker, all its threads busy with the largest task
    largest_task: str

    @property
    def cpu_total_s(self) -> float:
        return sum(self.cpu_s.values())


def task_memory_bytes(spec: SweepSpec) -> dict[str, int]:
    """Estimated peak memory of each kind of task beyond the worker's baseline [bytes]."""
    c = spec.cascade
    plane = c.bins * c.bins
    combos = spec.nebula.combination_count
    out = {
        "evaluate": int(8 * plane * 3 + combos * c.levels * _EVALUATE_BYTES_PER_COMBINATION_LEVEL)
    }
    if c.method == "montecarlo":
        out["shard"] = int(MC_SHARD_BYTES_PER_BIN_LEVEL * plane * c.levels)
        out["reduce"] = int(8 * plane * (c.levels + 1))  # uint64 sums of every level + one dense
    else:
        out["exact"] = int(EXACT_BYTES_PER_BIN * plane)
    return out


def estimate_cost(spec: SweepSpec, threads_per_worker: int | None = None) -> CostEstimate:
    c = spec.cascade
    n_st, plane = len(c.St_L), c.bins * c.bins
    combos = spec.nebula.combination_count
    samples = samples_per_sweep(spec)
    if c.method == "montecarlo":
        prune = c.levels if c.prune_level is None else c.prune_level
        cascade_s = samples / mc_samples_per_core_s(prune)
        # float32 probability, float64 off_grid_probability and stored_mass per level
        cube_bytes = n_st * c.levels * plane * 4 + n_st * c.levels * 8 * 2 * 5  # counts + n, flows
    else:
        per_bin_level = EXACT_CORE_S_PER_BIN_LEVEL + EXACT_WRITE_CORE_S_PER_BIN_LEVEL
        cascade_s = n_st * c.levels * plane * per_bin_level
        # float32 probability, float64 off_grid_probability and stored_mass per level
        cube_bytes = n_st * c.levels * plane * 4 + n_st * c.levels * 8 * 2
    evaluate_s = n_st * combos * c.levels * EVALUATE_CORE_S_PER_COMBINATION_LEVEL
    imf_bytes = n_st * combos * (_IMF_PER_LEVEL_VARIABLES * c.levels + _IMF_SCALAR_VARIABLES) * 8
    expected = int(cube_bytes * EXACT_STORED_FRACTION + imf_bytes) if c.method == "exact" else None
    tasks = task_memory_bytes(spec)
    largest = max(tasks, key=lambda k: tasks[k])
    threads = threads_per_worker or spec.cluster.threads_per_worker or 1
    return CostEstimate(
        samples=samples,
        cpu_s={"cascade": cascade_s, "evaluate": evaluate_s},
        store_bytes_max=int(cube_bytes + imf_bytes),
        store_bytes_expected=expected,
        worker_peak_bytes=int(WORKER_BASELINE_BYTES + threads * tasks[largest]),
        largest_task=largest,
    )


def free_disk_bytes(directory: str | os.PathLike) -> int:
    """Free bytes on the file system that holds ``directory`` (or its nearest existing parent)."""
    d = Path(directory).resolve()
    while not d.exists():
        d = d.parent
    return int(shutil.disk_usage(d).free)


def fit_warnings(
    cost: CostEstimate,
    spec: SweepSpec,
    store_dir: str | os.PathLike,
    memory_bytes: int | None = None,
    disk_free_bytes: int | None = None,
) -> list[str]:
    """Why the run may not fit this machine (memory per worker, disk); empty when it does.

    Memory: with the embedded LocalCluster, Dask shares the machine's memory equally among the
    workers (the spec's ``[cluster] workers``, default 2). With a remote ``scheduler`` the
    workers' machines are unknown here: no memory warning.
    """
    out = []
    if not spec.cluster.scheduler:
        workers = spec.cluster.workers or 2
        memory = machine_memory() if memory_bytes is None else memory_bytes
        share = memory / workers
        if cost.worker_peak_bytes > share:
            out.append(
                f"memory: a worker may need {_gb(cost.worker_peak_bytes)} ({cost.largest_task} "
                f"task) but gets {_gb(share)} ({workers} workers sharing {_gb(memory)}); use "
                "fewer workers or threads, or fewer bins"
            )
    need = cost.store_bytes_expected or cost.store_bytes_max
    free = free_disk_bytes(store_dir) if disk_free_bytes is None else disk_free_bytes
    if need > free:
        out.append(f"disk: the store may take {_gb(need)}, {_gb(free)} free under {store_dir}")
    return out


def _gb(n: float) -> str:
    return f"{n / 1e9:.3g} GB"


def describe(cost: CostEstimate) -> list[str]:
    """The lines ``cascade validate`` prints."""
    lines = []
    if cost.samples:
        lines.append(f"  cost: {cost.samples:.3g} Monte-Carlo samples")
    cpu = ", ".join(f"{k} {_duration(v)}" for k, v in cost.cpu_s.items())
    lines.append(
        f"  CPU time: about {_duration(cost.cpu_total_s)} core time ({cpu}), at rates measured "
        "on a 2-core development machine (docs/benchmarks.md); divide by the cores you use"
    )
    size = f"at most {_gb(cost.store_bytes_max)} uncompressed"
    if cost.store_bytes_expected is not None:
        size += f", about {_gb(cost.store_bytes_expected)} on disk"
    lines.append(f"  store: {size}")
    lines.append(
        f"  memory: about {_gb(cost.worker_peak_bytes)} peak per worker "
        f"(largest task: {cost.largest_task})"
    )
    return lines


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.2g} s"
    if seconds < 2 * 3600:
        return f"{seconds / 60:.3g} min"
    if seconds < 2 * 86400:
        return f"{seconds / 3600:.3g} h"
    return f"{seconds / 86400:.3g} days"
