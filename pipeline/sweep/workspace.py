"""Where a run lives on disk, and creating (or re-opening) its store for a plan.

A run of spec ``NAME`` in directory ``DIR`` keeps its store in ``DIR/NAME.zarr`` and its finished
Monte-Carlo shards in ``DIR/NAME.shards`` (removed once the run is complete).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pipeline.provenance as provenance
from pipeline.store import (
    catalog,
    cube,
    imf_attrs,
    integrity,
    location,
    results,
    run_store,
    vocabulary,
    zarr_io,
)
from pipeline.store.location import as_path
from pipeline.sweep.plan import Plan
from pipeline.sweep.spec import SweepSpec


@dataclass(frozen=True)
class Workspace:
    """What a task needs besides its own record: the store, the shard directory, the spec hash
    (as strings: the record travels to workers)."""

    store: str
    work_dir: str
    spec_hash: str
    # the engine versions whose shard files this run may use (those the store records); empty:
    # only this process's own (pipeline.provenance.engine_version)
    engine_versions: tuple[str, ...] = ()
    # on object storage: the token of the run's lease; every write of a task is fenced on it
    # (pipeline.store.lease.check_token), so a run whose lease was taken over writes nothing
    lease_token: str = ""


def store_paths(spec: SweepSpec, store_dir: str | Path) -> tuple[Path, Path]:
    """``(DIR/<name>.zarr, DIR/<name>.shards)``."""
    store = vocabulary.store_path(store_dir, spec.name)
    return store, vocabulary.shard_dir(store)


def check_store(plan: Plan, store: Path, catalog_dir: str | Path | None) -> None:
    """Refuse, without touching anything, a run whose name is registered for another spec, whose
    store holds another spec's run, or whose store's results another evaluation version wrote
    (:class:`~pipeline.store.run_store.RunStoreError`)."""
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
                    if any(as_path(r.store).exists() for r in entry.runs)
                    else f", or remove {entry_file} (its stores no longer exist)."
                )
            )
    if store.exists():
        run_store.check_same_spec(store, spec.spec_hash)
        # results of another evaluation version are never resumed into, nor mixed with new ones
        evaluated = imf_attrs.store_evaluation_version(store)
        if evaluated is not None and evaluated != imf_attrs.EVALUATION_VERSION:
            raise run_store.RunStoreError(imf_attrs.outdated_message(store, evaluated))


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
    tmp = vocabulary.creating_path(store)
    if tmp.exists():
        location.remove_tree(
            tmp
        )  # a template left by a client killed while creating it: never data
    try:
        write_template(plan, tmp, attrs)
        tmp.rename(store)  # the template appears whole or not at all
    except BaseException:  # e.g. a full disk: leave no half-written template behind
        location.remove_tree(tmp, ignore_errors=True)
        raise
    return str(attrs["created"])


def write_template(plan: Plan, path: Path, attrs: dict[str, Any]) -> None:
    """Write the whole template of ``plan``'s store at ``path`` (which must not exist): root
    attributes ``attrs``, the cube and imf groups, the integrity manifest (with the checksums of
    every array's metadata and coordinate values), consolidated metadata."""
    spec = plan.spec
    run_store.create_root(path, attrs)
    cube.create_cube(path, plan.method, plan.St_L, plan.levels, plan.grid)
    results.create_results(
        path, plan.St_L, plan.levels, plan.combinations, spec.model, error_groups=plan.error_groups
    )
    imf_variables = list(results.STORED_NAMES)
    if plan.error_groups:
        imf_variables += list(results.ERROR_VARIABLES)
    integrity.create_manifest(path, plan.St_L, plan.levels, imf_variables)
    integrity.create_fingerprints(path, len(plan.St_L), len(plan.levels))
    integrity.record_layout(path)  # (the template is whole: its metadata is now fixed)
    integrity.record_provenance(path)  # (the root's identity attributes, bound to their hash)
    zarr_io.consolidate(path)


def repair_records(plan: Plan, store: Path, found: integrity.RecordCheck) -> None:
    """Repair what :func:`pipeline.store.integrity.verify_records` found, holding the store's
    lock: the root's identity attributes that ``plan``'s spec determines (its hash is the
    store's, so they are known) are rewritten, the layout (metadata, coordinates, consolidated
    metadata, a removed layout record) from the template (:func:`repair_layout`). Regions not
    recorded complete are computed by the run anyway. What cannot be rewritten (an identity
    attribute only the run's creation could say, a removed checksum manifest or provenance
    record) raises :class:`~pipeline.store.run_store.RunStoreError` naming it, before anything
    is written."""
    store = as_path(store)
    fixed = [d for d in found.provenance_damage if not d.repairable]
    fixed += [
        d for d in found.layout_damage if not d.repairable and d.path.startswith(integrity.GROUP)
    ]
    if fixed:
        raise run_store.RunStoreError(
            f"{store}: damaged: {'; '.join(d.describe() for d in fixed)}; a re-run cannot "
            "restore it (it was recorded when the store was created); move the store aside "
            "and run again"
        )
    if found.provenance_damage:
        _repair_identity(plan, store)
    if found.layout_damage:
        repair_layout(plan, store, found.layout_damage)


def _repair_identity(plan: Plan, store: Path) -> None:
    """Rewrite the damaged identity attributes that the spec determines (after
    :func:`repair_records` has refused any other), then check them again."""
    spec = plan.spec
    fresh = run_store.provenance(
        spec.canonical_toml(),
        spec.spec_hash,
        spec.name,
        spec.cascade.seed if spec.cascade.method == "montecarlo" else None,
        model=spec.model,
    )
    attrs = run_store.read_attrs(store)
    damaged = {
        key
        for key in integrity.DERIVED_ATTRS
        if key not in attrs
        or integrity.verify_provenance(store, {**attrs, key: fresh[key]})
        != integrity.verify_provenance(store, attrs)
    }
    root = zarr_io.open_root(store, mode="r+")
    root.attrs.update({key: fresh[key] for key in sorted(damaged)})
    zarr_io.consolidate(store)
    left = integrity.verify_provenance(store)
    if left:
        raise run_store.RunStoreError(
            f"{store}: damaged: {'; '.join(d.describe() for d in left)}; a re-run cannot "
            "restore it (its spec gives the values the store holds: the record itself differs); "
            "move the store aside and run again"
        )


def repair_layout(plan: Plan, store: Path, damage: list[integrity.LayoutDamage]) -> None:
    """Rewrite from ``plan``'s template the metadata, written-once arrays (coordinates) and
    group attributes that ``damage`` names (:func:`pipeline.store.integrity.verify_layout`),
    then consolidate again; the regions' data and the completion records are kept.

    A fresh template is written beside the store and must record exactly the checksums the
    store records (same spec, same template code), unless the store's own record is missing or
    changed and this code created the store: then the store is checked against the fresh
    template's record and that record is written again. Damage that is only the consolidated
    copy needs no template. What cannot be rewritten (an array the run did not create, a store
    whose recorded checksums are not this template's, anything still damaged afterwards)
    raises :class:`~pipeline.store.run_store.RunStoreError` naming it, after the rest has been
    repaired.
    """
    store = as_path(store)
    if any(d.path != "zarr.json" for d in damage):  # (the consolidated copy needs no template)
        _repair_from_template(plan, store, damage)
    zarr_io.consolidate(store)
    left = integrity.verify_records(store).layout_damage
    if left:
        raise run_store.RunStoreError(
            f"{store}: cannot repair {'; '.join(d.describe() for d in left)}; move the store "
            "aside (or remove what the run did not create) and run again"
        )


def _repair_from_template(plan: Plan, store: Path, damage: list[integrity.LayoutDamage]) -> None:
    """The part of :func:`repair_layout` that copies from a fresh template of ``plan``."""
    fresh = store.with_name(f".{store.name}.repair")
    if fresh.exists():
        location.remove_tree(fresh)
    try:
        attrs = run_store.read_attrs(store)
        write_template(plan, fresh, attrs)
        want = integrity.recorded_layout(fresh)
        try:
            own = integrity.recorded_layout(store)
        except ValueError:  # the record itself was changed
            own = None
        if own != want and want is not None and _created_by_this_code(attrs):
            # The store's own record is missing or changed, and this code's template is the
            # one that created it: the store is checked against that template's record, what
            # differs is rewritten, and the record is written again.
            damage = [d for d in integrity.verify_layout(store, want) or [] if d.repairable]
            _rewrite(fresh, store, damage, want)
            record = zarr_io.open_root(fresh, mode="r")[integrity.GROUP].attrs[
                integrity.LAYOUT_ATTR
            ]
            zarr_io.open_root(store, mode="r+")[integrity.GROUP].attrs[integrity.LAYOUT_ATTR] = (
                record
            )
        elif own != want:
            raise run_store.RunStoreError(
                f"{store}: damaged ({'; '.join(d.describe() for d in damage)}), and the "
                "checksums it records are not those of this spec's template (another code "
                "version, or the manifest itself was changed), so it cannot be rewritten; move "
                "the store aside and run again"
            )
        else:
            _rewrite(fresh, store, damage, want)
    finally:
        location.remove_tree(fresh, ignore_errors=True)


def _created_by_this_code(attrs: dict[str, Any]) -> bool:
    """Whether the code version that created the store (the first it records) is this one."""
    creator = run_store.recorded_code_versions(attrs)[0]
    current = provenance.code_version()
    return all(creator.get(k) == v for k, v in current.items())


def _rewrite(
    fresh: Path,
    store: Path,
    damage: list[integrity.LayoutDamage],
    recorded: dict[str, dict[str, str]] | None,
) -> None:
    """Copy from the template at ``fresh`` what ``damage`` names: a group's attributes, a
    coordinate whole, a region array's metadata only (its chunks are the run's data)."""
    groups = set(integrity.LAYOUT_GROUPS)
    for d in damage:
        if not d.repairable or d.path == "zarr.json" or d.path.startswith(f"{integrity.GROUP} "):
            continue  # (the consolidated metadata is rewritten by the caller; records too)
        if d.path in groups:
            _restore_group_attrs(fresh, store, d.path)
            continue
        src, dst = fresh / d.path, store / d.path
        if d.path in (recorded or {}).get("values", {}):  # a coordinate: the template has it
            if dst.exists():
                location.remove_tree(dst)
            location.copy_tree(src, dst)
        else:
            dst.mkdir(parents=True, exist_ok=True)
            location.copy_file(src / "zarr.json", dst / "zarr.json")


def _restore_group_attrs(fresh: Path, store: Path, group: str) -> None:
    """The template's attributes of ``group``, keeping the record of completed regions."""
    try:
        done = zarr_io.open_root(store, mode="r")[group].attrs.get(zarr_io.COMPLETE_ATTR)
    except Exception:  # the group's metadata is unreadable: its regions are recomputed
        done = None
    location.copy_file(fresh / group / "zarr.json", store / group / "zarr.json")
    if done is not None:
        zarr_io.open_root(store, mode="r+")[group].attrs[zarr_io.COMPLETE_ATTR] = done
