"""The plan is pure: shard keys, seeds and cascade splits derive from the spec alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from pipeline.sweep.plan import (
    ShardKey,
    combination_grid,
    make_plan,
    shard_cascades,
    shard_seed,
)
from pipeline.sweep.spec import load_spec, parse_spec

ROOT = Path(__file__).resolve().parents[1]


@given(st.integers(1, 10**9), st.integers(1, 500))
def test_shard_cascades_partition_the_total(cascades: int, shards: int) -> None:
    sizes = [shard_cascades(cascades, shards, j) for j in range(shards)]
    assert sum(sizes) == cascades
    assert max(sizes) - min(sizes) <= 1
    assert sizes == sorted(sizes, reverse=True)


@given(st.integers(0, 2**32 - 1), st.integers(0, 50), st.integers(0, 50))
def test_shard_seed_depends_on_key_only(seed: int, i: int, j: int) -> None:
    a = shard_seed(seed, ShardKey(i, j)).generate_state(4)
    b = shard_seed(seed, ShardKey(i, j)).generate_state(4)
    assert np.array_equal(a, b)
    other = shard_seed(seed, ShardKey(i, j + 1)).generate_state(4)
    assert not np.array_equal(a, other)
    swapped = shard_seed(seed, ShardKey(j, i)).generate_state(4)
    if i != j:
        assert not np.array_equal(a, swapped)


def test_plan_of_quickstart_is_complete_and_deterministic() -> None:
    spec = load_spec(ROOT / "sweeps" / "quickstart.toml")
    p1, p2 = make_plan(spec), make_plan(spec)
    assert p1 == p2
    c = spec.cascade
    assert len(p1.shard_tasks) == len(c.St_L) * c.shards
    assert len({t.key for t in p1.shard_tasks}) == len(p1.shard_tasks)
    for i, st_l in enumerate(c.St_L):
        tasks = p1.shards_of(i)
        assert sum(t.cascades for t in tasks) == c.cascades
        assert all(t.St_L == st_l for t in tasks)
    assert p1.levels == tuple(range(1, c.levels + 1))
    keys = {p1.dask_key("shard", t.key.name) for t in p1.shard_tasks}
    assert len(keys) == len(p1.shard_tasks)


def test_cluster_settings_do_not_change_the_plan() -> None:
    text = (ROOT / "sweeps" / "quickstart.toml").read_text()
    a = parse_spec(text)
    b = parse_spec(text.replace("workers = 2", "workers = 7"))
    assert make_plan(a).shard_tasks == make_plan(b).shard_tasks
    assert make_plan(a).dask_key("x") == make_plan(b).dask_key("x")


def test_restrictions_mask_combinations() -> None:
    spec = load_spec(ROOT / "sweeps" / "paper-inner.toml")
    combos = combination_grid(spec)
    mesh = combos.mesh()
    assert combos.allowed is not None
    banned = (mesh["A_ratio"] == 30) & (mesh["F_rho"] != 0.3)
    assert banned.any()
    assert not combos.allowed[banned].any()
    assert combos.allowed[~banned].all()
    assert not combos.in_budget()[banned].any()
