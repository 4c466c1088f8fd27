"""Rewriting a run's ``imf`` results without ever leaving them half-written: the new results are
written beside the old ones and swapped in by renames (``cascade reevaluate``;
docs/integrity-checks.md#re-evaluation).

Beside the store, ``DIR/.NAME.zarr.reevaluation/`` (on the store's filesystem, so that the swap
is a rename; outside the store, so that zarr, xarray and the consolidated metadata never see
it; :func:`pipeline.store.vocabulary.reevaluation_path`) holds:

- ``new/``: a small zarr hierarchy with the new ``imf`` group and, for a store with a checksum
  manifest, the new ``imf`` part of it (``integrity/imf_variable``, ``integrity/imf_checksum``);
- ``COMMIT``: written (atomically) once ``new/`` is complete, with the root attributes to record
  (the re-evaluation history, the code versions). Before it exists the store is untouched;
- ``old/``: where the old arrays are moved aside during the swap.

The swap, once ``COMMIT`` exists: for each of ``imf``, ``integrity/imf_variable``,
``integrity/imf_checksum`` the old directory is renamed into ``old/`` and the new one into
place; then the root attributes are set, the metadata consolidated, ``COMMIT`` deleted and
the scratch directory removed. Every step can be repeated, so a process killed at any moment leaves
a state that :func:`recover` completes: without ``COMMIT``, the old results are whole and the
new ones are deleted (rolled back); with it, the swap is finished (rolled forward). Recovery
needs the store's exclusive lock; the next ``open_run``, report, plot, explore, ``cascade
verify``, ``cascade run`` or ``cascade reevaluate`` of the store does it
(:func:`recover_if_interrupted`), and ``cascade catalog list`` says when one is pending.
"""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pipeline.store import atomic, location, vocabulary, zarr_io
from pipeline.store.location import as_path
from pipeline.store.run_store import RunStoreError
from pipeline.store.vocabulary import IMF_GROUP

log = logging.getLogger(__name__)

#: The parts of the scratch directory.
NEW = "new"
OLD = "old"
COMMIT = "COMMIT"
#: What a swap replaces (paths inside the store), in this order.
SWAPPED = (IMF_GROUP, "integrity/imf_variable", "integrity/imf_checksum")

#: Test hook: ``CASCADE_TEST_PAUSE_AT=<step>`` makes the process stop (sleep) at that step of a
#: swap after saying so on stderr, so that a test can kill it exactly there. Steps: ``written``
#: (new results complete, not committed), ``committed``, ``aside:<path>`` (old ``<path>`` moved
#: aside, the new one not yet in place), ``swapped``, ``attributes``, ``consolidated``.
PAUSE_ENV = "CASCADE_TEST_PAUSE_AT"

State = Literal["uncommitted", "committed"]


def scratch_dir(store: Path) -> Path:
    return vocabulary.reevaluation_path(store)


def state(store: Path) -> State | None:
    """``None`` (no rewrite under way or left over), ``"uncommitted"`` (new results being
    written, or left half-written: the old ones are whole) or ``"committed"`` (a swap under
    way or interrupted: :func:`recover` finishes it)."""
    scratch = scratch_dir(store)
    if not scratch.is_dir():
        return None
    return "committed" if (scratch / COMMIT).is_file() else "uncommitted"


def pause_point(step: str) -> None:
    """The test hook (:data:`PAUSE_ENV`): stop here when asked to (nothing otherwise)."""
    if os.environ.get(PAUSE_ENV) != step:
        return
    os.write(2, f"cascade: paused at {step} (pid {os.getpid()})\n".encode())
    while True:  # until killed
        time.sleep(60)


@dataclass(frozen=True)
class ImfRewrite:
    """A rewrite of ``store``'s ``imf`` results under way: write them into :attr:`root` (a zarr
    hierarchy of its own, with the groups named as in the store), then :meth:`commit`."""

    store: Path

    @property
    def root(self) -> Path:
        return scratch_dir(self.store) / NEW

    def commit(self, root_attrs: dict[str, Any]) -> None:
        """Swap the new results in (and set ``root_attrs`` on the store's root): from here on
        the new results win, also if the process is killed before this returns."""
        pause_point("written")
        moves = [p for p in SWAPPED if (self.root / p).is_dir()]
        record = {"moves": moves, "root_attrs": root_attrs}
        atomic.write_atomically(
            scratch_dir(self.store) / COMMIT, json.dumps(record, sort_keys=True), fsync=True
        )
        pause_point("committed")
        _finish(self.store)


def begin(store: Path) -> ImfRewrite:
    """Start rewriting ``store``'s ``imf`` results (the caller holds the store's exclusive
    lock): a rewrite left by a killed process is completed or rolled back first."""
    store = as_path(store)
    recover(store)
    rewrite = ImfRewrite(store)
    rewrite.root.mkdir(parents=True)
    return rewrite


def _finish(store: Path) -> None:
    """The swap of a committed rewrite, every step idempotent (module docstring)."""
    scratch = scratch_dir(store)
    record = json.loads((scratch / COMMIT).read_text())
    for rel in record["moves"]:
        new, live, old = scratch / NEW / rel, store / rel, scratch / OLD / rel
        if not new.exists():
            continue  # (moved in by a process killed after that step)
        if live.exists():
            old.parent.mkdir(parents=True, exist_ok=True)
            live.rename(old)
            pause_point(f"aside:{rel}")
        live.parent.mkdir(parents=True, exist_ok=True)
        new.rename(live)
    pause_point("swapped")
    root = zarr_io.open_root(store, mode="r+")
    root.attrs.update(record["root_attrs"])
    pause_point("attributes")
    zarr_io.consolidate(store)
    pause_point("consolidated")
    (scratch / COMMIT).unlink()  # (done: whatever is left in the scratch is the old results)
    location.remove_tree(scratch)


def recover(store: Path) -> str | None:
    """Complete (committed) or roll back (uncommitted) a rewrite left by a killed process; the
    caller holds the store's exclusive lock. Returns what was done, or None."""
    found = state(store)
    if found is None:
        return None
    if found == "committed":
        _finish(store)
        done = "finished the interrupted swap of its re-evaluated imf results"
    else:
        location.remove_tree(scratch_dir(store))
        done = "deleted the half-written results of an interrupted re-evaluation (kept the old)"
    log.warning("%s: %s", store, done)
    return done


def recover_if_interrupted(store: Path) -> None:
    """For a reader, before it reads: recover a rewrite left by a killed process, taking the
    store's exclusive lock for it. When the lock is held by someone else: a rewrite that is not
    committed leaves the old results whole (read them); a committed one is being swapped in
    right now or cannot be finished while others hold the store: :class:`RunStoreError`
    saying so, naming who holds it."""
    from pipeline.store import lock

    store = as_path(store)
    if state(store) is None:
        return
    try:
        held = lock.acquire(store)
    except lock.StoreLockedError as err:
        if state(store) == "committed":
            raise RunStoreError(
                f"{store}: its imf results are being swapped for re-evaluated ones and cannot "
                f"be read until that is finished ({err})"
            ) from None
        return
    with held:
        recover(store)


def pending_note(store: Path) -> str:
    """`` (re-evaluation interrupted: finished on next open)`` when a committed rewrite was left
    by a killed process (nobody holds the store's lock), ``" (re-evaluation interrupted: old
    results kept)"`` for an uncommitted one, ``" (re-evaluating)"`` while one runs; else ``""``."""
    from pipeline.store import lock

    found = state(store)
    if found is None:
        return ""
    if lock.is_held(store):
        return " (re-evaluating)"
    if found == "committed":
        return " (re-evaluation interrupted: finished on next open)"
    return " (re-evaluation interrupted: old results kept)"
