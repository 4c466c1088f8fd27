"""The up-front limits of pipeline.sweep.limits, called directly (not through ``cascade validate``).

Expected values come from the rules the module's docstring and comments state (samples per
cascade ``sum_N 2^min(N, N_p + 1)``, the bytes per bin of each task kind, the limits' constants),
written out here rather than taken from the code under test.
"""

from __future__ import annotations

import pytest

from pipeline.sweep import limits, measured, task_memory
from pipeline.sweep.cluster_settings import ClusterSettings, resolve_settings
from pipeline.sweep.spec import SpecError, SweepSpec, parse_spec
from pipeline.sweep.task_memory import TaskMemory
from tests.conftest import small_spec_text

BASELINE = 224e6  # WORKER_BASELINE_BYTES: every worker's own memory, paid once (module doc)
BIG_MACHINE = 64e9  # machine_bytes for checks that are not about memory


def exact_spec(bins: int = 64, levels: int = 10) -> SweepSpec:
    """small_spec_text as an exact-method sweep (the Monte-Carlo keys removed)."""
    text = small_spec_text(levels=levels).replace('"montecarlo"', '"exact"')
    for key in ("prune_level", "cascades", "shards", "seed"):
        text = "\n".join(line for line in text.splitlines() if not line.startswith(key))
    return parse_spec(text.replace("bins = 64", f"bins = {bins}"))


def local(workers: int = 2, threads: int = 1, memory_limit: str | None = None) -> ClusterSettings:
    """Resolved settings of the embedded LocalCluster, as `cascade run` flags give them."""
    flags = {"workers": workers, "threads_per_worker": threads, "memory_limit": memory_limit}
    return resolve_settings(flags, None)


def test_samples_per_sweep_follows_the_documented_sum() -> None:
    # 2 St_L x 40 cascades; levels 1..10 at N_p = 5: 2^1..2^6 for N <= 6, then 2^6 four times
    spec = parse_spec(small_spec_text(levels=10, prune=5, cascades=40))
    per_cascade = (2 + 4 + 8 + 16 + 32 + 64) + 4 * 64
    assert limits.samples_per_sweep(spec) == 2 * 40 * per_cascade == 30560
    assert limits.samples_per_sweep(exact_spec()) == 0


def test_rate_is_the_measured_one_at_the_nearer_prune_level() -> None:
    shallow, deep = measured.MC_PRUNE_LEVEL, measured.MC_DEEP_PRUNE_LEVEL
    assert limits.mc_samples_per_core_s(shallow) == measured.MC_SAMPLES_PER_CORE_S
    assert limits.mc_samples_per_core_s(deep) == measured.MC_DEEP_SAMPLES_PER_CORE_S
    assert limits.mc_samples_per_core_s(deep + 40) == measured.MC_DEEP_SAMPLES_PER_CORE_S
    assert limits.mc_samples_per_core_s(0) == measured.MC_SAMPLES_PER_CORE_S
    # halfway between the two measured prune levels the shallow (faster) rate is taken
    assert limits.mc_samples_per_core_s((shallow + deep) // 2) == measured.MC_SAMPLES_PER_CORE_S
    assert limits.mc_samples_per_core_s((shallow + deep) // 2 + 1) == (
        measured.MC_DEEP_SAMPLES_PER_CORE_S
    )


def test_task_memory_of_each_kind_from_its_bytes_per_bin() -> None:
    # 64^2 bins, 10 levels, 2^4 x 2 thresholds = 32 combinations (the module's comments):
    # shard uint8 + uint32 per bin and level, estimated from the measured 2000^2, N_max 60
    # shard's peak beyond the baseline; reduce uint64 per bin for levels + 1 planes; exact 16
    # float64 planes, estimated from the measured 2000^2 exact worker; evaluate 3 float64
    # planes + 8 float64 outputs and temporaries per combination and level. The bound is the
    # larger of the arrays and the estimate.
    plane = 64 * 64
    shard_per_bin_level = (measured.MC_SHARD_PEAK_BYTES - BASELINE) / (2000**2 * 60)
    shard_estimate = int(shard_per_bin_level * plane * 10)  # ~2.11 B per bin and level
    evaluate = 8 * plane * 3 + 32 * 10 * 8 * 8
    mc = task_memory.task_memory(parse_spec(small_spec_text(levels=10)))
    assert mc == {
        "shard": TaskMemory(estimate=shard_estimate, bound=5 * plane * 10),
        "reduce": TaskMemory(estimate=8 * plane * 11, bound=8 * plane * 11),
        "evaluate": TaskMemory(estimate=evaluate, bound=evaluate),
    }
    exact_estimate = int((measured.EXACT_WORKER_PEAK_BYTES - BASELINE) / 2000**2 * plane)
    exact = task_memory.task_memory(exact_spec(levels=10))
    assert exact == {
        # ~134 B per bin measured, above the 16 x 8 B arrays: the bound is the measurement
        "exact": TaskMemory(estimate=exact_estimate, bound=max(8 * plane * 16, exact_estimate)),
        "evaluate": TaskMemory(estimate=evaluate, bound=evaluate),
    }


def test_task_memory_scales_with_bins_and_levels_as_the_tasks_hold_planes() -> None:
    def bounds(text: str) -> dict[str, int]:
        return {k: m.bound for k, m in task_memory.task_memory(parse_spec(text)).items()}

    small = bounds(small_spec_text(levels=10))
    finer = bounds(small_spec_text(levels=10).replace("bins = 64", "bins = 128"))
    deeper = bounds(small_spec_text(levels=20))
    assert finer["shard"] == 4 * small["shard"]  # a plane per level: bins^2 x levels
    assert deeper["shard"] == 2 * small["shard"]
    assert finer["reduce"] == 4 * small["reduce"]
    assert 11 * deeper["reduce"] == 21 * small["reduce"]  # levels + 1 planes
    # evaluate: its 3 planes grow with the bins, its per-(combination, level) outputs with the
    # levels (32 combinations x 10 more levels x 64 B)
    assert finer["evaluate"] - small["evaluate"] == 8 * 3 * (128**2 - 64**2)
    assert deeper["evaluate"] - small["evaluate"] == 32 * 10 * 64
    # the exact solver holds one level's planes at a time: the levels do not change it
    exact_small = task_memory.task_memory(exact_spec(bins=64, levels=10))["exact"]
    exact_deeper = task_memory.task_memory(exact_spec(bins=64, levels=20))["exact"]
    exact_finer = task_memory.task_memory(exact_spec(bins=128, levels=10))["exact"]
    assert exact_deeper == exact_small
    # 4x the bins (within the truncation to whole bytes of each estimate)
    assert abs(exact_finer.estimate - 4 * exact_small.estimate) < 4
    assert abs(exact_finer.bound - 4 * exact_small.bound) < 4


def test_too_many_shard_tasks_are_refused_naming_shards() -> None:
    spec = parse_spec(small_spec_text(cascades=60_000, shards=60_000))
    with pytest.raises(SpecError) as err:
        limits.check_limits(spec, local(), machine_bytes=BIG_MACHINE)
    assert err.value.key == "cascade.shards"
    assert "2 St_L x 60000 shards = 120000 shard tasks" in err.value.reason
    assert f"at most {limits.MAX_SHARD_TASKS} are allowed" in err.value.reason
    # the largest number of shards allowed passes: 2 St_L x 50000 = MAX_SHARD_TASKS
    assert limits.MAX_SHARD_TASKS == 100_000
    allowed = parse_spec(small_spec_text(cascades=50_000, shards=50_000))
    limits.check_limits(allowed, local(), machine_bytes=BIG_MACHINE)


def test_too_many_samples_are_refused_with_the_core_hours() -> None:
    # levels 60 at N_p 20: 2^1..2^21 (sum 2^22 - 2) then 39 levels of 2^21, per cascade
    per_cascade = (2**22 - 2) + 39 * 2**21
    cascades = limits.MAX_SAMPLES // (2 * per_cascade) + 1
    spec = parse_spec(small_spec_text(levels=60, prune=20, cascades=cascades, shards=4))
    samples = 2 * cascades * per_cascade
    assert samples > limits.MAX_SAMPLES
    with pytest.raises(SpecError) as err:
        limits.check_limits(spec, local(), machine_bytes=BIG_MACHINE)
    assert err.value.key == "cascade.cascades"
    rate = measured.MC_DEEP_SAMPLES_PER_CORE_S  # the rate measured at N_p 20
    hours = samples / rate / 3600
    assert (
        f"is {samples:.3g} samples, about {hours:.3g} core-hours at {rate:.3g} samples/s"
        in err.value.reason
    )
    assert "at most 1e+15 samples" in err.value.reason
    # one cascade fewer per St_L is at most MAX_SAMPLES: allowed
    fewer = parse_spec(small_spec_text(levels=60, prune=20, cascades=cascades - 1, shards=4))
    limits.check_limits(fewer, local(), machine_bytes=BIG_MACHINE)


def test_memory_refusal_at_the_largest_task_times_threads() -> None:
    # 64^2 bins, 10 levels: shard bound 5 x 4096 x 10 = 204800 B, evaluate 118784 B, reduce
    # 8 x 4096 x 11 = 360448 B, the largest; a worker needs the baseline plus that per thread
    spec = parse_spec(small_spec_text(levels=10))
    peak = 8 * 64 * 64 * 11
    one = int(BASELINE + peak)
    limits.check_limits(spec, local(memory_limit=str(one)))  # exactly enough
    with pytest.raises(SpecError) as err:
        limits.check_limits(spec, local(memory_limit=str(one - 1)))
    assert err.value.key == "cascade.bins"
    assert err.value.reason.startswith(
        f"a reduce task needs about {peak / 2**30:.3g} GiB (64x64 bins, 10 levels) besides"
    )
    assert "per worker of --memory-limit" in err.value.reason
    assert "threads" not in err.value.reason
    two = int(BASELINE + 2 * peak)
    limits.check_limits(spec, local(threads=2, memory_limit=str(two)))
    with pytest.raises(SpecError, match=r"10 levels\) x 2 threads besides the worker's own"):
        limits.check_limits(spec, local(threads=2, memory_limit=str(two - 1)))


def test_memory_refusal_names_the_nebula_when_combinations_dominate() -> None:
    # 16^2 bins: exact arrays 8 x 256 x 16 = 32768 B (its estimate ~134 B x 256, ~34 kB);
    # evaluate at 30 levels 8 x 256 x 3 + 32 x 30 x 64 = 67584 B, less than half of it the
    # planes: the combinations are the cause
    spec = exact_spec(bins=16, levels=30)
    assert task_memory.task_memory(spec)["evaluate"].bound == 67584
    limits.check_limits(spec, local(memory_limit=str(int(BASELINE) + 67584)))
    with pytest.raises(SpecError) as err:
        limits.check_limits(spec, local(memory_limit=str(int(BASELINE) + 67583)))
    assert err.value.key == "nebula"
    assert err.value.reason.startswith("a evaluate task needs about")
    # one level, 64^2 bins: evaluate (8 x 4096 x 3 + 32 x 1 x 64 = 100352 B) is still the
    # largest task (reduce 8 x 4096 x 2, shard 5 x 4096), but its planes are most of it: bins
    planes = parse_spec(small_spec_text(levels=1, prune=1))
    with pytest.raises(SpecError) as err:
        limits.check_limits(planes, local(memory_limit=str(int(BASELINE) + 100351)))
    assert err.value.key == "cascade.bins"
    assert err.value.reason.startswith("a evaluate task needs about")


def test_machine_memory_takes_a_lower_cgroup_limit(monkeypatch: pytest.MonkeyPatch) -> None:
    physical = task_memory.os.sysconf("SC_PAGE_SIZE") * task_memory.os.sysconf("SC_PHYS_PAGES")
    assert 0 < task_memory.machine_memory() <= physical
    files = {"/sys/fs/cgroup/memory.max": "max\n"}

    class FakePath:
        def __init__(self, path: str) -> None:
            self.path = path

        def read_text(self) -> str:
            if self.path not in files:
                raise FileNotFoundError(self.path)
            return files[self.path]

    monkeypatch.setattr(task_memory, "Path", FakePath)
    assert task_memory.machine_memory() == physical  # "max": no limit
    files["/sys/fs/cgroup/memory/memory.limit_in_bytes"] = f"{physical // 3}\n"
    assert task_memory.machine_memory() == physical // 3  # cgroup v1 limit below the machine
    files["/sys/fs/cgroup/memory.max"] = str(physical * 2)
    assert task_memory.machine_memory() == physical // 3  # the lower of the two
    assert task_memory.default_worker_memory(2) == physical // 3 // 2
    assert task_memory.default_worker_memory(0) == physical // 3  # at least one worker


def test_the_default_limit_is_the_machine_split_between_workers(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # no machine_bytes given: the embedded default splits machine_memory() between the workers;
    # the largest task is the reduce (8 x 64^2 x 11 B) on top of the baseline
    spec = parse_spec(small_spec_text(levels=10))
    need = int(BASELINE + 8 * 64 * 64 * 11)
    monkeypatch.setattr(task_memory, "machine_memory", lambda: 4 * need)
    assert task_memory.worker_memory(local(workers=5)).detail == (
        f"5 workers sharing {4 * need / 1e9:.3g} GB"
    )
    limits.check_limits(spec, local(workers=4))
    # one worker would fit: the number of workers is what to change (issue 33: not the bins)
    with pytest.raises(SpecError, match=r"--workers: 5 workers share .* at most 4 workers fit$"):
        limits.check_limits(spec, local(workers=5))
    # not even one worker fits: the spec's size is what to change
    monkeypatch.setattr(task_memory, "machine_memory", lambda: need - 1)
    with pytest.raises(SpecError, match="per worker of the embedded cluster's default"):
        limits.check_limits(spec, local(workers=1))
