"""Where a run lives on disk, and creating (or re-opening) its store for a plan.

A run of spec ``NAME`` in directory ``DIR`` keeps its store in ``DIR/NAME.zarr`` and its finished
Monte-Carlo shards in ``DIR/NAME.shards`` (removed once the run is complete).
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

from pipeline.store import catalog, cube, integrity, results, run_store, zarr_io
from pipeline.sweep.plan import Plan
from pipeline.sweep.spec import SweepSpec


@dataclass(frozen=True)
class Workspace:
    """What a task needs besides its own record: the store, the shard directory, the spec hash
    (as strings: the record travels to workers)."""

    store: str
    work_dir: str
    spec_hash: str


def store_paths(spec: SweepSpec, store_dir: str | Path) -> tuple[Path, Path]:
    """``(DIR/<name>.zarr, DIR/<name>.shards)``."""
    d = Path(store_dir)
    return d / f"{spec.name}.zarr", d / f"{spec.name}.shards"


def check_store(plan: Plan, store: Path, catalog_dir: str | Path | None) -> None:
    """Refuse, without touching anything, a run whose name is registered for another spec or
    whose store holds another spec's run (:class:`~pipeline.store.run_store.RunStoreError`)."""
    spec = plan.spec
    entry_file = catalog.entry_path(spec.name, catalog_dir)
    if entry_file.exists():
        try:
            entry = catalog.read_entry(spec.name, catalog_dir)
        except catalog.CatalogError as err:
            raise run_store.RunStoreError(str(err)) from None
        if entry.spec_hash != spec.spec_hash:
            stores = ", ".join(r.store for r in entry.runs)
            raise run_store.RunStoreError(
                f"{entry_file}: a run named {spec.name!r} with a different spec "
                f"(hash {entry.spec_hash[:12]}, this spec {spec.spec_hash[:12]}) is registered "
                f"at {stores}; refusing to overwrite it. Rename the sweep (`name = ...`)"
                + (
                    "."
                    if any(Path(r.store).exists() for r in entry.runs)
                    else f", or remove {entry_file} (its stores no longer exist)."
                )
            )
    if store.exists():
        run_store.check_same_spec(store, spec.spec_hash)


def prepare_store(plan: Plan, store: Path, catalog_dir: str | Path | None) -> str:
    """Create the store (template first) or check that it belongs to this spec.

    Returns the creation timestamp. Nothing is modified when the spec does not match.
    """
    spec = plan.spec
    check_store(plan, store, catalog_dir)
    if store.exists():
        return str(run_store.read_attrs(store).get("created", ""))
    attrs = run_store.provenance(
        spec.canonical_toml(),
        spec.spec_hash,
        spec.name,
        spec.cascade.seed if spec.cascade.method == "montecarlo" else None,
        model=spec.model,
    )
    tmp = store.with_name(f".{store.name}.creating")
    if tmp.exists():
        shutil.rmtree(tmp)  # a template left by a client killed while creating it: never data
    run_store.create_root(tmp, attrs)
    cube.create_cube(tmp, plan.method, plan.St_L, plan.levels, plan.grid)
    results.create_results(
        tmp, plan.St_L, plan.levels, plan.combinations, spec.model, error_groups=plan.error_groups
    )
    imf_variables = list(results.STORED_NAMES)
    if plan.error_groups:
        imf_variables += list(results.ERROR_VARIABLES)
    integrity.create_manifest(tmp, plan.St_L, plan.levels, imf_variables)
    integrity.create_fingerprints(tmp, len(plan.St_L), len(plan.levels))
    zarr_io.consolidate(tmp)
    tmp.rename(store)  # the template appears whole or not at all
    return str(attrs["created"])
