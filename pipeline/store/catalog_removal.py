"""``cascade catalog rm NAME``: what removing a run deletes, checked first, then deleted holding
every store's lock exclusively (:mod:`pipeline.store.catalog` is the catalog itself).

Removal deletes only what it can show is the run's (docs/security.md#integrity-of-results):

- the store ``DIR/NAME.zarr`` the entry lists, when it is a real directory (not a link) named
  after the entry's run, whose root attributes name that run, its spec hash and the creation
  time the entry records (a store planted there, or a copy from elsewhere, is refused);
- beside that store and only then, in the store's own naming: the lock file ``DIR/NAME.lock``,
  the leftover template ``DIR/.NAME.zarr.creating`` and re-evaluation
  ``DIR/.NAME.zarr.reevaluation`` (pipeline.store.imf_swap), the shard directory ``DIR/NAME.shards``
  when every file in it is one of the run's shard files (named as shards are, carrying the
  entry's spec hash; a directory holding anything else is kept, its files too), and the SLURM
  log directory ``DIR/NAME.jobs`` when it holds only job logs (``*.out``, ``*.err``).

An entry whose store path is relative was not written by ``cascade run`` (which registers the
absolute path): it is refused, not resolved against the current directory. An entry whose store
is gone is removed alone: the files beside the missing store cannot be shown to be the run's and
are kept (each named). Refusals are one line naming what was kept and why.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from pipeline.store.catalog import (
    CatalogEntry,
    CatalogError,
    CatalogRun,
    entry_path,
    read_entry,
)

#: A Monte-Carlo shard file's name (pipeline.store.shards.shard_path of a shard key), and the
#: temporary and quarantine names of one (pipeline.store.atomic, integrity.quarantine).
_SHARD_FILE = re.compile(r"(\.)?st\d+-shard\d+\.npz(\.tmp-[0-9a-f-]+|\.damaged)?\Z")
#: What a SLURM job writes into the run's log directory (dask-jobqueue's job output).
_JOB_LOG = re.compile(r"[^/]*\.(out|err)\Z")


@dataclass(frozen=True)
class RemovalPlan:
    """What ``cascade catalog rm NAME`` would delete (paths that exist), their size, and what it
    keeps (one line each, saying why)."""

    entry: CatalogEntry
    entry_file: Path
    paths: tuple[Path, ...]  # in deletion order reversed: store first, its neighbours after
    nbytes: int
    stores: tuple[Path, ...] = ()  # the stores shown to be the run's (their locks are taken)
    kept: tuple[str, ...] = ()  # "PATH: why it is kept"
    gone: tuple[Path, ...] = ()  # stores the entry lists that do not exist any more


def _tree_bytes(path: Path) -> int:
    if path.is_file():
        return path.stat().st_size
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def _shard_spec_hash(path: Path) -> str | None:
    """The spec hash a shard file records (only that member is read), None if unreadable."""
    import numpy as np

    try:
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:
            return str(z["spec_hash"])
    except Exception:  # any unreadable file: not shown to be the run's
        return None


def _is_runs_shard(entry: CatalogEntry) -> Callable[[Path], bool]:
    def check(p: Path) -> bool:
        if not _SHARD_FILE.match(p.name):
            return False
        if p.name.startswith("."):  # (a temporary or quarantined file: named after a shard)
            return True
        return _shard_spec_hash(p) == entry.spec_hash

    return check


def _owned_directory(
    directory: Path, belongs: Callable[[Path], bool], what: str
) -> tuple[Path | None, str | None]:
    """``(directory, None)`` when every entry of ``directory`` is a regular file ``belongs``
    accepts; ``(None, "DIR: why kept")`` otherwise; ``(None, None)`` when it does not exist."""
    if not (directory.exists() or directory.is_symlink()):
        return None, None
    if directory.is_symlink() or not directory.is_dir():
        return None, f"{directory}: kept, not a directory of the run's {what} (a link or a file)"
    foreign = [
        p.name
        for p in sorted(directory.iterdir())
        if p.is_symlink() or not p.is_file() or not belongs(p)
    ]
    if foreign:
        more = f" and {len(foreign) - 3} more" if len(foreign) > 3 else ""
        shown = ", ".join(foreign[:3]) + more
        return None, f"{directory}: kept, holds files that are not the run's {what} ({shown})"
    return directory, None


def _check_owned(entry: CatalogEntry, run: CatalogRun, store: Path) -> None:
    """Raise :class:`CatalogError` (one line, naming the store and what differs) unless the
    existing ``store`` is provably the run ``run`` of ``entry`` created."""
    from pipeline.store import run_store, vocabulary

    head = f"run {entry.name!r}: kept {store} and everything beside it"
    if store.is_symlink():
        raise CatalogError(
            f"{head}: a symbolic link (to {os.path.realpath(store)}), and a run registers its "
            "store by its real path; nothing removed"
        )
    if not store.is_dir() or not (store / "zarr.json").is_file():
        raise CatalogError(f"{head}: not a run's store (not a directory with a zarr.json)")
    if store.name != f"{entry.name}{vocabulary.STORE_SUFFIX}":
        raise CatalogError(
            f"{head}: a run of {entry.name!r} is stored as {entry.name}.zarr, this store is "
            "named otherwise (the entry was edited to point elsewhere); nothing removed"
        )
    try:
        attrs = run_store.check_same_spec(store, entry.spec_hash)
    except run_store.RunStoreError as err:
        raise CatalogError(f"{head}: {err}; nothing removed") from None
    name, created = str(attrs.get("name", "")), str(attrs.get("created", ""))
    if name != entry.name or created != run.created:
        raise CatalogError(
            f"{head}: its root attributes name run {name!r} created {created or '?'}, the entry "
            f"records run {entry.name!r} created {run.created or '?'} (a copy or another run of "
            "the same spec); nothing removed"
        )


def _owned_paths(entry: CatalogEntry, run: CatalogRun, store: Path) -> tuple[list[Path], list[str]]:
    """The paths of the run stored at ``store`` (checked by :func:`_check_owned`) that exist,
    store first, and the notes of what beside it is kept."""
    from pipeline.store import vocabulary

    _check_owned(entry, run, store)
    paths, kept = [store], []
    leftovers = (vocabulary.creating_path(store), vocabulary.reevaluation_path(store))
    for p in (vocabulary.lock_path(store), *leftovers):
        if p.is_symlink() or (p.exists() and not (p.is_file() or p.is_dir())):
            kept.append(f"{p}: kept, not a regular file or directory")
        elif p.exists():
            paths.append(p)
    jobs = store.with_name(f"{entry.name}.jobs")
    for directory, belongs, what in (
        (vocabulary.shard_dir(store), _is_runs_shard(entry), "shard files"),
        (jobs, lambda p: bool(_JOB_LOG.match(p.name)), "job logs"),
    ):
        owned, note = _owned_directory(directory, belongs, what)
        if owned is not None:
            paths.append(owned)
        if note is not None:
            kept.append(note)
    return paths, kept


def plan_removal(name: str, directory: str | os.PathLike[str] | None = None) -> RemovalPlan:
    """Check that run ``name`` may be removed and list what would go (module docstring).

    Refused (:class:`CatalogError`, nothing touched) when the run is in progress (some process
    holds a store's lock exclusively, as ``cascade run`` does for as long as it lives, stopped
    or not; or its catalog entry or its store's status is ``running``), while a reader holds a
    store's lock shared (``open_run``, report, plot, explore, verify; named), and when a store
    path is relative or holds something that is not provably this run's.
    """
    from pipeline.store import run_store, vocabulary

    entry = read_entry(name, directory)
    paths: list[Path] = []
    kept: list[str] = []
    stores: list[Path] = []
    gone: list[Path] = []
    for run in entry.runs:  # every store the sweep was run into
        if run.store.startswith("s3://"):
            raise CatalogError(
                f"run {name!r}: kept everything: its store {run.store} is on object storage, "
                "which `catalog rm` does not remove yet (issue 39); delete the objects under "
                f"{run.store.removesuffix('.zarr')}.* with your S3 tools, then remove "
                f"{entry_path(name, directory)}"
            )
        store = Path(run.store)
        if not store.is_absolute():
            raise CatalogError(
                f"run {name!r}: kept everything: its entry lists the store {run.store!r}, a "
                "relative path (`cascade run` registers absolute paths, so the entry was edited; "
                "it is not resolved against the current directory); fix the path in "
                f"{entry_path(name, directory)} or remove that file"
            )
        _refuse_if_locked(name, store)
        status = run.status
        if not (store.exists() or store.is_symlink()):
            gone.append(store)
            neighbours = [vocabulary.lock_path(store), vocabulary.shard_dir(store)]
            neighbours += [vocabulary.creating_path(store), vocabulary.reevaluation_path(store)]
            neighbours.append(store.with_name(f"{name}.jobs"))
            for p in neighbours:
                if p.exists() or p.is_symlink():
                    kept.append(
                        f"{p}: kept, the store {store} is gone, so it cannot be shown to be "
                        "the run's"
                    )
            if run.status == "running":
                raise CatalogError(_in_progress(name, store))
            continue
        owned, notes = _owned_paths(entry, run, store)
        status = str(run_store.read_attrs(store).get("status", status))
        if "running" in (status, run.status):
            raise CatalogError(_in_progress(name, store))
        paths += owned
        kept += notes
        stores.append(store)
    nbytes = sum(_tree_bytes(p) for p in paths)
    return RemovalPlan(
        entry,
        entry_path(name, directory),
        tuple(paths),
        nbytes,
        tuple(stores),
        tuple(kept),
        tuple(gone),
    )


def _in_progress(name: str, store: Path) -> str:
    return (
        f"run {name!r} is in progress (status 'running' in its catalog entry or store "
        f"{store}); wait for it to finish or stop it first. A run stopped without cleaning up "
        "(killed) is finished by running it again, which also ends this status."
    )


def _refuse_if_locked(name: str, store: Path) -> None:
    from pipeline.store import lock as store_lock

    path = store_lock.lock_path(store)
    if store_lock.is_held(store):
        holder = store_lock.read_holder(path)
        who = holder.describe() if holder else "another process"
        raise CatalogError(
            f"run {name!r}: its store {store} is in use by {who} (lock {path}); not removed. "
            "Wait for it to finish or stop it first"
        )
    readers = store_lock.readers_of(store)
    if readers:
        raise CatalogError(
            f"run {name!r}: its store {store} is being read by "
            f"{store_lock.describe_readers(readers)} (lock {path}); not removed. Close it there "
            "first"
        )


def remove_run(plan: RemovalPlan) -> None:
    """Delete what ``plan`` lists and finally the catalog entry (see :func:`plan_removal`),
    holding each store's lock exclusively (taken without waiting): a run or a reader that
    started since the plan was made is refused (:class:`CatalogError`, naming it) and nothing
    deleted. Under the locks each store is checked again to be the run's and to have the same
    files beside it as planned.

    The entry goes last, so an interrupted removal can simply be repeated.
    """
    import contextlib
    import shutil

    from pipeline.store import lock

    entry = plan.entry
    with contextlib.ExitStack() as held:
        for store in plan.stores:
            try:
                held.enter_context(lock.acquire(store))
            except lock.StoreLockedError as err:
                raise CatalogError(f"run {entry.name!r}: {err}; not removed") from None
        now: list[Path] = []
        for store in plan.stores:
            run = entry.run_in(store)
            assert run is not None  # (plan.stores come from the entry's runs)
            now += _owned_paths(entry, run, store)[0]
        # (the lock file did not exist before acquire() created it: it is the run's too)
        planned = set(plan.paths) | {lock.lock_path(s) for s in plan.stores}
        if not set(now) <= planned:
            extra = ", ".join(str(p) for p in sorted(set(now) - planned))
            raise CatalogError(
                f"run {entry.name!r}: {extra} appeared since the removal was planned; nothing "
                "removed, run `cascade catalog rm` again"
            )
        # neighbours first, the store, then its lock file (still held: deleted last of all)
        locks = {lock.lock_path(s) for s in plan.stores}
        for path in reversed(plan.paths):
            if path in locks:
                continue
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            else:
                path.unlink(missing_ok=True)
        for path in locks:
            path.unlink(missing_ok=True)
    plan.entry_file.unlink(missing_ok=True)
