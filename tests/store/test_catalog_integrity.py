"""The catalog is bound to its runs (issue 27): names stay inside the catalog, a name opens only
the store of its own spec, `catalog rm` never deletes a store someone holds, and the smaller
failure paths (a file as catalog, a full disk, a lost race for a name, a dead client's workers)
are one line and leave nothing behind."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.cli import main
from pipeline.store import catalog, catalog_removal, lock, run_store
from pipeline.sweep import runner, workspace
from pipeline.sweep.plan import make_plan
from pipeline.sweep.spec import parse_spec
from pipeline.sweep.tasks import OrphanedTaskError, execute
from tests.cli.test_catalog_rm import files, make_run
from tests.conftest import small_spec_text


def _one_error_line(capsys, *needles: str) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cascade: error:"), err
    for n in needles:
        assert n in err[0], (n, err[0])
    return err[0]


# ---------------------------------------------------------------- catalog rm takes the lock


def test_rm_is_refused_while_the_store_lock_is_held(tmp_path: Path, capsys) -> None:
    store = make_run(tmp_path, "busy")  # status "complete", as during a resumed run's checks
    before = files(tmp_path)
    cat = str(tmp_path / "catalog")
    with lock.acquire(store):
        before = files(tmp_path)
        assert main(["catalog", "--catalog", cat, "rm", "busy", "--yes"]) == 2
        _one_error_line(capsys, "in use by", f"pid {os.getpid()}", "not removed")
        assert files(tmp_path) == before
    # released: removed, its lock file with it
    assert main(["catalog", "--catalog", cat, "rm", "busy", "--yes"]) == 0
    assert files(tmp_path) == ["catalog", "results"]


def test_rm_is_refused_while_a_stopped_process_holds_the_lock(tmp_path: Path, capsys) -> None:
    store = make_run(tmp_path, "stopped")
    code = (
        "import sys, time; from pathlib import Path; from pipeline.store import lock; "
        f"held = lock.acquire(Path({str(store)!r})); print('held', flush=True); time.sleep(60)"
    )
    holder = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        os.kill(holder.pid, signal.SIGSTOP)
        before = files(tmp_path)
        assert (
            main(["catalog", "--catalog", str(tmp_path / "catalog"), "rm", "stopped", "--yes"]) == 2
        )
        _one_error_line(capsys, "in use by", f"pid {holder.pid}")
        assert files(tmp_path) == before and store.exists()
    finally:
        os.kill(holder.pid, signal.SIGKILL)
        holder.wait(timeout=30)
        if holder.stdout is not None:
            holder.stdout.close()


def test_rm_of_a_run_whose_directory_is_gone_creates_nothing(tmp_path: Path) -> None:
    import shutil

    store = make_run(tmp_path, "gone", results="deep/results")
    shutil.rmtree(tmp_path / "deep")
    catalog_removal.remove_run(catalog_removal.plan_removal("gone", tmp_path / "catalog"))
    assert not (tmp_path / "deep").exists() and not store.parent.exists()
    assert files(tmp_path) == ["catalog"]


def test_remove_run_takes_the_lock_even_after_the_plan_was_made(tmp_path: Path) -> None:
    """A run that starts between `rm`'s question and its answer is not deleted under it."""
    store = make_run(tmp_path, "late")
    plan = catalog_removal.plan_removal("late", tmp_path / "catalog")
    with lock.acquire(store), pytest.raises(catalog.CatalogError, match="in use by"):
        catalog_removal.remove_run(plan)
    assert store.exists() and catalog.entry_path("late", tmp_path / "catalog").exists()


# ---------------------------------------------------------------- names stay in the catalog


@pytest.mark.parametrize("name", ["../B/small", "/abs/small", "a/b", "..", ".hidden", ""])
@pytest.mark.parametrize("command", ["rm", "show", "verify"])
def test_catalog_names_cannot_leave_the_catalog(
    tmp_path: Path, capsys, monkeypatch, name: str, command: str
) -> None:
    (tmp_path / "A").mkdir()
    other = tmp_path / "B"
    store = make_run(other, "small")
    (other / "catalog").rename(tmp_path / "Bcat")  # catalog B is tmp/Bcat: ../Bcat/small
    name = name.replace("B/", "Bcat/")
    monkeypatch.setenv(catalog.ENV_VAR, str(tmp_path / "A"))
    monkeypatch.chdir(tmp_path / "A")
    before = files(tmp_path)
    argv = {
        "rm": ["catalog", "rm", name, "--yes"],
        "show": ["catalog", "show", name],
        "verify": ["verify", name],
    }[command]
    assert main(argv) == 2
    _one_error_line(capsys, "not a run name" if name else "")
    assert files(tmp_path) == before and store.exists()


def test_valid_names_are_those_a_spec_may_have() -> None:
    for ok in ("small", "paper-inner", "run_1.v2", "A"):
        assert catalog.check_name(ok) == ok
    for bad in ("../x", "x/y", "/x", ".x", "-x", "", "x y"):
        with pytest.raises(catalog.CatalogError, match="not a run name"):
            catalog.check_name(bad)


# ---------------------------------------------------------------- a name opens its own run


def _replace_by_link(tmp_path: Path) -> tuple[Path, Path]:
    store = make_run(tmp_path, "med", spec_hash="a" * 64)
    other = make_run(tmp_path, "else", spec_hash="b" * 64, results="other")
    import shutil

    shutil.rmtree(store)
    store.symlink_to(other, target_is_directory=True)
    return store, other


def test_a_store_replaced_by_a_link_to_another_run_is_refused(tmp_path: Path, capsys) -> None:
    _replace_by_link(tmp_path)
    cat = tmp_path / "catalog"
    assert main(["verify", "--catalog", str(cat), "med"]) == 2
    _one_error_line(capsys, "'med'", "a" * 12, "b" * 12)
    with pytest.raises(catalog.CatalogError, match="b" * 12):
        catalog.open_run("med", catalog_dir=cat)


def test_a_link_to_a_store_of_the_same_spec_is_refused_too(tmp_path: Path) -> None:
    store = make_run(tmp_path, "med", spec_hash="a" * 64)
    copy = tmp_path / "copy.zarr"
    store.rename(copy)
    store.symlink_to(copy, target_is_directory=True)
    with pytest.raises(catalog.CatalogError, match="symbolic link"):
        catalog.resolve_store("med", tmp_path / "catalog")


def test_a_store_replaced_by_another_spec_is_refused(tmp_path: Path) -> None:
    store = make_run(tmp_path, "med", spec_hash="a" * 64)
    other = make_run(tmp_path, "else", spec_hash="b" * 64, results="other")
    import shutil

    shutil.rmtree(store)
    shutil.copytree(other, store)
    with pytest.raises(catalog.CatalogError, match="holds spec hash bbbbbbbbbbbb"):
        catalog.resolve_store("med", tmp_path / "catalog")
    assert catalog.resolve_store(str(store)) == store  # by path: the store is what it is


# ---------------------------------------------------------------- the smaller failure paths


def test_a_file_as_catalog_is_refused_before_anything_is_created(tmp_path: Path, capsys) -> None:
    not_a_dir = tmp_path / "catalog.txt"
    not_a_dir.write_text("")
    assert main(["catalog", "--catalog", str(not_a_dir), "list"]) == 2
    _one_error_line(capsys, str(not_a_dir), "must be a directory")
    spec = tmp_path / "s.toml"
    spec.write_text(small_spec_text(name="s", levels=6, prune=4, cascades=8, shards=2))
    before = files(tmp_path)
    status = main(["run", str(spec), "--store", str(tmp_path / "r"), "--catalog", str(not_a_dir)])
    assert status == 2
    _one_error_line(capsys, "must be a directory")
    assert files(tmp_path) == before  # no lock, no store directory


def test_argument_errors_of_subcommands_start_like_every_other_error(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["run"])
    assert exc.value.code == 2
    line = _one_error_line(capsys)
    assert "cascade run --help" in line


def test_a_full_disk_leaves_no_template(tmp_path: Path, monkeypatch) -> None:
    plan = make_plan(parse_spec(small_spec_text(name="full", levels=6, prune=4, cascades=8)))
    store = tmp_path / "r" / "full.zarr"

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(workspace.results, "create_results", full)
    with pytest.raises(OSError, match="No space"):
        workspace.prepare_store(plan, store, tmp_path / "c")
    assert files(tmp_path / "r") == []  # neither the store nor `.full.zarr.creating`


def test_a_full_disk_while_registering_names_the_catalog_entry(tmp_path: Path, monkeypatch) -> None:
    def full(self, *args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")  # (no file name, as on close)

    entry = catalog.CatalogEntry(
        "x", "a" * 64, "exact", (catalog.CatalogRun("/s.zarr", "complete", "", "", "0"),)
    )
    monkeypatch.setattr(Path, "write_text", full)
    with pytest.raises(OSError) as exc:
        catalog.write_entry(entry, tmp_path / "cat")
    assert exc.value.filename == str(tmp_path / "cat" / "x.toml")
    assert files(tmp_path / "cat") == []


def test_the_loser_of_a_race_for_a_name_leaves_nothing(tmp_path: Path, monkeypatch) -> None:
    """Two runs of one name and two specs into two stores, both past the read-only checks:
    the one that registers second must not leave its template behind."""
    spec = parse_spec(small_spec_text(name="race", levels=6, prune=4, cascades=8, shards=2))
    cat = tmp_path / "c"
    winner = catalog.CatalogRun(str(tmp_path / "w" / "race.zarr"), "running", "", "", "0")
    catalog.register_run("race", "f" * 64, "montecarlo", winner, cat)
    # as if the winner registered after this run's read-only checks had passed
    monkeypatch.setattr(workspace, "check_store", lambda *a: None)
    store = (tmp_path / "r" / "race.zarr").resolve()
    with pytest.raises(catalog.CatalogError, match="another spec"):
        runner._run_locked(
            make_plan(spec), store, store.with_suffix(".shards"), cat, None, lambda e: None,
            False, True, None,
        )  # type: ignore[arg-type]  # fmt: skip  # (fails before the client or warmup is used)
    assert files(tmp_path / "r") == []
    assert catalog.read_entry("race", cat).spec_hash == "f" * 64


def test_a_dead_clients_workers_write_nothing(tmp_path: Path) -> None:
    spec = parse_spec(small_spec_text(name="orphan", levels=6, prune=4, cascades=8, shards=2))
    task = make_plan(spec).shard_tasks[0]
    store, work = tmp_path / "orphan.zarr", tmp_path / "orphan.shards"
    ws = workspace.Workspace(str(store), str(work), spec.spec_hash)
    with lock.acquire(store):  # the client is alive: the task runs
        assert execute(task, ws).ran
    (work / f"{task.key.name}.npz").unlink()
    # a client that took the lock and was killed (its lock file stays, naming a dead process)
    code = (
        "import os; from pathlib import Path; from pipeline.store import lock; "
        f"lock.acquire(Path({str(store)!r})); os.kill(os.getpid(), 9)"
    )
    subprocess.run([sys.executable, "-c", code], timeout=120)
    assert lock.holder_is_gone(store)
    with pytest.raises(OrphanedTaskError, match="no `cascade run` holds"):
        execute(task, ws)
    assert not any(work.iterdir())
    # a holder on another host is never taken for dead (its locks may not be visible here)
    record = json.loads(lock.lock_path(store).read_text())
    lock.lock_path(store).write_text(json.dumps({**record, "host": "elsewhere"}))
    assert not lock.holder_is_gone(store)


def test_truncated_root_metadata_is_one_line(tmp_path: Path, capsys) -> None:
    store = make_run(tmp_path, "trunc")
    meta = store / "zarr.json"
    meta.write_bytes(meta.read_bytes()[:40])
    assert main(["verify", str(store)]) == 2
    _one_error_line(capsys, str(meta), "cannot be read")
    with pytest.raises(run_store.RunStoreError, match="cannot be read"):
        run_store.read_attrs(store)


# ---------------------------------------------------------------- issue 33 (12): smaller


def test_an_entry_with_fields_that_are_not_strings_is_named_not_listed(
    tmp_path: Path, capsys
) -> None:
    make_run(tmp_path, "good")
    cat = tmp_path / "catalog"
    text = catalog.entry_path("good", cat).read_text()
    (cat / "odd.toml").write_text(
        text.replace('name = "good"', 'name = "odd"').replace('status = "complete"', "status = 5")
    )
    (cat / "table.toml").write_text(
        text.replace('name = "good"', 'name = "table"').replace("[[runs]]", "runs = [1]\n[x]")
    )
    assert main(["catalog", "--catalog", str(cat), "list"]) == 0
    out, err = capsys.readouterr()
    assert "good" in out and "odd" not in out and "table" not in out
    assert f"{cat / 'odd.toml'}: runs[0].status is an int (5): must be quoted strings" in err
    assert f"{cat / 'table.toml'}: " in err
    assert main(["catalog", "--catalog", str(cat), "rm", "odd", "--yes"]) == 2
    _one_error_line(capsys, "odd.toml", "runs[0].status is an int")


def test_a_read_only_catalog_refuses_the_run_before_its_lock_file(
    tmp_path: Path, capsys, monkeypatch
) -> None:
    """`cascade run --catalog RO` left results/NAME.lock (and results/) behind."""
    spec = tmp_path / "rel.toml"
    spec.write_text(small_spec_text(name="rel", levels=6, prune=4, cascades=8, shards=2))
    ro = tmp_path / "ro-catalog"

    def read_only(directory: object = None) -> None:
        raise OSError(errno.EROFS, "Read-only file system", str(ro))

    monkeypatch.setattr(catalog, "check_writable", read_only)
    argv = ["run", str(spec), "--store", str(tmp_path / "results"), "--catalog", str(ro)]
    assert main(argv) == 1
    _one_error_line(capsys, str(ro), "Read-only file system")
    assert files(tmp_path) == ["rel.toml"]


# ---------------------------------------------------------------- readers hold the store shared


def test_a_reader_holds_the_store_against_rm_and_writers_and_says_who(
    tmp_path: Path, capsys
) -> None:
    store = make_run(tmp_path, "read")
    cat = str(tmp_path / "catalog")
    reader = lock.acquire_shared(store)
    assert reader is not None and reader.shared
    second = lock.acquire_shared(store)  # readers share it
    assert second is not None
    second.release()
    assert not lock.is_held(store)  # "running" means a writer: readers do not make it so
    assert [r.pid for r in lock.readers_of(store)] == [os.getpid()]
    before = files(tmp_path)
    assert main(["catalog", "--catalog", cat, "rm", "read", "--yes"]) == 2
    _one_error_line(capsys, "being read by", f"pid {os.getpid()}", "not removed")
    with pytest.raises(lock.StoreLockedError, match=f"being read by pid {os.getpid()}"):
        lock.acquire(store)  # a writer (run, reevaluate) is refused too
    # a plan made before the reader came is refused when it is carried out
    reader.release()
    plan = catalog_removal.plan_removal("read", cat)
    reader = lock.acquire_shared(store)
    with pytest.raises(catalog.CatalogError, match="being read by"):
        catalog_removal.remove_run(plan)
    assert files(tmp_path) == before
    reader.release()  # closed: the record it left does not count any more
    assert lock.readers_of(store) == []
    assert main(["catalog", "--catalog", cat, "rm", "read", "--yes"]) == 0
    assert files(tmp_path) == ["catalog", "results"]


def test_a_reader_this_process_dropped_does_not_hold_off_its_writer(tmp_path: Path) -> None:
    """A dropped tree of open_run keeps its shared lock until the garbage collector frees it
    (a DataTree is a reference cycle); a writer of the same process found it held and refused
    (a flaky re-run after ``open_run(store).children`` in tests/e2e/test_reliability.py)."""
    import gc
    import weakref

    store = make_run(tmp_path, "dropped")

    class Tree:  # a reference cycle holding the reader, released when finalized
        def __init__(self) -> None:
            self.me = self

    def open_dropped_reader() -> None:
        tree = Tree()
        reader = lock.acquire_shared(store)
        assert reader is not None
        weakref.finalize(tree, reader.release)

    gc.disable()
    try:
        open_dropped_reader()
        assert [r.pid for r in lock.readers_of(store)] == [os.getpid()]  # not freed yet
        with lock.acquire(store) as writer:
            assert writer.held
        kept = lock.acquire_shared(store)  # a reader still referenced still refuses the writer
        with pytest.raises(lock.StoreLockedError, match=f"being read by pid {os.getpid()}"):
            lock.acquire(store)
        assert kept is not None
        kept.release()
    finally:
        gc.enable()


def test_a_reader_never_waits_for_nor_disturbs_a_writer(tmp_path: Path) -> None:
    store = make_run(tmp_path, "busy")
    with lock.acquire(store) as writer:
        assert lock.acquire_shared(store) is None  # reads on without a lock
        assert lock.is_held(store) and writer.held
        holder = lock.read_holder(lock.lock_path(store))
        assert holder is not None and holder.pid == os.getpid() and not holder.shared
    # the writer's record replaces the readers' when it takes the lock
    reader = lock.acquire_shared(store)
    assert reader is not None
    reader.release()
    with lock.acquire(store):
        assert not [r for r in lock._records(lock.lock_path(store)) if r.shared]


def test_a_reader_of_a_missing_store_creates_no_lock_file(tmp_path: Path) -> None:
    assert lock.acquire_shared(tmp_path / "none.zarr") is None
    assert list(tmp_path.iterdir()) == []


def test_verify_holds_the_store_while_it_checks(tmp_path: Path, capsys, monkeypatch) -> None:
    """rm proceeded while `cascade verify` read the store (issue 33, 5)."""
    from pipeline.store import verification

    make_run(tmp_path, "checked")
    cat = str(tmp_path / "catalog")
    seen: list[int] = []
    original = verification.verify_run_store

    def verify_and_try_rm(store: Path, *, quick: bool = False) -> object:
        seen.append(main(["catalog", "--catalog", cat, "rm", "checked", "--yes"]))
        return original(store, quick=quick)

    monkeypatch.setattr(verification, "verify_run_store", verify_and_try_rm)
    main(["verify", "checked", "--catalog", cat])
    assert seen == [2]
    assert "being read by" in capsys.readouterr().err
    assert catalog.entry_path("checked", cat).exists()
