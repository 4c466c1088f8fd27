"""Packaging metadata and the Makefile's install step (issue 8, items 3 and 6)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def test_license_is_an_spdx_string_and_setuptools_supports_it() -> None:
    """A TOML-table license is deprecated by setuptools (a warning on every install); the SPDX
    string form needs setuptools >= 77."""
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert meta["project"]["license"] == "BSD-3-Clause"
    requires = meta["build-system"]["requires"]
    (setuptools,) = [r for r in requires if r.startswith("setuptools")]
    m = re.fullmatch(r"setuptools>=(\d+)(\.\d+)*", setuptools.replace(" ", ""))
    assert m and int(m.group(1)) >= 77, setuptools


def _makefile_block(start: str) -> str:
    makefile = (ROOT / "Makefile").read_text(encoding="utf-8")
    return makefile[makefile.index(start) :].split("\n\n")[0]


def test_install_is_exactly_the_lock() -> None:
    """make demo/test install uv.lock as it is (--frozen: no re-resolution), after checking it
    is not stale, and the Docker image installs from the same lock."""
    recipe = _makefile_block("define sync_selection")  # every stamp's recipe (one per extra)
    assert "check-lock" in recipe
    (sync,) = [ln for ln in recipe.splitlines() if " sync " in ln]
    assert "--frozen" in sync and "with_heartbeat" in sync
    assert "$(call sync_selection," in _makefile_block("$(STAMP):")
    dockerfile = (ROOT / "Dockerfile").read_text(encoding="utf-8")
    assert re.search(r"^COPY .*\buv\.lock\b", dockerfile, flags=re.M)
    assert re.search(r"^RUN uv sync --frozen\b", dockerfile, flags=re.M)
    assert not re.search(r"pip install (?!\"uv==)", dockerfile)


def test_every_locked_package_has_hashes() -> None:
    lock = tomllib.loads((ROOT / "uv.lock").read_text(encoding="utf-8"))
    packages = lock["package"]
    assert len(packages) > 50
    for package in packages:
        if package.get("source", {}).get("editable") or package.get("source", {}).get("virtual"):
            continue  # the project itself
        artefacts = [
            *package.get("wheels", []),
            *([package["sdist"]] if "sdist" in package else []),
        ]
        assert artefacts, package["name"]
        for artefact in artefacts:
            assert re.fullmatch(r"sha256:[0-9a-f]{64}", artefact["hash"]), package["name"]


def _heartbeat_makefile(tmp_path: Path, command: str) -> Path:
    """A Makefile holding the project's own with_heartbeat macro and one target using it."""
    makefile = (ROOT / "Makefile").read_text(encoding="utf-8")
    start = makefile.index("define with_heartbeat")
    macro = makefile[start : makefile.index("endef", start) + len("endef")]
    path = tmp_path / "Makefile"
    path.write_text(f"{macro}\n\nrun:\n\t$(call with_heartbeat,{command})\n", encoding="utf-8")
    return path


def test_install_heartbeat_prints_without_a_terminal(tmp_path: Path) -> None:
    """A long install step says it is alive every 10 s even when stdout is a pipe, and the
    step's own exit status is kept."""
    makefile = _heartbeat_makefile(tmp_path, "sleep 11")
    done = subprocess.run(
        ["make", "-s", "-f", str(makefile), "run"], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    beats = [ln for ln in done.stdout.splitlines() if "still installing" in ln]
    assert beats == ["  ... still installing (10 s)"]
    failing = _heartbeat_makefile(tmp_path, "exit 3")
    done = subprocess.run(
        ["make", "-s", "-f", str(failing), "run"], capture_output=True, text=True, timeout=60
    )
    assert done.returncode != 0


@pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")
def test_stale_lock_fails_with_one_line(tmp_path: Path) -> None:
    """Editing pyproject.toml's dependencies without `make lock` makes `make check-lock` (and so
    `make test`) fail with one line that says what to do; the committed pair passes."""
    for name in ("pyproject.toml", "uv.lock", "Makefile", "README.md"):
        shutil.copy(ROOT / name, tmp_path / name)
    shutil.copytree(
        ROOT / "pipeline", tmp_path / "pipeline", ignore=shutil.ignore_patterns("__pycache__")
    )
    env = {**os.environ, "UV": _uv()}

    def check_lock() -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            ["make", "-s", "check-lock"],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            env=env,
            timeout=120,
        )

    ok = check_lock()
    assert ok.returncode == 0, ok.stderr
    pyproject = tmp_path / "pyproject.toml"
    text = pyproject.read_text(encoding="utf-8")
    assert '"scipy>=1.12' in text
    pyproject.write_text(text.replace('"scipy>=1.12', '"scipy>=1.13', 1), encoding="utf-8")
    stale = check_lock()
    assert stale.returncode != 0
    errors = [ln for ln in stale.stderr.splitlines() if ln.startswith("make: uv.lock")]
    assert errors == [
        "make: uv.lock is out of date with pyproject.toml: run 'make lock' and commit uv.lock"
    ]


def _uv() -> str:
    """The uv that make uses: on PATH, else the one the Makefile bootstrapped into .uv/."""
    found = shutil.which("uv") or str(ROOT / ".uv" / "bin" / "uv")
    if not Path(found).exists():
        pytest.fail("uv is neither on PATH nor bootstrapped into .uv/ (make installs it)")
    return found
