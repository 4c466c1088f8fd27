"""Running ``cascade`` in this process: ``main(argv)`` is what the console script calls, so a test
of a message or an exit status needs no interpreter start of its own (a few seconds each on a
loaded 2-core machine). Tests of the console script itself still start the real process."""

from __future__ import annotations

import subprocess

import pytest

from pipeline.cli import main


def in_process(argv: list[str], capsys: pytest.CaptureFixture[str]) -> subprocess.CompletedProcess:
    """``cascade ARGV`` as ``main(ARGV)``: its status (argparse's own exit included) and output."""
    try:
        status = main(argv)
    except SystemExit as exc:
        status = exc.code
    captured = capsys.readouterr()
    return subprocess.CompletedProcess(argv, status, captured.out, captured.err)
