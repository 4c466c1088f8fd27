"""Honest progress: the runner's typed event stream and the CLI's lines from it.

Every phase that can take a second is announced (connecting, the store template, compiling the
kernels), the stage lines fit the method (no shard counts for the exact solver), and an ETA
appears only once the current stage's own pace is known (never the elapsed time restated).
"""

from __future__ import annotations

import io

import pytest

from pipeline.cli import ProgressPrinter
from pipeline.sweep.events import (
    PhaseFinished,
    PhaseStarted,
    RunFinished,
    StageCounts,
    TaskFinished,
    TasksSubmitted,
    current_stage,
    stage_eta,
)
from pipeline.sweep.runner import run_sweep
from pipeline.sweep.spec import parse_spec
from tests.conftest import small_spec_text


def exact_spec_text(name: str) -> str:
    lines = [
        ln
        for ln in small_spec_text(name=name, levels=4).splitlines()
        if not ln.startswith(("prune_level", "cascades", "shards", "seed"))
    ]
    return "\n".join(lines).replace('"montecarlo"', '"exact"').replace("bins = 64", "bins = 16")


def test_stage_eta_needs_two_finished_tasks_of_the_stage() -> None:
    assert stage_eta(None, 50.0, 0, 4) is None
    assert stage_eta(40.0, 50.0, 1, 4) is None  # one task: no pace yet
    # 2 more tasks in 10 s after the first: 5 s each, 2 left
    assert stage_eta(40.0, 50.0, 3, 5) == pytest.approx(10.0)
    assert stage_eta(40.0, 50.0, 5, 5) is None  # nothing left
    # time before the stage's first task (other stages, compilation) never counts
    assert stage_eta(80.0, 90.0, 2, 3) == pytest.approx(10.0)


def test_current_stage_is_the_earliest_unfinished() -> None:
    totals = StageCounts(4, 2, 2)
    assert current_stage(StageCounts(3, 0, 0), totals) == "shard"
    assert current_stage(StageCounts(4, 1, 0), totals) == "cascade"
    assert current_stage(StageCounts(4, 2, 1), totals) == "evaluate"
    assert current_stage(StageCounts(0, 1, 0), StageCounts(0, 2, 2)) == "cascade"  # exact


def printed(events: list) -> list[str]:
    out = io.StringIO()
    printer = ProgressPrinter(out, interval_s=0.0)
    for e in events:
        printer(e)
    return out.getvalue().splitlines()


def test_printer_exact_run_has_no_shard_line_and_phases_are_announced() -> None:
    totals = StageCounts(0, 2, 2)
    lines = printed(
        [
            PhaseStarted("template", "writing the store template /r/x.zarr"),
            PhaseFinished("template", 1.25),
            PhaseStarted("compile", "compiling the exact and evaluation kernels on 2 worker(s)"),
            PhaseFinished("compile", 12.0),
            TasksSubmitted("exact", totals, 0),
            TaskFinished("cascade", 0.01, StageCounts(0, 1, 0), totals, 5.0, 0, "cascade", None),
            TaskFinished("cascade", 0.04, StageCounts(0, 2, 0), totals, 9.0, 0, "evaluate", None),
            RunFinished(12.0),
        ]
    )
    assert lines[0] == "writing the store template /r/x.zarr ..."
    assert lines[1] == "template written in 1.2s"
    assert lines[3] == "kernels ready in 12.0s"
    assert lines[4] == "submitted: 2 exact-solver and 2 evaluate tasks"
    assert not any("shard" in ln for ln in lines)
    assert lines[5] == "[cascade]  St_L cubes 1/2  evaluated 0/2  elapsed 5s"
    assert lines[6].startswith("[evaluate]  St_L cubes 2/2") and "ETA" not in lines[6]


def events_of(spec_text: str, tmp_path, client) -> list:
    events: list = []
    spec = parse_spec(spec_text)
    run_sweep(
        spec, tmp_path / "r", catalog_dir=tmp_path / "c", client=client, progress=events.append
    )
    return events


def _check_stream(events: list, method: str) -> None:
    kinds = [type(e).__name__ for e in events]
    phases = [e.phase for e in events if isinstance(e, PhaseStarted)]
    # the client was given: no connect phase; the workers compile while the template is written
    assert phases == ["compile", "template"]
    assert kinds.index("PhaseStarted") < kinds.index("RunStarted") < kinds.index("TasksSubmitted")
    compile_end = next(
        k for k, e in enumerate(events) if isinstance(e, PhaseFinished) and e.phase == "compile"
    )
    assert compile_end < kinds.index("TasksSubmitted")
    submitted = next(e for e in events if isinstance(e, TasksSubmitted))
    assert submitted.method == method and (submitted.totals.shard > 0) == (method == "montecarlo")
    finished = [e for e in events if isinstance(e, TaskFinished)]
    assert finished[-1].done == submitted.totals
    for e in finished:
        assert e.current == current_stage(e.done, e.totals)
        if e.eta_s is not None:  # only with a pace: two tasks of the current stage finished
            assert getattr(e.done, e.current) >= 2
            assert getattr(e.done, e.current) < getattr(e.totals, e.current)
    assert isinstance(events[-1], RunFinished)


def test_event_stream_of_an_exact_run(tmp_path, dask_inproc) -> None:
    _check_stream(events_of(exact_spec_text("ev-exact"), tmp_path, dask_inproc), "exact")


def test_event_stream_of_a_montecarlo_run(tmp_path, dask_inproc) -> None:
    text = small_spec_text(name="ev-mc", levels=6, prune=3, cascades=12, shards=6)
    events = events_of(text, tmp_path, dask_inproc)
    _check_stream(events, "montecarlo")
    # with 6 shards per St_L the shard stage gets a pace, hence an ETA, before it ends
    assert any(
        e.eta_s is not None and e.current == "shard" for e in events if isinstance(e, TaskFinished)
    )
    # a rerun finds everything done: no connection, template or compilation (only the resume's
    # check of the stored regions), nothing submitted
    again = events_of(text, tmp_path, dask_inproc)
    assert [e.phase for e in again if isinstance(e, PhaseStarted)] == ["check"]
    assert next(e for e in again if isinstance(e, TasksSubmitted)).totals == StageCounts()


def _wait_for(out: io.StringIO, text: str, timeout_s: float = 20.0) -> str:
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if text in out.getvalue():
            return out.getvalue()
        time.sleep(0.05)
    raise AssertionError(f"{text!r} not printed within {timeout_s} s: {out.getvalue()!r}")


def test_a_quiet_phase_gets_a_heartbeat_naming_it() -> None:
    """No step of `make demo` is silent for 10 s (issue 38, item 7): while a phase runs with
    nothing to print, the heartbeat names it; the workers' compilation still running after the
    template is written is named alone; the heartbeat stops with the printer."""
    from pipeline.cli.progress import HEARTBEAT_S

    assert HEARTBEAT_S < 10
    out = io.StringIO()
    with ProgressPrinter(out, heartbeat_s=0.2) as printer:
        printer(PhaseStarted("compile", "compiling the kernels"))
        printer(PhaseStarted("template", "writing the store template results/q.zarr"))
        text = _wait_for(out, "  ... still compiling the kernels; writing the store template")
        printer(PhaseFinished("template", 0.3))
        _wait_for(out, "template written in 0.3s\n  ... still compiling the kernels (")
        printer(PhaseFinished("compile", 0.5))
        printer(TasksSubmitted("exact", StageCounts(0, 2, 2), 0))
        _wait_for(out, "  ... still computing (")
    after = out.getvalue()
    import time

    time.sleep(0.5)
    assert out.getvalue() == after  # stopped
    assert text.startswith("compiling the kernels ...\nwriting the store template")


def test_a_heartbeat_counts_from_the_start_of_its_activity() -> None:
    from pipeline.cli.progress import Heartbeat

    out = io.StringIO()
    with Heartbeat(out, 0.2, "writing the report r.html") as beat:
        line = _wait_for(out, "  ... still writing the report r.html (").splitlines()[0]
        beat.print("a line of its own")
    assert line.startswith("  ... still writing the report r.html (") and line.endswith("s)")
    assert "a line of its own\n" in out.getvalue()
