"""README's benchmark table is the one benchmarks/readme_table.py renders from the saved JSON."""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import readme_table  # noqa: E402


def test_readme_table_is_generated_from_the_results() -> None:
    readme = (ROOT / "README.md").read_text()
    assert readme_table.rewrite(readme, readme_table.table()) == readme, (
        "README.md's benchmark table is stale or edited by hand: run benchmarks/readme_table.py"
    )


def test_table_follows_the_json(tmp_path: Path) -> None:
    src = ROOT / "benchmarks" / "results" / "cascade_mc.json"
    data = json.loads(src.read_text())
    data["cpu_ratio"] = 123.4
    (tmp_path / "cascade_mc.json").write_text(json.dumps(data))
    text = readme_table.table(tmp_path)
    assert "123.4x" in text and text.count("\n| ") == 2  # the two kernel rows
