"""`cascade --version`, `catalog list`'s header and help text on every option (issue 8, item 6)."""

from __future__ import annotations

import argparse
import subprocess
from importlib import metadata
from pathlib import Path

import pytest

from pipeline.cli import build_parser, main
from pipeline.store import catalog

ROOT = Path(__file__).resolve().parents[2]


def _parsers(
    parser: argparse.ArgumentParser, name: str = "cascade"
) -> list[tuple[str, argparse.ArgumentParser]]:
    """The parser and every subcommand's parser, recursively, with their command names."""
    out = [(name, parser)]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                out += _parsers(sub, f"{name} {sub_name}")
    return out


def test_version_prints_package_version_and_git_revision(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out.strip()
    assert out.startswith(f"cascade-pipeline {metadata.version('cascade-pipeline')} (")
    head = subprocess.run(
        ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, timeout=30
    )
    if head.returncode == 0:  # a git checkout: the revision is the checkout's
        assert f"git {head.stdout.strip()}" in out
    else:
        assert "git revision unknown" in out


def test_version_needs_no_subcommand_and_wins_over_one(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["--version", "validate"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.startswith("cascade-pipeline ")


def test_every_option_and_subcommand_has_help() -> None:
    missing = []
    for name, parser in _parsers(build_parser()):
        for action in parser._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            if isinstance(action, argparse._SubParsersAction):
                missing += [
                    f"{name} {choice.dest}"
                    for choice in action._choices_actions
                    if not (choice.help or "").strip()
                ]
                continue
            what = "/".join(action.option_strings) or action.dest
            if not (action.help or "").strip() or action.help == argparse.SUPPRESS:
                missing.append(f"{name} {what}")
    assert not missing, f"options without help text: {missing}"


def test_help_cites_repository_docs_only() -> None:
    for name, parser in _parsers(build_parser()):
        text = parser.format_help()
        # the team's private notes are not part of the repository: help never names them
        assert "MODEL" + ".md" not in text and "DESIGN" + ".md" not in text, name
        assert "../" not in text, name


def test_concentration_help_explains_its_physical_options() -> None:
    parsers = dict(_parsers(build_parser()))
    help_of = {
        a.dest: a.help or "" for a in parsers["cascade concentration"]._actions if a.option_strings
    }
    assert "Stokes number" in help_of["St_L"] and "dimensionless" in help_of["St_L"]
    assert "turbulence parameter" in help_of["alpha"] and "L = H alpha^(1/2)" in help_of["alpha"]
    assert "km" in help_of["ell_km"] and "level" in help_of["ell_km"]
    assert "AU" in help_of["a_au"]
    assert "(0, 1)" in help_of["fractions"]
    assert "docs/model.md#concentration" in parsers["cascade concentration"].format_help()


def test_catalog_list_has_a_header_and_aligned_columns(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    names = ("quickstart", "paper-inner-with-a-long-name")
    rows = zip(names, ("complete", "interrupted"), ("montecarlo", "exact"), strict=True)
    for name, status, method in rows:
        catalog.register_run(
            name,
            "0" * 64,
            method,
            catalog.CatalogRun(
                store=f"/data/{name}.zarr",
                status=status,
                created="2026-12-12T17:42:15Z",
                finished="",
                package_version="0.1.0",
            ),
            tmp_path,
        )
    assert main(["catalog", "--catalog", str(tmp_path), "list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["NAME", "STATUS", "METHOD", "CREATED", "STORE"]
    assert [ln.split()[0] for ln in lines[1:]] == sorted(names)
    # every column starts where its header does
    starts = [lines[0].index(h) for h in ("STATUS", "METHOD", "CREATED", "STORE")]
    for line in lines[1:]:
        fields = line.split()
        assert [line.index(f, s) for f, s in zip(fields[1:], starts, strict=True)] == starts
    assert lines[1].split()[1:3] == ["interrupted", "exact"]  # paper-inner... sorts first


def test_catalog_list_of_an_empty_catalog(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["catalog", "--catalog", str(tmp_path / "none"), "list"]) == 0
    assert "no runs registered" in capsys.readouterr().out


def test_python_dash_m_pipeline_cli_is_the_cascade_command() -> None:
    """``python -m pipeline.cli`` (what `cascade sbatch`'s batch script and the benchmarks run)
    parses like the console script: its help, exit status 0; a bad command, exit 2."""
    import sys

    out = subprocess.run(
        [sys.executable, "-m", "pipeline.cli", "--help"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("usage: cascade ") and "validate" in out.stdout
    bad = subprocess.run(
        [sys.executable, "-m", "pipeline.cli", "frobnicate"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and bad.stderr.startswith("cascade: error: "), bad.stderr


def test_paper_reads_the_shipped_sweeps_by_default() -> None:
    """``cascade paper`` without ``--sweeps`` uses the repository's sweeps/ directory, where the
    paper specs are."""
    sweeps = Path(build_parser().parse_args(["paper"]).sweeps)
    assert sweeps == ROOT / "sweeps"
    assert (sweeps / "paper-inner.toml").is_file() and (sweeps / "paper-outer.toml").is_file()
