"""A task that fails on a worker is reported with its key (issue 35 item 4): the error the runner
raises names the task in the spec's terms (``shard (St_L=0.04, shard 3)``) and its Dask key, and
keeps the task's own error as its cause."""

from __future__ import annotations

import pytest

from pipeline.sweep import tasks
from pipeline.sweep.plan import make_plan, task_label
from pipeline.sweep.runner import run_sweep
from pipeline.sweep.spec import parse_spec
from pipeline.sweep.tasks import TaskFailedError
from tests.conftest import FIGURE_RUN, small_spec_text


def test_every_task_of_a_plan_has_a_label_naming_its_key() -> None:
    mc = make_plan(parse_spec(small_spec_text(shards=4)))
    labels = {task_label(t) for t in mc.tasks}
    # St_L by value (the spec lists 0.04 first), shard by its index within that St_L
    assert "shard (St_L=0.04, shard 3)" in labels
    assert "shard (St_L=0.01, shard 0)" in labels
    assert {"reduce (St_L=0.04)", "evaluate (St_L=0.01)"} <= labels
    assert len(labels) == len(mc.tasks)  # no two tasks share a label
    exact = make_plan(parse_spec(FIGURE_RUN.format(name="e", method="exact", montecarlo="")))
    assert {task_label(t) for t in exact.tasks} == {
        f"{kind} (St_L={s:g})" for kind in ("exact", "evaluate") for s in (0.04, 0.01)
    }


@pytest.fixture
def threaded_client():
    """An in-process cluster: its worker threads run this process's (patched) task code."""
    from distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=1,
            threads_per_worker=1,
            processes=False,
            dashboard_address=None,
            worker_dashboard_address="127.0.0.1:0",  # loopback only, as every test server
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


def test_a_failing_task_is_reported_with_its_key(tmp_path, monkeypatch, threaded_client) -> None:
    shard = tasks._shard

    def failing(task, ws, t0):
        if task.St_L == 0.04 and task.key.shard_index == 3:
            raise ValueError("the sampler broke")
        return shard(task, ws, t0)

    monkeypatch.setattr(tasks, "_shard", failing)
    spec = parse_spec(small_spec_text(name="fails", shards=4))
    with pytest.raises(TaskFailedError) as raised:
        run_sweep(spec, tmp_path / "r", catalog_dir=tmp_path / "c", client=threaded_client)
    err = raised.value
    assert str(err).startswith("task shard (St_L=0.04, shard 3) [cascade-")
    assert str(err).endswith("failed: ValueError: the sampler broke")
    assert err.key == make_plan(spec).dask_key(
        next(t for t in make_plan(spec).tasks if task_label(t) == err.label)
    )
    assert isinstance(err.error, ValueError) and err.__cause__ is err.error
