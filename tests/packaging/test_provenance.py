"""The ground floor: pipeline.provenance (version, git revision, source hash, libraries)."""

from __future__ import annotations

import ast
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pipeline
from pipeline import provenance
from pipeline.store import run_store

ROOT = Path(__file__).resolve().parents[2]


def test_the_package_version_is_the_provenance_modules() -> None:
    assert pipeline.__version__ == provenance.__version__ == provenance.package_version()
    assert provenance.__version__ == metadata.version(provenance.DISTRIBUTION)


def test_the_store_does_not_re_export_the_provenance() -> None:
    # one place to import the code's provenance from: pipeline.provenance (issue 35)
    names = ["LIBRARIES", "code_version", "engine_version", "git_revision", "library_versions"]
    names += ["package_version", "source_hash"]
    assert all(hasattr(provenance, name) for name in names)
    assert not [name for name in names if hasattr(run_store, name)]


def test_provenance_imports_nothing_of_the_package() -> None:
    tree = ast.parse((ROOT / "pipeline" / "provenance.py").read_text())
    imported = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    imported += [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    assert not [m for m in imported if m.split(".")[0] == "pipeline"], imported
    # and importing it loads no other module of the package (the root only, as a parent)
    code = (
        "import sys, pipeline.provenance; "
        "extra = sorted(m for m in sys.modules if m.startswith('pipeline.') "
        "and m != 'pipeline.provenance'); assert not extra, extra"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr


def test_code_version_and_engine_version_name_the_sources() -> None:
    v = provenance.code_version()
    assert v == {
        "package_version": provenance.__version__,
        "git_revision": provenance.git_revision(),
        "source_hash": provenance.source_hash(),
    }
    assert provenance.source_hash() == provenance.source_hash(ROOT / "pipeline")
    assert provenance.engine_version() == f"{v['package_version']}+src.{v['source_hash'][:16]}"
    assert run_store.engine_version_of(v) == provenance.engine_version()


def test_library_versions_cover_every_library() -> None:
    libs = provenance.library_versions()
    assert tuple(libs) == provenance.LIBRARIES
    assert libs["numpy"] == metadata.version("numpy")


def test_git_revision_is_unknown_outside_a_repository(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(provenance, "PACKAGE_DIR", tmp_path)
    assert provenance.git_revision() == "unknown"
