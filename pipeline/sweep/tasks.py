"""What each task of a plan does on a worker (docs/README.md#data-flow).

Every task is idempotent: a shard whose file exists is not recomputed, and a region is always
written whole, so a lost worker's task can simply run again. Tasks never record completion; the
runner's client does, after the task has returned.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

import pipeline.provenance as provenance
from pipeline.model.combinations import CombinationGrid
from pipeline.model.evaluation import StokesEvaluation, evaluate_stokes
from pipeline.model.grid import BinGrid
from pipeline.model.montecarlo.results import ShardResult, sum_shards
from pipeline.store import cube, cube_copy, integrity, lease, results, shards
from pipeline.store import lock as store_lock
from pipeline.store.location import S3Path, as_path
from pipeline.sweep import worker_memory
from pipeline.sweep.plan import (
    CopyCubeTask,
    EvaluateTask,
    ExactTask,
    ReduceTask,
    ShardKey,
    ShardTask,
    Task,
)
from pipeline.sweep.workspace import Workspace

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TaskOutcome:
    """What a finished task reports: whether it computed anything and how many samples."""

    name: str
    ran: bool = True
    samples: int = 0
    seconds: float = 0.0
    # an exact task's evaluation of the planes it stored, for its St_L's evaluate task
    evaluation: StokesEvaluation | None = None


class TaskFailedError(RuntimeError):
    """A task of a run failed on a worker (after Dask's retries).

    The message names the task (:func:`pipeline.sweep.plan.task_label`) and its Dask key, then
    the task's own error; ``error`` (also ``__cause__``) is that error, so a caller can tell a
    full disk (``OSError``) from a damaged store or a bug.
    """

    def __init__(self, label: str, key: str, error: BaseException) -> None:
        super().__init__(f"task {label} [{key}] failed: {type(error).__name__}: {error}")
        self.label = label
        self.key = key
        self.error = error


class OrphanedTaskError(RuntimeError):
    """The run this task belongs to is gone (its client no longer holds the store's lock)."""


def _stop_if_orphaned(ws: Workspace) -> None:
    """Refuse to write for a run whose client is gone: ``cascade run`` holds the store's lock
    for as long as it lives, and the kernel drops it when the client dies (SIGKILL included),
    while its workers may go on running queued tasks until they notice the lost scheduler.
    Only a provably dead client counts (:func:`pipeline.store.lock.holder_is_gone`: on this
    host, not alive); without a lock file (tasks run by hand, e.g. in tests) nothing is
    checked."""
    store = as_path(ws.store)
    if isinstance(store, S3Path):
        fence(ws)
        return
    if store_lock.holder_is_gone(store):
        raise OrphanedTaskError(
            f"{store}: no `cascade run` holds this store's lock any more; not writing for it"
        )


def fence(ws: Workspace) -> None:
    """On object storage, before every write: the run's lease must still carry the token it
    was started with (:func:`pipeline.store.lease.check_token`), else
    :class:`~pipeline.store.lease.LeaseLostError` and nothing is written. A worker of a client
    killed on another host stops writing once another run has taken the lease over. A local
    store has its lock checked once per task (:func:`_stop_if_orphaned`)."""
    store = as_path(ws.store)
    if isinstance(store, S3Path) and ws.lease_token:
        lease.check_token(store, ws.lease_token)


def execute(task: Task, ws: Workspace, *done: TaskOutcome) -> TaskOutcome:
    """Run ``task`` (``done`` are its dependencies' outcomes, passed only to order it)."""
    t0 = time.perf_counter()
    _stop_if_orphaned(ws)
    worker_memory.retain_freed_memory()  # once per process: big arrays without page faults
    if isinstance(task, ShardTask):
        return _shard(task, ws, t0)
    if isinstance(task, ReduceTask):
        _reduce(task, ws)
    elif isinstance(task, ExactTask):
        ev = _exact(task, ws)
        return TaskOutcome(task.name, seconds=time.perf_counter() - t0, evaluation=ev)
    elif isinstance(task, CopyCubeTask):
        ev = _copy_cube(task, ws)
        return TaskOutcome(task.name, seconds=time.perf_counter() - t0, evaluation=ev)
    elif isinstance(task, EvaluateTask):
        handed = [o.evaluation for o in done if o.evaluation is not None]
        _evaluate(task, ws, handed[0] if handed else None)
    else:
        raise TypeError(f"not a task of a plan: {type(task).__name__}")
    return TaskOutcome(task.name, seconds=time.perf_counter() - t0)


def warm_kernels(method: str, combinations: CombinationGrid) -> float:
    """Compile (or load from numba's cache) every kernel a worker will run, on a tiny input of
    the same types; returns the seconds it took. Run once per worker before the real tasks, so
    compilation is a phase of its own instead of a silent first task. Changes no result."""
    t0 = time.perf_counter()
    grid = BinGrid(8, -2.0, 2.0)
    if method == "montecarlo":
        from pipeline.model.montecarlo import run_shard

        run_shard(0.04, 3, 1, 1, grid, np.random.SeedSequence(0))
    else:
        from pipeline.model.exact import exact_levels

        for _ in exact_levels(0.04, 2, grid):
            pass
    P = np.full((grid.bins, grid.bins), 1.0 / grid.bins**2)
    evaluate_stokes(0.04, iter([(1, P)]), grid, combinations)
    if method != "montecarlo":  # the exact task encodes its planes and evaluates them as float32
        evaluate_stokes(0.04, iter([(1, cube.stored_probability(P))]), grid, combinations)
    return time.perf_counter() - t0


def _shard(task: ShardTask, ws: Workspace, t0: float) -> TaskOutcome:
    """One Monte-Carlo shard into its file; a no-op when the file already exists."""
    from pipeline.model.montecarlo import run_shard

    path = shards.shard_path(as_path(ws.work_dir), task.key.name)
    if path.exists():  # written by an earlier attempt of this very task (retries)
        return TaskOutcome(task.name, ran=False)
    result = run_shard(
        task.St_L,
        task.levels,
        task.prune_level,
        task.cascades,
        task.grid,
        task.seed_sequence(),
        params=task.params,
    )
    key = (task.key.st_index, task.key.shard_index)
    _stop_if_orphaned(ws)  # (a shard takes a while: its client may have died meanwhile)
    fence(ws)
    shards.write_shard(path, result, ws.spec_hash, key, provenance.engine_version())
    samples = int(np.sum(result.n_samples))
    return TaskOutcome(task.name, samples=samples, seconds=time.perf_counter() - t0)


def _engine_versions(ws: Workspace) -> tuple[str, ...]:
    """Engines whose shard files this task may use: those the store records, and its own."""
    return (*ws.engine_versions, provenance.engine_version())


def _checked_shard(key: ShardKey, ws: Workspace, recipes: dict[ShardKey, ShardTask]) -> ShardResult:
    """Shard ``key`` read from its file after every check, or recomputed from its recipe when
    the file is damaged, swapped or missing (:func:`pipeline.store.shards.read_or_recompute`)."""
    from pipeline.model.montecarlo import run_shard

    recipe = recipes.get(key)

    def recompute() -> ShardResult:
        if recipe is None:  # a task built without recipes (never by make_plan)
            raise integrity.ShardFileError(
                shards.shard_path(as_path(ws.work_dir), key.name),
                "damaged and no recipe to recompute it",
            )
        _stop_if_orphaned(ws)
        return run_shard(
            recipe.St_L,
            recipe.levels,
            recipe.prune_level,
            recipe.cascades,
            recipe.grid,
            recipe.seed_sequence(),
            params=recipe.params,
        )

    return shards.read_or_recompute(
        shards.shard_path(as_path(ws.work_dir), key.name),
        (key.st_index, key.shard_index),
        ws.spec_hash,
        _engine_versions(ws),
        recompute,
        provenance.engine_version(),
    )


def _reduce(task: ReduceTask, ws: Workspace) -> None:
    """Sum one ``St_L``'s shards and write its cube region (counts, n_samples, flows); the
    writer checks each plane's mass identity and records its checksum. Every shard file is
    checked as it is read; a damaged one is recomputed, never summed."""
    recipes = {t.key: t for t in task.recipes}
    total = sum_shards(_checked_shard(k, ws, recipes) for k in task.shards)
    fence(ws)
    cube.write_counts(
        as_path(ws.store),
        task.St_L,
        ((N - 1, total.dense(N)) for N in range(1, total.levels + 1)),
        total.n_samples,
        total.underflow,
        total.overflow,
        total.off_grid,
    )


def _exact(task: ExactTask, ws: Workspace) -> StokesEvaluation | None:
    """Stream the exact solver's levels of one ``St_L`` into its cube region (each level's mass
    checked and its checksum recorded by the writer); with ``task.combinations``, evaluate the
    stored planes on the way and return the evaluation."""
    from pipeline.model.exact import exact_levels

    stream = (
        (lev.N - 1, lev.probability, lev.off_grid)
        for lev in exact_levels(task.St_L, task.levels, task.grid, params=task.params)
    )
    fence(ws)
    written = cube.write_exact_levels(as_path(ws.store), task.St_L, stream, task.levels)
    if task.combinations is None:
        for _ in written:
            pass
        return None
    # level N is stored at index N - 1; the stored float32 plane holds exactly the values
    # cube.level_probabilities gives an evaluate task reading the cube (there widened to
    # float64, here by the integrator: the same numbers)
    ev = evaluate_stokes(
        task.St_L,
        ((k + 1, stored) for k, stored in written),
        task.grid,
        task.combinations,
        params=task.params,
    )
    for _ in written:  # (evaluate_stokes reads every level; the region is recorded at the end)
        pass
    return ev


def _copy_cube(task: CopyCubeTask, ws: Workspace) -> StokesEvaluation | None:
    """Copy one ``St_L``'s cube region from the run with the same cube; solve it instead if
    the source cannot be read or fails a check (it is never trusted blindly, never changed).

    Each plane is decoded once, to check it, and evaluated on the way as a solve's planes are
    (:func:`_exact`), so this ``St_L``'s evaluate task need not read the cube back: the
    evaluation of the copied planes is returned (None without ``combinations``).
    """
    fallback = task.fallback
    try:
        fence(ws)
        copied = cube_copy.copy_exact_levels(as_path(task.source), as_path(ws.store), task.St_L)
        if fallback.combinations is None:
            for _ in copied:
                pass
            return None
        ev = evaluate_stokes(
            task.St_L,
            ((k + 1, plane) for k, plane in copied),
            fallback.grid,
            fallback.combinations,
            params=fallback.params,
        )
        for _ in copied:  # (the region is recorded when the copy is exhausted)
            pass
        return ev
    except (OSError, ValueError, KeyError, integrity.IntegrityError) as err:
        log.warning(
            "St_L = %g: cannot reuse the cube of %s (%s); solving it instead",
            task.St_L,
            task.source,
            err,
        )
        return _exact(fallback, ws)


def _evaluate(task: EvaluateTask, ws: Workspace, handed: StokesEvaluation | None) -> None:
    """Evaluate every combination of one ``St_L`` from the cube and write its ``imf`` region.

    ``handed`` is the evaluation the exact task that has just written this region made of the
    planes it stored (the same numbers, without reading the cube back); without it (a resumed
    or repaired run, a copied cube, Monte-Carlo) the cube is read. With ``task.error_groups``
    the groups' shard files, still in the work directory, give the Monte-Carlo standard errors,
    one group in memory at a time (docs/model.md#monte-carlo).
    """
    store = as_path(ws.store)
    if handed is not None and not task.error_groups:
        fence(ws)
        results.write_evaluation(store, task.St_L, handed, task.combinations)
        return
    probabilities = cube.level_probabilities(store, task.St_L)
    groups = None
    has_error_variables = results.has_error_variables(store)
    # (a store created before the error variables existed is evaluated without them)
    if task.error_groups and has_error_variables:
        # (the plan recomputes missing shard files before this task, Plan.pending; one
        # removed or damaged while the run was going is recomputed here from its recipe)
        recipes = {t.key: t for t in task.recipes}
        groups = shards.sample_groups(task.error_groups, lambda k: _checked_shard(k, ws, recipes))
    ev = evaluate_stokes(
        task.St_L,
        probabilities,
        task.grid,
        task.combinations,
        sample_groups=groups,
        params=task.params,
    )
    if groups is None and has_error_variables:
        # the store's template has error variables this evaluation could not estimate: they
        # are written as unknown (NaN, -1), never left at the template's zeros
        ev = results.with_unknown_errors(ev)
    fence(ws)
    results.write_evaluation(store, task.St_L, ev, task.combinations)
