"""Up-front limits: refuse, before anything runs, a sweep whose plan or memory cannot fit.

``cascade validate`` and ``cascade run`` call :func:`check_limits`; each refusal is a
:class:`~pipeline.sweep.spec.SpecError` naming the key to change. The checks are arithmetic on
the spec (no plan is built, nothing is allocated), so they take microseconds whatever the spec.

* **Work.** A Monte-Carlo sweep generates ``len(St_L) x cascades x sum_N 2^min(N, N_p + 1)``
  values (docs/model.md #monte-carlo). Above :data:`MAX_SAMPLES` (1e15, thousands of core-hours
  at the kernel's rate measured on the 2-core development machine, :mod:`pipeline.sweep.measured`)
  a sweep would not finish in any reasonable time and is refused.
* **Tasks.** At most :data:`MAX_SHARD_TASKS` shards in all: each is a Dask task and a file.
* **Memory per worker.** The largest task's memory (estimates below) times the threads per
  worker must fit in the worker's memory limit (the ``--memory-limit`` / ``cluster.memory_limit``
  given, else the embedded LocalCluster's default: the machine's memory shared by its workers).
"""

from __future__ import annotations

import os
from pathlib import Path

from pipeline.sweep import measured
from pipeline.sweep.spec import SpecError, SweepSpec

MAX_SAMPLES = 10**15
MEASURED_SAMPLES_PER_CORE_S = measured.MC_SAMPLES_PER_CORE_S
"""The Monte-Carlo kernel's binned samples per core-second at N_p 10 (docs/benchmarks.md)."""
MAX_SHARD_TASKS = 100_000

# Bytes per bin of one (St_L, N) plane held at once by each kind of task (upper bounds):
# Monte-Carlo shard: uint8 + uint32 count planes per level (montecarlo.py "Memory");
# reduce: the uint64 sums of every level of one St_L plus one dense level being written;
# exact: the solver's working arrays, measured at ~15 float64 planes (the 44.7 GiB it tried to
# allocate at 20000^2 bins, issue 9) -> 16 planes with headroom.
_MC_SHARD_BYTES_PER_BIN_LEVEL = 5
_MC_REDUCE_BYTES_PER_BIN_LEVEL = 8
_EXACT_PLANES = 16
_EVALUATE_PLANES = 3  # one probability plane and two float64 working copies
_EVALUATE_BYTES_PER_COMBINATION_LEVEL = 8 * 8  # per-level float64 outputs and temporaries


def mc_samples_per_core_s(prune_level: int) -> float:
    """The kernel's measured rate [binned samples per core-second] at the measured prune level
    nearer to ``prune_level``: more live values per cascade (a higher N_p) run slower."""
    shallow, deep = measured.MC_PRUNE_LEVEL, measured.MC_DEEP_PRUNE_LEVEL
    if abs(prune_level - deep) < abs(prune_level - shallow):
        return float(measured.MC_DEEP_SAMPLES_PER_CORE_S)
    return float(measured.MC_SAMPLES_PER_CORE_S)


def samples_per_sweep(spec: SweepSpec) -> int:
    """Values the Monte-Carlo cascade stage generates (0 for the exact method)."""
    c = spec.cascade
    if c.method != "montecarlo":
        return 0
    prune = c.levels if c.prune_level is None else c.prune_level
    # 2^min(N, N_p + 1) values per cascade at level N (montecarlo.expected_samples_per_level),
    # in Python integers: exact for any spec, and no numba import for `validate`
    per_cascade = sum(1 << min(N, prune + 1) for N in range(1, c.levels + 1))
    return len(c.St_L) * int(c.cascades or 0) * per_cascade


def task_memory_bytes(spec: SweepSpec) -> dict[str, int]:
    """Estimated peak memory of each kind of task [bytes] (upper bounds, see module doc)."""
    c = spec.cascade
    plane = c.bins * c.bins
    combos = spec.nebula.combination_count
    out = {
        "evaluate": 8 * plane * _EVALUATE_PLANES
        + combos * c.levels * _EVALUATE_BYTES_PER_COMBINATION_LEVEL,
    }
    if c.method == "montecarlo":
        out["shard"] = _MC_SHARD_BYTES_PER_BIN_LEVEL * plane * c.levels
        out["reduce"] = _MC_REDUCE_BYTES_PER_BIN_LEVEL * plane * (c.levels + 1)
    else:
        out["exact"] = 8 * plane * _EXACT_PLANES
    return out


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


def default_worker_memory(workers: int) -> int:
    """The embedded LocalCluster's default per-worker limit: the machine's memory split evenly
    between its workers (Dask's ``memory_limit="auto"``)."""
    return machine_memory() // max(1, workers)


def _gib(n: float) -> str:
    return f"{n / 2**30:.3g} GiB"


def check_limits(
    spec: SweepSpec,
    *,
    workers: int = 2,
    threads_per_worker: int = 1,
    memory_limit_bytes: int | None = None,
    limit_source: str = "the embedded cluster's default",
    check_memory: bool = True,
) -> None:
    """Raise SpecError (naming the key) when ``spec`` cannot run within the limits."""
    c = spec.cascade
    path = spec.source or "<string>"
    if c.method == "montecarlo":
        n_tasks = len(c.St_L) * int(c.shards or 1)
        if n_tasks > MAX_SHARD_TASKS:
            raise SpecError(
                path,
                "cascade.shards",
                f"{len(c.St_L)} St_L x {c.shards} shards = {n_tasks} shard tasks; at most "
                f"{MAX_SHARD_TASKS} are allowed (each is a Dask task and a file)",
            )
        samples = samples_per_sweep(spec)
        if samples > MAX_SAMPLES:
            rate = mc_samples_per_core_s(c.levels if c.prune_level is None else c.prune_level)
            hours = samples / rate / 3600
            raise SpecError(
                path,
                "cascade.cascades",
                f"{c.cascades} cascades x {len(c.St_L)} St_L at levels {c.levels} (prune level "
                f"{c.prune_level}) is {samples:.3g} samples, about {hours:.3g} core-hours at "
                f"{rate:.3g} samples/s; at most {MAX_SAMPLES:.0e} samples "
                "are allowed",
            )
    if not check_memory:
        return
    limit = memory_limit_bytes
    if limit is None:
        limit = default_worker_memory(workers)
    need = task_memory_bytes(spec)
    kind, peak = max(need.items(), key=lambda kv: kv[1])
    if peak * threads_per_worker > limit:
        key = "cascade.bins"
        if kind == "evaluate" and 8 * c.bins * c.bins * _EVALUATE_PLANES < peak / 2:
            key = "nebula"
        raise SpecError(
            path,
            key,
            f"a {kind} task needs about {_gib(peak)} ({c.bins}x{c.bins} bins, {c.levels} levels)"
            + (f" x {threads_per_worker} threads" if threads_per_worker > 1 else "")
            + f", more than the {_gib(limit)} per worker of {limit_source}; use fewer bins or "
            "levels, or workers with more memory",
        )
