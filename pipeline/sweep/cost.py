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
* Memory per worker. The interpreter with the package and Dask loaded plus the largest task's
  measured estimate times the threads of a worker (:mod:`pipeline.sweep.task_memory`, which
  also gives the upper bound the refusals of :mod:`pipeline.sweep.limits` compare).
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from pipeline.sweep import measured
from pipeline.sweep.cluster_settings import ClusterSettings
from pipeline.sweep.limits import (
    MEASURED_SAMPLES_PER_CORE_S as MEASURED_SAMPLES_PER_CORE_S,  # re-exported: validate's rate
)
from pipeline.sweep.limits import mc_samples_per_core_s, samples_per_sweep
from pipeline.sweep.spec import SweepSpec
from pipeline.sweep.task_memory import task_memory, worker_bytes, worker_memory, worker_threads

EXACT_CORE_S_PER_BIN_LEVEL = measured.EXACT_CORE_S_PER_BIN_LEVEL
EXACT_WRITE_CORE_S_PER_BIN_LEVEL = measured.EXACT_WRITE_CORE_S_PER_BIN_LEVEL
EVALUATE_CORE_S_PER_COMBINATION_LEVEL = measured.EVALUATE_CORE_S_PER_COMBINATION_LEVEL
EXACT_STORED_FRACTION = measured.EXACT_STORED_FRACTION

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


def estimate_cost(
    spec: SweepSpec,
    threads_per_worker: int | None = None,
    settings: ClusterSettings | None = None,
) -> CostEstimate:
    """The cost of ``spec``; a worker runs ``threads_per_worker`` tasks at once, else as many as
    the resolved ``settings`` give it (:func:`pipeline.sweep.task_memory.worker_threads`), else
    the spec's ``cluster.threads_per_worker`` or 1."""
    c = spec.cascade
    n_st, plane = len(c.St_L), c.bins * c.bins
    combos = spec.nebula.combination_count
    samples = samples_per_sweep(spec)
    if c.method == "montecarlo":
        prune = c.levels if c.prune_level is None else c.prune_level
        cascade_s = samples / mc_samples_per_core_s(prune)
        # uint64 counts per bin (8 B: the upper bound must not assume a narrower dtype), and per
        # level the uint64 n_samples, under/overflow and off-grid counts
        cube_bytes = n_st * c.levels * plane * 8 + n_st * c.levels * 8 * 2 * 5
    else:
        per_bin_level = EXACT_CORE_S_PER_BIN_LEVEL + EXACT_WRITE_CORE_S_PER_BIN_LEVEL
        cascade_s = n_st * c.levels * plane * per_bin_level
        # float32 probability, float64 off_grid_probability and stored_mass per level
        cube_bytes = n_st * c.levels * plane * 4 + n_st * c.levels * 8 * 2
    evaluate_s = n_st * combos * c.levels * EVALUATE_CORE_S_PER_COMBINATION_LEVEL
    imf_bytes = n_st * combos * (_IMF_PER_LEVEL_VARIABLES * c.levels + _IMF_SCALAR_VARIABLES) * 8
    expected = int(cube_bytes * EXACT_STORED_FRACTION + imf_bytes) if c.method == "exact" else None
    tasks = {kind: memory.estimate for kind, memory in task_memory(spec).items()}
    largest = max(tasks, key=lambda k: tasks[k])
    threads = threads_per_worker or (
        worker_threads(settings) if settings is not None else spec.cluster.threads_per_worker or 1
    )
    cpu_s = {"cascade": cascade_s, "evaluate": evaluate_s}
    if spec.nebula.radial is not None:  # the distances' evaluation over the same cubes
        from pipeline.sweep import radial

        cpu_s["radial"] = radial.evaluation_core_s(spec)
    return CostEstimate(
        samples=samples,
        cpu_s=cpu_s,
        store_bytes_max=int(cube_bytes + imf_bytes),
        store_bytes_expected=expected,
        worker_peak_bytes=worker_bytes(tasks[largest], threads),
        largest_task=largest,
    )


def free_disk_bytes(directory: str | os.PathLike[str]) -> int:
    """Free bytes on the file system that holds ``directory`` (or its nearest existing parent)."""
    d = Path(directory).resolve()
    while not d.exists():
        d = d.parent
    return int(shutil.disk_usage(d).free)


def fit_warnings(
    cost: CostEstimate,
    spec: SweepSpec,
    store_dir: str | os.PathLike[str],
    memory_bytes: float | None = None,
    disk_free_bytes: int | None = None,
    settings: ClusterSettings | None = None,
) -> list[str]:
    """Why the run may not fit (memory per worker, disk); empty when it does.

    Memory: what one worker of the resolved ``settings`` has
    (:func:`pipeline.sweep.task_memory.worker_memory`; default: the spec's ``[cluster]`` table
    resolved): with the embedded LocalCluster, the machine's memory (``memory_bytes`` replaces
    it) shared equally among the workers, or the ``memory_limit`` given; with SLURM, a job's
    ``memory`` for its ``cores`` threads; with a remote ``scheduler`` the workers' machines are
    unknown here: no memory warning unless a ``memory_limit`` is given. ``cost`` is taken at
    the threads per worker the backend runs.
    """
    from pipeline.sweep.cluster_settings import resolve_settings

    if settings is None:
        settings = resolve_settings(None, spec.cluster, spec_path=spec.source)
    out = []
    worker = worker_memory(settings, memory_bytes)
    if worker.limit_bytes is not None and cost.worker_peak_bytes > worker.limit_bytes:
        out.append(
            f"memory: a worker may need {_gb(cost.worker_peak_bytes)} ({cost.largest_task} "
            f"task) but gets {_gb(worker.limit_bytes)} ({worker.detail}); use fewer workers or "
            "threads, or fewer bins"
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
