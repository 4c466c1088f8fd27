"""Layering (DESIGN.md): pipeline.model is pure — it never imports dask, zarr or xarray."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MODEL_MODULES = sorted(p.stem for p in (ROOT / "pipeline" / "model").glob("*.py"))
FORBIDDEN = ("dask", "distributed", "zarr", "xarray")


@pytest.mark.parametrize("module", MODEL_MODULES)
def test_model_module_imports_no_storage_or_scheduler(module: str) -> None:
    tree = ast.parse((ROOT / "pipeline" / "model" / f"{module}.py").read_text())
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module]
        for name in names:
            assert name.split(".")[0] not in FORBIDDEN, f"pipeline.model.{module} imports {name}"
            if name.startswith("pipeline."):
                assert name.startswith("pipeline.model"), f"{module} reaches up to {name}"


def test_importing_the_model_loads_none_of_them_and_prints_nothing() -> None:
    imports = "; ".join(f"import pipeline.model.{m}" for m in MODEL_MODULES)
    code = (
        f"import sys; {imports}; "
        f"bad = [m for m in sys.modules if m.split('.')[0] in {FORBIDDEN!r}]; "
        "assert not bad, bad"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout == ""
