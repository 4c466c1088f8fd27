"""Run (or resume) a sweep on Dask (``pipeline.sweep.cluster`` starts and connects the cluster).

The plan (:mod:`pipeline.sweep.plan`) holds every task of both stages (docs/README.md#data-flow):

1. *cascade* — Monte-Carlo: one task per shard writes a shard file, then one reduce task per
   ``St_L`` sums its shards in integers and writes that ``St_L``'s region of the cube; exact: one
   task per ``St_L`` streams the solver's levels into the cube.
2. *evaluate* — one task per ``St_L`` evaluates every nebula combination and writes its region of
   the ``imf`` group.

The runner drops what is already finished on disk, submits the rest (:mod:`pipeline.sweep.tasks`
says what each task does) and follows progress. Only the client records completion
(``complete`` arrays, root status, catalog), after the task that wrote a region has returned,
and only while it holds the store's lock (:mod:`pipeline.store.lock`, taken before anything is
created or deleted). Every task is idempotent and keyed by the spec hash, so a lost worker's
tasks are simply recomputed, and a re-run resumes from what is recorded on disk after checking
it (:mod:`pipeline.store.integrity`): damaged regions of a finished run are recomputed, damaged
shard files never used.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pipeline.provenance as provenance
from pipeline.store import (
    catalog,
    cube,
    imf_swap,
    integrity,
    lease,
    location,
    results,
    run_store,
    shards,
    zarr_io,
)
from pipeline.store import lock as store_lock
from pipeline.store.location import as_path
from pipeline.sweep import cluster, resume_decision, reuse
from pipeline.sweep.events import (
    CubeReused,
    DamageFound,
    PhaseFinished,
    PhaseStarted,
    PreviousRunGone,
    Progress,
    ProgressEvent,
    RunFinished,
    RunStarted,
    StageCounts,
    TaskFinished,
    TasksSubmitted,
    current_stage,
    stage_eta,
)
from pipeline.sweep.plan import (
    CopyCubeTask,
    Plan,
    ShardTask,
    StoreRegion,
    Task,
    make_plan,
    reuse_cube_regions,
    task_label,
)
from pipeline.sweep.spec import SweepSpec
from pipeline.sweep.tasks import TaskFailedError, TaskOutcome, execute, fence
from pipeline.sweep.warmup import KernelWarmup
from pipeline.sweep.workspace import (
    Workspace,
    check_store,
    prepare_store,
    repair_records,
    store_paths,
)

if TYPE_CHECKING:
    from distributed import Client, Future

log = logging.getLogger(__name__)


# The cluster's errors (unreachable scheduler, bad settings, blind workers) are
# ``pipeline.sweep.cluster.ClusterError``; re-exported here for callers of the runner.
ClusterError = cluster.ClusterError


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
    # a radial sweep's evaluation over its distances (pipeline.sweep.radial.summarize), or None
    radial: dict[str, Any] | None = None
    # exact cube regions planned as copies from another run (reuse); a copy whose source turns
    # out damaged solves instead (logged by the task)
    cubes_copied: int = 0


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


def _connect_phase(settings: cluster.ClusterSettings) -> str:
    if settings.backend == "scheduler":
        return (
            f"connecting to the Dask scheduler at {settings.scheduler} "
            f"(timeout {settings.connect_timeout:g}s)"
        )
    if settings.backend == "slurm":
        return "starting the Slurm cluster (worker jobs wait in the queue)"
    return "starting the embedded Dask cluster on 127.0.0.1"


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
    an embedded LocalCluster of 2 workers x 1 thread, docs/README.md#architecture;
    ``pipeline.sweep.cluster``).
    Cluster settings never change a result. Connecting is a progress phase of its own."""
    if client is not None:
        yield cluster.Session(client)
        return
    settings = cluster.resolve_settings(cluster_flags, spec.cluster, spec_path=spec.source)
    emit(PhaseStarted("connect", _connect_phase(settings)))
    t0 = time.perf_counter()
    with cluster.connect(settings, store_dir, name=spec.name, emit=emit) as session:
        emit(PhaseFinished("connect", time.perf_counter() - t0))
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
    allow_mixed_versions: bool = False,
    reuse_cube: bool = True,
) -> RunReport:
    """Run or resume ``spec``; return what was done. Cluster settings never change a result.

    With ``reuse_cube`` (default) the exact cube regions another run in the catalog has
    completed with the same cube identity are copied, checked, instead of solved
    (:mod:`pipeline.sweep.reuse`); the results are the same either way.

    ``cluster_flags`` are the CLI's settings named as in ``pipeline.sweep.cluster.SETTINGS``
    (``backend``, ``jobs``, ``queue``, ``tls_ca_file``, ...); ``None`` values are not given.

    Order (nothing is created or repointed before success is possible): the read-only checks
    (the store and the catalog entry belong to this spec); the cluster is reached (an
    unreachable scheduler fails after ``connect_timeout``) and every worker is shown to see the
    store's directory
    before anything of the run is written; then the store's lock is taken and held for the
    rest of the call: a second run on the same store raises
    :class:`~pipeline.store.lock.StoreLockedError` before touching anything. Resuming a store
    written by another code version raises ``RunStoreError`` unless ``allow_mixed_versions``.
    """
    t_start = time.perf_counter()
    plan = make_plan(spec)
    store, work_dir = store_paths(spec, store_dir)
    store = store.resolve()
    work_dir = work_dir.resolve()
    emit = progress or _ignore
    if imf_swap.state(store) is not None:  # a re-evaluation killed: finish or roll it back
        with store_lock.acquire(store):
            imf_swap.recover(store)
    check_store(plan, store, catalog_dir)
    # a catalog that cannot be written refuses the run before the lock file (or the store's
    # directory) is created, not after
    catalog.check_writable(catalog_dir)
    if _looks_complete(plan, store, work_dir):
        # Nothing to compute unless the check finds damage: no cluster is started for it.
        with store_lock.acquire(store):
            finished = _resume_complete(
                plan, store, work_dir, catalog_dir, emit, allow_mixed_versions
            )
        if finished is not None:
            finished.wall_s = time.perf_counter() - t_start
            return finished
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
        store_lock.acquire(store) as held,
    ):
        session_emit = session.annotate(emit)
        # the workers compile while the client writes the template and plans (warmup.py)
        warmup = KernelWarmup.start(session.client, plan, session_emit)
        try:
            report = _run_locked(
                plan,
                store,
                work_dir,
                catalog_dir,
                session.client,
                session_emit,
                allow_mixed_versions,
                reuse_cube,
                warmup,
                lease_token=getattr(held, "token", ""),
            )
        finally:
            warmup.cancel()  # (a no-op once it has been waited for)
    report.wall_s = time.perf_counter() - t_start
    return report


def _run_locked(
    plan: Plan,
    store: Path,
    work_dir: Path,
    catalog_dir: str | Path | None,
    client: Client,
    emit: Progress,
    allow_mixed_versions: bool,
    reuse_cube: bool,
    warmup: KernelWarmup,
    lease_token: str = "",
) -> RunReport:
    """The run, once the store's lock is held (the only code that writes status);
    ``lease_token``: the token of the lease that lock is on object storage."""
    spec = plan.spec
    resuming = store.exists()
    previous = ""
    if resuming:
        previous = str(run_store.check_same_spec(store, spec.spec_hash).get("status", ""))
    catalog.check_writable(catalog_dir)  # fail before creating anything, not after
    if not resuming:
        emit(PhaseStarted("template", f"writing the store template {store}"))
    t_template = time.perf_counter()
    created = prepare_store(plan, store, catalog_dir)
    if not resuming:
        emit(PhaseFinished("template", time.perf_counter() - t_template))
    versions = run_store.check_code_version(
        store, run_store.read_attrs(store), allow_mixed_versions
    )
    engines = tuple(sorted({run_store.engine_version_of(v) for v in versions}))
    report = RunReport(spec.name, store, spec.spec_hash)
    if resume_decision.previous_run_gone(previous):  # we hold the lock: its writer is gone
        emit(PreviousRunGone("interrupted (process gone)"))
    if resuming:
        # the records first (provenance, metadata, coordinates...): the region checks read them
        records = integrity.verify_records(store)
        if records.damage:
            emit(DamageFound(tuple(d.describe() for d in records.damage)))
            repair_records(plan, store, records)
        damage = _check_resumed(store)
        if damage:
            emit(DamageFound(tuple(d.describe() for d in damage)))
            _reopen_damaged(store, damage)

    def register(status: str, finished: str = "") -> None:
        catalog.register_run(
            spec.name,
            spec.spec_hash,
            plan.method,
            catalog.CatalogRun(
                store=str(store),
                status=status,
                created=created,
                finished=finished,
                package_version=provenance.package_version(),
            ),
            catalog_dir,
        )

    if reuse_cube:
        plan = _reuse_cube(plan, store, catalog_dir, emit)
        report.cubes_copied = sum(isinstance(t, CopyCubeTask) for t in plan.tasks)
    try:
        register("running")
    except catalog.CatalogError:
        # another run of this name but another spec registered first (into another store):
        # the template this run has just created is nobody's, so it goes
        if not resuming:
            location.remove_tree(store, ignore_errors=True)
        raise
    run_store.set_status(store, "running")
    ws = Workspace(str(store), str(work_dir), spec.spec_hash, engines, lease_token)
    try:
        _execute(client, plan, ws, report, emit, engines, warmup)
        if spec.nebula.radial is not None:
            report.radial = _evaluate_radial(plan, store, client, emit)
    except BaseException:
        if not _lease_lost(ws):  # (a run whose lease was taken over writes nothing more)
            _mark_interrupted(store, register)
        raise
    fence(ws)
    run_store.set_status(store, "complete", finished=True)  # (consolidates the metadata)
    finished = str(run_store.read_attrs(store)["finished"])
    register("complete", finished)
    if work_dir.exists():
        # Every shard is summed into the cube and recorded: the files are now redundant.
        location.remove_tree(work_dir)
    return report


def _evaluate_radial(plan: Plan, store: Path, client: Client, emit: Progress) -> dict[str, Any]:
    """The ``radial`` group of a radial sweep, once every cube is complete: evaluation only
    (:mod:`pipeline.sweep.radial`), one task per distance."""
    from pipeline.sweep import radial

    rule = plan.spec.nebula.radial
    assert rule is not None
    emit(PhaseStarted("radial", f"evaluating {len(rule.a_au)} distance(s) into {store}"))
    t0 = time.perf_counter()
    summary = radial.evaluate_store(store, plan.spec, client)
    emit(PhaseFinished("radial", time.perf_counter() - t0))
    return summary


def _looks_complete(plan: Plan, store: Path, work_dir: Path) -> bool:
    """Whether ``store`` records every region of ``plan`` complete and the run finished (read
    only, before the lock: :func:`_resume_complete` looks again holding it); the rule is
    :func:`pipeline.sweep.resume_decision.looks_complete`."""
    if not (store / "zarr.json").exists() or work_dir.exists():
        return False
    try:
        record = resume_decision.StoreRecord(
            exists=True,
            status=run_store.read_attrs(store).get("status"),
            complete={
                g: frozenset(zarr_io.completed(store, g)) for g in (cube.GROUP, results.GROUP)
            },
            work_dir_exists=False,
        )
    except Exception as err:  # anything unusual: the full path decides, and reports it
        log.info("%s: not resuming as complete: %s", store, err)
        return False
    return resume_decision.looks_complete(plan.St_L, record)


def _check_resumed(store: Path) -> list[integrity.Damage]:
    """The check of every resume (docs/integrity-checks.md): a cascade region whose files have
    the stored-bytes fingerprints recorded when they were written is trusted without decoding;
    every other region (and every ``imf`` region) is decoded and checked, and the fingerprints
    of those found intact are recorded, so the next resume reads bytes only."""
    check = integrity.verify_run(store, quick=True)
    log.info(
        "%s: checked %d cascade region(s) by their stored bytes, %d by decoding, in %.1fs",
        store,
        len(check.by_fingerprint),
        len(check.decoded),
        check.seconds,
    )
    integrity.record_checked_regions(store, check)
    return check.damage


def _resume_complete(
    plan: Plan,
    store: Path,
    work_dir: Path,
    catalog_dir: str | Path | None,
    emit: Progress,
    allow_mixed_versions: bool,
) -> RunReport | None:
    """Re-run of a complete run, holding the store's lock: the resume check and nothing else
    (the status, its timestamps and the data stay as they are; the catalog entry is written
    only when it does not already record this store complete). None when the run is not
    complete after all, or the check found damage: then the full path repairs it."""
    spec = plan.spec
    if not _looks_complete(plan, store, work_dir):
        return None
    attrs = run_store.check_same_spec(store, spec.spec_hash)
    run_store.check_code_version(store, attrs, allow_mixed_versions)
    regions = len(plan.St_L)
    emit(PhaseStarted("check", f"checking the {regions} complete region(s) of {store}"))
    t0 = time.perf_counter()
    # the records (a few ms: the same check `cascade verify` makes), then the regions; any
    # damage: the full path repairs it
    records_damaged = bool(integrity.verify_records(store).damage)
    region_damage = [] if records_damaged else _check_resumed(store)
    if not resume_decision.complete_run_is_intact(records_damaged, region_damage):
        return None  # (the full path checks again, reports the damage and repairs it)
    emit(PhaseFinished("check", time.perf_counter() - t0))
    run = catalog.CatalogRun(
        store=str(store),
        status="complete",
        created=str(attrs.get("created", "")),
        finished=str(attrs.get("finished", "")),
        package_version=provenance.package_version(),
    )
    if not _catalog_records(spec, run, catalog_dir):
        catalog.register_run(spec.name, spec.spec_hash, plan.method, run, catalog_dir)
    emit(RunStarted(str(store), None))
    emit(TasksSubmitted(plan.method, StageCounts(), 0))
    emit(RunFinished(0.0))
    return RunReport(spec.name, store, spec.spec_hash)


def _catalog_records(
    spec: SweepSpec, run: catalog.CatalogRun, catalog_dir: str | Path | None
) -> bool:
    """Whether the catalog entry of ``spec`` already lists ``run`` as it is."""
    try:
        entry = catalog.read_entry(spec.name, catalog_dir)
    except Exception:  # no entry, or one register_run reports
        return False
    return entry.spec_hash == spec.spec_hash and run in entry.runs


def _reuse_cube(plan: Plan, store: Path, catalog_dir: str | Path | None, emit: Progress) -> Plan:
    """``plan`` with the exact regions still to solve copied from a run with the same cube,
    where the catalog has one; the source is recorded in the store's provenance."""
    needed = set(plan.St_L) - set(zarr_io.completed(store, cube.GROUP))
    source = reuse.find_cube_source(plan.spec, needed, store, catalog_dir)
    if source is None:
        return plan
    run_store.record_cube_source(store, str(source.store), source.spec_hash, source.St_L)
    emit(CubeReused(str(source.store), source.name, source.St_L))
    return reuse_cube_regions(plan, str(source.store), source.St_L)


def _mark_interrupted(store: Path, register: Callable[[str], None]) -> None:
    """Record ``interrupted`` where it can be written. On a full or read-only disk it may not
    be: the status then says ``running``, and the released lock tells the truth (lock.py)."""
    for write in (
        lambda: run_store.set_status(store, "interrupted"),
        lambda: register("interrupted"),
    ):
        try:
            write()
        except Exception as err:  # never hide the error that interrupted the run
            # INFO, not WARNING: the failure itself is the one line the user needs; the lock
            # makes `catalog list` say "interrupted (process gone)" anyway
            log.info("could not record status 'interrupted': %s", err)


def _lease_lost(ws: Workspace) -> bool:
    """Whether the run's lease (object storage) was taken over by another run."""
    try:
        fence(ws)
    except lease.LeaseLostError:
        return True
    except Exception:  # (the server unreachable, say: the status write reports it)
        return False
    return False


def _reopen_damaged(store: Path, damage: list[integrity.Damage]) -> None:
    """Clear the completion of damaged regions so that this run recomputes exactly those
    (:func:`pipeline.sweep.resume_decision.regions_to_reopen`: a damaged cascade region also
    reopens its imf region, which is computed from it)."""
    for d in damage:
        log.info("damaged: %s; recomputing it", d.describe())  # the CLI prints DamageFound
    reopen = resume_decision.regions_to_reopen(damage)
    for St_L in sorted(reopen.imf):
        zarr_io.mark_incomplete(store, results.GROUP, St_L)
    for St_L in sorted(reopen.cascade):
        zarr_io.mark_incomplete(store, cube.GROUP, St_L)


def _finished_work(
    plan: Plan, ws: Workspace, engine_versions: tuple[str, ...]
) -> tuple[set[StoreRegion], set[str]]:
    """Regions recorded complete in the store, and intact shard files of unfinished cubes."""
    regions = {t.region for t in plan.tasks if t.region is not None}
    flags = {g: zarr_io.completed(as_path(ws.store), g) for g in {r.group for r in regions}}
    complete = {r for r in regions if r.St_L in flags[r.group]}
    open_shards = [
        (t.key.name, t.key.st_index, t.key.shard_index)
        for t in plan.pending(complete, ())
        if isinstance(t, ShardTask)
    ]
    try:
        on_disk = shards.finished_shards(
            as_path(ws.work_dir), open_shards, ws.spec_hash, engine_versions
        )
    except ValueError as err:
        raise run_store.RunStoreError(str(err)) from None
    return complete, on_disk


def _execute(
    client: Client,
    plan: Plan,
    ws: Workspace,
    report: RunReport,
    emit: Progress,
    engine_versions: tuple[str, ...],
    warmup: KernelWarmup,
) -> None:
    from distributed import as_completed

    report.dashboard = getattr(client, "dashboard_link", None)
    emit(RunStarted(ws.store, report.dashboard))
    complete, on_disk = _finished_work(plan, ws, engine_versions)
    todo = plan.pending(complete, on_disk)
    report.shards_found_on_disk = len(on_disk)
    report.shards_total = len(on_disk) + sum(isinstance(t, ShardTask) for t in todo)
    if todo:
        warmup.wait()
    else:
        warmup.cancel()
    totals = StageCounts()
    futures: dict[str, Future[Any]] = {}
    tasks_by_key: dict[str, Task] = {}
    t0 = time.perf_counter()
    for task in todo:
        deps = [futures[d] for d in task.deps if d in futures]
        key = plan.dask_key(task)
        futures[task.name] = client.submit(execute, task, ws, *deps, key=key, retries=2)
        tasks_by_key[key] = task
        totals = totals.plus_one(task.stage)
    report.cascade_tasks, report.evaluate_tasks = totals.cascade, totals.evaluate
    emit(TasksSubmitted(plan.method, totals, report.shards_found_on_disk))
    done = StageCounts()
    samples = 0
    first_done: dict[str, float] = {}
    for fut in as_completed(list(futures.values())):
        task = tasks_by_key[fut.key]
        try:
            outcome: TaskOutcome = fut.result()
        except Exception as err:
            # Dask re-raises the worker's error without saying which task raised it
            raise TaskFailedError(task_label(task), str(fut.key), err) from err
        now = time.perf_counter() - t0
        first_done.setdefault(task.stage, now)
        done = done.plus_one(task.stage)
        if isinstance(task, ShardTask):
            report.shards_executed += int(outcome.ran)
            samples += outcome.samples
        elif task.region is not None:
            fence(ws)  # (on object storage: still this run's store)
            zarr_io.mark_complete(as_path(ws.store), task.region.group, task.region.St_L)
        stage = current_stage(done, totals)
        eta = stage_eta(first_done.get(stage), now, getattr(done, stage), getattr(totals, stage))
        emit(TaskFinished(task.stage, task.St_L, done, totals, now, samples, stage, eta))
        fut.release()
    emit(RunFinished(time.perf_counter() - t0))


def _ignore(event: ProgressEvent) -> None:
    return None
