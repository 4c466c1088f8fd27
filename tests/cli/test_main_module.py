"""``python -m pipeline.cli`` in this process (runpy), the fast tier's check of the module entry
point that tests/cli/test_cli_help.py runs as a real interpreter."""

from __future__ import annotations

import runpy
import sys

import pytest

from pipeline import __version__


def test_python_dash_m_runs_main_with_the_command_line(monkeypatch, capsys) -> None:
    monkeypatch.setattr(sys, "argv", ["cascade", "--version"])
    with pytest.raises(SystemExit) as exc:
        runpy.run_module("pipeline.cli", run_name="__main__", alter_sys=False)
    assert exc.value.code in (0, None)
    assert __version__ in capsys.readouterr().out
