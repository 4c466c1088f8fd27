"""The reading commands on a run in a bucket (the real S3 server of tests/s3_server.py):
``cascade plot``, ``report``, ``explore`` and ``compare`` of an ``s3://`` run exit 0 and say
what the same command says of the identical run on local disk
(docs/user-guide.md#object-storage)."""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from pipeline.sweep.runner import run_sweep
from pipeline.sweep.spec import parse_spec
from tests.cli_helpers import in_process
from tests.conftest import _point_at, small_spec_text


@dataclass(frozen=True)
class TwinRuns:
    """The same sweep run to local disk and to a bucket."""

    local: str
    remote: str


@pytest.fixture(scope="module")
def twin_runs(s3_server, dask_inproc, tmp_path_factory) -> Iterator[TwinRuns]:
    """One small run to local disk and the identical run to a fresh bucket, for the module
    (the AWS variables point at the server while its tests run)."""
    import uuid

    root = tmp_path_factory.mktemp("twins")
    with pytest.MonkeyPatch.context() as mp:
        _point_at(s3_server, mp)
        bucket = f"s3-commands-{uuid.uuid4().hex[:8]}"
        s3_server.make_bucket(bucket)
        text = small_spec_text(name="twin")
        local = run_sweep(
            parse_spec(text), root / "local", catalog_dir=root / "c1", client=dask_inproc
        )
        remote = run_sweep(
            parse_spec(text), f"s3://{bucket}/runs", catalog_dir=root / "c2", client=dask_inproc
        )
        yield TwinRuns(str(local.store), str(remote.store))


def _same_words(text: str, run: str, out: Path) -> str:
    """``text`` with the run's location and the output's directory put as placeholders."""
    return text.replace(str(out), "OUT").replace(run, "RUN")


_WHEN = re.compile(r"\d{4}-\d\d-\d\d[T ]\d\d:\d\d:\d\d(\.\d+)?Z?")
_UUID = re.compile(r"[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}")
_BOKEH_ID = re.compile(r"\bp\d{3,}\b")


def _page(text: str, run: str, out: Path) -> str:
    """An HTML page as far as it is the same for the same data: the locations as placeholders,
    the run's own times (two runs, started seconds apart) and the ids Bokeh draws afresh for
    every page (random UUIDs, a counter of the process) numbered by first appearance."""
    text = _WHEN.sub("WHEN", _same_words(text, run, out))
    text = _UUID.sub("UUID", text)
    ids: dict[str, str] = {}
    return _BOKEH_ID.sub(lambda m: ids.setdefault(m.group(0), f"id{len(ids)}"), text)


COMMANDS = {
    "plot imf": ["plot", "imf", "{run}", "-o", "{out}/fig.png"],
    "plot peaks": ["plot", "peaks", "{run}", "-o", "{out}/fig.png"],
    "plot joint-pdf": ["plot", "joint-pdf", "{run}", "-o", "{out}/fig.png"],
    "plot diameter": ["plot", "diameter", "{run}", "-o", "{out}/fig.png"],
    "report": ["report", "{run}", "-o", "{out}/report.html"],
    "explore": ["explore", "{run}", "-o", "{out}/explore.html"],
    "compare": ["compare", "{run}", "{run}"],
}


@pytest.mark.parametrize("command", COMMANDS)
def test_a_reading_command_on_an_s3_run_says_what_it_says_of_the_local_run(
    twin_runs, command, tmp_path, capsys
) -> None:
    said = {}
    written = {}
    for where, run in (("local", twin_runs.local), ("s3", twin_runs.remote)):
        out = tmp_path / where
        out.mkdir()
        argv = [a.format(run=run, out=out) for a in COMMANDS[command]]
        done = in_process(argv, capsys)
        assert done.returncode == 0, (where, done.stdout, done.stderr)
        said[where] = _same_words(done.stdout, run, out)
        written[where] = {p.name: p.read_bytes() for p in out.iterdir()}
    assert said["s3"] == said["local"]
    assert sorted(written["s3"]) == sorted(written["local"])
    for name, data in written["local"].items():
        other = written["s3"][name]
        if name.endswith(".html"):
            # the pages name their run's location; otherwise the same
            a = _page(data.decode(), twin_runs.local, tmp_path / "local")
            b = _page(other.decode(), twin_runs.remote, tmp_path / "s3")
            assert b == a, name
        else:
            assert other == data, name


def test_report_and_explore_of_an_s3_run_default_to_the_current_directory(
    twin_runs, tmp_path, capsys, monkeypatch
) -> None:
    """Without ``-o`` the pages of a run in a bucket are written to the current directory under
    the names they have beside a local store, and nothing is written into the bucket; the
    report links the explorer written there before it."""
    from pipeline.store import location

    prefix = location.as_path(twin_runs.remote).parent
    before = sorted(str(p) for p in prefix.rglob("*"))
    monkeypatch.chdir(tmp_path)
    explored = in_process(["explore", twin_runs.remote], capsys)
    assert explored.returncode == 0, explored.stderr
    assert explored.stdout.startswith("explorer: twin-explore.html (")
    reported = in_process(["report", twin_runs.remote], capsys)
    assert reported.returncode == 0, reported.stderr
    assert reported.stdout == "report: twin.html\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["twin-explore.html", "twin.html"]
    page = (tmp_path / "twin.html").read_text()
    assert '<a href="twin-explore.html">twin-explore.html</a>, in the current directory' in page
    assert sorted(str(p) for p in prefix.rglob("*")) == before


def test_reevaluate_of_an_s3_run_is_refused_in_one_line_and_touches_nothing(
    twin_runs, capsys
) -> None:
    from pipeline.store import location

    prefix = location.as_path(twin_runs.remote).parent
    before = {str(p): p.read_bytes() for p in prefix.rglob("*")}
    refused = in_process(["reevaluate", twin_runs.remote], capsys)
    assert refused.returncode != 0
    assert refused.stdout == ""
    assert refused.stderr == (
        f"cascade: error: {twin_runs.remote}: cascade reevaluate does not work on object "
        "storage yet (the swap of the imf results needs atomic renames, which S3 has not); "
        "the run is untouched\n"
    )
    assert {str(p): p.read_bytes() for p in prefix.rglob("*")} == before
