"""The statuses `cascade catalog list` shows (pipeline.store.catalog.current_status,
evaluation_note, with_current_statuses): the recorded status corrected by the store's lock, and
a note for results of another evaluation version."""

from __future__ import annotations

from pathlib import Path

import zarr

from pipeline.store import catalog, imf_attrs, lock


def _run(store: Path, status: str) -> catalog.CatalogRun:
    return catalog.CatalogRun(
        store=str(store),
        status=status,
        created="2026-01-01T00:00:00Z",
        finished="",
        package_version="0",
    )


def _store_with_results(path: Path, version: int | None) -> Path:
    """A zarr group with an ``imf`` group recording evaluation ``version`` (None: the group
    predates the record, which reads as version 1)."""
    root = zarr.open_group(str(path), mode="w")
    attrs = {} if version is None else {imf_attrs.EVALUATION_VERSION_ATTR: version}
    root.create_group(imf_attrs.GROUP, attributes=attrs)
    return path


def test_running_without_a_lock_holder_is_reported_as_interrupted(tmp_path: Path) -> None:
    store = tmp_path / "a.zarr"
    assert catalog.current_status(_run(store, "running")) == "interrupted (process gone)"
    with lock.acquire(store):  # a live writer: the recorded status is the truth
        assert catalog.current_status(_run(store, "running")) == "running"
    for recorded in ("complete", "interrupted", "failed"):  # only "running" can be stale
        assert catalog.current_status(_run(store, recorded)) == recorded


def test_evaluation_note_names_only_another_evaluation_version(tmp_path: Path) -> None:
    current = imf_attrs.EVALUATION_VERSION
    old = _store_with_results(tmp_path / "old.zarr", None)
    assert catalog.evaluation_note(old) == " (evaluation v1: reevaluate)"
    other = _store_with_results(tmp_path / "other.zarr", current + 1)
    assert catalog.evaluation_note(other) == f" (evaluation v{current + 1}: reevaluate)"
    assert catalog.evaluation_note(_store_with_results(tmp_path / "now.zarr", current)) == ""
    no_results = tmp_path / "cube-only.zarr"
    zarr.open_group(str(no_results), mode="w")
    assert catalog.evaluation_note(no_results) == ""
    assert catalog.evaluation_note(tmp_path / "missing.zarr") == ""  # a listing never fails


def test_with_current_statuses_rewrites_every_run_and_keeps_the_rest(tmp_path: Path) -> None:
    stale = _store_with_results(tmp_path / "stale.zarr", None)
    fresh = _store_with_results(tmp_path / "fresh.zarr", imf_attrs.EVALUATION_VERSION)
    entries = [
        catalog.CatalogEntry("a", "h1", "exact", (_run(stale, "running"), _run(fresh, "complete"))),
        catalog.CatalogEntry("b", "h2", "montecarlo", (_run(fresh, "running"),)),
    ]
    shown = catalog.with_current_statuses(entries)
    assert [[r.status for r in e.runs] for e in shown] == [
        ["interrupted (process gone) (evaluation v1: reevaluate)", "complete"],
        ["interrupted (process gone)"],
    ]
    for before, after in zip(entries, shown, strict=True):  # only the statuses differ
        assert (after.name, after.spec_hash, after.method) == (
            before.name,
            before.spec_hash,
            before.method,
        )
        assert [(r.store, r.created) for r in after.runs] == [
            (r.store, r.created) for r in before.runs
        ]
    assert entries[0].runs[0].status == "running"  # the entries given are not changed
