"""`cascade catalog rm NAME [--yes]`: deletes a run's store, shards and entry, and nothing else."""

from __future__ import annotations

import io
from dataclasses import replace
from pathlib import Path

import pytest
import zarr

from pipeline.cli import main
from pipeline.store import catalog, run_store


def make_run(
    root: Path,
    name: str,
    status: str = "complete",
    spec_hash: str = "a" * 64,
    results: str = "results",
) -> Path:
    """A registered run as `cascade run` leaves it: store, shard directory, catalog entry."""
    store = root / results / f"{name}.zarr"
    run_store.create_root(store, run_store.provenance("x = 1\n", spec_hash, name, 1))
    run_store.set_status(store, status)
    # a real array with one written chunk (the store stays a zarr hierarchy: set_status
    # re-consolidates its metadata)
    zarr.open_group(str(store), mode="r+").create_array("cascade", shape=(1000,), dtype="u1")[:] = 1
    shard_dir = root / results / f"{name}.shards"
    shard_dir.mkdir()
    (shard_dir / "st000-shard0000.npz").write_bytes(b"\1" * 500)
    run = catalog.CatalogRun(str(store), status, "2026-12-12T00:00:00Z", "", "0")
    catalog.register_run(name, spec_hash, "exact", run, root / "catalog")
    return store


def _rewrite(root: Path, name: str, **changes: str) -> None:
    """Change fields of an entry (``spec_hash``) or of its runs (``status``) by hand."""
    e = catalog.read_entry(name, root / "catalog")
    runs = tuple(replace(r, **{k: v for k, v in changes.items() if k == "status"}) for r in e.runs)
    top = {k: v for k, v in changes.items() if k != "status"}
    catalog.write_entry(replace(e, runs=runs, **top), root / "catalog")


def files(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def test_rm_yes_removes_store_shards_and_entry_only(tmp_path: Path, capsys) -> None:
    store = make_run(tmp_path, "old")
    make_run(tmp_path, "keep")
    assert main(["catalog", "--catalog", str(tmp_path / "catalog"), "rm", "old", "--yes"]) == 0
    out = capsys.readouterr().out
    assert "removed run 'old'" in out and str(store) in out
    assert not store.exists()
    assert not (tmp_path / "results" / "old.shards").exists()
    assert not catalog.entry_path("old", tmp_path / "catalog").exists()
    remaining = files(tmp_path)
    assert not [f for f in remaining if "old" in f]
    assert "results/keep.zarr/cascade/c/0" in remaining
    assert "results/keep.shards/st000-shard0000.npz" in remaining
    assert [e.name for e in catalog.list_entries(tmp_path / "catalog")] == ["keep"]


@pytest.mark.parametrize("where", ["entry", "store"])
def test_rm_refuses_a_run_in_progress(tmp_path: Path, capsys, where: str) -> None:
    store = make_run(tmp_path, "busy", status="complete")
    if where == "store":
        run_store.set_status(store, "running")
    else:
        _rewrite(tmp_path, "busy", status="running")
    before = files(tmp_path)
    assert main(["catalog", "--catalog", str(tmp_path / "catalog"), "rm", "busy", "--yes"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cascade: error:") and "in progress" in err[0]
    assert files(tmp_path) == before


def test_rm_refuses_a_store_of_another_spec(tmp_path: Path, capsys) -> None:
    make_run(tmp_path, "mine", spec_hash="b" * 64)
    _rewrite(tmp_path, "mine", spec_hash="c" * 64)
    before = files(tmp_path)
    assert main(["catalog", "--catalog", str(tmp_path / "catalog"), "rm", "mine", "--yes"]) == 2
    assert "different spec" in capsys.readouterr().err
    assert files(tmp_path) == before


def test_rm_without_yes_asks_and_keeps_everything_unless_confirmed(
    tmp_path: Path, capsys, monkeypatch
) -> None:
    make_run(tmp_path, "r")
    before = files(tmp_path)
    argv = ["catalog", "--catalog", str(tmp_path / "catalog"), "rm", "r"]
    monkeypatch.setattr("sys.stdin", io.StringIO(""))  # not a terminal: never delete silently
    assert main(argv) == 2
    assert "--yes" in capsys.readouterr().err
    assert files(tmp_path) == before

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    monkeypatch.setattr("sys.stdin", Tty("n\n"))
    assert main(argv) == 1
    assert files(tmp_path) == before
    monkeypatch.setattr("sys.stdin", Tty("y\n"))
    assert main(argv) == 0
    assert files(tmp_path) == ["catalog", "results"]


def test_rm_unknown_name_and_missing_store(tmp_path: Path, capsys) -> None:
    assert main(["catalog", "--catalog", str(tmp_path / "catalog"), "rm", "nope", "--yes"]) == 2
    assert "no run named 'nope'" in capsys.readouterr().err
    store = make_run(tmp_path, "gone")
    import shutil

    shutil.rmtree(store)  # deleted by hand: rm still cleans up the shards and the entry
    assert main(["catalog", "--catalog", str(tmp_path / "catalog"), "rm", "gone", "--yes"]) == 0
    assert files(tmp_path) == ["catalog", "results"]


def test_rm_removes_every_store_the_entry_lists(tmp_path: Path, capsys) -> None:
    first = make_run(tmp_path, "twice")
    second = make_run(tmp_path, "twice", results="elsewhere")
    assert len(catalog.read_entry("twice", tmp_path / "catalog").runs) == 2
    assert main(["catalog", "--catalog", str(tmp_path / "catalog"), "rm", "twice", "--yes"]) == 0
    assert not first.exists() and not second.exists()
    assert files(tmp_path) == ["catalog", "elsewhere", "results"]
