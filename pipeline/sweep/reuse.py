"""Reuse of an identical exact cube from another registered run (docs/spec.md#cube-reuse).

The exact cube depends only on the cascade settings and the model parameters the engines use
(:attr:`pipeline.sweep.spec.SweepSpec.cube_identity`). Runs that differ in anything else (the
nebula grid, We*, phi_limit, rho_s, phi1_factor: a sensitivity series, say) would solve the same
cube again; instead the runner copies the regions another run has completed, and each copy is
checked plane by plane as a fresh solve is (:func:`pipeline.store.cube_copy.copy_exact_region`).

:func:`reevaluate_store` re-evaluates a store's results from its own cube, for a store whose
results another evaluation version wrote (docs/thresholds.md#versions).

Monte-Carlo cubes are not reused: their error estimate needs the run's own shard files, which
a finished run no longer has, and producing those is the cost of the cube anyway.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pipeline.provenance as provenance
from pipeline.store import catalog, cube, integrity, lock, run_store, vocabulary, zarr_io
from pipeline.store.location import as_path, is_remote
from pipeline.sweep.spec import SweepSpec, parse_spec

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CubeSource:
    """A store holding complete regions of the same cube."""

    store: Path
    name: str  # the run's name
    spec_hash: str
    St_L: tuple[float, ...]  # the regions it can give, ascending


def find_cube_source(
    spec: SweepSpec,
    needed: set[float],
    store: Path,
    catalog_dir: str | Path | None = None,
) -> CubeSource | None:
    """The registered store that can give most of the ``needed`` exact cube regions of
    ``spec``, or ``None``. Candidates are every store of every catalog entry, other than
    ``store``, that exists, is not locked by a run in progress, was written by the same engine
    version, whose recorded spec has ``spec``'s cube identity and whose records pass
    :func:`pipeline.store.integrity.verify_records` (the stored spec hashes to the store's
    spec hash: a spec rewritten to another's text never makes a store a source). Unreadable or
    damaged candidates are skipped (logged), never an error: reuse only saves time."""
    if spec.cascade.method != "exact" or not needed:
        return None
    identity = spec.cube_identity
    engine = provenance.engine_version()
    best: CubeSource | None = None
    for entry in catalog.list_entries(catalog_dir):
        for run in entry.runs:
            path = as_path(run.store).resolve()
            if path == as_path(store).resolve() or not (path / "zarr.json").exists():
                continue
            try:
                attrs = run_store.read_attrs(path)
                other = parse_spec(vocabulary.stored_spec_text(attrs))
                versions = run_store.recorded_code_versions(attrs)
                if other.cube_identity != identity or lock.is_held(path):
                    continue
                if any(run_store.engine_version_of(v) != engine for v in versions):
                    continue
                # the identity above is the stored spec's: only a store whose spec is bound to
                # its hash (and whose other records are intact) says truly which cube it holds
                damage = integrity.verify_records(path).damage
                if damage:
                    log.info(
                        "not reusing the cube of %s: damaged: %s",
                        path,
                        "; ".join(d.describe() for d in damage),
                    )
                    continue
                have = needed & set(zarr_io.completed(path, cube.GROUP))
            except Exception as err:  # a broken candidate is only not a candidate
                log.info("not reusing the cube of %s: %s", path, err)
                continue
            if have and (best is None or len(have) > len(best.St_L)):
                best = CubeSource(
                    path, other.name, str(attrs.get("spec_hash", "")), tuple(sorted(have))
                )
    return best


# --------------------------------------------------------------------------------------------
# Re-evaluation of a stored cube (docs/thresholds.md#versions)


@dataclass(frozen=True)
class Reevaluation:
    """What :func:`reevaluate_store` did: the versions and the ``St_L`` it evaluated."""

    store: Path
    from_version: int | None  # None: the store had no imf group
    to_version: int
    St_L: tuple[float, ...]  # evaluated (those whose cube region is complete), ascending
    pending: tuple[float, ...]  # cube not complete yet: evaluated by a resumed `cascade run`
    seconds: float
    error_bars_unknown: bool  # Monte-Carlo error variables stored as unknown (no shard files)


def reevaluate_store(
    store: str | Path, *, progress: Callable[[str], None] | None = None
) -> Reevaluation:
    """Evaluate ``store``'s ``imf`` results again from its stored cube, with this code's
    evaluation (:data:`pipeline.model.forming.EVALUATION_VERSION`), without solving anything.

    The spec is the one the store records (its ``[model]`` table included; keys it predates take
    their defaults). The ``imf`` group and the ``imf`` part of the integrity manifest are
    replaced whole, atomically: written beside the old ones and swapped in
    (:mod:`pipeline.store.imf_swap`; a kill at any moment leaves the old or the new results);
    the cube is only read. Every ``St_L`` whose cube region is complete is
    evaluated; the others are left for ``cascade run`` (which resumes the store afterwards).
    Monte-Carlo error bars need the run's shard files, which a finished run has deleted: they are
    re-estimated when the files are still there and stored as unknown (NaN, -1) otherwise.
    The store's lock is held throughout; the root records the re-evaluation
    (``reevaluations``) and this code version (``code_versions``).
    """
    import json
    import time

    from pipeline.model.evaluation import evaluate_stokes
    from pipeline.model.forming import EVALUATION_VERSION
    from pipeline.store import imf_attrs, imf_swap, integrity, results, shards
    from pipeline.sweep.plan import EvaluateTask, make_plan

    say = progress or (lambda _msg: None)
    store = as_path(store).resolve()
    if is_remote(store):
        # The swap is safe against a kill because a local rename is atomic; S3 has no rename
        # (S3Path.rename copies, then deletes), so a kill mid-swap could leave neither result.
        raise run_store.RunStoreError(
            f"{store}: cascade reevaluate does not work on object storage yet (the swap of the "
            "imf results needs atomic renames, which S3 has not); the run is untouched"
        )
    t0 = time.perf_counter()
    run_store.read_attrs(store)  # a run's store (one line if not)
    with lock.acquire(store):
        # what the re-evaluation reads is checked first, as every reader of a run checks it
        # (docs/integrity-checks.md): the records (the spec among them), then the cube as a
        # resume checks it (its stored bytes, decoded where they differ); the imf results it
        # replaces are not read
        integrity.raise_if_records_damaged(store)
        attrs = run_store.read_attrs(store)
        spec = parse_spec(vocabulary.stored_spec_text(attrs))
        if spec.spec_hash != attrs["spec_hash"]:
            raise run_store.RunStoreError(
                f"{store}: its recorded spec no longer gives its spec hash with this code "
                f"({spec.spec_hash[:12]} vs {str(attrs['spec_hash'])[:12]}); refusing to "
                "re-evaluate"
            )
        plan = make_plan(spec)
        cube_damage = [
            d for d in integrity.verify_run(store, quick=True).damage if d.group == cube.GROUP
        ]
        if cube_damage:
            raise integrity.DamagedRunError(
                f"{store}: damaged: "
                + "; ".join(d.describe() for d in cube_damage)
                + ". `cascade run` of its spec recomputes it; refusing to re-evaluate"
            )
        before = imf_attrs.store_evaluation_version(store)
        done = sorted(zarr_io.completed(store, cube.GROUP))
        pending = tuple(sorted(set(plan.St_L) - set(done)))
        work_dir = vocabulary.shard_dir(store)
        say(
            f"re-evaluating {store} (evaluation version {before} -> {EVALUATION_VERSION}) from "
            f"its cube: {len(done)} St_L, no solving"
        )
        # the new results go beside the old ones (into `new`), swapped in at the end
        rewrite = imf_swap.begin(store)
        new = rewrite.root
        results.create_results(
            new, plan.St_L, plan.levels, plan.combinations, spec.model, plan.error_groups
        )
        imf_variables = list(results.STORED_NAMES)
        if plan.error_groups:
            imf_variables += list(results.ERROR_VARIABLES)
        if integrity.has_manifest(store):
            integrity.create_manifest(new, plan.St_L, plan.levels, imf_variables)
        has_errors = results.has_error_variables(new)
        unknown_errors = False
        tasks = {t.St_L: t for t in plan.tasks if isinstance(t, EvaluateTask)}
        for St_L in done:
            t1 = time.perf_counter()
            groups = None
            task = tasks[St_L]
            if has_errors and task.error_groups:
                names = [[k.name for k in grp] for grp in task.error_groups]
                paths = [shards.shard_path(work_dir, n) for grp in names for n in grp]
                if all(p.exists() for p in paths):
                    # every file checked (key, spec hash, checksum) as it is read, one group at
                    # a time (pipeline.store.shards.read_shard)
                    groups = shards.sample_groups(
                        task.error_groups,
                        lambda k: shards.read_shard(
                            shards.shard_path(work_dir, k.name),
                            spec.spec_hash,
                            (k.st_index, k.shard_index),
                        ),
                    )
            levels = cube.level_probabilities(store, St_L)
            try:
                ev = evaluate_stokes(
                    St_L, levels, plan.grid, plan.combinations, sample_groups=groups,
                    params=spec.model,
                )  # fmt: skip
            except integrity.ShardFileError as err:  # the cube is intact; only error bars lost
                say(f"  St_L = {St_L:g}: {err}; its error bars are stored as unknown")
                groups = None
                ev = evaluate_stokes(
                    St_L, levels, plan.grid, plan.combinations, sample_groups=None,
                    params=spec.model,
                )  # fmt: skip
            if groups is None and has_errors:
                ev = results.with_unknown_errors(ev)
                unknown_errors = True
            results.write_evaluation(new, St_L, ev, plan.combinations)
            zarr_io.mark_complete(new, results.GROUP, St_L)
            say(f"  St_L = {St_L:g} evaluated in {time.perf_counter() - t1:.1f}s")
        root = zarr_io.open_root(store, mode="r")
        versions = run_store.recorded_code_versions(dict(root.attrs))
        current = provenance.code_version()
        if current not in versions:
            versions.append(dict(current))
        history = root.attrs.get("reevaluations")
        history = list(history) if isinstance(history, list) else []
        history.append(
            {
                "from_evaluation_version": before,
                "to_evaluation_version": EVALUATION_VERSION,
                "St_L": [float(s) for s in done],
                "at": run_store.utc_now(),
                "code_version": dict(current),
            }
        )
        rewrite.commit(  # (sets these attributes and consolidates)
            {"code_versions": json.dumps(versions, sort_keys=True), "reevaluations": history}
        )
    return Reevaluation(
        store,
        before,
        EVALUATION_VERSION,
        tuple(done),
        pending,
        time.perf_counter() - t0,
        unknown_errors,
    )
