"""Run (or resume) a sweep on Dask: the only module that talks to the scheduler.

Stages (DESIGN.md, data flow):

1. *cascade* — Monte-Carlo: one task per shard writes a shard file (skipped when it exists), then
   one reduce task per ``St_L`` sums its shards in integers and writes that ``St_L``'s region of
   the cube; exact: one task per ``St_L`` streams the solver's levels into the cube.
2. *evaluate* — one task per ``St_L`` evaluates every nebula combination and writes its region of
   the ``imf`` group.

Only the client records completion (``complete`` arrays, root status, catalog), after the task
that wrote a region has returned. Every task is idempotent and keyed by the spec hash, so a lost
worker's tasks are simply recomputed, and a re-run resumes from what is recorded on disk.
"""

from __future__ import annotations

import logging
import shutil
import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pipeline.model.constants import PHI_LIMIT
from pipeline.model.evaluation import CombinationGrid, evaluate_stokes
from pipeline.model.grid import BinGrid
from pipeline.model.imf import goal_production_rate
from pipeline.store import catalog, cube, results, run_store, shards, zarr_io
from pipeline.sweep.plan import Plan, ShardTask, combination_grid, make_plan
from pipeline.sweep.spec import SweepSpec

if TYPE_CHECKING:
    from distributed import Client

log = logging.getLogger(__name__)

Progress = Callable[[dict], None]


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


# ---------------------------------------------------------------- tasks (run on workers)


def shard_task(
    task: ShardTask, levels: int, prune_level: int, grid: BinGrid, work_dir: str, spec_hash: str
) -> dict:
    """Run one Monte-Carlo shard and write its file; a no-op when the file already exists."""
    from pipeline.model.montecarlo import run_shard

    path = shards.shard_path(Path(work_dir), task.key.name)
    if path.exists():
        return {"key": task.key.name, "ran": False}
    t0 = time.perf_counter()
    result = run_shard(task.St_L, levels, prune_level, task.cascades, grid, task.seed_sequence())
    shards.write_shard(path, result, spec_hash)
    return {
        "key": task.key.name,
        "ran": True,
        "samples": int(np.sum(result.n_samples)),
        "seconds": time.perf_counter() - t0,
    }


def reduce_task(
    store: str,
    work_dir: str,
    st_index: int,
    key_names: list[str],
    spec_hash: str,
    *shard_done: dict,
) -> int:
    """Sum one ``St_L``'s shard files and write its cube region (counts, n_samples, flows)."""
    paths = [shards.shard_path(Path(work_dir), k) for k in key_names]
    grid, _levels, boxes, n_samples, underflow, overflow = shards.sum_shards(paths, spec_hash)

    def dense_levels():
        for k, (r0, c0, acc) in enumerate(boxes):
            dense = np.zeros((grid.bins, grid.bins), dtype=np.uint64)
            nr, nc = acc.shape
            dense[r0 : r0 + nr, c0 : c0 + nc] = acc
            yield k, dense

    cube.write_counts(Path(store), st_index, dense_levels(), n_samples, underflow, overflow)
    return st_index


def exact_task(store: str, st_index: int, St_L: float, levels: int, grid: BinGrid) -> int:
    """Stream the exact solver's levels of one ``St_L`` into its cube region."""
    from pipeline.model.exact import exact_levels

    off_grid = np.zeros(levels, dtype=np.float64)
    for lev in exact_levels(St_L, levels, grid):
        cube.write_probability_level(Path(store), st_index, lev.N - 1, lev.probability)
        off_grid[lev.N - 1] = lev.off_grid
    cube.write_off_grid(Path(store), st_index, off_grid)
    return st_index


def evaluate_task(
    store: str,
    st_index: int,
    St_L: float,
    grid: BinGrid,
    combos: CombinationGrid,
    *cascade_done: int,
    error_groups: list[list[str]] | None = None,
    work_dir: str | None = None,
    spec_hash: str = "",
) -> dict:
    """Evaluate every combination of one ``St_L`` from the cube and write its ``imf`` region.

    With ``error_groups`` (shard key names per jackknife group) the groups' shard files, still
    in ``work_dir``, give the Monte-Carlo standard errors, one group in memory at a time.
    """
    groups = (
        shards.sample_groups(Path(work_dir or "."), error_groups, spec_hash)
        if error_groups
        else None
    )
    ev = evaluate_stokes(
        St_L, cube.level_probabilities(Path(store), st_index), grid, combos, sample_groups=groups
    )
    results.write_evaluation(Path(store), st_index, ev)
    return {
        "st_index": st_index,
        "evaluated": int(ev.in_budget.sum()),
        "forming": int(ev.forms_planetesimals.sum()),
    }


# ---------------------------------------------------------------- client side


def store_paths(spec: SweepSpec, store_dir: str | Path) -> tuple[Path, Path]:
    """``(DIR/<name>.zarr, DIR/<name>.shards)``."""
    d = Path(store_dir)
    return d / f"{spec.name}.zarr", d / f"{spec.name}.shards"


def prepare_store(plan: Plan, store: Path, catalog_dir: str | Path | None) -> str:
    """Create the store (template first) or check that it belongs to this spec.

    Returns the creation timestamp. Nothing is modified when the spec does not match.
    """
    spec = plan.spec
    entry_file = catalog.entry_path(spec.name, catalog_dir)
    if entry_file.exists():
        entry = catalog.read_entry(spec.name, catalog_dir)
        if entry.spec_hash != spec.spec_hash:
            raise run_store.RunStoreError(
                f"{entry_file}: a run named {spec.name!r} with a different spec "
                f"(hash {entry.spec_hash[:12]}, this spec {spec.spec_hash[:12]}) is registered "
                f"at {entry.store}; refusing to overwrite it. Rename the sweep (`name = ...`)"
                + (
                    "."
                    if Path(entry.store).exists()
                    else f", or remove {entry_file} (its store no longer exists)."
                )
            )
    if store.exists():
        attrs = run_store.check_same_spec(store, spec.spec_hash)
        return str(attrs.get("created", ""))
    attrs = run_store.provenance(
        spec.canonical_toml(),
        spec.spec_hash,
        spec.name,
        spec.cascade.seed if spec.cascade.method == "montecarlo" else None,
    )
    tmp = store.with_name(f".{store.name}.creating")
    if tmp.exists():
        shutil.rmtree(tmp)  # a template left by a client killed while creating it: never data
    run_store.create_root(tmp, attrs)
    cube.create_cube(tmp, plan.method, plan.St_L, plan.levels, plan.grid)
    combos = combination_grid(spec)
    results.create_results(
        tmp,
        plan.St_L,
        plan.levels,
        spec.combination_axes(),
        {
            "region": combos.region.name,
            "a_au": combos.region.a_au,
            "annulus_au": [combos.region.a1_au, combos.region.a2_au],
            "phi_limit": PHI_LIMIT,
            "Mdot_goal_g_per_s": float(goal_production_rate(combos.region.M_goal_g)),
            "drag_law": combos.drag_law,
            "rho_m_g_per_cm3": combos.rho_m,
        },
        error_groups=plan.error_groups,
    )
    zarr_io.consolidate(tmp)
    tmp.rename(store)  # the template appears whole or not at all
    return attrs["created"]


@contextmanager
def dask_client(
    scheduler: str | None, workers: int, threads_per_worker: int, memory_limit: str | None
):
    """A client on ``scheduler``, or on an embedded LocalCluster on 127.0.0.1."""
    from distributed import Client, LocalCluster

    if scheduler:
        client = Client(scheduler, timeout="30s")
        try:
            yield client
        finally:
            client.close()
        return
    kwargs = {} if memory_limit is None else {"memory_limit": memory_limit}
    # Dask's INFO chatter (nannies starting, comms closing at shutdown) is not progress: the
    # runner reports progress itself. -v on the CLI turns library logging back on.
    kwargs["silence_logs"] = logging.INFO if log.isEnabledFor(logging.INFO) else logging.ERROR
    with (
        LocalCluster(
            n_workers=workers,
            threads_per_worker=threads_per_worker,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",
            **kwargs,
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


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
) -> RunReport:
    """Run or resume ``spec``; return what was done. Cluster settings never change a result."""
    t_start = time.perf_counter()
    plan = make_plan(spec)
    store, work_dir = store_paths(spec, store_dir)
    store = store.resolve()
    work_dir = work_dir.resolve()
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
    emit = progress or (lambda event: None)
    cl = spec.cluster
    # DESIGN.md: the embedded default is a LocalCluster of 2 workers x 1 thread.
    n_workers = workers or cl.workers or 2
    n_threads = threads_per_worker or cl.threads_per_worker or 1
    sched = scheduler or cl.scheduler
    try:
        if client is not None:
            _execute(client, plan, store, work_dir, report, emit)
        else:
            with dask_client(sched, n_workers, n_threads, memory_limit or cl.memory_limit) as c:
                _execute(c, plan, store, work_dir, report, emit)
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
    report.wall_s = time.perf_counter() - t_start
    return report


def _execute(
    client: Client,
    plan: Plan,
    store: Path,
    work_dir: Path,
    report: RunReport,
    emit: Progress,
) -> None:
    from distributed import as_completed

    spec = plan.spec
    report.dashboard = getattr(client, "dashboard_link", None)
    emit({"event": "start", "dashboard": report.dashboard, "store": str(store)})
    cascade_done = zarr_io.completed(store, cube.GROUP)
    imf_done = zarr_io.completed(store, results.GROUP)
    combos = combination_grid(spec)
    grid = plan.grid
    c = spec.cascade
    futures = []
    kinds = {}
    cascade_futures = {}
    shard_total = 0
    t0 = time.perf_counter()
    for i, st in enumerate(plan.St_L):
        if cascade_done[i]:
            continue
        if plan.method == "montecarlo":
            tasks = plan.shards_of(i)
            names = [t.key.name for t in tasks]
            try:
                on_disk = shards.finished_shards(work_dir, names, spec.spec_hash)
            except ValueError as err:
                raise run_store.RunStoreError(str(err)) from None
            report.shards_total += len(tasks)
            report.shards_found_on_disk += len(on_disk)
            deps = []
            for t in tasks:
                if t.key.name in on_disk:
                    continue
                f = client.submit(
                    shard_task,
                    t,
                    c.levels,
                    c.prune_level,
                    grid,
                    str(work_dir),
                    spec.spec_hash,
                    key=plan.dask_key("shard", t.key.name),
                    retries=2,
                )
                deps.append(f)
                kinds[f.key] = ("shard", i)
                futures.append(f)
                shard_total += 1
            red = client.submit(
                reduce_task,
                str(store),
                str(work_dir),
                i,
                names,
                spec.spec_hash,
                *deps,
                key=plan.dask_key("reduce", i),
                retries=2,
            )
        else:
            red = client.submit(
                exact_task,
                str(store),
                i,
                st,
                c.levels,
                grid,
                key=plan.dask_key("exact", i),
                retries=2,
            )
        kinds[red.key] = ("cascade", i)
        futures.append(red)
        cascade_futures[i] = red
        report.cascade_tasks += 1
    with_errors = bool(plan.error_groups) and results.has_error_variables(store)
    for i, st in enumerate(plan.St_L):
        if imf_done[i]:
            continue
        deps = [cascade_futures[i]] if i in cascade_futures else []
        groups = None
        if with_errors:
            groups = [[t.key.name for t in grp] for grp in plan.error_groups_of(i)]
            if cascade_done[i]:
                _check_error_shards(work_dir, groups, spec.spec_hash, plan.St_L[i])
        ev = client.submit(
            evaluate_task,
            str(store),
            i,
            st,
            grid,
            combos,
            *deps,
            error_groups=groups,
            work_dir=str(work_dir),
            spec_hash=spec.spec_hash,
            key=plan.dask_key("evaluate", i),
            retries=2,
        )
        kinds[ev.key] = ("evaluate", i)
        futures.append(ev)
        report.evaluate_tasks += 1
    emit(
        {
            "event": "submitted",
            "shards": shard_total,
            "cascade": report.cascade_tasks,
            "evaluate": report.evaluate_tasks,
            "shards_on_disk": report.shards_found_on_disk,
        }
    )
    done = {"shard": 0, "cascade": 0, "evaluate": 0}
    samples = 0
    for fut in as_completed(futures):
        kind, i = kinds[fut.key]
        value = fut.result()  # re-raises a task's error here, with its traceback
        done[kind] += 1
        if kind == "shard":
            report.shards_executed += int(value["ran"])
            samples += int(value.get("samples", 0))
        elif kind == "cascade":
            zarr_io.mark_complete(store, cube.GROUP, i)
        else:
            zarr_io.mark_complete(store, results.GROUP, i)
        elapsed = time.perf_counter() - t0
        emit(
            {
                "event": "progress",
                "kind": kind,
                "St_L": plan.St_L[i],
                "done": dict(done),
                "totals": {
                    "shard": shard_total,
                    "cascade": report.cascade_tasks,
                    "evaluate": report.evaluate_tasks,
                },
                "elapsed_s": elapsed,
                "samples": samples,
            }
        )
        fut.release()
    emit({"event": "finished", "elapsed_s": time.perf_counter() - t0})


def _check_error_shards(
    work_dir: Path, groups: list[list[str]], spec_hash: str, St_L: float
) -> None:
    """The error estimate of a finished cube needs its shard files: refuse early if any is gone."""
    names = [k for grp in groups for k in grp]
    try:
        on_disk = shards.finished_shards(work_dir, names, spec_hash)
    except ValueError as err:
        raise run_store.RunStoreError(str(err)) from None
    missing = [k for k in names if k not in on_disk]
    if missing:
        raise run_store.RunStoreError(
            f"{work_dir}: shard files {', '.join(missing[:3])}{' ...' if len(missing) > 3 else ''}"
            f" of St_L = {St_L:g} are gone, but its error estimate (cascade.error_groups) "
            "needs them; remove the store to recompute the run"
        )


def summarize(store: Path) -> dict:
    """A short summary of a finished run's results (read from the store)."""
    import xarray as xr

    ds = xr.open_zarr(str(store), group=results.GROUP, chunks=None)
    in_budget = np.asarray(ds["in_budget"].values, dtype=bool)
    forms = np.asarray(ds["forms_planetesimals"].values, dtype=bool)
    d = np.asarray(ds["D_peak_km"].values)[forms]
    out = {
        "combinations_evaluated": int(in_budget.sum()),
        "combinations_total": int(in_budget.size),
        "forming_planetesimals": int(forms.sum()),
        "D_peak_km_min": float(np.nanmin(d)) if d.size else None,
        "D_peak_km_max": float(np.nanmax(d)) if d.size else None,
    }
    if "D_peak_km_stderr" in ds:
        out.update(_error_summary(ds, forms))
    return out


def _error_summary(ds, forms: np.ndarray) -> dict:  # type: ignore[no-untyped-def]
    """Relative standard errors of D_peak and Mdot_ratio over the forming combinations."""

    def relative(name: str) -> np.ndarray:
        value = np.asarray(ds[name].values, dtype=np.float64)[forms]
        se = np.asarray(ds[f"{name}_stderr"].values, dtype=np.float64)[forms]
        with np.errstate(divide="ignore", invalid="ignore"):
            return se / np.abs(value)

    def quantiles(x: np.ndarray) -> dict:
        finite = x[np.isfinite(x)]
        if not finite.size:
            return {"median": None, "p90": None}
        return {"median": float(np.median(finite)), "p90": float(np.quantile(finite, 0.9))}

    rel_d, rel_m = relative("D_peak_km"), relative("Mdot_ratio")
    n_region = np.asarray(ds["n_region_samples"].values)[forms]
    return {
        "error_groups": int(ds["D_peak_km_stderr"].attrs.get("error_groups", 0)),
        "D_peak_rel_stderr": quantiles(rel_d),
        "Mdot_ratio_rel_stderr": quantiles(rel_m),
        "peaks_without_stderr": int((~np.isfinite(rel_d)).sum()),
        "peaks_below_10_samples": int((n_region < 10).sum()),
    }
