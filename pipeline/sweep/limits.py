"""Up-front limits: refuse, before anything runs, a sweep whose plan or memory cannot fit.

``cascade validate`` and ``cascade run`` call :func:`check_limits`; each refusal is a
:class:`~pipeline.sweep.spec.SpecError` naming the key to change. The checks are arithmetic on
the spec (no plan is built, nothing is allocated), so they take microseconds whatever the spec.

* **Work.** A Monte-Carlo sweep generates ``len(St_L) x cascades x sum_N 2^min(N, N_p + 1)``
  values (docs/model.md #monte-carlo). Above :data:`MAX_SAMPLES` (1e15, thousands of core-hours
  at the kernel's rate measured on the 2-core development machine, :mod:`pipeline.sweep.measured`)
  a sweep would not finish in any reasonable time and is refused.
* **Tasks.** At most :data:`MAX_SHARD_TASKS` shards in all: each is a Dask task and a file.
* **Memory per worker.** The worker's baseline plus the largest task's upper bound times the
  threads of a worker must fit in the memory that worker has
  (:mod:`pipeline.sweep.task_memory`: the ``--memory-limit`` / ``cluster.memory_limit`` given,
  else the embedded LocalCluster's default, the machine's memory shared by its workers; a SLURM
  job's ``memory`` for its ``cores`` threads; not checked against a running scheduler's workers
  unless a limit is given).
"""

from __future__ import annotations

from pipeline.sweep import measured
from pipeline.sweep.cluster_settings import ClusterSettings
from pipeline.sweep.spec import SpecError, SweepSpec
from pipeline.sweep.task_memory import (
    EMBEDDED_DEFAULT_SOURCE,
    EVALUATE_PLANES,
    WORKER_BASELINE_BYTES,
    WorkerMemory,
    default_worker_memory,
    task_memory,
    worker_bytes,
    worker_memory,
)

MAX_SAMPLES = 10**15
MEASURED_SAMPLES_PER_CORE_S = measured.MC_SAMPLES_PER_CORE_S
"""The Monte-Carlo kernel's binned samples per core-second at N_p 10 (docs/benchmarks.md)."""
MAX_SHARD_TASKS = 100_000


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


def _gib(n: float) -> str:
    return f"{n / 2**30:.3g} GiB"


def check_limits(
    spec: SweepSpec, settings: ClusterSettings, *, machine_bytes: float | None = None
) -> None:
    """Raise SpecError (naming the key) when ``spec`` cannot run within the limits, its memory
    checked against what a worker of the resolved ``settings`` has (``machine_bytes`` replaces
    this machine's memory for the embedded cluster's default)."""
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
    worker = worker_memory(settings, machine_bytes)
    if worker.limit_bytes is None:
        return
    tasks = task_memory(spec)
    kind = max(tasks, key=lambda k: tasks[k].bound)
    peak = tasks[kind].bound
    threads = worker.threads
    if worker_bytes(peak, threads) > worker.limit_bytes:
        _check_worker_count(spec, settings, worker, peak, kind, machine_bytes)
        key = "cascade.bins"
        if kind == "evaluate" and 8 * c.bins * c.bins * EVALUATE_PLANES < peak / 2:
            key = "nebula"
        raise SpecError(
            path,
            key,
            f"a {kind} task needs about {_gib(peak)} ({c.bins}x{c.bins} bins, {c.levels} levels)"
            + (f" x {threads} threads" if threads > 1 else "")
            + f" besides the worker's own {_gib(WORKER_BASELINE_BYTES)}, more than the "
            f"{_gib(worker.limit_bytes)} per worker of {worker.source}; use fewer bins or "
            "levels, or workers with more memory",
        )


def _check_worker_count(
    spec: SweepSpec,
    settings: ClusterSettings,
    worker: WorkerMemory,
    peak: float,
    kind: str,
    machine_bytes: float | None,
) -> None:
    """When the embedded cluster's workers share this machine and fewer of them would fit, the
    number of workers is what to change, not the bins (``workers = 100000`` leaves each a few
    hundred kB): raise naming the workers setting."""
    if worker.source != EMBEDDED_DEFAULT_SOURCE:
        return
    need = worker_bytes(peak, worker.threads)
    if need > default_worker_memory(1, machine_bytes):
        return  # not even one worker fits: the spec's size is the problem
    total = default_worker_memory(1, machine_bytes)  # the machine's memory
    fitting = max(1, int(total // need))  # each of N workers has total // N bytes
    while fitting > 1 and default_worker_memory(fitting, total) < need:
        fitting -= 1  # (the floor division may leave a byte short)
    source = settings.sources.get("workers", "default")
    path = spec.source or "<string>"
    key = source if source.startswith("--") else "cluster.workers"
    raise SpecError(
        path,
        key,
        f"{settings.workers} workers share this machine's memory, "
        f"{_gib(worker.limit_bytes or 0)} each; a {kind} task needs about {_gib(peak)}"
        + (f" x {worker.threads} threads" if worker.threads > 1 else "")
        + f" besides the worker's own {_gib(WORKER_BASELINE_BYTES)}; at most {fitting} workers fit",
    )
