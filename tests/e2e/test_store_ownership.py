"""Issue 33 (5, 6) with real processes: a process reading a run holds it against `catalog rm`
(shared lock), and a `cascade reevaluate` killed (SIGKILL) at any step of its swap leaves the
old or the new results whole, consistent metadata and a truthful catalog status."""

from __future__ import annotations

import gc
import os
import shutil
import signal
import subprocess
import sys
import threading
import warnings
from pathlib import Path

import numpy as np
import pytest
import zarr

import pipeline
from pipeline.cli import main
from pipeline.model.forming import EVALUATION_VERSION
from pipeline.store import catalog, imf_swap, lock, run_store, vocabulary
from pipeline.sweep.reuse import reevaluate_store
from tests.golden import store_digest
from tests.sweep.test_reevaluate import _as_version_1

CASCADE = str(Path(sys.executable).with_name("cascade"))


def _register(store: Path, cat: Path) -> None:
    """Register ``store`` (a copy of a finished run) in catalog ``cat`` as `cascade run` does."""
    attrs = run_store.read_attrs(store)
    run = catalog.CatalogRun(
        str(store), str(attrs["status"]), str(attrs["created"]), str(attrs["finished"]), "0"
    )
    catalog.register_run(str(attrs["name"]), str(attrs["spec_hash"]), "exact", run, cat)


@pytest.fixture
def registered(figure_runs, tmp_path) -> Path:
    """A finished exact run copied into ``tmp_path/results`` and registered in
    ``tmp_path/catalog``."""
    store = tmp_path / "results" / "fig-exact.zarr"
    store.parent.mkdir()
    shutil.copytree(figure_runs["exact"], store)
    _register(store, tmp_path / "catalog")
    return store


# ---------------------------------------------------------------- readers hold the store

READER = """
import sys, pipeline
from pipeline.store.reader import open_reader
if sys.argv[1] == "open_run":
    held = pipeline.open_run(sys.argv[2])
    total = lambda: float(held["imf"]["I_P"].sum())
else:
    held = open_reader(sys.argv[2])
    total = lambda: float(held.results()["I_P"].sum())
print("open", total(), flush=True)
sys.stdin.readline()
print("sum", total(), flush=True)
held.close()
print("closed", flush=True)
sys.stdin.readline()
"""


@pytest.mark.parametrize("how", ["open_run", "reader"])
def test_rm_is_refused_while_another_process_reads_the_run(
    registered: Path, tmp_path: Path, capsys, how: str
) -> None:
    """Issue 33 (5): a process holding open_run(store) read counts.sum() == 0 after rm."""
    cat = str(tmp_path / "catalog")
    proc = subprocess.Popen(
        [sys.executable, "-c", READER, how, str(registered)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdin is not None and proc.stdout is not None
    try:
        first = proc.stdout.readline().split()
        assert first[0] == "open" and float(first[1]) > 0, first
        assert main(["catalog", "--catalog", cat, "rm", "fig-exact", "--yes"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("cascade: error:"), err
        assert f"being read by pid {proc.pid} on host" in err[0] and "not removed" in err[0]
        # a writer is refused the same way (reevaluate rewrites the results under a reader)
        assert main(["reevaluate", str(registered)]) == 2
        assert f"being read by pid {proc.pid}" in capsys.readouterr().err
        proc.stdin.write("\n")
        proc.stdin.flush()
        again = proc.stdout.readline().split()
        assert again == ["sum", first[1]]  # still there, unchanged
        assert proc.stdout.readline().strip() == "closed"
        # closed (the process still alive): nothing holds the store any more
        assert main(["catalog", "--catalog", cat, "rm", "fig-exact", "--yes"]) == 0
        assert not registered.exists()
    finally:
        proc.kill()
        proc.wait(timeout=30)
        proc.stdin.close()
        proc.stdout.close()


def test_open_run_holds_the_store_until_closed_or_collected(registered: Path) -> None:
    tree = pipeline.open_run(str(registered))
    with pytest.raises(lock.StoreLockedError, match=f"being read by pid {os.getpid()}"):
        lock.acquire(registered)
    del tree
    gc.collect()
    lock.acquire(registered).release()
    tree = pipeline.open_run(str(registered))
    tree.close()
    lock.acquire(registered).release()
    # while a writer holds it, a reader reads without the lock and leaves the writer alone
    with lock.acquire(registered) as writer:
        tree = pipeline.open_run(str(registered))
        assert float(tree["imf"]["I_P"].sum()) > 0 and writer.held and lock.is_held(registered)
        tree.close()
        assert lock.is_held(registered)


# ---------------------------------------------------------------- atomic re-evaluation


def _imf_digest(store: Path) -> dict[str, str]:
    return store_digest(store, groups=("imf",))["imf"]


@pytest.fixture(scope="module")
def versions(figure_runs, tmp_path_factory) -> tuple[dict[str, str], dict[str, str]]:
    """``(digest of a version-1 store's imf, digest after an undisturbed reevaluation)``."""
    d = tmp_path_factory.mktemp("versions")
    old = _as_version_1(Path(figure_runs["exact"]), d)
    before = _imf_digest(old)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        reevaluate_store(old)
    return before, _imf_digest(old)


def _kill_reevaluate_at(store: Path, step: str) -> None:
    """Run `cascade reevaluate STORE` in a real process, SIGKILL it once it stops at ``step``."""
    env = dict(os.environ, **{imf_swap.PAUSE_ENV: step})
    proc = subprocess.Popen(
        [CASCADE, "reevaluate", str(store)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    watchdog = threading.Timer(300, proc.kill)
    watchdog.start()
    try:
        assert proc.stderr is not None
        seen = []
        for line in proc.stderr:
            seen.append(line)
            if f"paused at {step}" in line:
                break
        else:
            pytest.fail(f"reevaluate never reached {step}: {''.join(seen)}")
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        watchdog.cancel()
        proc.kill()
        proc.wait(timeout=30)
        if proc.stderr is not None:
            proc.stderr.close()


def _consolidated_matches(store: Path) -> None:
    """The root's consolidated copy of the imf group says what the group itself says."""
    live = zarr.open_group(str(store), mode="r", use_consolidated=False)["imf"]
    copy = zarr.open_group(str(store), mode="r", use_consolidated=True)["imf"]
    assert dict(copy.attrs) == dict(live.attrs)
    assert sorted(n for n, _ in copy.arrays()) == sorted(n for n, _ in live.arrays())


# step -> (whose results a reader finds afterwards, the `catalog list` note before recovery,
# the first reader after the kill: it finishes or rolls back the swap)
STEPS = {
    "written": ("old", "re-evaluation interrupted: old results kept", "open_run"),
    "committed": ("new", "re-evaluation interrupted: finished on next open", "verify"),
    "aside:imf": ("new", "re-evaluation interrupted: finished on next open", "report"),
    "aside:integrity/imf_checksum": (
        "new",
        "re-evaluation interrupted: finished on next open",
        "open_run",
    ),
    "swapped": ("new", "re-evaluation interrupted: finished on next open", "verify"),
    "consolidated": ("new", "re-evaluation interrupted: finished on next open", "open_run"),
}


@pytest.mark.parametrize("step", list(STEPS))
def test_a_reevaluation_killed_at_any_step_leaves_old_or_new_results(
    figure_runs, tmp_path: Path, capsys, versions, step: str
) -> None:
    """Issue 33 (6): SIGKILL during reevaluate left imf half rebuilt while catalog list said
    complete, and report failed on "No group found"."""
    whose, note, first_reader = STEPS[step]
    (tmp_path / "results").mkdir()
    store = _as_version_1(Path(figure_runs["exact"]), tmp_path / "results")
    cat = tmp_path / "catalog"
    _register(store, cat)
    _kill_reevaluate_at(store, step)
    assert imf_swap.state(store) == ("uncommitted" if step == "written" else "committed")
    assert main(["catalog", "--catalog", str(cat), "list"]) == 0
    listing = capsys.readouterr().out
    assert f"complete ({note}" in listing, listing
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # (version 1: "reevaluate" said)
        if first_reader == "open_run":
            tree = pipeline.open_run(str(store))
            assert float(np.asarray(tree["imf"]["I_P"].sum())) > 0
            tree.close()
        elif first_reader == "verify":
            assert main(["verify", str(store)]) == 0, capsys.readouterr()
        else:
            out = tmp_path / "report.html"
            assert main(["report", str(store), "-o", str(out)]) == 0, capsys.readouterr()
            assert out.stat().st_size > 0
        assert imf_swap.state(store) is None  # finished or rolled back
        assert not vocabulary.reevaluation_path(store).exists()
        old, new = versions
        assert _imf_digest(store) == (old if whose == "old" else new)
        _consolidated_matches(store)
        assert main(["verify", str(store)]) == 0
        tree = pipeline.open_run(str(store))
        expected = 1 if whose == "old" else EVALUATION_VERSION
        assert int(tree["imf"].attrs.get("evaluation_version", 1)) == expected
        tree.close()
    assert main(["catalog", "--catalog", str(cat), "list"]) == 0
    listing = capsys.readouterr().out
    assert "interrupted" not in listing and "complete" in listing
    if whose == "new":  # the root records the re-evaluation once, whatever step it was killed at
        history = run_store.read_attrs(store)["reevaluations"]
        assert len(history) == 1 and history[0]["to_evaluation_version"] == EVALUATION_VERSION
