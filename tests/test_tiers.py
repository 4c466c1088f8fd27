"""The tier rules of tests/tiers.py (tests/README.md): which markers a test gets, and the guard
that fails a test outside the process-starting tiers that starts a process."""

from __future__ import annotations

import subprocess
import sys
import threading
from pathlib import Path

import pytest

from tests import tiers


def test_fixtures_give_the_cluster_browser_and_slurm_markers() -> None:
    assert tiers.tier_markers("store/test_x.py", ["tmp_path", "dask_client"], "t") == {"cluster"}
    assert tiers.tier_markers("sweep/test_x.py", ["cluster_reference"], "t") == {"cluster"}
    assert tiers.tier_markers("figures/test_x.py", ["browser", "chromium"], "t") == {"browser"}
    assert tiers.tier_markers("cli/test_x.py", ["slurm"], "t") == {"slurm", "process"}
    # (s3_bucket is built on s3_server: pytest's closure lists both)
    s3 = ["s3_bucket", "s3_server"]
    assert tiers.tier_markers("store/test_x.py", s3, "t") == {"s3", "process"}


def test_an_in_process_cluster_and_plain_fixtures_give_no_marker() -> None:
    in_process = ["figure_runs", "dask_inproc"]
    assert tiers.tier_markers("figures/test_x.py", in_process, "t") == set()
    assert tiers.tier_markers("model/test_x.py", ["tmp_path", "capsys"], "t") == set()


def test_folders_files_and_the_process_table_give_their_markers() -> None:
    assert tiers.tier_markers("e2e/test_anything.py", [], "t") == {"process"}
    assert tiers.tier_markers("e2e/test_slurm.py", [], "t") == {"process", "slurm"}
    assert tiers.tier_markers("e2e/test_golden.py", [], "t") == {"process", "golden"}
    assert tiers.tier_markers("model/test_paper_inner_golden.py", [], "t") == {"golden"}
    listed = sorted(tiers.PROCESS_TESTS["cli/test_cli.py"])[0]
    assert tiers.tier_markers("cli/test_cli.py", [], listed) == {"process"}
    assert tiers.tier_markers("cli/test_cli.py", [], "test_not_listed") == set()
    # the same name in another file is not the listed test
    assert tiers.tier_markers("cli/test_other.py", [], listed) == set()


def test_the_fast_tier_excludes_every_heavy_marker() -> None:
    assert set(tiers.SPAWNING) <= set(tiers.HEAVY)
    for marker in tiers.HEAVY:
        assert marker in tiers.FAST
    assert tiers.FAST.startswith("not (")


def test_make_test_fast_runs_the_same_marker_expression() -> None:
    makefile = (Path(__file__).resolve().parents[1] / "Makefile").read_text()
    line = next(ln for ln in makefile.splitlines() if ln.startswith("FAST_TIER :="))
    assert line.split(":=", 1)[1].strip() == tiers.FAST
    assert '-m "$(FAST_TIER)"' in makefile


def test_every_tier_marker_is_registered(pytestconfig) -> None:
    registered = {line.split(":", 1)[0] for line in pytestconfig.getini("markers")}
    assert set(tiers.HEAVY) <= registered


def test_collection_applied_the_markers_to_this_session(request) -> None:
    """The hook ran on this very session: the table's tests carry ``process``, a test that uses
    the session cluster carries ``cluster`` (read from the collected items)."""
    items = {item.nodeid: item for item in request.session.items}
    guard_test = "tests/test_tiers.py::test_the_guard_fails_an_unmarked_test_that_starts_a_process"
    if guard_test in items:  # (not when deselected, e.g. in the fast tier)
        assert items[guard_test].get_closest_marker("process") is not None
    assert request.node.get_closest_marker("process") is None
    assert request.node.get_closest_marker("cluster") is None


def test_quick_programs_are_git_fc_list_ldconfig_uname_and_a_bash_syntax_check() -> None:
    assert tiers.is_quick(["git", "rev-parse", "HEAD"])
    assert tiers.is_quick(["/usr/bin/fc-list"])
    assert tiers.is_quick(["/sbin/ldconfig", "-p"])
    assert tiers.is_quick(["uname", "-p"])
    assert tiers.is_quick(["bash", "-n"])
    assert not tiers.is_quick(["bash", "-c", "sleep 1"])
    assert not tiers.is_quick([sys.executable, "-c", "pass"])
    assert not tiers.is_quick(["cascade", "run", "x.toml"])
    assert not tiers.is_quick([])


def test_the_verdict_names_the_process_and_the_fix() -> None:
    assert tiers.spawn_verdict(set(), []) is None
    for marker in tiers.SPAWNING:
        assert tiers.spawn_verdict({marker}, ["python -c pass"]) is None
    verdict = tiers.spawn_verdict({"golden", "slow"}, ["python -c pass"])
    assert verdict is not None
    assert "python -c pass" in verdict and "PROCESS_TESTS" in verdict


def test_the_recorder_sees_subprocesses_of_any_thread_and_not_quick_ones() -> None:
    with tiers.recording() as started:
        subprocess.run(["git", "--version"], capture_output=True, check=True)
    assert started == []
    with tiers.recording() as started:
        thread = threading.Thread(target=subprocess.run, args=(["true"],))
        thread.start()
        thread.join()
    assert started == ["true"]


class _Item:
    """What the guard reads of a test item: its markers."""

    def __init__(self, *markers: str) -> None:
        self.markers = [getattr(pytest.mark, m).mark for m in markers]

    def iter_markers(self):
        return iter(self.markers)


def _start(how: str) -> None:
    if how == "subprocess":
        subprocess.run(["true"], check=True)
    else:
        import multiprocessing

        proc = multiprocessing.get_context("spawn").Process(target=int)
        proc.start()
        proc.join()
        assert proc.exitcode == 0


@pytest.mark.parametrize("how", ["subprocess", "multiprocessing"])
def test_the_guard_fails_an_unmarked_test_that_starts_a_process(how) -> None:
    """The hooks' wrapper (tests/tiers.py ``_guarded``) around a phase that starts a process:
    an unmarked test fails with the verdict, a ``process`` one does not. (This test is in
    PROCESS_TESTS, so the real guard around it lets it start them.)"""
    guard = tiers._guarded(_Item("golden"))
    next(guard)  # the phase begins
    _start(how)
    with pytest.raises(pytest.fail.Exception, match="PROCESS_TESTS"):
        guard.send(None)  # the phase ends

    guard = tiers._guarded(_Item("process"))
    next(guard)
    _start(how)
    with pytest.raises(StopIteration):
        guard.send(None)

    guard = tiers._guarded(_Item())
    next(guard)  # a phase that starts nothing
    with pytest.raises(StopIteration):
        guard.send(None)
