"""Run (or resume) a sweep on Dask (``pipeline.sweep.cluster`` starts and connects the cluster).

The plan (:mod:`pipeline.sweep.plan`) holds every task of both stages (DESIGN.md, data flow):

1. *cascade* — Monte-Carlo: one task per shard writes a shard file, then one reduce task per
   ``St_L`` sums its shards in integers and writes that ``St_L``'s region of the cube; exact: one
   task per ``St_L`` streams the solver's levels into the cube.
2. *evaluate* — one task per ``St_L`` evaluates every nebula combination and writes its region of
   the ``imf`` group.

The runner drops what is already finished on disk, submits the rest (:mod:`pipeline.sweep.tasks`
says what each task does) and follows progress. Only the client records completion
(``complete`` arrays, root status, catalog), after the task that wrote a region has returned.
Every task is idempotent and keyed by the spec hash, so a lost worker's tasks are simply
recomputed, and a re-run resumes from what is recorded on disk.
"""

from __future__ import annotations

import logging
import shutil
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pipeline.store import catalog, run_store, shards, zarr_io
from pipeline.store.cube import GROUP as CUBE_GROUP
from pipeline.sweep import cluster
from pipeline.sweep.events import (
    Progress,
    ProgressEvent,
    RunFinished,
    RunStarted,
    StageCounts,
    TaskFinished,
    TasksSubmitted,
)
from pipeline.sweep.plan import EvaluateTask, Plan, ShardTask, StoreRegion, Task, make_plan
from pipeline.sweep.spec import SweepSpec
from pipeline.sweep.tasks import TaskOutcome, execute
from pipeline.sweep.workspace import Workspace, prepare_store, store_paths

if TYPE_CHECKING:
    from distributed import Client, Future

log = logging.getLogger(__name__)


@dataclass
class RunReport:
    """What a run did; counts let tests prove that a resume recomputed nothing finished."""

    name: str
    store: Path
    spec_hash: str
    shards_total: int = 0
    shards_found_on_disk: int = 0
    shards_executed: int = 0
    cascade_tasks: int = 0
    evaluate_tasks: int = 0
    dashboard: str | None = None
    wall_s: float = 0.0


@contextmanager
def dask_client(
    scheduler: str | None, workers: int, threads_per_worker: int, memory_limit: str | None
) -> Iterator[Client]:
    """A client on ``scheduler``, or on an embedded LocalCluster on 127.0.0.1."""
    settings = cluster.resolve_settings(
        {
            "scheduler": scheduler,
            "workers": workers,
            "threads_per_worker": threads_per_worker,
            "memory_limit": memory_limit,
        }
    )
    with cluster.connect(settings, Path("results")) as session:
        yield session.client


@contextmanager
def run_client(
    spec: SweepSpec,
    client: Client | None,
    cluster_flags: Mapping[str, Any],
    store_dir: Path,
    emit: Progress,
) -> Iterator[cluster.Session]:
    """The session a run uses: ``client`` if given, else one from the cluster settings (CLI
    flags, then the spec's ``[cluster]`` table, then Dask's configuration, then the defaults:
    an embedded LocalCluster of 2 workers x 1 thread, DESIGN.md; ``pipeline.sweep.cluster``).
    Cluster settings never change a result."""
    if client is not None:
        yield cluster.Session(client)
        return
    settings = cluster.resolve_settings(cluster_flags, spec.cluster, spec_path=spec.source)
    with cluster.connect(settings, store_dir, name=spec.name, emit=emit) as session:
        yield session


def run_sweep(
    spec: SweepSpec,
    store_dir: str | Path = "results",
    *,
    catalog_dir: str | Path | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    threads_per_worker: int | None = None,
    memory_limit: str | None = None,
    progress: Progress | None = None,
    client: Client | None = None,
    cluster_flags: Mapping[str, Any] | None = None,
) -> RunReport:
    """Run or resume ``spec``; return what was done. Cluster settings never change a result.

    ``cluster_flags`` are the CLI's settings named as in ``pipeline.sweep.cluster.SETTINGS``
    (``backend``, ``jobs``, ``queue``, ``tls_ca_file``, ...); ``None`` values are not given.
    """
    t_start = time.perf_counter()
    plan = make_plan(spec)
    store, work_dir = store_paths(spec, store_dir)
    store = store.resolve()
    work_dir = work_dir.resolve()
    emit = progress or _ignore
    flags = {
        "scheduler": scheduler,
        "workers": workers,
        "threads_per_worker": threads_per_worker,
        "memory_limit": memory_limit,
        **(cluster_flags or {}),
    }
    with (
        run_client(spec, client, flags, store.parent, emit) as session,
        # Before anything is written: every worker must see the store's directory.
        cluster.shared_storage(session.client, store.parent),
    ):
        report = _run(plan, store, work_dir, catalog_dir, session.client, session.annotate(emit))
    report.wall_s = time.perf_counter() - t_start
    return report


def _run(
    plan: Plan,
    store: Path,
    work_dir: Path,
    catalog_dir: str | Path | None,
    client: Client,
    emit: Progress,
) -> RunReport:
    spec = plan.spec
    created = prepare_store(plan, store, catalog_dir)
    report = RunReport(spec.name, store, spec.spec_hash)

    def register(status: str, finished: str = "") -> None:
        catalog.write_entry(
            catalog.CatalogEntry(
                name=spec.name,
                store=str(store),
                spec_hash=spec.spec_hash,
                status=status,
                created=created,
                finished=finished,
                package_version=run_store.package_version(),
                method=plan.method,
            ),
            catalog_dir,
        )

    register("running")
    run_store.set_status(store, "running")
    ws = Workspace(str(store), str(work_dir), spec.spec_hash)
    try:
        _execute(client, plan, ws, report, emit)
    except BaseException:
        run_store.set_status(store, "interrupted")
        register("interrupted")
        raise
    run_store.set_status(store, "complete", finished=True)
    zarr_io.consolidate(store)
    finished = str(run_store.read_attrs(store)["finished"])
    register("complete", finished)
    if work_dir.exists():
        # Every shard is summed into the cube and recorded: the files are now redundant.
        shutil.rmtree(work_dir)
    return report


def _finished_work(plan: Plan, ws: Workspace) -> tuple[set[StoreRegion], set[str]]:
    """Regions recorded complete in the store, and shard files on disk of unfinished cubes."""
    regions = {t.region for t in plan.tasks if t.region is not None}
    flags = {g: zarr_io.completed(Path(ws.store), g) for g in {r.group for r in regions}}
    complete = {r for r in regions if flags[r.group][r.st_index]}
    open_shards = [t.key.name for t in plan.pending(complete, ()) if isinstance(t, ShardTask)]
    try:
        on_disk = shards.finished_shards(Path(ws.work_dir), open_shards, ws.spec_hash)
    except ValueError as err:
        raise run_store.RunStoreError(str(err)) from None
    return complete, on_disk


def _check_error_shards(
    plan: Plan, ws: Workspace, todo: tuple[Task, ...], complete: set[StoreRegion]
) -> None:
    """An evaluation with an error estimate reads its St_L's shard files: when the cube is
    already complete (no shard task will write them) they must still be there."""
    for task in todo:
        if not isinstance(task, EvaluateTask) or not task.error_groups:
            continue
        if StoreRegion(CUBE_GROUP, task.st_index) not in complete:
            continue
        names = [k.name for grp in task.error_groups for k in grp]
        try:
            found = shards.finished_shards(Path(ws.work_dir), names, ws.spec_hash)
        except ValueError as err:
            raise run_store.RunStoreError(str(err)) from None
        missing = [k for k in names if k not in found]
        if missing:
            more = " ..." if len(missing) > 3 else ""
            raise run_store.RunStoreError(
                f"{ws.work_dir}: shard files {', '.join(missing[:3])}{more} of St_L = "
                f"{task.St_L:g} are gone, but its error estimate (cascade.error_groups) needs "
                "them; remove the store to recompute the run"
            )


def _execute(
    client: Client, plan: Plan, ws: Workspace, report: RunReport, emit: Progress
) -> None:
    from distributed import as_completed

    report.dashboard = getattr(client, "dashboard_link", None)
    emit(RunStarted(ws.store, report.dashboard))
    complete, on_disk = _finished_work(plan, ws)
    todo = plan.pending(complete, on_disk)
    _check_error_shards(plan, ws, todo, complete)
    report.shards_found_on_disk = len(on_disk)
    report.shards_total = len(on_disk) + sum(isinstance(t, ShardTask) for t in todo)
    totals = StageCounts()
    futures: dict[str, Future] = {}
    tasks_by_key: dict[str, Task] = {}
    t0 = time.perf_counter()
    for task in todo:
        deps = [futures[d] for d in task.deps if d in futures]
        key = plan.dask_key(task)
        futures[task.name] = client.submit(execute, task, ws, *deps, key=key, retries=2)
        tasks_by_key[key] = task
        totals = totals.plus_one(task.stage)
    report.cascade_tasks, report.evaluate_tasks = totals.cascade, totals.evaluate
    emit(TasksSubmitted(totals, report.shards_found_on_disk))
    done = StageCounts()
    samples = 0
    for fut in as_completed(list(futures.values())):
        task = tasks_by_key[fut.key]
        outcome: TaskOutcome = fut.result()  # re-raises a task's error here, with its traceback
        done = done.plus_one(task.stage)
        if isinstance(task, ShardTask):
            report.shards_executed += int(outcome.ran)
            samples += outcome.samples
        elif task.region is not None:
            zarr_io.mark_complete(Path(ws.store), task.region.group, task.region.st_index)
        emit(TaskFinished(task.stage, task.St_L, done, totals, time.perf_counter() - t0, samples))
        fut.release()
    emit(RunFinished(time.perf_counter() - t0))


def _ignore(event: ProgressEvent) -> None:
    return None
