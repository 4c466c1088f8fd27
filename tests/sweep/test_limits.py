"""The up-front limits of pipeline.sweep.limits, called directly (not through ``cascade validate``).

Expected values come from the rules the module's docstring and comments state (samples per
cascade ``sum_N 2^min(N, N_p + 1)``, the bytes per bin of each task kind, the limits' constants),
written out here rather than taken from the code under test.
"""

from __future__ import annotations

import pytest

from pipeline.sweep import limits, measured
from pipeline.sweep.spec import SpecError, SweepSpec, parse_spec
from tests.conftest import small_spec_text


def exact_spec(bins: int = 64, levels: int = 10) -> SweepSpec:
    """small_spec_text as an exact-method sweep (the Monte-Carlo keys removed)."""
    text = small_spec_text(levels=levels).replace('"montecarlo"', '"exact"')
    for key in ("prune_level", "cascades", "shards", "seed"):
        text = "\n".join(line for line in text.splitlines() if not line.startswith(key))
    return parse_spec(text.replace("bins = 64", f"bins = {bins}"))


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
    # shard uint8 + uint32 per bin and level; reduce uint64 per bin for levels + 1 planes;
    # exact 16 float64 planes; evaluate 3 float64 planes + 8 float64 per combination and level
    plane = 64 * 64
    mc = limits.task_memory_bytes(parse_spec(small_spec_text(levels=10)))
    assert mc == {
        "shard": 5 * plane * 10,
        "reduce": 8 * plane * 11,
        "evaluate": 8 * plane * 3 + 32 * 10 * 8 * 8,
    }
    exact = limits.task_memory_bytes(exact_spec(levels=10))
    assert exact == {"exact": 8 * plane * 16, "evaluate": 8 * plane * 3 + 32 * 10 * 64}


def test_task_memory_scales_with_bins_and_levels_as_the_tasks_hold_planes() -> None:
    small = limits.task_memory_bytes(exact_spec(bins=64, levels=10))
    finer = limits.task_memory_bytes(exact_spec(bins=128, levels=10))
    deeper = limits.task_memory_bytes(exact_spec(bins=64, levels=20))
    assert finer["exact"] == 4 * small["exact"]  # one level's planes at a time
    assert deeper["exact"] == small["exact"]
    assert deeper["evaluate"] > small["evaluate"]  # per-level outputs of every combination


def test_too_many_shard_tasks_are_refused_naming_shards() -> None:
    spec = parse_spec(small_spec_text(cascades=60_000, shards=60_000))
    with pytest.raises(SpecError) as err:
        limits.check_limits(spec, check_memory=False)
    assert err.value.key == "cascade.shards"
    assert "2 St_L x 60000 shards = 120000 shard tasks" in err.value.reason
    assert f"at most {limits.MAX_SHARD_TASKS}" in err.value.reason
    # the largest number of shards allowed passes
    limits.check_limits(
        parse_spec(small_spec_text(cascades=50_000, shards=50_000)), check_memory=False
    )


def test_too_many_samples_are_refused_with_the_core_hours() -> None:
    # levels 60 at N_p 20: 2^1..2^21 (sum 2^22 - 2) then 39 levels of 2^21, per cascade
    per_cascade = (2**22 - 2) + 39 * 2**21
    cascades = limits.MAX_SAMPLES // (2 * per_cascade) + 1
    spec = parse_spec(small_spec_text(levels=60, prune=20, cascades=cascades, shards=4))
    samples = 2 * cascades * per_cascade
    assert samples > limits.MAX_SAMPLES
    with pytest.raises(SpecError) as err:
        limits.check_limits(spec, check_memory=False)
    assert err.value.key == "cascade.cascades"
    hours = samples / measured.MC_DEEP_SAMPLES_PER_CORE_S / 3600
    assert f"is {samples:.3g} samples, about {hours:.3g} core-hours" in err.value.reason
    assert "at most 1e+15 samples" in err.value.reason
    # one cascade fewer per St_L is at most MAX_SAMPLES: allowed
    fewer = parse_spec(small_spec_text(levels=60, prune=20, cascades=cascades - 1, shards=4))
    limits.check_limits(fewer, check_memory=False)


def test_memory_refusal_at_the_largest_task_times_threads() -> None:
    spec = parse_spec(small_spec_text(levels=10))
    peak = max(limits.task_memory_bytes(spec).values())  # the reduce task here
    limits.check_limits(spec, memory_limit_bytes=peak)  # exactly enough
    with pytest.raises(SpecError) as err:
        limits.check_limits(spec, memory_limit_bytes=peak - 1, limit_source="--memory-limit")
    assert err.value.key == "cascade.bins"
    assert err.value.reason.startswith("a reduce task needs about")
    assert "(64x64 bins, 10 levels)" in err.value.reason
    assert "per worker of --memory-limit" in err.value.reason
    assert "threads" not in err.value.reason
    with pytest.raises(SpecError, match=r"\) x 2 threads, more than"):
        limits.check_limits(spec, memory_limit_bytes=2 * peak - 1, threads_per_worker=2)


def test_memory_refusal_names_the_nebula_when_combinations_dominate() -> None:
    # 16^2 bins: exact needs 8 x 256 x 16 = 32768 B; evaluate at 30 levels 8 x 256 x 3 +
    # 32 x 30 x 64 = 67584 B, less than half of it the planes: the combinations are the cause
    spec = exact_spec(bins=16, levels=30)
    assert limits.task_memory_bytes(spec) == {"exact": 32768, "evaluate": 67584}
    with pytest.raises(SpecError) as err:
        limits.check_limits(spec, memory_limit_bytes=67583)
    assert err.value.key == "nebula"
    assert err.value.reason.startswith("a evaluate task needs about")


def test_machine_memory_takes_a_lower_cgroup_limit(monkeypatch: pytest.MonkeyPatch) -> None:
    physical = limits.os.sysconf("SC_PAGE_SIZE") * limits.os.sysconf("SC_PHYS_PAGES")
    assert 0 < limits.machine_memory() <= physical
    files = {"/sys/fs/cgroup/memory.max": "max\n"}

    class FakePath:
        def __init__(self, path: str) -> None:
            self.path = path

        def read_text(self) -> str:
            if self.path not in files:
                raise FileNotFoundError(self.path)
            return files[self.path]

    monkeypatch.setattr(limits, "Path", FakePath)
    assert limits.machine_memory() == physical  # "max": no limit
    files["/sys/fs/cgroup/memory/memory.limit_in_bytes"] = f"{physical // 3}\n"
    assert limits.machine_memory() == physical // 3  # cgroup v1 limit below the machine
    files["/sys/fs/cgroup/memory.max"] = str(physical * 2)
    assert limits.machine_memory() == physical // 3  # the lower of the two
    assert limits.default_worker_memory(2) == physical // 3 // 2
    assert limits.default_worker_memory(0) == physical // 3  # at least one worker


def test_the_default_limit_is_the_machine_split_between_workers(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    spec = parse_spec(small_spec_text(levels=10))
    peak = max(limits.task_memory_bytes(spec).values())
    monkeypatch.setattr(limits, "machine_memory", lambda: 4 * peak)
    limits.check_limits(spec, workers=4)
    with pytest.raises(SpecError, match="per worker of the embedded cluster's default"):
        limits.check_limits(spec, workers=5)
