"""What each make target installs from uv.lock (issue 38, item 5): `make demo` the runtime
only, `make test` the test extra, `make docs` the test and docs extras, `make notebook` the
notebook extra; never by removing what another target installed, and each once per lock."""

from __future__ import annotations

import os
import shutil
import subprocess
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")


@pytest.fixture
def project(tmp_path: Path) -> Path:
    """The Makefile and the lock in an empty directory, with a .venv that has no stamp yet."""
    for name in ("Makefile", "pyproject.toml", "uv.lock"):
        shutil.copy(ROOT / name, tmp_path / name)
    (tmp_path / ".venv").mkdir()
    (tmp_path / "pipeline").mkdir()  # (the report's rule lists its sources)
    (tmp_path / "results" / "quickstart.zarr").mkdir(parents=True)  # (and reads the store's)
    (tmp_path / "results" / "quickstart.zarr" / "zarr.json").write_text("{}")
    return tmp_path


def _dry(project: Path, target: str) -> str:
    """``make -n TARGET``: the commands make would run (nothing installed)."""
    done = subprocess.run(
        ["make", "-n", "--no-print-directory", target],
        cwd=project,
        capture_output=True,
        text=True,
        env={**os.environ, "UV": _uv()},
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


def _uv() -> str:
    """The uv that make uses: on PATH, else the one the Makefile bootstrapped into .uv/."""
    found = shutil.which("uv") or str(ROOT / ".uv" / "bin" / "uv")
    if not Path(found).exists():
        pytest.fail("uv is neither on PATH nor bootstrapped into .uv/ (make installs it)")
    return found


def _syncs(out: str) -> list[str]:
    return [ln.split(" sync ", 1)[1] for ln in out.splitlines() if " sync --frozen" in ln]


def test_each_target_installs_its_own_selection(project: Path) -> None:
    (runtime,) = _syncs(_dry(project, ".venv/.synced-runtime"))
    assert "--extra" not in runtime and "--all-extras" not in runtime
    assert "--inexact" in runtime  # `make demo` after `make test` keeps the test tools
    (test,) = _syncs(_dry(project, ".venv/.synced-test"))
    assert "--inexact" in test and "--extra test" in test
    docs = _syncs(_dry(project, "docs"))
    assert sorted(s.split("--extra ")[1].split()[0] for s in docs) == ["docs", "test"]
    assert all("--inexact" in s for s in docs)
    notebook = _dry(project, "notebook")
    ((nb,),) = [_syncs(notebook)]
    assert "--extra notebook" in nb
    (lab,) = [ln for ln in notebook.splitlines() if ln.startswith(".venv/bin/jupyter lab ")]
    allow_root = ["--allow-root"] if os.geteuid() == 0 else []  # (Jupyter refuses root without)
    assert lab.split()[2:] == [*allow_root, "examples/tour.ipynb"]
    # the demo installs nothing but the runtime (printed twice by -n: the report's rule needs
    # the stamp too, which -n does not create)
    demo = _syncs(_dry(project, "demo"))
    assert demo and all("--extra" not in d and "--all-extras" not in d for d in demo)


def test_a_selection_is_installed_once_per_lock(project: Path) -> None:
    """Each stamp newer than the lock: nothing to install, whatever ran before."""
    for stamp in ("runtime", "test"):
        (project / ".venv" / f".synced-{stamp}").touch()
    assert _syncs(_dry(project, "demo")) == []
    assert _syncs(_dry(project, ".venv/.synced-test")) == []
    # a new lock: the selection is installed again
    (project / ".venv" / ".synced-runtime").touch()
    os.utime(project / "uv.lock", None)
    stamp = project / ".venv" / ".synced-runtime"
    os.utime(stamp, (stamp.stat().st_atime - 10, stamp.stat().st_mtime - 10))
    assert len(_syncs(_dry(project, ".venv/.synced-runtime"))) == 1


def test_the_notebook_extra_is_locked() -> None:
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    extras = meta["project"]["optional-dependencies"]
    assert any(r.startswith("jupyterlab") for r in extras["notebook"])
    lock = tomllib.loads((ROOT / "uv.lock").read_text(encoding="utf-8"))
    names = {p["name"] for p in lock["package"]}
    assert "jupyterlab" in names
    (me,) = [p for p in lock["package"] if p["name"] == "cascade-pipeline"]
    assert "notebook" in me["metadata"]["provides-extras"]


def test_the_report_is_redrawn_when_the_explorer_appears(project: Path) -> None:
    """The report links the explorer when one exists beside the store (issue 38): `make demo`
    redraws it once `cascade explore` has written one, and not again after that."""

    def report_commands() -> list[str]:
        return [ln for ln in _dry(project, "results/quickstart.html").splitlines()
                if "cascade report" in ln]  # fmt: skip

    results = project / "results"
    stamp = project / ".venv" / ".synced-runtime"
    for k, path in enumerate((project / "uv.lock", project / "pyproject.toml", stamp,
                              results / "quickstart.zarr" / "zarr.json",
                              results / "quickstart.html")):  # fmt: skip
        path.touch()
        os.utime(path, (1_000_000 + k, 1_000_000 + k))  # oldest first
    assert report_commands() == []
    (results / "quickstart-explore.html").write_text("<html></html>")
    assert len(report_commands()) == 1
    os.utime(results / "quickstart-explore.html", (1_000_003, 1_000_003))
    assert report_commands() == []
