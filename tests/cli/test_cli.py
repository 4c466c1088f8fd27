"""The `cascade` command: exit codes, one-line errors, summaries."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.cli import main
from tests.cli_helpers import in_process
from tests.conftest import small_spec_text

ROOT = Path(__file__).resolve().parents[2]
CASCADE = str(Path(sys.executable).with_name("cascade"))


def test_validate_shipped_quickstart(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", str(ROOT / "sweeps" / "quickstart.toml")]) == 0
    out = capsys.readouterr().out
    assert "ok" in out and "quickstart" in out


@pytest.mark.parametrize(
    ("edit", "key"),
    [
        (("levels = 10", "levels = 10.5"), "cascade.levels"),
        (("prune_level = 5", "prune_level = 50"), "cascade.prune_level"),
        (("alpha = [1e-4, 1e-3]", "alpha = [-1e-4, 1e-3]"), "nebula.alpha"),
        (("bins = 64", "bins = 1"), "cascade.bins"),
        (("bins = 64", "bins = 64\ncolour = 3"), "cascade.colour"),
    ],
)
def test_bad_spec_is_one_line_exit_2_and_writes_nothing(
    tmp_path: Path, edit, key, capsys, monkeypatch
) -> None:
    spec = tmp_path / "bad.toml"
    spec.write_text(small_spec_text(name="bad").replace(*edit))
    # the first case through the real console script, the others through main() in this
    # process (what the script calls): two interpreter starts instead of ten
    real = key == "cascade.levels"
    monkeypatch.chdir(tmp_path)
    for command in (["validate", str(spec)], ["run", str(spec), "--store", str(tmp_path / "r")]):
        out = (
            subprocess.run(
                [CASCADE, *command], capture_output=True, text=True, timeout=120, cwd=tmp_path
            )
            if real
            else in_process(command, capsys)
        )
        assert out.returncode == 2, out
        lines = out.stderr.strip().splitlines()
        assert len(lines) == 1, out.stderr
        assert str(spec) in lines[0] and key in lines[0]
        assert "Traceback" not in out.stderr
    assert not (tmp_path / "r").exists() and not (tmp_path / "catalog").exists()


def test_run_summary_and_catalog(tmp_path: Path) -> None:
    spec = tmp_path / "cli.toml"
    spec.write_text(small_spec_text(name="cli", levels=6, prune=4, cascades=8, shards=2))
    run = subprocess.run(
        [CASCADE, "run", str(spec), "--store", str(tmp_path / "r"), "--workers", "1"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    store = (tmp_path / "r" / "cli.zarr").resolve()
    assert str(store) in run.stdout
    assert 'xr.open_zarr("' in run.stdout and "combinations evaluated" in run.stdout
    assert "[cascade]" in run.stderr or "[evaluate]" in run.stderr  # progress goes to stderr
    listing = subprocess.run(
        [CASCADE, "catalog", "list"], capture_output=True, text=True, cwd=tmp_path, timeout=60
    )
    assert listing.returncode == 0 and "cli" in listing.stdout and "complete" in listing.stdout
    show = subprocess.run(
        [CASCADE, "catalog", "show", "cli"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=60,
    )
    assert show.returncode == 0 and str(store) in show.stdout
    missing = subprocess.run(
        [CASCADE, "catalog", "show", "nope"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=60,
    )
    assert missing.returncode == 2 and "nope" in missing.stderr
    # a different spec under the same name: refused, exit 2, the store untouched
    before = sorted(p.stat().st_mtime_ns for p in store.rglob("*") if p.is_file())
    spec.write_text(small_spec_text(name="cli", levels=6, prune=4, cascades=9, shards=2))
    again = subprocess.run(
        [CASCADE, "run", str(spec), "--store", str(tmp_path / "r")],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert again.returncode == 2 and "different spec" in again.stderr
    assert sorted(p.stat().st_mtime_ns for p in store.rglob("*") if p.is_file()) == before


def test_progress_printer_reads_typed_events() -> None:
    import io

    from pipeline.cli import ProgressPrinter
    from pipeline.sweep.events import (
        RunFinished,
        RunStarted,
        StageCounts,
        TaskFinished,
        TasksSubmitted,
    )

    out = io.StringIO()
    printer = ProgressPrinter(out, interval_s=0.0)
    totals = StageCounts(shard=4, cascade=2, evaluate=2)
    printer(RunStarted("/r/x.zarr", "http://127.0.0.1:1/status"))
    printer(TasksSubmitted("montecarlo", totals, shards_on_disk=1))
    printer(TaskFinished("shard", 0.04, StageCounts(shard=2), totals, 10.0, 2000, "shard", 10.0))
    printer(
        TaskFinished("evaluate", 0.01, StageCounts(4, 2, 2), totals, 20.0, 4000, "evaluate", None)
    )
    printer(RunFinished(20.5))
    lines = out.getvalue().splitlines()
    assert lines[:2] == ["dashboard: http://127.0.0.1:1/status", "store: /r/x.zarr"]
    assert lines[2] == "submitted: 4 shards (1 already on disk), 2 reduce and 2 evaluate tasks"
    assert lines[3].startswith("[cascade]  shards 2/4  St_L cubes 0/2  evaluated 0/2  200 samples")
    assert "ETA shards 10s" in lines[3]
    assert "ETA" not in lines[4]
    assert lines[4].startswith("[evaluate]  shards 4/4  St_L cubes 2/2  evaluated 2/2")
    assert lines[5] == "all tasks done in 20.5s"
