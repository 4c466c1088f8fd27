"""The test tiers (tests/README.md): markers applied at collection from the fixtures a test uses,
its folder and the tables below, and a guard that fails a test without a process-starting marker
that starts a process anyway, so the fast tier (``make test-fast``) stays free of them.

The hooks are installed by tests/conftest.py. The rules are pure functions
(:func:`tier_markers`, :func:`spawn_verdict`), tested in tests/test_tiers.py.
"""

from __future__ import annotations

import multiprocessing.process
import os
import subprocess
import threading
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

# ------------------------------------------------------------------------------ the rules

#: Every marker of a tier; the fast tier is the tests with none of them (make test-fast).
HEAVY = ("cluster", "process", "browser", "slurm", "golden", "slow")
#: Markers whose tests may start processes (a Dask cluster's workers count).
SPAWNING = ("cluster", "process", "browser", "slurm")
#: The fast tier's marker expression (the Makefile's test-fast uses the same).
FAST = "not (" + " or ".join(HEAVY) + ")"

#: Fixtures that bring a Dask cluster with worker processes (tests/conftest.py). Pytest's
#: ``fixturenames`` is the closure, so a fixture built on one of these counts too.
CLUSTER_FIXTURES = frozenset({"dask_client", "cluster_reference"})
#: Fixtures that start a SLURM node (munged, slurmctld, slurmd).
SLURM_FIXTURES = frozenset({"slurm"})
#: Fixtures that start the S3-compatible server (tests/s3_server.py: SeaweedFS's ``weed``).
S3_FIXTURES = frozenset({"s3_server", "s3_own_server"})
#: Fixtures that give the headless Chromium (tests/chromium.py).
BROWSER_FIXTURES = frozenset({"chromium"})
#: Folders (under tests/) whose every test is ``process``: end-to-end tests run ``cascade`` and
#: Dask's scheduler and workers as real processes.
PROCESS_FOLDERS = ("e2e",)
#: Files whose every test is ``slurm`` (paths under tests/).
SLURM_FILES = frozenset({"e2e/test_slurm.py"})
#: Files that compare a full computation with recorded reference data in tests/data.
GOLDEN_FILES = frozenset({"e2e/test_golden.py", "model/test_paper_inner_golden.py"})

#: Tests outside PROCESS_FOLDERS that start a process (a fresh interpreter, ``cascade`` as the
#: console script, a notebook kernel, a lock holder, ...): file under tests/ -> test functions.
#: The guard fails a test that starts one without being here (or having another SPAWNING
#: marker), so a missing entry cannot go unnoticed; an entry naming no function of its file is
#: a collection error.
PROCESS_TESTS: dict[str, frozenset[str]] = {
    "cli/test_cli.py": frozenset(
        {"test_bad_spec_is_one_line_exit_2_and_writes_nothing", "test_run_summary_and_catalog"}
    ),
    "cli/test_cli_help.py": frozenset(
        {
            "test_version_prints_package_version_and_git_revision",
            "test_python_dash_m_pipeline_cli_is_the_cascade_command",
        }
    ),
    "cli/test_input_errors.py": frozenset({"test_validate_into_a_closed_pipe_exits_quietly"}),
    "docs/test_readme_table.py": frozenset({"test_check_mode_exit_status"}),
    "figures/test_figure_fonts.py": frozenset(
        {"test_mathtext_figures_are_quiet_with_a_fresh_and_with_a_stale_font_cache"}
    ),
    "figures/test_figures.py": frozenset({"test_library_uses_no_pyplot"}),
    "figures/test_figures_tour.py": frozenset(
        {"test_tour_notebook_executes_and_its_answers_match_the_run"}
    ),
    "model/test_concentration_query.py": frozenset({"test_cli_json", "test_cli_bad_arguments"}),
    "model/test_drag.py": frozenset({"test_model_modules_import_pure"}),
    "packaging/test_deployment.py": frozenset(
        {"test_the_tls_variant_serves_the_dashboard_over_https"}
    ),
    "packaging/test_layers.py": frozenset(
        {
            "test_importing_the_model_loads_no_storage_or_scheduler_and_prints_nothing",
            "test_validating_a_spec_does_not_load_numba",
            "test_the_numba_free_check_can_fail",
        }
    ),
    "packaging/test_packaging.py": frozenset(
        {"test_install_heartbeat_prints_without_a_terminal", "test_stale_lock_fails_with_one_line"}
    ),
    "packaging/test_provenance.py": frozenset({"test_provenance_imports_nothing_of_the_package"}),
    "store/test_catalog_integrity.py": frozenset(
        {
            "test_rm_is_refused_while_a_stopped_process_holds_the_lock",
            "test_a_dead_clients_workers_write_nothing",
        }
    ),
    "packaging/test_install_selection.py": frozenset(
        {
            "test_each_target_installs_its_own_selection",
            "test_a_selection_is_installed_once_per_lock",
            "test_the_report_is_redrawn_when_the_explorer_appears",
        }
    ),
    "packaging/test_next_steps.py": frozenset(
        {
            "test_the_readme_gives_the_same_next_steps_and_two_quickstart_commands",
        }
    ),
    "store/test_vocabulary.py": frozenset({"test_names_does_not_load_numpy"}),
    "sweep/test_cost.py": frozenset({"test_validate_prints_the_cost_without_loading_numba"}),
    "sweep/test_spec_model.py": frozenset({"test_cli_reports_a_bad_model_value_in_one_line"}),
    "sweep/test_worker_memory.py": frozenset({"test_glibc_takes_the_settings_once_per_process"}),
    "sweep/test_job_submission.py": frozenset(
        {
            "test_a_refusal_records_the_commands_stderr_as_one_line",
            "test_a_missing_command_is_the_environments_failure",
            "test_a_hung_command_and_its_children_are_killed_after_the_timeout",
            "test_after_start_up_a_failure_is_logged_and_the_next_round_tries_again",
        }
    ),
    "sweep/test_spec_nebula_law.py": frozenset(
        {
            "test_cascade_validate_exits_2_naming_the_key",
            "test_cascade_validate_shows_the_region_and_the_law",
        }
    ),
    "test_tiers.py": frozenset(
        {
            "test_the_recorder_sees_subprocesses_of_any_thread_and_not_quick_ones",
            "test_the_guard_fails_an_unmarked_test_that_starts_a_process",
        }
    ),
}

#: Programs a test may start in any tier: each returns in milliseconds (git for the code
#: version every store records and for the tracked files; fontconfig's listing for matplotlib;
#: ldconfig for ctypes' library lookup, e.g. libc for the workers' mallopt; uname for Python's
#: platform.processor(), which a library calls once per process).
QUICK_PROGRAMS = frozenset({"git", "fc-list", "ldconfig", "uname"})


def tier_markers(rel: str, fixturenames: Iterable[str], name: str) -> set[str]:
    """The tier markers of the test function ``name`` in ``rel`` (its path under tests/, with
    ``/``) that uses ``fixturenames``."""
    fixtures = set(fixturenames)
    found = set()
    if fixtures & CLUSTER_FIXTURES:
        found.add("cluster")
    if fixtures & SLURM_FIXTURES or rel in SLURM_FILES:
        found |= {"slurm", "process"}
    if fixtures & BROWSER_FIXTURES:
        found.add("browser")
    if fixtures & S3_FIXTURES:
        # (``process`` keeps it out of the fast tier; ``s3`` selects the object-storage tests)
        found |= {"s3", "process"}
    if rel.split("/", 1)[0] in PROCESS_FOLDERS or name in PROCESS_TESTS.get(rel, ()):
        found.add("process")
    if rel in GOLDEN_FILES:
        found.add("golden")
    return found


def is_quick(argv: list[str]) -> bool:
    """Whether ``argv`` is a program of :data:`QUICK_PROGRAMS`, or ``bash -n`` (a syntax check
    that runs nothing)."""
    if not argv:
        return False
    program = os.path.basename(str(argv[0]))
    return program in QUICK_PROGRAMS or (program == "bash" and list(argv[1:2]) == ["-n"])


def spawn_verdict(markers: Iterable[str], started: list[str]) -> str | None:
    """Why a test with ``markers`` that started ``started`` breaks the tiers, or None."""
    if not started or set(markers) & set(SPAWNING):
        return None
    listed = "; ".join(started[:3]) + (
        f" (and {len(started) - 3} more)" if len(started) > 3 else ""
    )
    return (
        f"this test started {len(started)} process(es) ({listed}) but has none of the markers "
        f"{', '.join(SPAWNING)}: add it to PROCESS_TESTS in tests/tiers.py (or use a fixture "
        "that marks it; tests/README.md), so that the fast tier stays free of process starts"
    )


# ------------------------------------------------------------------------------ the recorder

_lock = threading.Lock()
_recording: list[str] | None = None
_installed = False


def _note(what: str) -> None:
    with _lock:
        if _recording is not None:
            _recording.append(what)


def install_recorder() -> None:
    """Wrap every way this suite starts a process (``subprocess.Popen``, which ``run``,
    ``check_output`` and asyncio's subprocesses use, and ``multiprocessing``'s ``start``, which
    Dask's nannies and process pools use) so that :func:`recording` sees it. Idempotent."""
    global _installed
    if _installed:
        return
    _installed = True
    popen_init = subprocess.Popen.__init__
    mp_start = multiprocessing.process.BaseProcess.start

    def recorded_popen_init(self, args, *a, **kw):  # type: ignore[no-untyped-def]
        if isinstance(args, str | bytes | os.PathLike):  # a command line, or a program alone
            argv = os.fsdecode(args).split()
        else:
            argv = [os.fsdecode(x) if isinstance(x, bytes | os.PathLike) else str(x) for x in args]
        if not is_quick(argv):
            _note(" ".join(argv)[:120])
        popen_init(self, args, *a, **kw)

    def recorded_start(self):  # type: ignore[no-untyped-def]
        _note(f"multiprocessing {type(self).__name__} {self.name}")
        return mp_start(self)

    subprocess.Popen.__init__ = recorded_popen_init  # type: ignore[method-assign]
    multiprocessing.process.BaseProcess.start = recorded_start  # type: ignore[method-assign]


@contextmanager
def recording() -> Iterator[list[str]]:
    """The processes started (by any thread) while the block runs, as short descriptions."""
    global _recording
    install_recorder()
    with _lock:
        outer, _recording = _recording, []
        mine = _recording
    try:
        yield mine
    finally:
        with _lock:
            _recording = outer
            if outer is not None:
                outer.extend(mine)


# ------------------------------------------------------------------------------ the hooks


def _rel(item: pytest.Item) -> str:
    tests_dir = Path(__file__).resolve().parent
    try:
        return item.path.resolve().relative_to(tests_dir).as_posix()
    except ValueError:
        return item.path.name


def pytest_configure(config: pytest.Config) -> None:
    install_recorder()


@pytest.hookimpl(tryfirst=True)  # before ``-m`` deselects by the markers added here
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    checked = set()
    parallel = config.pluginmanager.hasplugin("xdist")
    for item in items:
        rel = _rel(item)
        if rel in PROCESS_TESTS and rel not in checked:
            checked.add(rel)
            module = getattr(item, "module", None)
            stale = sorted(n for n in PROCESS_TESTS[rel] if not hasattr(module, n))
            if stale:
                raise pytest.UsageError(
                    f"tests/tiers.py PROCESS_TESTS names {', '.join(stale)} in tests/{rel}, "
                    "which has no such test"
                )
        name = getattr(item, "originalname", item.name)
        markers = sorted(tier_markers(rel, getattr(item, "fixturenames", ()), name))
        for marker in markers:
            item.add_marker(marker)
        if parallel:
            item.add_marker(pytest.mark.xdist_group(xdist_group(rel, markers)))


def xdist_group(rel: str, markers: list[str]) -> str:
    """The group of a test under ``pytest -n N --dist loadgroup`` (make test, make test-fast):
    its file (so a module's fixtures are built once, in one worker), except that every SLURM
    test is in one group (one one-node SLURM cluster at a time on the machine)."""
    return "slurm" if "slurm" in markers else rel


def _guarded(item: pytest.Item) -> Iterator[None]:
    with recording() as started:
        result = yield
    markers = {m.name for m in item.iter_markers()}
    verdict = spawn_verdict(markers, started)
    if verdict:
        pytest.fail(verdict, pytrace=False)
    return result


@pytest.hookimpl(wrapper=True)
def pytest_runtest_setup(item: pytest.Item) -> Iterator[None]:
    return (yield from _guarded(item))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item: pytest.Item) -> Iterator[None]:
    return (yield from _guarded(item))
