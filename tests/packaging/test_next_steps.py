"""The next steps `make demo` ends with (issue 38, item 1) work when copied literally from the
project root: the commands are read from the Makefile's own output (`make next-steps`, what
`make demo` prints last) and from the README's Quickstart, and run in a small project directory
that has the demo's layout (`.venv`, `catalog/`, `results/quickstart.zarr` and its report)."""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import small_spec_text

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")


def printed_next_steps() -> list[str]:
    """The commands `make demo` prints last, comments removed, in order."""
    done = subprocess.run(
        ["make", "-s", "--no-print-directory", "next-steps"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    start = next(k for k, ln in enumerate(lines) if ln.startswith("next steps"))
    return [ln.split("#", 1)[0].strip() for ln in lines[start + 1 :] if ln.strip()]


def readme_next_steps() -> list[str]:
    """The same block as the README's Quickstart prints it."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    quickstart = text[text.index("## Quickstart") : text.index("## Installing")]
    return [
        ln.split("#", 1)[0].strip()
        for ln in quickstart.splitlines()
        if ln.startswith("    ") and ln.split()[:2] not in (["make", "demo"], ["make", "test"])
    ]


def test_the_readme_gives_the_same_next_steps_and_two_quickstart_commands() -> None:
    assert readme_next_steps() == printed_next_steps()
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    quickstart = text[text.index("## Quickstart") : text.index("## Installing")]
    first_block = quickstart.split("Two commands:", 1)[1].split("\n\n")[1]
    assert [ln.split("#")[0].strip() for ln in first_block.splitlines()] == [
        "make demo",
        "make test",
    ]


@pytest.fixture
def demo_layout(tmp_path: Path, dask_client) -> Path:
    """A directory laid out as the project root after `make demo`, with a small run."""
    from pipeline.figures.report import write_report
    from pipeline.store.reader import open_reader
    from pipeline.sweep.runner import run_sweep
    from pipeline.sweep.spec import parse_spec

    (tmp_path / ".venv").symlink_to(Path(sys.prefix))
    for name in ("Makefile", "pyproject.toml", "uv.lock"):
        shutil.copy(ROOT / name, tmp_path / name)
    (tmp_path / "pipeline").mkdir()  # (the report's rule lists the sources)
    spec = parse_spec(small_spec_text(name="quickstart", levels=6, prune=3, cascades=20))
    run = run_sweep(spec, tmp_path / "results", catalog_dir=tmp_path / "catalog",
                    client=dask_client)
    write_report(open_reader(run.store), tmp_path / "results" / "quickstart.html")
    return tmp_path


def test_the_printed_next_steps_work_as_printed(
    demo_layout: Path, tmp_path_factory: pytest.TempPathFactory
) -> None:
    opened = tmp_path_factory.mktemp("browser") / "opened"
    browser = opened.parent / "browser.sh"  # a browser that writes down what it was asked to open
    browser.write_text(f'#!/bin/sh\nprintf "%s" "$1" > {shlex.quote(str(opened))}\n')
    browser.chmod(0o755)
    env = {k: v for k, v in os.environ.items() if k != "CASCADE_CATALOG"}
    env["BROWSER"] = str(browser)
    steps = printed_next_steps()
    assert len(steps) == 3, steps
    open_report, explore, paper = steps

    def run(command: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            command, shell=True, cwd=demo_layout, capture_output=True, text=True, env=env,
            timeout=600,
        )  # fmt: skip

    done = run(open_report)
    assert done.returncode == 0, done.stderr
    assert (demo_layout / opened.read_text()).resolve() == (
        demo_layout / "results" / "quickstart.html"
    ).resolve()

    done = run(explore)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("explorer: ")
    page = Path(done.stdout.split()[1])
    assert (demo_layout / page).is_file() and page.name == "quickstart-explore.html"

    # `make paper` runs the paper's sweeps (minutes): here its commands are checked as make
    # would run them, and the cascade command it runs is parsed by cascade's own parser
    assert paper == "make paper"
    done = run("make -n --no-print-directory paper")
    assert done.returncode == 0, done.stderr
    (command,) = [ln for ln in done.stdout.splitlines() if "/cascade paper" in ln]
    from pipeline.cli.parser import build_parser

    args = build_parser().parse_args(shlex.split(command)[1:])
    assert args.func.__name__ == "cmd_paper"

    # and `source .venv/bin/activate` puts plain `cascade` on PATH
    done = run(". .venv/bin/activate && cascade catalog list")
    assert done.returncode == 0, done.stderr
    assert "quickstart" in done.stdout
