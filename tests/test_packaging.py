"""Packaging metadata and the Makefile's install step (issue 8, items 3 and 6)."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_license_is_an_spdx_string_and_setuptools_supports_it() -> None:
    """A TOML-table license is deprecated by setuptools (a warning on every install); the SPDX
    string form needs setuptools >= 77."""
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert meta["project"]["license"] == "BSD-3-Clause"
    requires = meta["build-system"]["requires"]
    (setuptools,) = [r for r in requires if r.startswith("setuptools")]
    m = re.fullmatch(r"setuptools>=(\d+)(\.\d+)*", setuptools.replace(" ", ""))
    assert m and int(m.group(1)) >= 77, setuptools


def test_make_install_says_what_it_does_and_shows_pip() -> None:
    makefile = (ROOT / "Makefile").read_text(encoding="utf-8")
    recipe = makefile[makefile.index("$(STAMP):") :].split("\n\n")[0]
    assert re.search(r"@echo \"installing dependencies into \$\(VENV\)", recipe)
    pip_lines = [ln for ln in recipe.splitlines() if "pip install" in ln]
    assert len(pip_lines) == 2
    assert not any("--quiet" in ln or re.search(r"\s-q\b", ln) for ln in pip_lines)
