"""The plan is pure: shard keys, seeds and cascade splits derive from the spec alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from pipeline.model.combinations import COMBINATION_DIMS
from pipeline.sweep.plan import (
    EvaluateTask,
    ExactTask,
    ReduceTask,
    ShardKey,
    ShardTask,
    StoreRegion,
    combination_grid,
    make_plan,
    shard_cascades,
    shard_seed,
)
from pipeline.sweep.spec import load_spec, parse_spec
from tests.conftest import small_spec_text

ROOT = Path(__file__).resolve().parents[2]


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
    keys = {p1.dask_key(t) for t in p1.tasks}
    assert len(keys) == len(p1.tasks)


def test_cluster_settings_do_not_change_the_plan() -> None:
    text = (ROOT / "sweeps" / "quickstart.toml").read_text()
    a = parse_spec(text)
    b = parse_spec(text.replace("workers = 2", "workers = 7"))
    assert make_plan(a).shard_tasks == make_plan(b).shard_tasks
    assert [make_plan(a).dask_key(t) for t in make_plan(a).tasks] == [
        make_plan(b).dask_key(t) for t in make_plan(b).tasks
    ]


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


def test_plan_holds_every_task_with_its_dependencies_and_region() -> None:
    spec = parse_spec(small_spec_text(name="p", shards=3, cascades=7))
    plan = make_plan(spec)
    names = [t.name for t in plan.tasks]
    assert len(set(names)) == len(names)
    position = {t.name: k for k, t in enumerate(plan.tasks)}
    for t in plan.tasks:
        # dependency order: every task comes after what it needs
        assert all(position[d] < position[t.name] for d in t.deps), t.name
    n_st = len(spec.cascade.St_L)
    reduces = [t for t in plan.tasks if isinstance(t, ReduceTask)]
    evaluations = [t for t in plan.tasks if isinstance(t, EvaluateTask)]
    assert [t.st_index for t in reduces] == [t.st_index for t in evaluations] == list(range(n_st))
    for r in reduces:
        assert r.region == StoreRegion("cascade", spec.cascade.St_L[r.st_index])
        assert set(r.deps) == {t.name for t in plan.shards_of(r.st_index)}
        assert sum(t.cascades for t in plan.shards_of(r.st_index)) == 7
    for e in evaluations:
        assert e.region == StoreRegion("imf", spec.cascade.St_L[e.st_index])
        # the reduce, and (error estimate) the shard files the jackknife reads
        shard_names = tuple(f"shard-{k.name}" for g in e.error_groups for k in g)
        assert set(shard_names) == {t.name for t in plan.shards_of(e.st_index)}
        assert e.deps == (reduces[e.st_index].name, *shard_names)
        assert e.combinations is plan.combinations  # the grid is built once
    assert all(t.region is None and t.deps == () for t in plan.shard_tasks)
    assert len(plan.tasks) == 3 * n_st + 2 * n_st


def test_pending_drops_finished_work_and_its_edges() -> None:
    text = small_spec_text(name="p", shards=3, cascades=7)
    assert "shards = 3\n" in text
    # without an error estimate (error_groups = 1) the evaluation needs only the cube
    plan = make_plan(parse_spec(text.replace("shards = 3\n", "shards = 3\nerror_groups = 1\n")))
    assert plan.pending((), ()) == plan.tasks
    # St_L 0's cube is complete: its shards and its reduce are done, its evaluation is not.
    cube0 = StoreRegion("cascade", plan.St_L[0])
    todo = plan.pending({cube0}, ())
    assert {t.name for t in plan.tasks} - {t.name for t in todo} == {
        "shard-st000-shard0000",
        "shard-st000-shard0001",
        "shard-st000-shard0002",
        "reduce-st000",
    }
    # Two shard files of St_L 1 on disk, and St_L 1 evaluated (a resumed evaluate-only run).
    todo = plan.pending({StoreRegion("imf", plan.St_L[1])}, {"st001-shard0000", "st001-shard0002"})
    assert "shard-st001-shard0000" not in {t.name for t in todo}
    assert "shard-st001-shard0001" in {t.name for t in todo}
    assert "reduce-st001" in {t.name for t in todo} and "evaluate-st001" not in {
        t.name for t in todo
    }
    everything = {StoreRegion(g, st) for g in ("cascade", "imf") for st in plan.St_L}
    assert plan.pending(everything, ()) == ()


def test_pending_recomputes_missing_shard_files_an_error_estimate_needs() -> None:
    """An evaluation with error bars still to run (e.g. repairing a damaged imf region after
    the shard files were removed) gets its shards back, never a lost error estimate."""
    plan = make_plan(parse_spec(small_spec_text(name="p", shards=3, cascades=7)))
    assert plan.error_groups == 3
    cube0 = StoreRegion("cascade", plan.St_L[0])
    todo = {t.name for t in plan.pending({cube0}, ())}
    assert "reduce-st000" not in todo and "evaluate-st000" in todo
    assert {f"shard-st000-shard000{k}" for k in range(3)} <= todo
    # with the evaluation done too, the shards are not needed
    todo = {t.name for t in plan.pending({cube0, StoreRegion("imf", plan.St_L[0])}, ())}
    assert not any(n.startswith("shard-st000") for n in todo)
    # shard files already on disk are reused
    todo = {t.name for t in plan.pending({cube0}, {"st000-shard0001"})}
    assert "shard-st000-shard0001" not in todo and "shard-st000-shard0000" in todo


def test_exact_plan_has_one_solver_task_per_st_and_no_shards() -> None:
    lines = [
        ln
        for ln in small_spec_text(name="ex").splitlines()
        if not ln.startswith(("prune_level", "cascades", "shards", "seed"))
    ]
    plan = make_plan(parse_spec("\n".join(lines).replace('"montecarlo"', '"exact"')))
    assert plan.shard_tasks == ()
    exact = [t for t in plan.tasks if isinstance(t, ExactTask)]
    assert [t.st_index for t in exact] == [0, 1] and all(t.deps == () for t in exact)
    assert [t.deps for t in plan.tasks if isinstance(t, EvaluateTask)] == [
        ("exact-st000",),
        ("exact-st001",),
    ]
    assert not any(isinstance(t, ShardTask | ReduceTask) for t in plan.tasks)


def test_combination_grid_owns_the_results_coordinates() -> None:
    spec = load_spec(ROOT / "sweeps" / "quickstart.toml")
    combos = make_plan(spec).combinations
    coords = combos.coords()
    assert tuple(coords)[: len(COMBINATION_DIMS)] == COMBINATION_DIMS
    assert combos.shape == tuple(coords[d][1].size for d in COMBINATION_DIMS)
    assert list(coords["threshold"][1]) == ["nominal", "relaxed"]
    # numeric coordinates ascending (the spec lists F_beta descending); labels as listed
    assert list(spec.nebula.F_beta) != sorted(spec.nebula.F_beta)
    np.testing.assert_array_equal(coords["F_beta"][1], sorted(spec.nebula.F_beta))
    for name in ("alpha", "F_rho", "A_ratio"):
        np.testing.assert_array_equal(coords[name][1], sorted(getattr(spec.nebula, name)))
    # the threshold factors are coordinates along the threshold dimension
    assert coords["f_1"][0] == coords["f_2"][0] == "threshold"
    np.testing.assert_array_equal(coords["f_1"][1], [1.0, 1 / 3])
    np.testing.assert_array_equal(coords["f_2"][1], [1.0, 1 / 3])
    assert all("long_name" in v[2] for v in coords.values())
    assert combos.attrs()["Mdot_goal_g_per_s"] == combos.Mdot_goal > 0
