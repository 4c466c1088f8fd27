"""``cascade run SPEC``: run (or resume) a sweep, with progress on stderr and a summary of the
results on stdout."""

from __future__ import annotations

import argparse
import logging
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from pipeline.cli.catalog_option import add_catalog_option
from pipeline.cli.cluster_options import (
    _add_cluster_flags,
    _check_resources,
    _cluster_flags,
)
from pipeline.cli.errors import EXIT_ENVIRONMENT, describe_os_error, fail
from pipeline.cli.progress import HEARTBEAT_S, Heartbeat, ProgressPrinter
from pipeline.cli.sigterm import SigtermGuard, Terminated
from pipeline.cli.summaries import error_bar_line, forming_summary_lines
from pipeline.store.location import (
    StoreLocationError,
    as_path,
    is_remote,
    object_store_problem,
)
from pipeline.sweep.cluster_settings import FLAG_ORDER, LOCAL_FLAG_SETTINGS

#: The variable that names the default ``--store`` (a directory or an s3:// prefix).
STORE_ENV_VAR = "CASCADE_STORE"

if TYPE_CHECKING:
    from pipeline.cli.subcommands import Subcommands
    from pipeline.sweep.spec import SweepSpec


def add_parser(sub: Subcommands) -> None:
    """Register ``run``."""
    r = sub.add_parser(
        "run",
        help="run (or resume) a sweep",
        description="Run a sweep, or resume it where it stopped; progress on stderr. The store "
        "is DIR/<name>.zarr (variables: docs/variables.md). Cluster options never change a "
        "result.",
    )
    r.add_argument("spec", help="sweep spec, a TOML file (docs/spec.md)")
    r.add_argument(
        "--store",
        default=None,
        metavar="DIR",
        help="directory of run stores, or an S3 prefix s3://BUCKET/PREFIX (credentials from "
        "the AWS variables or files, docs/user-guide.md#object-storage); the run goes to "
        f"DIR/<name>.zarr (default: ${STORE_ENV_VAR}, else results)",
    )
    r.add_argument(
        "--endpoint-url",
        default=None,
        metavar="URL",
        help="the S3 endpoint of an S3-compatible server for an s3:// store (default: "
        "$AWS_ENDPOINT_URL, else AWS's own); the embedded cluster's workers are given it too",
    )
    # the embedded cluster's and a running scheduler's flags, --catalog, then the backend's: the
    # order --help has always listed them in
    _add_cluster_flags(r, names=LOCAL_FLAG_SETTINGS)
    add_catalog_option(r, "catalog directory to register the run in")
    _add_cluster_flags(r, names=[n for n in FLAG_ORDER if n not in LOCAL_FLAG_SETTINGS])
    r.add_argument(
        "--allow-mixed-versions",
        action="store_true",
        help="resume a store written by another code version (both are recorded)",
    )
    r.add_argument(
        "--no-reuse",
        action="store_true",
        help="solve the exact cube even where another registered run has the same cube "
        "(same [cascade] and cascade model parameters); by default its regions are copied",
    )
    r.set_defaults(func=cmd_run)


def cmd_run(args: argparse.Namespace) -> int:
    """Run ``args.spec`` into ``args.store``; print the run summary."""
    from pipeline.sweep.spec import load_spec

    # the spec and the flags first: what a user can fix is one line, straight away
    spec = load_spec(args.spec)
    _check_resources(spec, args)
    store_text = args.store or os.environ.get(STORE_ENV_VAR) or "results"
    try:
        store_dir = as_path(store_text)
    except StoreLocationError as err:
        return fail(f"--store {err}")
    if args.endpoint_url:
        if not args.endpoint_url.startswith(("http://", "https://")):
            return fail(f"--endpoint-url {args.endpoint_url}: not an http:// or https:// URL")
        # the standard variable: this process's clients read it, and the embedded cluster's
        # workers (started from this process) inherit it
        os.environ["AWS_ENDPOINT_URL"] = args.endpoint_url
    if not is_remote(store_dir) and store_dir.exists() and not store_dir.is_dir():
        return fail(f"--store {store_dir}: is a file, not a directory", EXIT_ENVIRONMENT)
    # then a heartbeat while Dask and the pipeline's run modules load (seconds; 30 s were seen
    # at load 20), until the run's progress printer takes over (issue 38: no step of `make
    # demo` silent for 10 s)
    with Heartbeat(sys.stderr, HEARTBEAT_S, "loading Dask and the pipeline") as loading:
        return _run(args, spec, store_dir, loading)


def _run(args: argparse.Namespace, spec: SweepSpec, store_dir: Path, loading: Heartbeat) -> int:
    """:func:`cmd_run` once the spec is checked and the ``loading`` heartbeat runs (stopped
    when the run's own progress printer, with its heartbeat, takes over)."""
    import signal

    from pipeline.store.catalog import CatalogError
    from pipeline.store.reader import RunReader
    from pipeline.store.run_store import RunStoreError
    from pipeline.sweep.cluster import ClusterError, SchedulerUnreachableError
    from pipeline.sweep.runner import run_sweep
    from pipeline.sweep.tasks import TaskFailedError

    sigterm = SigtermGuard()
    previous = signal.signal(signal.SIGTERM, sigterm)
    loading.close()
    printer = ProgressPrinter(heartbeat_s=HEARTBEAT_S)
    try:
        report = run_sweep(
            spec,
            store_dir,
            catalog_dir=args.catalog,
            progress=sigterm.guarding(printer),
            cluster_flags=_cluster_flags(args),
            allow_mixed_versions=args.allow_mixed_versions,
            reuse_cube=not args.no_reuse,
        )
    except TaskFailedError as err:
        # a full disk or a store refused on a worker: one line naming the task, as on the
        # client; anything else is a bug, whose traceback ends in the task's name
        cause = err.error
        remote = object_store_problem(cause, store_dir / f"{spec.name}.zarr")
        if remote is not None:
            return fail(f"task {err.label}: {remote}", EXIT_ENVIRONMENT)
        if isinstance(cause, OSError):
            if not cause.filename:
                cause.filename = str(store_dir / f"{spec.name}.zarr")
            if args.verbose:
                logging.getLogger("pipeline").error("task failed", exc_info=err)
            return fail(f"task {err.label}: {describe_os_error(cause)}", EXIT_ENVIRONMENT)
        if isinstance(cause, (RunStoreError, CatalogError)):
            return fail(f"task {err.label}: {cause}")
        raise
    except SchedulerUnreachableError as err:  # the environment's failure, not the user's
        return fail(str(err), EXIT_ENVIRONMENT)
    except (RunStoreError, CatalogError, ClusterError) as err:
        return fail(str(err))
    except Terminated:
        print("cascade: terminated; run the same command again to resume", file=sys.stderr)
        return 128 + signal.SIGTERM
    except Exception as err:
        # the object store refused or could not be reached (wrong credentials, a missing
        # bucket, the server down): the environment's failure, one line
        remote = object_store_problem(err, store_dir / f"{spec.name}.zarr")
        if remote is not None:
            if args.verbose:
                logging.getLogger("pipeline").error("object storage", exc_info=err)
            return fail(remote, EXIT_ENVIRONMENT)
        if not isinstance(err, OSError):
            raise
        if not err.filename:  # zarr's writes do not always name the file: name the store
            err.filename = str(store_dir / f"{spec.name}.zarr")
        raise
    finally:
        printer.close()
        signal.signal(signal.SIGTERM, previous)
    # the run's own store, checked as it was written and left complete: its summary only
    with RunReader(report.store, verify=False) as finished:
        s = finished.summary()
    print(f"run {spec.name!r} complete in {report.wall_s:.1f}s (spec hash {spec.spec_hash[:12]})")
    if report.shards_total:
        print(
            f"  shards: {report.shards_executed} computed, {report.shards_found_on_disk} reused"
            f" from an earlier attempt, of {report.shards_total}"
        )
    for line in forming_summary_lines(s):
        print(line)
    if s["D_peak_km_min"] is not None:
        print(f"  D_peak: {s['D_peak_km_min']:.4g} .. {s['D_peak_km_max']:.4g} km")
    if "error_groups" in s:
        print(error_bar_line(s))
    if report.cubes_copied:
        print(
            f"  cube: {report.cubes_copied} St_L region(s) copied from a run with the same cube "
            f"(not solved), {report.cascade_tasks - report.cubes_copied} solved"
        )
    if report.radial is not None:
        r = report.radial
        goal = "" if r["goal_defined"] else "; no goal rule: Mdot_ratio undefined (NaN)"
        cubes = f", {r['cubes_used']} cube(s) used" if "cubes_used" in r else ""
        print(
            f"  radial: {r['distances']} distance(s) x {r['particles']}{cubes}; "
            f"{r['combinations_evaluated']} combinations evaluated, "
            f"{r['with_admissible_peak']} with an admissible peak{goal}"
        )
    print(f"  results: {report.store}")
    if is_remote(report.store):
        print(f'  open with: pipeline.open_run("{report.store}")')
    else:
        print(f'  open with: xr.open_zarr("{report.store}", group="imf")')
        if report.radial is not None:
            print(f'  radial results: xr.open_zarr("{report.store}", group="radial")')
    return 0
