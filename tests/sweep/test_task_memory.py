"""The up-front limits (pipeline.sweep.limits) and the one memory model they share with the cost
estimate (pipeline.sweep.task_memory): the upper bound a refusal compares is never below the
estimate `cascade validate` displays, and each backend's worker memory is the one checked."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.model.montecarlo import expected_samples_per_level
from pipeline.sweep import limits, measured, task_memory
from pipeline.sweep.cluster_settings import resolve_settings
from pipeline.sweep.cost import estimate_cost, fit_warnings
from pipeline.sweep.spec import SpecError, load_spec, parse_spec
from tests.conftest import small_spec_text

ROOT = Path(__file__).resolve().parents[2]
SWEEPS = sorted((ROOT / "sweeps").rglob("*.toml"))
GIB = 2**30


def exact_text(name: str = "ex", bins: int = 64, levels: int = 10) -> str:
    lines = [
        ln
        for ln in small_spec_text(name=name, levels=levels).splitlines()
        if not ln.startswith(("prune_level", "cascades", "shards", "seed"))
    ]
    text = "\n".join(lines).replace('"montecarlo"', '"exact"') + "\n"
    return text.replace("bins = 64", f"bins = {bins}")


def local(workers: int = 2, threads: int = 1, memory_limit: str | None = None):
    flags = {"workers": workers, "threads_per_worker": threads, "memory_limit": memory_limit}
    return resolve_settings(flags, None)


# ---------------------------------------------------------------- the memory model


@pytest.mark.parametrize("path", SWEEPS, ids=lambda p: str(p.relative_to(ROOT / "sweeps")))
def test_the_bound_is_never_below_the_estimate_for_the_shipped_sweeps(path: Path) -> None:
    tasks = task_memory.task_memory(load_spec(path))
    assert tasks, path
    for kind, memory in tasks.items():
        assert memory.bound >= memory.estimate > 0, (path, kind, memory)


@settings(
    max_examples=60,
    derandomize=True,
    database=None,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(
    method=st.sampled_from(["montecarlo", "exact"]),
    bins=st.integers(2, 20000),
    levels=st.integers(1, 60),
    n_alpha=st.integers(1, 40),
)
def test_the_bound_is_never_below_the_estimate_for_generated_specs(
    method: str, bins: int, levels: int, n_alpha: int
) -> None:
    alphas = ", ".join(repr(1e-5 * (i + 1)) for i in range(n_alpha))
    prune = min(levels, 5)
    text = small_spec_text(levels=levels, prune=prune) if method == "montecarlo" else exact_text()
    text = text.replace("bins = 64", f"bins = {bins}").replace("levels = 10", f"levels = {levels}")
    spec = parse_spec(text.replace("alpha = [1e-4, 1e-3]", f"alpha = [{alphas}]"))
    worker_estimate = estimate_cost(spec).worker_peak_bytes
    tasks = task_memory.task_memory(spec)
    for memory in tasks.values():
        assert memory.bound >= memory.estimate >= 0
    # and so the worker a refusal considers is never smaller than the one validate displays
    assert task_memory.worker_bytes(max(m.bound for m in tasks.values()), 1) >= worker_estimate


def test_paper_inner_refusal_bound_covers_its_measured_worker() -> None:
    """The exact worker of paper-inner was measured at EXACT_WORKER_PEAK_BYTES; the refusal's
    bound of that worker is at least that (it was 0.51 GB, below the 0.76 GB displayed)."""
    spec = load_spec(ROOT / "sweeps" / "paper-inner.toml")
    exact = task_memory.task_memory(spec)["exact"]
    assert spec.cascade.bins == measured.EXACT_WORKER_BINS
    assert task_memory.worker_bytes(exact.bound, 1) >= measured.EXACT_WORKER_PEAK_BYTES
    assert estimate_cost(spec).worker_peak_bytes == task_memory.worker_bytes(exact.estimate, 1)


def test_a_task_memory_below_its_estimate_is_refused() -> None:
    with pytest.raises(ValueError, match="below estimate"):
        task_memory.TaskMemory(estimate=2, bound=1)


def test_worker_memory_of_each_backend() -> None:
    default = task_memory.worker_memory(local(workers=4), machine_bytes=8e9)
    assert (default.limit_bytes, default.threads) == (2_000_000_000, 1)
    assert default.source == "the embedded cluster's default"
    assert default.detail == "4 workers sharing 8 GB"
    given_limit = task_memory.worker_memory(local(threads=3, memory_limit="3GB"), 8e9)
    assert (given_limit.limit_bytes, given_limit.threads, given_limit.source) == (
        3e9,
        3,
        "--memory-limit",
    )
    auto = task_memory.worker_memory(local(memory_limit="auto"), machine_bytes=8e9)
    assert auto.limit_bytes == 4_000_000_000
    slurm = resolve_settings({"backend": "slurm", "cores": 4, "memory": "6GB"}, None)
    job = task_memory.worker_memory(slurm, machine_bytes=8e9)
    assert (job.limit_bytes, job.threads, job.source) == (6e9, 4, "--memory")
    remote = resolve_settings({"scheduler": "tcp://h:1"}, None)
    assert task_memory.worker_memory(remote).limit_bytes is None


# ---------------------------------------------------------------- limits


def test_samples_per_sweep_is_the_samplers_count() -> None:
    spec = parse_spec(small_spec_text(levels=12, prune=5, cascades=40))
    assert limits.samples_per_sweep(spec) == 2 * int(expected_samples_per_level(12, 5, 40).sum())
    assert limits.samples_per_sweep(parse_spec(exact_text())) == 0


def test_the_rate_is_the_measurement_at_the_nearer_prune_level() -> None:
    assert limits.mc_samples_per_core_s(10) == measured.MC_SAMPLES_PER_CORE_S
    assert limits.mc_samples_per_core_s(20) == measured.MC_DEEP_SAMPLES_PER_CORE_S
    assert limits.mc_samples_per_core_s(16) == measured.MC_DEEP_SAMPLES_PER_CORE_S
    assert limits.mc_samples_per_core_s(14) == measured.MC_SAMPLES_PER_CORE_S


def test_too_many_shard_tasks_or_samples_are_refused() -> None:
    shards = parse_spec(small_spec_text(cascades=200_000, shards=60_000), path="s.toml")
    with pytest.raises(SpecError, match=r"^s.toml: cascade.shards: 2 St_L x 60000 shards"):
        limits.check_limits(shards, local(), machine_bytes=64e9)
    deep = small_spec_text(levels=60, prune=20, cascades=10**9, shards=1)
    with pytest.raises(SpecError, match=r"cascade.cascades: .* core-hours at 5.97e\+07"):
        limits.check_limits(parse_spec(deep), local(), machine_bytes=64e9)


def test_memory_refusal_uses_the_bound_and_the_workers_memory() -> None:
    spec = parse_spec(exact_text(bins=2000, levels=10), path="e.toml")
    bound = task_memory.task_memory(spec)["exact"].bound
    need = task_memory.worker_bytes(bound, 1)
    limits.check_limits(spec, local(memory_limit=str(need)))  # exactly enough: runs
    with pytest.raises(SpecError) as err:
        limits.check_limits(spec, local(memory_limit=str(need - 1)))
    message = str(err.value)
    assert message.startswith("e.toml: cascade.bins: a exact task needs about ")
    assert f"{bound / GIB:.3g} GiB (2000x2000 bins, 10 levels)" in message
    assert "of --memory-limit;" in message
    # two threads need two tasks' memory on one worker
    with pytest.raises(SpecError, match=r" x 2 threads besides the worker's own"):
        limits.check_limits(spec, local(threads=2, memory_limit=str(need)))
    # the embedded default: the machine shared by the workers
    limits.check_limits(spec, local(workers=2), machine_bytes=2 * need)
    # (too many workers for the machine: the workers are blamed, with how many fit)
    with pytest.raises(SpecError, match="--workers: 3 workers share this machine's memory") as err:
        limits.check_limits(spec, local(workers=3), machine_bytes=2 * need)
    assert "at most 2 workers fit" in str(err.value)


def test_slurm_memory_is_checked_per_job_and_a_remote_scheduler_is_not() -> None:
    spec = parse_spec(exact_text(bins=2000, levels=10), path="e.toml")
    need = task_memory.worker_bytes(task_memory.task_memory(spec)["exact"].bound, 1)
    job = {"backend": "slurm", "memory": str(need)}
    limits.check_limits(spec, resolve_settings(job, None), machine_bytes=1)
    with pytest.raises(SpecError, match=r"x 2 threads .* per worker of --memory;"):
        limits.check_limits(spec, resolve_settings({**job, "cores": 2}, None))
    remote = resolve_settings({"scheduler": "tcp://h:1"}, None)
    limits.check_limits(spec, remote, machine_bytes=1)  # its workers' memory is unknown here
    with pytest.raises(SpecError, match="of --memory-limit"):
        limits.check_limits(
            spec, resolve_settings({"scheduler": "tcp://h:1"} | {"memory_limit": "100MB"}, None)
        )


def test_fit_warnings_use_the_slurm_jobs_memory() -> None:
    text = exact_text(bins=2000, levels=10) + '[cluster]\nbackend = "slurm"\nmemory = "0.5GB"\n'
    spec = parse_spec(text, path="e.toml")
    cluster = resolve_settings(None, spec.cluster, spec_path="e.toml")
    est = estimate_cost(spec, settings=cluster)
    (warning,) = fit_warnings(est, spec, "results", memory_bytes=1e15, disk_free_bytes=10**15)
    assert warning.startswith("memory: a worker may need")
    assert "but gets 0.5 GB (e.toml: cluster.memory per job)" in warning
    more = resolve_settings({"backend": "slurm", "memory": "64GB", "cores": 4}, None)
    assert fit_warnings(est, spec, "results", 1.0, 10**15, settings=more) == []
    # a job's cores are its worker's threads
    four = estimate_cost(spec, settings=more)
    assert four.worker_peak_bytes == task_memory.worker_bytes(
        task_memory.task_memory(spec)["exact"].estimate, 4
    )
