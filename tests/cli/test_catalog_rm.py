"""`cascade catalog rm NAME [--yes]`: deletes a run's store, shards and entry, and nothing else."""

from __future__ import annotations

import io
from dataclasses import replace
from pathlib import Path

import numpy as np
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
    write_shard_file(shard_dir / "st000-shard0000.npz", spec_hash)
    created = str(run_store.read_attrs(store)["created"])
    run = catalog.CatalogRun(str(store), status, created, "", "0")
    catalog.register_run(name, spec_hash, "exact", run, root / "catalog")
    return store


def write_shard_file(path: Path, spec_hash: str) -> None:
    """A shard file as far as removal reads it: its name and the spec hash it carries."""
    np.savez(path, spec_hash=np.asarray(spec_hash), counts=np.ones(500, np.uint8))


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

    shutil.rmtree(store)  # deleted by hand: rm removes the entry only, and says so
    assert main(["catalog", "--catalog", str(tmp_path / "catalog"), "rm", "gone", "--yes"]) == 0
    out = capsys.readouterr().out
    assert f"{store}: the store is gone; its catalog entry only is removed" in out
    shards = tmp_path / "results" / "gone.shards"
    assert f"{shards}: kept, the store {store} is gone" in out
    assert files(tmp_path) == [
        "catalog",
        "results",
        "results/gone.shards",
        "results/gone.shards/st000-shard0000.npz",
    ]


def test_rm_removes_every_store_the_entry_lists(tmp_path: Path, capsys) -> None:
    first = make_run(tmp_path, "twice")
    second = make_run(tmp_path, "twice", results="elsewhere")
    assert len(catalog.read_entry("twice", tmp_path / "catalog").runs) == 2
    assert main(["catalog", "--catalog", str(tmp_path / "catalog"), "rm", "twice", "--yes"]) == 0
    assert not first.exists() and not second.exists()
    assert files(tmp_path) == ["catalog", "elsewhere", "results"]


# ---------------------------------------------------------------- only what is provably the run's


def _point_at(root: Path, name: str, store: str) -> None:
    """Edit the entry of ``name`` by hand so that its run's store is ``store``."""
    e = catalog.read_entry(name, root / "catalog")
    runs = tuple(replace(r, store=store) for r in e.runs)
    catalog.write_entry(replace(e, runs=runs), root / "catalog")


def _neighbours(directory: Path, name: str) -> None:
    """A user's own files named like a run's: ``NAME.shards/`` with a file in it, ``NAME.lock``."""
    (directory / f"{name}.shards").mkdir(parents=True)
    (directory / f"{name}.shards" / "user-notes.txt").write_text("mine")
    (directory / f"{name}.lock").write_text("mine too")


def _rm(root: Path, name: str) -> int:
    return main(["catalog", "--catalog", str(root / "catalog"), "rm", name, "--yes"])


def test_rm_of_an_entry_whose_store_does_not_exist_keeps_the_neighbours(
    tmp_path: Path, capsys
) -> None:
    """Issue 33 (4): the entry pointed at a missing important.zarr; rm deleted important.shards/
    (with a user file) and important.lock. Now: the entry only, and each kept path said."""
    make_run(tmp_path, "mine")
    missing = tmp_path / "results" / "important.zarr"
    _neighbours(tmp_path / "results", "important")
    _point_at(tmp_path, "mine", str(missing))
    before = [f for f in files(tmp_path) if not f.startswith("catalog")]
    assert _rm(tmp_path, "mine") == 0
    out = capsys.readouterr().out
    assert f"{missing}: the store is gone; its catalog entry only is removed" in out
    assert f"{tmp_path / 'results' / 'important.shards'}: kept" in out
    assert f"{tmp_path / 'results' / 'important.lock'}: kept" in out
    assert [f for f in files(tmp_path) if not f.startswith("catalog")] == before
    assert (tmp_path / "results" / "important.shards" / "user-notes.txt").read_text() == "mine"
    assert not catalog.entry_path("mine", tmp_path / "catalog").exists()


def test_rm_of_a_missing_store_named_like_the_run_keeps_its_neighbours(
    tmp_path: Path, capsys
) -> None:
    store = make_run(tmp_path, "important")
    import shutil

    shutil.rmtree(store)
    shutil.rmtree(tmp_path / "results" / "important.shards")
    _neighbours(tmp_path / "results", "important")
    before = [f for f in files(tmp_path) if not f.startswith("catalog")]
    assert _rm(tmp_path, "important") == 0
    assert "kept, the store" in capsys.readouterr().out
    assert [f for f in files(tmp_path) if not f.startswith("catalog")] == before


@pytest.mark.parametrize("planted_name", ["important", "mine"])
def test_rm_refuses_a_same_hash_store_planted_elsewhere(
    tmp_path: Path, capsys, planted_name: str
) -> None:
    """A store of the same spec hash elsewhere (named otherwise, or named like the run but not
    the one the run created): nothing of it, nor beside it, is deleted; the entry is kept."""
    make_run(tmp_path, "mine")
    other = tmp_path / "other"
    planted = other / f"{planted_name}.zarr"
    run_store.create_root(planted, run_store.provenance("x = 1\n", "a" * 64, planted_name, 1))
    _neighbours(other, planted_name)
    _point_at(tmp_path, "mine", str(planted))
    before = files(tmp_path)
    assert _rm(tmp_path, "mine") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cascade: error:"), err
    assert f"kept {planted} and everything beside it" in err[0]
    assert ("named otherwise" if planted_name == "important" else "created") in err[0]
    assert files(tmp_path) == before


def test_rm_refuses_a_relative_store_path(tmp_path: Path, capsys, monkeypatch) -> None:
    """A relative store path is not resolved against the current directory (where the probe
    found and deleted someone else's run): refused, everything kept."""
    make_run(tmp_path, "mine")
    _point_at(tmp_path, "mine", "results/mine.zarr")
    monkeypatch.chdir(tmp_path)
    before = files(tmp_path)
    assert _rm(tmp_path, "mine") == 2
    err = capsys.readouterr().err
    assert "'results/mine.zarr', a relative path" in err and "kept everything" in err
    assert files(tmp_path) == before


def test_rm_refuses_a_store_replaced_by_a_link(tmp_path: Path, capsys) -> None:
    store = make_run(tmp_path, "mine")
    real = tmp_path / "elsewhere" / "mine.zarr"
    real.parent.mkdir()
    store.rename(real)
    store.symlink_to(real)
    before = files(tmp_path)
    assert _rm(tmp_path, "mine") == 2
    assert "symbolic link" in capsys.readouterr().err
    assert files(tmp_path) == before


def test_rm_keeps_a_shard_directory_holding_what_the_run_did_not_write(
    tmp_path: Path, capsys
) -> None:
    store = make_run(tmp_path, "mine")
    shards = tmp_path / "results" / "mine.shards"
    (shards / "user-notes.txt").write_text("mine")
    write_shard_file(shards / "st001-shard0000.npz", "f" * 64)  # another spec's
    assert _rm(tmp_path, "mine") == 0
    out = capsys.readouterr().out
    assert f"{shards}: kept, holds files that are not the run's shard files" in out
    assert "st001-shard0000.npz" in out and "user-notes.txt" in out
    assert not store.exists() and not (tmp_path / "results" / "mine.lock").exists()
    assert sorted(p.name for p in shards.iterdir()) == [
        "st000-shard0000.npz",
        "st001-shard0000.npz",
        "user-notes.txt",
    ]


def test_rm_removes_the_runs_leftovers_in_its_own_naming(tmp_path: Path, capsys) -> None:
    """Beside a store shown to be the run's: its lock file, leftover template and re-evaluation
    directories, the shard files' temporaries and the SLURM job logs go with it; a job-log
    directory holding something else stays."""
    from pipeline.store import lock, vocabulary

    store = make_run(tmp_path, "mine")
    lock.acquire(store).release()  # the lock file, as a run leaves it
    vocabulary.creating_path(store).mkdir()
    (vocabulary.reevaluation_path(store) / "new").mkdir(parents=True)
    (tmp_path / "results" / "mine.shards" / ".st000-shard0001.npz.tmp-123-abc").write_bytes(b"")
    jobs = tmp_path / "results" / "mine.jobs"
    jobs.mkdir()
    (jobs / "slurm-1.out").write_text("log")
    (jobs / "slurm-1.err").write_text("log")
    make_run(tmp_path, "keep")
    keep_jobs = tmp_path / "results" / "keep.jobs"
    keep_jobs.mkdir()
    (keep_jobs / "script.sh").write_text("mine")
    assert _rm(tmp_path, "mine") == 0
    assert not [f for f in files(tmp_path) if "mine" in f]
    assert _rm(tmp_path, "keep") == 0
    assert f"{keep_jobs}: kept, holds files that are not the run's job logs" in (
        capsys.readouterr().out
    )
    assert files(tmp_path) == [
        "catalog",
        "results",
        "results/keep.jobs",
        "results/keep.jobs/script.sh",
    ]
