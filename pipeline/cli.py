"""Command line: ``cascade validate | run | verify | sbatch | tls-certs | catalog |
concentration | plot | report | explore | compare`` (README.md#command-line).

Argument parsing and human output only; the work is done by ``pipeline.sweep`` and
``pipeline.model``. Every expected failure prints one line on stderr, without a traceback
(``-v`` adds it): exit status 2 for errors a user can fix (bad spec, bad arguments, a store of
another spec or in use by another run), 1 for the environment's (disk full, permission denied,
read-only filesystem, a scheduler that cannot be reached) and for damage found by ``verify``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import re
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, ClassVar, NoReturn, TextIO

from pipeline.sweep.events import (
    CubeReused,
    DamageFound,
    PhaseFinished,
    PhaseStarted,
    PreviousRunGone,
    RunFinished,
    RunStarted,
    TaskFinished,
    TasksSubmitted,
    WorkerJobs,
)

if TYPE_CHECKING:
    from pipeline.model.parameters import ModelParameters
    from pipeline.sweep.events import Progress, ProgressEvent

EXIT_USAGE = 2
EXIT_ENVIRONMENT = 1
SCHEDULER_SCHEMES = ("tcp", "tls")
"""URL schemes ``--scheduler`` accepts (``tls://`` for every non-local scheduler,
docs/README.md#architecture)."""
MAX_CONCENTRATION_BINS = 20000  # the spec's cascade.bins limit; the query's cost grows with it


class UsageError(Exception):
    """A user error: printed as one line, exit status 2."""


def _fail(message: str, status: int = EXIT_USAGE) -> int:
    print(f"cascade: error: {' '.join(str(message).split())}", file=sys.stderr)
    return status


def check_scheduler_address(address: str, source: str = "--scheduler") -> str:
    """``address`` if it is a ``scheme://host:port`` URL of a supported scheme (UsageError)."""
    scheme, sep, rest = address.partition("://")
    if not sep or not rest:
        raise UsageError(
            f"{source}: {address!r} is not a scheduler address; expected e.g. tcp://HOST:8786"
        )
    if scheme not in SCHEDULER_SCHEMES:
        raise UsageError(
            f"{source}: unsupported scheme {scheme + '://'!r} in {address!r}; use "
            + " or ".join(f"{s}://" for s in SCHEDULER_SCHEMES)
        )
    return address


def parse_memory_limit(text: str, source: str = "--memory-limit") -> int | None:
    """Bytes of a per-worker memory limit (``"auto"``: None, the cluster default), parsed by
    Dask's own parser so that what is accepted here is what Dask accepts."""
    from dask.utils import parse_bytes

    if text.strip().lower() == "auto":
        return None
    try:
        n = parse_bytes(text)
    except (ValueError, TypeError):
        raise UsageError(
            f"{source}: cannot read {text!r} as a memory size (e.g. 4GB, 3.5GiB, auto)"
        ) from None
    if n <= 0:
        raise UsageError(f"{source}: must be a positive size, got {text!r}")
    return int(n)


def _positive_int(option: str):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if value < 1:
            raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
        return value

    return parse


# ---------------------------------------------------------------- validate


def cmd_validate(args: argparse.Namespace) -> int:
    from pipeline.sweep.spec import load_spec

    spec = load_spec(args.spec)
    _check_resources(spec, None)
    c, n = spec.cascade, spec.nebula
    combos = n.combination_count
    print(f"{args.spec}: ok — sweep {spec.name!r}, spec hash {spec.spec_hash[:12]}")
    print(
        f"  cascade: {c.method}, {len(c.St_L)} St_L, levels 1..{c.levels}, "
        f"{c.bins}x{c.bins} bins over log10 [{c.log10_range[0]}, {c.log10_range[1]}]"
    )
    if c.method == "montecarlo":
        print(
            f"  {c.cascades} cascades per St_L in {c.shards} shards, prune level {c.prune_level},"
            f" seed {c.seed}"
        )
    print(f"  nebula: region {n.region}, {combos} combinations per St_L (before the mass budget)")
    print(f"  model: {_model_summary(spec.model)}")
    from pipeline.sweep.cost import describe, estimate_cost, fit_warnings

    cost = estimate_cost(spec)
    for line in describe(cost):
        print(line)
    for warning in fit_warnings(cost, spec, args.store):
        print(f"  warning: {warning}")
    return 0


def _model_summary(params: ModelParameters) -> str:
    """``default parameters`` or the ``[model]`` values that differ, e.g. ``We_star = 3.0``."""
    from pipeline.model.parameters import DEFAULT_PARAMETERS

    changed = params.differences(DEFAULT_PARAMETERS)
    if not changed:
        return "default parameters"
    values = ", ".join(f"{k} = {getattr(params, k)!r}" for k in changed)
    return f"{values} (others at their defaults)"


# ---------------------------------------------------------------- run


class ProgressPrinter:
    """Human progress on stderr: each phase, then stage, tasks done/total, sample rate and an
    ETA once the current stage's pace is known (throttled to one line per ``interval_s``)."""

    PHASE_DONE: ClassVar[dict[str, str]] = {
        "connect": "cluster ready",
        "template": "template written",
        "compile": "kernels ready",
        "check": "store intact, nothing to compute: checked",
    }

    def __init__(self, stream: TextIO = sys.stderr, interval_s: float = 1.0) -> None:
        self.stream = stream
        self.interval_s = interval_s
        self._last = 0.0
        self._jobs: WorkerJobs | None = None

    def __call__(self, event: ProgressEvent) -> None:
        if isinstance(event, PhaseStarted):
            self._print(f"{event.detail} ...")
        elif isinstance(event, PhaseFinished):
            self._print(
                f"{self.PHASE_DONE.get(event.phase, event.phase)} in {event.elapsed_s:.1f}s"
            )
        elif isinstance(event, RunStarted):
            if event.dashboard:
                self._print(f"dashboard: {event.dashboard}")
            self._print(f"store: {event.store}")
        elif isinstance(event, TasksSubmitted):
            t = event.totals
            if event.method == "montecarlo":
                self._print(
                    f"submitted: {t.shard} shards ({event.shards_on_disk} already on disk),"
                    f" {t.cascade} reduce and {t.evaluate} evaluate tasks"
                )
            else:
                self._print(f"submitted: {t.cascade} exact-solver and {t.evaluate} evaluate tasks")
        elif isinstance(event, TaskFinished):
            self._progress(event)
        elif isinstance(event, RunFinished):
            self._print(f"all tasks done in {event.elapsed_s:.1f}s")
        elif isinstance(event, WorkerJobs):
            self._jobs = event
            if event.waiting:
                self._print(
                    f"waiting for a worker: jobs {event.pending} pending, {event.running} running"
                )
        elif isinstance(event, PreviousRunGone):
            self._print(f"previous run: {event.status}; resuming")
        elif isinstance(event, DamageFound):
            for region in event.regions:
                self._print(f"damaged: {region}; recomputing it")
        elif isinstance(event, CubeReused):
            self._print(
                f"cube: {len(event.St_L)} St_L region(s) copied from run {event.source_name!r} "
                f"({event.source}; same cascade settings) instead of solved; --no-reuse solves"
            )

    def _progress(self, event: TaskFinished) -> None:
        now = time.monotonic()
        done, totals = event.done, event.totals
        last = done.covers(totals)
        if not last and now - self._last < self.interval_s and event.stage == "shard":
            return
        self._last = now
        elapsed = max(event.elapsed_s, 1e-9)
        parts = ["[evaluate]" if event.current == "evaluate" else "[cascade]"]
        if totals.shard:
            parts.append(f"shards {done.shard}/{totals.shard}")
        parts.append(f"St_L cubes {done.cascade}/{totals.cascade}")
        parts.append(f"evaluated {done.evaluate}/{totals.evaluate}")
        if event.samples:
            parts.append(f"{event.samples / elapsed:.3g} samples/s")
        if event.eta_s is not None:
            what = {"shard": "shards", "cascade": "cubes", "evaluate": "evaluation"}[event.current]
            parts.append(f"ETA {what} {event.eta_s:.0f}s")
        parts.append(f"elapsed {elapsed:.0f}s")
        if self._jobs is not None:  # SLURM worker jobs pending/running
            parts.append(f"jobs {self._jobs.pending}P/{self._jobs.running}R")
        self._print("  ".join(parts))

    def _print(self, text: str) -> None:
        print(text, file=self.stream, flush=True)


def _check_resources(spec, args: argparse.Namespace | None) -> dict:
    """Check the cluster settings (flags over the spec's [cluster]) and the spec's limits
    against them; return the settings for the runner."""
    from pipeline.sweep.limits import check_limits

    cl = spec.cluster
    where = f"{spec.source}: cluster"

    def pick(name: str):
        flag = getattr(args, name, None) if args is not None else None
        if flag is not None:
            return flag, "--" + name.replace("_", "-")
        return getattr(cl, name), f"{where}.{name}"

    workers, _ = pick("workers")
    threads, _ = pick("threads_per_worker")
    scheduler, scheduler_source = pick("scheduler")
    memory, memory_source = pick("memory_limit")
    if scheduler is not None:
        check_scheduler_address(scheduler, scheduler_source)
    limit = parse_memory_limit(memory, memory_source) if memory is not None else None
    check_limits(
        spec,
        workers=workers or 2,
        threads_per_worker=threads or 1,
        memory_limit_bytes=limit,
        limit_source=memory_source if limit is not None else "the embedded cluster's default",
        # a running scheduler's workers have their own limits, unknown before connecting
        check_memory=scheduler is None or limit is not None,
    )
    return {
        "workers": workers,
        "threads_per_worker": threads,
        "scheduler": scheduler,
        "memory_limit": memory,
    }


class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that the run records ``interrupted``."""


class SigtermGuard:
    """The SIGTERM handler of ``cascade run``: raises :class:`Terminated` in the main thread, and
    again at the next progress event if that one was lost.

    Python discards an exception raised while the main thread runs a gc callback or a
    ``__del__`` ("Exception ignored in ..."; distributed registers gc callbacks), so a signal that
    lands there would otherwise let the run go on as if nothing had been asked.
    """

    def __init__(self) -> None:
        self.received = False

    def __call__(self, signum: int, frame: object) -> NoReturn:
        self.received = True
        raise Terminated

    def check(self) -> None:
        if self.received:
            raise Terminated

    def guarding(self, progress: Progress) -> Progress:
        """``progress`` that first raises :class:`Terminated` if a SIGTERM was received."""

        def guarded(event: ProgressEvent) -> None:
            self.check()
            progress(event)

        return guarded


def cmd_run(args: argparse.Namespace) -> int:
    import signal

    from pipeline.store.catalog import CatalogError
    from pipeline.store.results import summarize
    from pipeline.store.run_store import RunStoreError
    from pipeline.sweep.cluster import ClusterError, SchedulerUnreachableError
    from pipeline.sweep.runner import run_sweep
    from pipeline.sweep.spec import load_spec

    spec = load_spec(args.spec)
    _check_resources(spec, args)
    store_dir = Path(args.store)
    if store_dir.exists() and not store_dir.is_dir():
        return _fail(f"--store {store_dir}: is a file, not a directory", EXIT_ENVIRONMENT)
    sigterm = SigtermGuard()
    previous = signal.signal(signal.SIGTERM, sigterm)
    try:
        report = run_sweep(
            spec,
            store_dir,
            catalog_dir=args.catalog,
            progress=sigterm.guarding(ProgressPrinter()),
            cluster_flags=_cluster_flags(args),
            allow_mixed_versions=args.allow_mixed_versions,
            reuse_cube=not args.no_reuse,
        )
    except SchedulerUnreachableError as err:  # the environment's failure, not the user's
        return _fail(str(err), EXIT_ENVIRONMENT)
    except (RunStoreError, CatalogError, ClusterError) as err:
        return _fail(str(err))
    except Terminated:
        print("cascade: terminated; run the same command again to resume", file=sys.stderr)
        return 128 + signal.SIGTERM
    except OSError as err:
        if not err.filename:  # zarr's writes do not always name the file: name the store
            err.filename = str(store_dir / f"{spec.name}.zarr")
        raise
    finally:
        signal.signal(signal.SIGTERM, previous)
    s = summarize(report.store)
    print(f"run {spec.name!r} complete in {report.wall_s:.1f}s (spec hash {spec.spec_hash[:12]})")
    if report.shards_total:
        print(
            f"  shards: {report.shards_executed} computed, {report.shards_found_on_disk} reused"
            f" from an earlier attempt, of {report.shards_total}"
        )
    for line in _forming_summary_lines(s):
        print(line)
    if s["D_peak_km_min"] is not None:
        print(f"  D_peak: {s['D_peak_km_min']:.4g} .. {s['D_peak_km_max']:.4g} km")
    if "error_groups" in s:
        print(_error_bar_line(s))
    print(f"  results: {report.store}")
    print(f'  open with: xr.open_zarr("{report.store}", group="imf")')
    return 0


def _forming_summary_lines(s: dict) -> list[str]:
    """The run summary's lines on what forms (:func:`pipeline.store.results.summarize`; "forming"
    is a rate in the plausible band, docs/thresholds.md#forming)."""
    lo, hi = s["rate_band"]
    lines = [
        f"  combinations evaluated: {s['combinations_evaluated']} of {s['combinations_total']}"
        f" ({s['outside_mass_budget']} outside the mass budget, {s['excluded_by_restrict']}"
        " excluded by restrict rules)",
        f"  forming planetesimals (Mdot_pa/Mdot_goal in [{lo:g}, {hi:g}]): "
        f"{s['forming_planetesimals']}; with an admissible IMF peak: {s['with_admissible_peak']};"
        f" with some forming probability: {s['with_forming_probability']}"
        f" (thresholds {s['threshold_location']}, peak rule {s['peak_rule']})",
    ]
    for t, sm in s["smallest_forming_St_L"].items():
        if sm["St_L"] is None:
            lines.append(f"  smallest forming St_L ({t}): none forms")
            continue
        text = f"  smallest forming St_L ({t}): {sm['St_L']:g}, {sm['count']} combination(s)"
        if sm["Mdot_ratio"] is not None:
            rates = ", ".join(f"{r:.2g}" for r in sm["Mdot_ratio"])
            text += f" at Mdot_pa/Mdot_goal {rates} (a handful: check them before quoting it)"
        lines.append(text)
    return lines


def _error_bar_line(s: dict) -> str:
    """The run summary's line on the Monte-Carlo error bars (jackknife over shard groups)."""

    def pct(q: dict) -> str:
        if q["median"] is None:
            return "-"
        return f"{100 * q['median']:.2g}% (90th percentile {100 * q['p90']:.2g}%)"

    return (
        f"  error bars (jackknife over {s['error_groups']} shard groups): relative SE of D_peak "
        f"{pct(s['D_peak_rel_stderr'])}, of Mdot_ratio {pct(s['Mdot_ratio_rel_stderr'])}; "
        f"{s['peaks_below_10_samples']} of {s['with_admissible_peak']} admissible peaks "
        f"rest on < 10 samples in the region, {s['peaks_without_stderr']} have no D_peak SE"
    )


# ---------------------------------------------------------------- verify


def cmd_verify(args: argparse.Namespace) -> int:
    """Integrity checks of a run (mass identities, checksums, shard files); names every damaged
    region. Exit 0 when intact, 1 when damage was found (``cascade run`` repairs it)."""
    from pipeline.store import catalog, integrity, run_store
    from pipeline.store import lock as store_lock

    try:
        store = catalog.resolve_store(args.run, args.catalog)
        attrs = run_store.read_attrs(store)
    except (catalog.CatalogError, run_store.RunStoreError) as err:
        return _fail(str(err))
    layout = integrity.verify_layout(store)  # metadata, consolidated copy, coordinates
    try:
        # the same checks as integrity.verify_store, decoded in parallel; --quick trusts regions
        # whose stored bytes match their fingerprints (docs/integrity-checks.md)
        check = integrity.verify_run(store, quick=args.quick)
    except Exception as err:  # metadata the region checks need is unreadable (named above)
        if not layout:
            raise
        print(f"{store}: regions not checked ({type(err).__name__}: {err})".splitlines()[0])
        for ld in layout:
            print(f"  damaged: {ld.describe()}")
        print(f"{len(layout)} damaged array(s); `cascade run` of the same spec rewrites them")
        return EXIT_ENVIRONMENT
    damage, done = check.damage, check.done
    work_dir = store.with_name(store.name.removesuffix(".zarr") + ".shards")
    versions = run_store.recorded_code_versions(attrs)
    engines = sorted({run_store.engine_version_of(v) for v in versions})
    bad_shards = integrity.damaged_shard_files(work_dir, str(attrs["spec_hash"]), engines)
    status = store_lock.truthful_status(str(attrs.get("status", "")), store)
    n_cascade, n_imf = int(done["cascade"].sum()), int(done["imf"].sum())
    print(
        f"{store}: status {status}; complete regions: cascade {n_cascade}/{done['cascade'].size},"
        f" imf {n_imf}/{done['imf'].size}"
    )
    if not integrity.has_manifest(store):
        print("  no checksum manifest (written by an older version): mass identities only")
    elif layout is None:
        print("  no metadata checksums (written by an older version): regions' values only")
    layout = layout or []
    for ld in layout:
        print(f"  damaged: {ld.describe()}")
    from pipeline.store import imf_attrs

    evaluated = imf_attrs.store_evaluation_version(store)
    if evaluated is not None and evaluated != imf_attrs.EVALUATION_VERSION:
        print(f"  note: {imf_attrs.outdated_message(store, evaluated)}")
    if args.quick:
        print(
            f"  quick: {len(check.by_fingerprint)} cascade region(s) checked by their stored "
            f"bytes, {len(check.decoded)} by decoding (no fingerprint, or bytes changed)"
        )
    for d in damage:
        print(f"  damaged: {d.describe()}")
    for path, problem in bad_shards:
        print(f"  damaged shard file: {path}: {problem}")
    if damage or bad_shards or layout:
        print(
            f"{len(damage)} damaged region(s), {len(layout)} damaged array(s) or group(s), "
            f"{len(bad_shards)} damaged shard file(s); `cascade run` of the same spec "
            "recomputes exactly those"
        )
        return EXIT_ENVIRONMENT
    if args.quick:
        print(
            "  intact: every completed region matches its stored-bytes fingerprints or, "
            "decoded, its mass identity and checksum; every array its metadata and coordinates"
        )
        return 0
    print(
        "  intact: every completed region matches its mass identity and checksum, every "
        "array its metadata and coordinates"
    )
    return 0


# ---------------------------------------------------------------- reevaluate


def cmd_reevaluate(args: argparse.Namespace) -> int:
    """``cascade reevaluate RUN``: the run's results again from its stored cube
    (:func:`pipeline.sweep.reuse.reevaluate_store`), then the run summary's forming lines."""
    from pipeline.store import catalog, run_store
    from pipeline.store.lock import StoreLockedError
    from pipeline.store.results import summarize
    from pipeline.sweep.reuse import reevaluate_store
    from pipeline.sweep.spec import SpecError

    try:
        store = catalog.resolve_store(args.run, args.catalog)
        run_store.read_attrs(store)
        done = reevaluate_store(store, progress=print)
    except (catalog.CatalogError, run_store.RunStoreError, StoreLockedError, SpecError) as err:
        return _fail(str(err))
    print(
        f"{store}: evaluation version {done.from_version} -> {done.to_version}, "
        f"{len(done.St_L)} St_L in {done.seconds:.1f}s (cube read, nothing solved)"
    )
    if done.pending:
        print(
            f"  cube incomplete for St_L {', '.join(f'{s:g}' for s in done.pending)}: "
            "`cascade run` of the same spec finishes them"
        )
        return 0
    if done.error_bars_unknown:
        print("  Monte-Carlo error bars stored as unknown: the run's shard files are gone")
    for line in _forming_summary_lines(summarize(store)):
        print(line)
    return 0


def _evaluation_note(store: Path) -> str:
    """`` (results of evaluation version V: cascade reevaluate)`` for a store whose results
    another evaluation version wrote, else ``""`` (also for a missing or unreadable store)."""
    from pipeline.store import imf_attrs

    try:
        version = imf_attrs.store_evaluation_version(store)
    except Exception:  # a listing never fails on one store
        return ""
    if version is None or version == imf_attrs.EVALUATION_VERSION:
        return ""
    return f" (evaluation v{version}: reevaluate)"


# ---------------------------------------------------------------- catalog


def cmd_catalog(args: argparse.Namespace) -> int:
    from pipeline.store import catalog
    from pipeline.store import lock as store_lock

    if args.catalog_command == "list":
        try:
            entries, broken = catalog.scan_entries(args.catalog)
        except catalog.CatalogError as err:
            return _fail(str(err))
        for path, reason in broken:
            print(f"cascade: warning: {path}: {reason}", file=sys.stderr)
        if not entries:
            what = "no readable runs" if broken else "no runs"
            print(f"{what} registered in {catalog.catalog_dir(args.catalog)}")
            return 0
        # "running" without a lock holder: that process is gone (pipeline.store.lock)
        shown = [
            dataclasses.replace(
                e,
                runs=tuple(
                    dataclasses.replace(
                        r,
                        status=store_lock.truthful_status(r.status, Path(r.store))
                        + _evaluation_note(Path(r.store)),
                    )
                    for r in e.runs
                ),
            )
            for e in entries
        ]
        print(catalog_table(shown))
        return 0
    if args.catalog_command == "rm":
        return _catalog_rm(args)
    try:
        entry = catalog.read_entry(args.name, args.catalog)
    except catalog.CatalogError as err:
        return _fail(str(err))
    print(catalog.entry_path(args.name, args.catalog).read_text(), end="")
    for run in entry.runs:
        now = store_lock.truthful_status(run.status, Path(run.store))
        if now != run.status:
            print(f"# status now: {now} ({run.store})")
    return 0


def _catalog_rm(args: argparse.Namespace) -> int:
    """``cascade catalog rm NAME [--yes]``: delete a finished run's store, shards and entry."""
    from pipeline.store import catalog

    try:
        plan = catalog.plan_removal(args.name, args.catalog)
    except catalog.CatalogError as err:
        return _fail(str(err))
    what = ", ".join(str(p) for p in plan.paths) or "no files (the store is already gone)"
    size = f"{plan.nbytes / 1e9:.2f} GB" if plan.nbytes >= 1e7 else f"{plan.nbytes / 1e6:.2f} MB"
    print(f"run {args.name!r}: {what} ({size}) and {plan.entry_file}")
    if not args.yes:
        if not sys.stdin.isatty():
            return _fail(f"catalog rm {args.name}: not removed; confirm with --yes")
        if input("remove? [y/N] ").strip().lower() not in ("y", "yes"):
            print("not removed")
            return 1
    try:
        catalog.remove_run(plan)  # (takes every store's lock first: refused while one is held)
    except catalog.CatalogError as err:
        return _fail(str(err))
    print(f"removed run {args.name!r}")
    return 0


def catalog_table(entries: Sequence) -> str:
    """``cascade catalog list``: a header row, then one aligned row per store of each entry
    (every store a sweep was run into, in registration order)."""
    header = ("NAME", "STATUS", "METHOD", "CREATED", "STORE")
    rows = [header] + [
        (e.name, r.status, e.method, r.created, r.store) for e in entries for r in e.runs
    ]
    widths = [max(len(r[k]) for r in rows) for k in range(len(header) - 1)]
    return "\n".join(
        "  ".join(f"{v:<{w}}" for v, w in zip(r[:-1], widths, strict=True)) + "  " + r[-1]
        for r in rows
    )


# ---------------------------------------------------------------- concentration


def _parse_fractions(text: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise UsageError(f"--fractions: not a comma-separated list of numbers: {text!r}") from None
    if not values:
        raise UsageError("--fractions: give at least one fraction")
    bad = [v for v in values if not 0.0 < v < 1.0]
    if bad:
        raise UsageError(f"--fractions: each fraction must lie in (0, 1), got {bad[0]}")
    return values


def cmd_concentration(args: argparse.Namespace) -> int:
    from pipeline.model.concentration_query import concentration_at_scale

    fractions = _parse_fractions(args.fractions)
    if not 2 <= args.bins <= MAX_CONCENTRATION_BINS:
        raise UsageError(f"--bins: must be between 2 and {MAX_CONCENTRATION_BINS}, got {args.bins}")
    try:
        out = concentration_at_scale(
            St_L=args.St_L,
            alpha=args.alpha,
            region=args.region,
            a_au=args.a_au,
            ell_km=args.ell_km,
            fractions=fractions,
            bins=args.bins,
        )
    except ValueError as err:
        raise UsageError(str(err)) from None
    if args.json:
        print(json.dumps(out))
        return 0
    print(
        f"St_L = {out['St_L']:g}, alpha = {out['alpha']:g}, a = {out['a_au']:g} AU: "
        f"level N = {out['level']} (l = {out['ell_km']:.4g} km; L = {out['L_km']:.4g} km)"
    )
    for f, c in zip(out["fractions"], out["C"], strict=True):
        print(f"  a fraction {f:g} of the particles sits where C > {c:.4g}")
    print(
        f"  settling factor H/h_d = {out['settling_factor']:.4g}; total enhancement over cosmic "
        "= C x H/h_d x A/A_o"
    )
    return 0


# ---------------------------------------------------------------- compare


def cmd_compare(args: argparse.Namespace) -> int:
    from pipeline.analysis.compare import CompareError, compare_runs, format_comparison
    from pipeline.store import catalog

    try:
        stores = [catalog.resolve_store(r, args.catalog) for r in (args.run_a, args.run_b)]
        result = compare_runs(
            stores[0],
            stores[1],
            min_samples=args.min_samples,
            z_max=args.z_max,
            tolerance_dex=args.tolerance_dex,
        )
    except (CompareError, catalog.CatalogError) as err:
        return _fail(str(err))
    print(json.dumps(result.as_dict()) if args.json else format_comparison(result))
    return 0


# ---------------------------------------------------------------- cluster: run flags, sbatch

# (setting name, flag, type, help) of pipeline.sweep.cluster.SETTINGS, besides `run`'s
# --workers, --threads-per-worker, --memory-limit and --scheduler.
_CLUSTER_FLAGS: tuple[tuple[str, str, type, str], ...] = (
    ("jobs", "--jobs", int, "slurm: number of worker jobs (default 2)"),
    ("adapt", "--adapt", str, "slurm: MIN,MAX worker jobs, scaled with the work left"),
    ("queue", "--queue", str, "slurm: partition"),
    ("account", "--account", str, "slurm: account to charge"),
    ("walltime", "--walltime", str, "slurm: HH:MM:SS per job (default 00:30:00)"),
    ("cores", "--cores", int, "slurm: cores (worker threads) per job (default 1)"),
    ("memory", "--memory", str, "slurm: memory per job (default 4GB)"),
    ("interface", "--interface", str, "slurm: network interface, e.g. ib0"),
    ("tls_ca_file", "--tls-ca-file", str, "CA certificate (PEM) for tls:// (docs/user-guide.md)"),
    ("tls_cert", "--tls-cert", str, "client certificate (PEM) for tls://"),
    ("tls_key", "--tls-key", str, "client key (PEM) for tls://"),
)
_LOCAL_FLAGS = ("workers", "threads_per_worker", "memory_limit", "scheduler", "connect_timeout")


def _add_cluster_flags(p: argparse.ArgumentParser, sbatch: bool = False) -> None:
    if not sbatch:
        p.add_argument(
            "--cluster",
            dest="backend",
            choices=("local", "scheduler", "slurm"),
            default=None,
            help="where workers come from: local (default; scheduler when --scheduler is "
            "given) or slurm (worker jobs; docs/user-guide.md#slurm)",
        )
    for name, flag, kind, text in _CLUSTER_FLAGS:
        p.add_argument(flag, dest=name, type=kind, default=None, help=text)


def _cluster_flags(args: argparse.Namespace) -> dict:
    names = ("backend", *_LOCAL_FLAGS, *(name for name, *_ in _CLUSTER_FLAGS))
    return {name: getattr(args, name, None) for name in names}


def cmd_sbatch(args: argparse.Namespace) -> int:
    from pipeline.sweep.cluster import ClusterError, render_sbatch, resolve_settings
    from pipeline.sweep.spec import load_spec

    spec = load_spec(args.spec)
    flags = {**_cluster_flags(args), "backend": "slurm"}
    try:
        settings = resolve_settings(flags, spec.cluster, spec_path=spec.source)
    except ClusterError as err:
        return _fail(str(err))
    store_dir = Path(args.store).resolve()
    run_args = ["--store", str(store_dir), "--cluster", "slurm"]
    if args.catalog is not None:
        run_args += ["--catalog", str(Path(args.catalog).resolve())]
    for name, flag, *_ in _CLUSTER_FLAGS:
        value = flags.get(name)
        if value is not None:
            run_args += [flag, str(Path(value).resolve() if name.startswith("tls_") else value)]
    print(
        render_sbatch(
            str(Path(args.spec).resolve()),
            settings,
            run_args,
            name=spec.name,
            store_dir=str(store_dir),
            python=sys.executable,
            workdir=str(Path.cwd()),
        ),
        end="",
    )
    return 0


def cmd_tls_certs(args: argparse.Namespace) -> int:
    from pipeline.sweep.certificates import write_certificates

    hosts = [h for h in args.hostnames.split(",") if h.strip()]
    try:
        files = write_certificates(args.directory, hosts, days=args.days)
    except OSError as err:  # FileExistsError included: nothing is overwritten
        return _fail(str(err))
    for role, path in files.items():
        print(f"{role:<14} {path}")
    return 0


def _add_cluster_commands(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser(
        "sbatch",
        help="print a batch script that runs `cascade run` as a SLURM job",
        description="Print a batch script that runs `cascade run SPEC --cluster slurm` itself "
        "as a job, for clusters whose login nodes forbid long processes. Submit it with sbatch.",
    )
    s.add_argument("spec", help="sweep spec, a TOML file (docs/spec.md)")
    s.add_argument("--store", default="results", metavar="DIR", help="default: results")
    s.add_argument(
        "--catalog", default=None, metavar="DIR", help="default: $CASCADE_CATALOG, else ./catalog"
    )
    _add_cluster_flags(s, sbatch=True)
    s.set_defaults(func=cmd_sbatch)

    t = sub.add_parser(
        "tls-certs",
        help="write a CA and scheduler/worker/client certificates for tls://",
        description="Write ca.pem, ca-key.pem and a certificate and key for the scheduler, the "
        "workers and clients into DIRECTORY (keys readable by their owner only); existing "
        "files are never replaced.",
    )
    t.add_argument("directory", help="where to write them (created if missing)")
    t.add_argument(
        "--hostnames", default="localhost,127.0.0.1", help="comma-separated subjectAltNames"
    )
    t.add_argument("--days", type=int, default=365, help="validity (default 365)")
    t.set_defaults(func=cmd_tls_certs)


# ---------------------------------------------------------------- plot and report (figures)
# The figures and the report live in pipeline.figures; this block only parses and prints.

_SELECTOR_OPTIONS = (
    ("St_L", "--St-L", "Stokes number St_L (kinds concentration: a comma-separated list)"),
    ("alpha", "--alpha", "turbulence alpha (concentration, settling: a comma-separated list)"),
    ("F_rho", "--F-rho", "gas density factor F_rho"),
    ("A_ratio", "--A-ratio", "solids-to-gas ratio A/A_o"),
    ("F_beta", "--F-beta", "headwind factor F_beta"),
    ("ell_km", "--ell-km", "spatial scales in km, comma-separated (concentration)"),
)


def _number_list(option: str, text: str) -> list[float]:
    values = []
    for item in text.split(","):
        try:
            value = float(item)
        except ValueError:
            raise UsageError(f"{option}: not a number: {item.strip()!r}") from None
        if value != value or value in (float("inf"), float("-inf")):
            raise UsageError(f"{option}: not a finite number: {item.strip()!r}")
        values.append(value)
    return values


def _figure_selectors(args: argparse.Namespace) -> dict:
    selectors: dict = {}
    for dest, option, _ in _SELECTOR_OPTIONS:
        text = getattr(args, dest)
        selectors[dest] = None if text is None else _number_list(option, text)
    selectors["threshold"] = args.threshold
    selectors["level"] = args.level
    selectors["panels"] = args.panels
    selectors["region"] = args.region
    return selectors


def _open_run_for_figures(run: str | None, catalog_dir: str | None):
    from pipeline.store.reader import RunReadError, open_reader

    if run is None:
        return None
    try:
        return open_reader(run, catalog_dir)
    except RunReadError as err:
        raise UsageError(str(err)) from None


def cmd_plot(args: argparse.Namespace) -> int:
    from pipeline.figures import SelectionError, make_figure, save_figure
    from pipeline.figures._common import output_format
    from pipeline.figures.kinds import kind_name
    from pipeline.figures.names import KINDS

    try:
        kind = kind_name(args.kind)
        output_format(args.output)
    except (SelectionError, ValueError) as err:
        raise UsageError(str(err)) from None
    out = Path(args.output)
    if not out.parent.is_dir():
        raise UsageError(f"-o {out}: directory {out.parent} does not exist")
    selectors = _figure_selectors(args)
    reader = _open_run_for_figures(args.run, args.catalog)
    try:
        drawn = make_figure(kind, reader, selectors)
    except SelectionError as err:
        raise UsageError(str(err)) from None
    save_figure(drawn.figure, out)
    print(f"wrote {out} ({kind}: HC20 {KINDS[kind][0]}, {KINDS[kind][1]})")
    if drawn.chosen:
        print(f"  defaults chosen: {drawn.describe()}")
    for note in drawn.notes:
        print(f"  {note}")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from pipeline.figures.report import default_report_path, write_report

    out = Path(args.output) if args.output else None
    if out is not None:
        if out.suffix.lower() not in (".html", ".htm"):
            raise UsageError(f"-o {out}: the report is HTML; give a .html file name")
        if not out.parent.is_dir():
            raise UsageError(f"-o {out}: directory {out.parent} does not exist")
    reader = _open_run_for_figures(args.run, args.catalog)
    assert reader is not None
    path = write_report(reader, out or default_report_path(reader))
    print(f"report: {path}")
    return 0


def cmd_explore(args: argparse.Namespace) -> int:
    from pipeline.figures.explore import default_explorer_path, write_explorer

    out = Path(args.output) if args.output else None
    if out is not None:
        if out.suffix.lower() not in (".html", ".htm"):
            raise UsageError(f"-o {out}: the explorer is HTML; give a .html file name")
        if not out.parent.is_dir():
            raise UsageError(f"-o {out}: directory {out.parent} does not exist")
    reader = _open_run_for_figures(args.run, args.catalog)
    assert reader is not None
    path = write_explorer(reader, out or default_explorer_path(reader))
    print(f"explorer: {path} ({path.stat().st_size / 1e6:.1f} MB)")
    return 0


def _register_explore_command(sub: argparse._SubParsersAction) -> None:
    ex = sub.add_parser(
        "explore",
        help="one self-contained interactive HTML page for a run (docs/explore.md)",
        description="Every forming combination's IMF peak, filtered live; hover for its "
        "parameters, click for its IMF and thresholds. Opens from disk, offline.",
    )
    ex.add_argument("run", help="run store path or catalog name")
    ex.add_argument(
        "-o", "--output", default=None, help="HTML file (default: <name>-explore.html beside "
        "the store)"
    )  # fmt: skip
    ex.add_argument("--catalog", default=None, help="catalog directory (default ./catalog)")
    ex.set_defaults(func=cmd_explore)


# ---------------------------------------------------------------- paper (HC20 reproduced)
# `cascade paper`: run or reuse the shipped paper sweeps, then pipeline.figures.paper draws the
# figures, checks the claims (pipeline.analysis.claims) and writes the page (docs/paper.md).

PAPER_SWEEPS = (("inner", "paper-inner.toml"), ("outer", "paper-outer.toml"))


def _reusable_run(spec, catalog_dir: str | None):
    """A complete run of exactly ``spec`` (same spec hash) in the catalog, or ``None``."""
    from pipeline.store.reader import RunReadError, open_reader

    try:
        reader = open_reader(spec.name, catalog_dir)
    except RunReadError:
        return None
    return reader if reader.provenance()["spec_hash"] == spec.spec_hash else None


def cmd_paper(args: argparse.Namespace) -> int:
    import time

    from pipeline import __version__
    from pipeline.analysis.claims import Runs
    from pipeline.figures.paper import write_paper
    from pipeline.store.reader import open_reader
    from pipeline.store.run_store import git_revision
    from pipeline.sweep.runner import run_sweep
    from pipeline.sweep.spec import load_spec

    started = time.perf_counter()
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: is a file, not a directory")
    if not out.parent.is_dir():
        raise UsageError(f"--out {out}: directory {out.parent} does not exist")
    sweeps = Path(args.sweeps)
    specs = {}
    for role, file in PAPER_SWEEPS:  # every spec is checked before anything runs
        if not (sweeps / file).is_file():
            raise UsageError(f"--sweeps {sweeps}: no {file} there")
        specs[role] = load_spec(sweeps / file)
    readers, notes = {}, {}
    for role, spec in specs.items():
        reader = _reusable_run(spec, args.catalog)
        if reader is not None:
            notes[spec.name] = f"reused from the catalog ({reader.store})"
        else:
            print(f"paper: running {spec.name} (not in the catalog with spec hash "
                  f"{spec.spec_hash[:12]})")  # fmt: skip
            report = run_sweep(
                spec, Path(args.store), catalog_dir=args.catalog, progress=ProgressPrinter()
            )
            reader = open_reader(report.store)
            notes[spec.name] = f"computed now in {report.wall_s:.0f} s ({report.store})"
        readers[role] = reader
    path = write_paper(
        Runs(inner=readers["inner"], outer=readers["outer"]),
        out,
        started=started,
        code_version=__version__,
        code_revision=git_revision(),
        run_notes=notes,
    )
    print(f"paper: {path} ({time.perf_counter() - started:.1f} s)")
    return 0


def _register_paper_command(sub: argparse._SubParsersAction) -> None:
    default_sweeps = Path(__file__).resolve().parents[1] / "sweeps"
    pp = sub.add_parser(
        "paper",
        help="reproduce HC20: its Figs. 2-11 and every claim checked, on one page (docs/paper.md)",
        description="Runs the paper sweeps (paper-inner, paper-outer) or reuses complete runs of "
        "the same spec from the catalog, then writes DIR/paper.html with every figure (also as "
        "PNG and PDF) and every claim with its verdict.",
    )
    pp.add_argument("--out", default="paper", help="output directory (default ./paper)")
    pp.add_argument("--store", default="results", help="where new runs are written (./results)")
    pp.add_argument("--catalog", default=None, help="catalog directory (default ./catalog)")
    pp.add_argument(
        "--sweeps", default=str(default_sweeps), help="directory of paper-inner/outer.toml"
    )
    pp.set_defaults(func=cmd_paper)


def _register_figure_commands(sub: argparse._SubParsersAction) -> None:
    from pipeline.figures.names import KINDS

    kinds = ", ".join(f"{k} (HC20 {v[0]})" for k, v in KINDS.items())
    pl = sub.add_parser(
        "plot",
        help="draw one of HC20's figures 2-11 by kind name (docs/paper.md#figures)",
        description=f"Figure kinds in HC20's order: {kinds}. Omitted selectors get the defaults "
        "cascade report and cascade paper use too (printed).",
    )
    pl.add_argument("kind", help="figure kind by name: " + ", ".join(KINDS))
    pl.add_argument("run", nargs="?", help="run store path or catalog name")
    pl.add_argument("-o", "--output", required=True, help="output file (.png, .pdf or .svg)")
    for dest, option, text in _SELECTOR_OPTIONS:
        pl.add_argument(option, dest=dest, default=None, help=text)
    pl.add_argument("--threshold", default=None, help="threshold variant, e.g. nominal")
    pl.add_argument("--level", type=int, default=None, help="cascade level N (joint-pdf)")
    pl.add_argument(
        "--panels",
        default=None,
        help="peaks: panels by alpha (HC20 Figs. 3, 6), threshold (Fig. 4) or St_L (Figs. 5, 7, 8)",
    )
    pl.add_argument("--region", default=None, help="inner or outer (kinds needing no run)")
    pl.add_argument("--catalog", default=None, help="catalog directory (default ./catalog)")
    pl.set_defaults(func=cmd_plot)

    rp = sub.add_parser(
        "report", help="one self-contained HTML page for a run, with every figure kind"
    )
    rp.add_argument("run", help="run store path or catalog name")
    rp.add_argument("-o", "--output", default=None, help="HTML file (default: beside the store)")
    rp.add_argument("--catalog", default=None, help="catalog directory (default ./catalog)")
    rp.set_defaults(func=cmd_report)


# ---------------------------------------------------------------- parser


class _OneLineParser(argparse.ArgumentParser):
    """Argument errors as one line (plus a pointer to --help), exit status 2."""

    def error(self, message: str) -> NoReturn:
        # every error line starts `cascade: error:`, a subcommand's too (its prog is named in
        # the pointer to its help)
        self.exit(EXIT_USAGE, f"cascade: error: {message} (see {self.prog} --help)\n")


def version_text() -> str:
    """``cascade --version``: the package version and the git revision of its source tree."""
    from pipeline.store.run_store import git_revision, package_version

    rev = git_revision()
    where = "git revision unknown (not a git checkout)" if rev == "unknown" else f"git {rev}"
    return f"cascade-pipeline {package_version()} ({where})"


class _VersionAction(argparse.Action):
    """Like argparse's ``version`` action, but works out the git revision only when asked."""

    def __init__(self, option_strings: Sequence[str], dest: str, help: str | None = None) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, help=help)

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: object,
        option_string: str | None = None,
    ) -> NoReturn:
        print(version_text())
        parser.exit(0)


_NEGATIVE_NUMBER = re.compile(r"^-(\d|\.\d)")


def _join_negative_values(argv: Sequence[str]) -> list[str]:
    """``--alpha -1e-4`` -> ``--alpha=-1e-4``: argparse would take ``-1e-4`` for an option, and
    the user deserves the error about the value, not about a missing argument."""
    out: list[str] = []
    for token in argv:
        if (
            out
            and _NEGATIVE_NUMBER.match(token)
            and out[-1].startswith("--")
            and "=" not in out[-1]
        ):
            out[-1] = f"{out[-1]}={token}"
        else:
            out.append(token)
    return out


def _positive_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number of seconds: {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0 seconds, got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    p = _OneLineParser(
        prog="cascade",
        description="Cascade model of planetesimal formation (Hartlep & Cuzzi 2020) sweeps.",
        epilog="Documentation: docs/README.md (model: docs/model.md; stored variables: "
        "docs/variables.md; sweep spec: docs/spec.md).",
    )
    p.add_argument(
        "--version", action=_VersionAction, help="print the package version and git revision"
    )
    p.add_argument("-v", "--verbose", action="store_true", help="log library messages")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    v = sub.add_parser(
        "validate",
        help="check a sweep spec",
        description="Check a sweep spec and summarise it; errors are one line naming the file, "
        "the key and the reason (exit 2). Keys: docs/spec.md.",
    )
    v.add_argument("spec", help="sweep spec, a TOML file (docs/spec.md)")
    v.add_argument(
        "--store",
        default="results",
        metavar="DIR",
        help="directory the run would go to, for the free-disk check (default: results)",
    )
    v.set_defaults(func=cmd_validate)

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
        default="results",
        metavar="DIR",
        help="directory of run stores; the run goes to DIR/<name>.zarr (default: results)",
    )
    r.add_argument(
        "--workers",
        type=_positive_int("--workers"),
        default=None,
        help="worker processes of the embedded LocalCluster (default: the spec's [cluster] "
        "workers, else 2)",
    )
    r.add_argument(
        "--threads-per-worker",
        type=_positive_int("--threads-per-worker"),
        default=None,
        help="threads per LocalCluster worker (default: the spec's [cluster] value, else 1)",
    )
    r.add_argument(
        "--memory-limit",
        default=None,
        help="memory limit per worker, parsed by Dask, e.g. 4GB or auto (default: Dask's)",
    )
    r.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="address of a running Dask scheduler, tcp://HOST:8786 or tls://HOST:8786 (with "
        "--tls-*); no LocalCluster is "
        "started (the store directory must be visible to every worker)",
    )
    r.add_argument(
        "--connect-timeout",
        type=_positive_seconds,
        default=None,
        metavar="SECONDS",
        help="how long to wait for --scheduler before giving up with a one-line error; nothing "
        "is created before the scheduler answers (default: 10)",
    )
    r.add_argument(
        "--catalog",
        default=None,
        metavar="DIR",
        help="catalog directory to register the run in (default: $CASCADE_CATALOG, else ./catalog)",
    )
    _add_cluster_flags(r)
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
    _add_cluster_commands(sub)

    ver = sub.add_parser(
        "verify",
        help="integrity checks of a run; names every damaged region",
        description="Check every completed region of a run (mass identities, checksums) and "
        "its shard files; name every damaged region. Exit 0 if intact, 1 if damaged: "
        "`cascade run` of the same spec recomputes exactly the damaged regions.",
    )
    ver.add_argument("run", help="a RUN.zarr path or a run name in the catalog")
    ver.add_argument(
        "--catalog",
        default=None,
        metavar="DIR",
        help="catalog directory (default: $CASCADE_CATALOG, else ./catalog)",
    )
    ver.add_argument(
        "--quick",
        action="store_true",
        help="compare each cube region's stored bytes with the fingerprints recorded when it "
        "was written, decoding only regions without them or whose bytes changed "
        "(docs/integrity-checks.md)",
    )
    ver.set_defaults(func=cmd_verify)

    rev = sub.add_parser(
        "reevaluate",
        help="evaluate a run's results again from its stored cube (no solving)",
        description="Re-evaluate the imf results of a run from its stored cube with this code's "
        "evaluation version (docs/thresholds.md#versions): the imf group is rewritten in "
        "place, the cube is only read. For a store evaluated by another version, which "
        "`cascade run` refuses to resume.",
    )
    rev.add_argument("run", help="a RUN.zarr path or a run name in the catalog")
    rev.add_argument(
        "--catalog",
        default=None,
        metavar="DIR",
        help="catalog directory (default: $CASCADE_CATALOG, else ./catalog)",
    )
    rev.set_defaults(func=cmd_reevaluate)

    c = sub.add_parser(
        "catalog",
        help="registered runs",
        description="List the registered runs, or show one run's catalog entry.",
    )
    c.add_argument(
        "--catalog",
        default=None,
        metavar="DIR",
        help="catalog directory (default: $CASCADE_CATALOG, else ./catalog)",
    )
    csub = c.add_subparsers(dest="catalog_command", required=True, metavar="ACTION")
    csub.add_parser("list", help="list registered runs: name, status, method, created, store")
    show = csub.add_parser("show", help="show one run's entry")
    show.add_argument("name", help="the run's name (the sweep's name)")
    rm = csub.add_parser(
        "rm", help="delete a run's store, shard files and catalog entry (not while it runs)"
    )
    rm.add_argument("name", help="the run's name (the sweep's name)")
    rm.add_argument("--yes", action="store_true", help="do not ask for confirmation")
    c.set_defaults(func=cmd_catalog)

    k = sub.add_parser(
        "concentration",
        help="concentration C exceeded by given fractions of the particles "
        "(docs/model.md#concentration)",
        description="The particle concentration factor C = Phi/<Phi> exceeded by each given "
        "mass fraction of the particles at one spatial scale, from the exact one-point "
        "distribution of the cascade (docs/model.md#concentration).",
    )
    k.add_argument(
        "--St-L",
        dest="St_L",
        type=float,
        required=True,
        metavar="ST_L",
        help="Stokes number of the particles at the largest eddy scale L, St_L = t_s Omega "
        "(dimensionless, in (0, 10]); sets the particle size",
    )
    k.add_argument(
        "--alpha",
        type=float,
        required=True,
        help="turbulence parameter alpha of the nebula (dimensionless, in (0, 1)); the largest "
        "eddy is L = H alpha^(1/2)",
    )
    k.add_argument(
        "--region",
        choices=("inner", "outer"),
        required=True,
        help="nebula region: inner (asteroids, 3 AU) or outer (TNOs, 25 AU) "
        "(docs/model.md#mass-budget)",
    )
    k.add_argument(
        "--a-au",
        type=float,
        default=None,
        metavar="AU",
        help="heliocentric distance in AU (default: the region's, 3 or 25)",
    )
    k.add_argument(
        "--ell-km",
        type=float,
        required=True,
        metavar="KM",
        help="spatial scale l in km; mapped to the nearest cascade level N = round(3 log2(L/l)), "
        "and at most L",
    )
    k.add_argument(
        "--fractions",
        required=True,
        metavar="F[,F...]",
        help="mass fractions F of the particles, comma-separated, each in (0, 1), e.g. "
        "0.5,0.3,0.01",
    )
    k.add_argument(
        "--bins",
        type=int,
        default=2000,
        help="bins of the log10 C grid over [-10, 10] (default: 2000, i.e. 0.01 decade)",
    )
    k.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    k.set_defaults(func=cmd_concentration)

    m = sub.add_parser(
        "compare", help="compare two runs over their common coordinates (e.g. MC vs exact)"
    )
    m.add_argument("run_a", help="run name (catalog) or path to RUN.zarr")
    m.add_argument("run_b", help="run name (catalog) or path to RUN.zarr")
    m.add_argument(
        "--min-samples",
        type=int,
        default=10,
        help="samples in the forming region that resolve it (k, default 10)",
    )
    m.add_argument("--z-max", type=float, default=3.0, help="largest |z| that agrees (default 3)")
    m.add_argument(
        "--tolerance-dex",
        type=float,
        default=0.01,
        help="largest |dlog10| that agrees when neither run has errors (default 0.01)",
    )
    m.add_argument(
        "--catalog",
        default=None,
        help="catalog directory (default: $CASCADE_CATALOG, else ./catalog)",
    )
    m.add_argument("--json", action="store_true", help="print one JSON object")
    m.set_defaults(func=cmd_compare)

    _register_figure_commands(sub)
    _register_explore_command(sub)
    _register_paper_command(sub)
    return p


def describe_os_error(err: OSError) -> str:
    """One line naming the path and the reason, with what to do for the common cases."""
    import errno

    where = err.filename or ""
    if err.filename2:
        where = f"{where} -> {err.filename2}"
    reason = err.strerror or str(err)
    hint = {
        errno.ENOSPC: "; free some space and run the same command again to resume",
        errno.EDQUOT: "; free some space and run the same command again to resume",
        errno.EACCES: "; the store, its directory and the catalog must be writable",
        errno.EROFS: "; the store, its directory and the catalog must be on a writable filesystem",
    }.get(err.errno or 0, "")
    return f"{where}: {reason}{hint}" if where else f"{reason}{hint}"


def main(argv: Sequence[str] | None = None) -> int:
    from pipeline.sweep.spec import SpecError

    parser = build_parser()
    args = parser.parse_args(_join_negative_values(sys.argv[1:] if argv is None else argv))
    level = logging.INFO if args.verbose else logging.WARNING
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    # Dask sets its own loggers to INFO; filter at the handler so -v alone decides.
    for handler in logging.getLogger().handlers:
        handler.setLevel(level)
    if getattr(args, "store", None) is not None:
        args.store = Path(args.store)
    try:
        return args.func(args)
    except SpecError as err:
        return _fail(str(err))
    except UsageError as err:
        return _fail(str(err))
    except OSError as err:  # disk full, permission denied, read-only filesystem, ...
        if args.verbose:
            logging.getLogger("pipeline").exception("environment error")
        return _fail(describe_os_error(err), EXIT_ENVIRONMENT)
    except KeyboardInterrupt:
        print("cascade: interrupted; run the same command again to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
