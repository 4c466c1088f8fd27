"""``cascade catalog rm NAME``: what removing a run deletes, checked first, then deleted holding
every store's lock (:mod:`pipeline.store.catalog` is the catalog itself)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from pipeline.store.catalog import CatalogEntry, CatalogError, entry_path, read_entry

if TYPE_CHECKING:
    from types import ModuleType


@dataclass(frozen=True)
class RemovalPlan:
    """What ``cascade catalog rm NAME`` would delete (paths that exist), and their size."""

    entry: CatalogEntry
    entry_file: Path
    paths: tuple[Path, ...]  # store, shard directory, leftover template; only existing ones
    nbytes: int
    stores: tuple[Path, ...] = ()  # every store the entry lists (their locks are taken)


def _tree_bytes(path: Path) -> int:
    if path.is_file():
        return path.stat().st_size
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def plan_removal(name: str, directory: str | os.PathLike[str] | None = None) -> RemovalPlan:
    """Check that run ``name`` may be removed and list what would go: every store its entry
    lists, with their shard directories and leftover templates.

    Refused (:class:`CatalogError`, nothing touched) when the run is in progress (some process
    holds a store's lock, as ``cascade run`` does for as long as it lives, stopped or not; or
    its catalog entry or its store's status is ``running``), or when the entry's store path
    holds something other than this run (not a run store, or a store of another spec): removal
    deletes only what provably belongs to the run. The shard directory is the store's sibling
    ``<name>.shards`` (``pipeline.sweep.runner.store_paths``).
    """
    from pipeline.store import lock, run_store, vocabulary

    entry = read_entry(name, directory)
    candidates: list[Path] = []
    for run in entry.runs:  # every store the sweep was run into
        store = Path(run.store)
        status = run.status
        _refuse_if_locked(name, store, lock)
        if store.exists():
            try:
                attrs = run_store.check_same_spec(store, entry.spec_hash)
            except run_store.RunStoreError as err:
                raise CatalogError(f"catalog entry {name!r} points at {store}: {err}") from None
            status = str(attrs.get("status", status))
        if "running" in (status, run.status):
            raise CatalogError(
                f"run {name!r} is in progress (status 'running' in its catalog entry or store "
                f"{store}); wait for it to finish or stop it first. A run stopped without "
                "cleaning up (killed) is finished by running it again, which also ends this "
                "status."
            )
        candidates += [store, vocabulary.shard_dir(store), vocabulary.creating_path(store)]
    paths = tuple(p for p in candidates if p.exists() or p.is_symlink())
    nbytes = sum(_tree_bytes(p) for p in paths if not p.is_symlink())
    stores = tuple(Path(r.store) for r in entry.runs)
    return RemovalPlan(entry, entry_path(name, directory), paths, nbytes, stores)


def _refuse_if_locked(name: str, store: Path, lock: ModuleType) -> None:
    if lock.is_held(store):
        holder = lock.read_holder(lock.lock_path(store))
        who = holder.describe() if holder else "another process"
        raise CatalogError(
            f"run {name!r}: its store {store} is in use by {who} (lock {lock.lock_path(store)}); "
            "not removed. Wait for it to finish or stop it first"
        )


def remove_run(plan: RemovalPlan) -> None:
    """Delete a run's shard files, store, lock file and finally its catalog entry (see
    :func:`plan_removal`), holding each store's lock (the ``flock`` of ``cascade run``, taken
    without waiting) while doing so: a run that started since the plan was made is refused
    (:class:`CatalogError`) and nothing of it deleted.

    The entry goes last, so an interrupted removal can simply be repeated.
    """
    import contextlib
    import shutil

    from pipeline.store import lock

    with contextlib.ExitStack() as held:
        for store in plan.stores:
            if not store.parent.is_dir():  # (its whole directory is gone: nothing to lock)
                continue
            try:
                held.enter_context(lock.acquire(store))
            except lock.StoreLockedError as err:
                raise CatalogError(f"run {plan.entry.name!r}: {err}; not removed") from None
        # leftover template and shards first, the store, then its lock file (still held)
        for path in reversed(plan.paths):
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            else:
                path.unlink(missing_ok=True)
        for store in plan.stores:
            lock.lock_path(store).unlink(missing_ok=True)
    plan.entry_file.unlink(missing_ok=True)
