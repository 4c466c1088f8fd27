"""The memory a sweep's tasks need and the memory a worker has: one model, read two ways.

Each kind of task (Monte-Carlo ``shard``, its ``reduce``, the ``exact`` solver, ``evaluate``)
gets two numbers from the same constants (:class:`TaskMemory`):

* ``estimate`` — what the task is expected to use, from the benchmarks' peak RSS where one was
  measured (:mod:`pipeline.sweep.measured`: a 2000^2-bin, N_max 60 shard; the exact worker of
  paper-inner) and from the arrays it holds where none was. ``cascade validate`` displays it
  (:mod:`pipeline.sweep.cost`).
* ``bound`` — an upper bound used to refuse a sweep before it starts
  (:func:`pipeline.sweep.limits.check_limits`): the larger of the arrays the task holds at once
  and the measured estimate, so the bound is never below the estimate.

Both are beyond the worker's own :data:`WORKER_BASELINE_BYTES` (the interpreter with the
package and Dask loaded), which every worker pays once whatever its threads run:
:func:`worker_bytes`. What a worker has comes from the resolved cluster settings
(:func:`worker_memory`): the embedded cluster's ``memory_limit`` (else the machine shared by its
workers), a SLURM job's ``memory`` for its ``cores`` threads, or for a running scheduler only a
``memory_limit`` given by the user (its workers' limits are unknown before connecting).

Arithmetic on the spec only: nothing is allocated, no numba is loaded.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from pipeline.sweep import measured
from pipeline.sweep.cluster_settings import ClusterSettings
from pipeline.sweep.spec import SweepSpec

WORKER_BASELINE_BYTES = 224e6
"""Peak RSS of a Python process after importing the package's engines, dask.distributed,
xarray and zarr (``resource.getrusage``)."""

# The arrays each kind of task holds at once, per bin of one (St_L, N) plane:
# Monte-Carlo shard: uint8 + uint32 count planes per level (montecarlo.py "Memory");
MC_SHARD_ARRAY_BYTES_PER_BIN_LEVEL = 5
# reduce: the uint64 sums of every level of one St_L plus one dense level being written;
REDUCE_BYTES_PER_BIN_LEVEL = 8
# exact: the solver's working arrays, ~15 float64 planes (the 44.7 GiB it tried to allocate at
# 20000^2 bins, issue 9) -> 16 planes with headroom;
EXACT_ARRAY_PLANES = 16
# evaluate: one probability plane and two float64 working copies, and per (combination, level)
# the float64 outputs (I_P, Phibar, M_g, D_km) and as many temporaries.
EVALUATE_PLANES = 3
EVALUATE_BYTES_PER_COMBINATION_LEVEL = 8 * 8

MC_SHARD_BYTES_PER_BIN_LEVEL = (measured.MC_SHARD_PEAK_BYTES - WORKER_BASELINE_BYTES) / (
    measured.MC_SHARD_BINS**2 * measured.MC_SHARD_LEVELS
)
"""One Monte-Carlo shard's measured peak memory beyond the baseline, per bin and level."""

EXACT_BYTES_PER_BIN = (measured.EXACT_WORKER_PEAK_BYTES - WORKER_BASELINE_BYTES) / (
    measured.EXACT_WORKER_BINS**2
)
"""An exact worker's measured peak memory beyond the baseline, per bin of one plane."""

EMBEDDED_DEFAULT_SOURCE = "the embedded cluster's default"


@dataclass(frozen=True)
class TaskMemory:
    """One kind of task's memory beyond the worker's baseline [bytes]."""

    estimate: int  # expected (measured where measured): what `cascade validate` displays
    bound: int  # upper bound (never below the estimate): what a refusal compares

    def __post_init__(self) -> None:
        if self.bound < self.estimate:
            raise ValueError(f"bound {self.bound} below estimate {self.estimate}")


def task_memory(spec: SweepSpec) -> dict[str, TaskMemory]:
    """``{kind: TaskMemory}`` for every kind of task ``spec`` runs (see the module doc)."""
    c = spec.cascade
    plane = c.bins * c.bins
    combos = spec.nebula.combination_count
    evaluate = int(
        8 * plane * EVALUATE_PLANES + combos * c.levels * EVALUATE_BYTES_PER_COMBINATION_LEVEL
    )
    out = {"evaluate": _task(estimate=evaluate, arrays=evaluate)}
    if c.method == "montecarlo":
        out["shard"] = _task(
            estimate=int(MC_SHARD_BYTES_PER_BIN_LEVEL * plane * c.levels),
            arrays=MC_SHARD_ARRAY_BYTES_PER_BIN_LEVEL * plane * c.levels,
        )
        reduce = REDUCE_BYTES_PER_BIN_LEVEL * plane * (c.levels + 1)
        out["reduce"] = _task(estimate=reduce, arrays=reduce)
    else:
        out["exact"] = _task(
            estimate=int(EXACT_BYTES_PER_BIN * plane), arrays=8 * plane * EXACT_ARRAY_PLANES
        )
    return out


def _task(*, estimate: int, arrays: int) -> TaskMemory:
    # The measurement includes what the array count misses (buffers, the evaluation of the
    # planes a worker stores); the array count what a measurement at one size may miss.
    return TaskMemory(estimate=estimate, bound=max(arrays, estimate))


def worker_bytes(task_bytes: float, threads: int) -> int:
    """A worker's peak [bytes] with each of its ``threads`` running a task of ``task_bytes``."""
    return int(WORKER_BASELINE_BYTES + threads * task_bytes)


def machine_memory() -> int:
    """Memory this process may use [bytes]: physical memory, or a cgroup's limit if lower
    (what Dask's ``memory_limit="auto"`` starts from; without importing distributed)."""
    total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(path).read_text().strip()
        except OSError:
            continue
        if text.isdigit():
            total = min(total, int(text))
    return total


def default_worker_memory(workers: int, machine_bytes: float | None = None) -> int:
    """The embedded LocalCluster's default per-worker limit: the machine's memory split evenly
    between its workers (Dask's ``memory_limit="auto"``)."""
    total = machine_memory() if machine_bytes is None else machine_bytes
    return int(total // max(1, workers))


@dataclass(frozen=True)
class WorkerMemory:
    """What one worker has: ``limit_bytes`` for ``threads`` concurrent tasks (``None``: not
    known before connecting), ``source`` naming where the limit came from."""

    threads: int
    limit_bytes: int | None
    source: str
    detail: str  # how the limit arises, for messages, e.g. "2 workers sharing 8 GB"


def worker_threads(settings: ClusterSettings) -> int:
    """Tasks one worker runs at once: a SLURM job's ``cores``, else ``threads_per_worker``."""
    return settings.cores if settings.backend == "slurm" else settings.threads_per_worker


def worker_memory(settings: ClusterSettings, machine_bytes: float | None = None) -> WorkerMemory:
    """The memory one worker of the ``settings``' backend has (see the module doc);
    ``machine_bytes`` replaces this machine's memory (:func:`machine_memory`)."""
    from dask.utils import parse_bytes

    threads = worker_threads(settings)
    if settings.backend == "slurm":
        limit = int(parse_bytes(settings.memory))
        source = settings.sources.get("memory", "--memory")
        return WorkerMemory(threads, limit, source, f"{source} per job")
    given = settings.memory_limit
    if given is not None and given.strip().lower() != "auto":
        source = settings.sources.get("memory_limit", "--memory-limit")
        return WorkerMemory(threads, int(parse_bytes(given)), source, source)
    if settings.backend == "scheduler":
        return WorkerMemory(threads, None, "the scheduler's workers", "")
    total = machine_memory() if machine_bytes is None else machine_bytes
    workers = settings.workers
    return WorkerMemory(
        threads,
        default_worker_memory(workers, total),
        EMBEDDED_DEFAULT_SOURCE,
        f"{workers} workers sharing {total / 1e9:.3g} GB",
    )
