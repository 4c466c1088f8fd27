"""Every generated number is the one benchmarks/readme_table.py renders from the saved JSON:
the benchmark table of docs/benchmarks.md, the runtimes of README.md, the sensitivity table,
the sweeps' comment blocks and the cost model's rates (pipeline/sweep/measured.py)."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

import readme_table  # noqa: E402

from pipeline.sweep import cost, measured  # noqa: E402
from pipeline.sweep.spec import load_spec  # noqa: E402


def test_every_generated_file_is_current() -> None:
    stale = [p.relative_to(ROOT).as_posix() for p in readme_table.stale()]
    assert not stale, f"stale or edited by hand: {stale}; run benchmarks/readme_table.py"


def test_table_follows_the_json(tmp_path: Path) -> None:
    src = ROOT / "benchmarks" / "results" / "cascade_mc.json"
    data = json.loads(src.read_text())
    data["cpu_ratio"] = 123.4
    (tmp_path / "cascade_mc.json").write_text(json.dumps(data))
    text = readme_table.table(tmp_path)
    assert "123.4x" in text and text.count("\n| ") == 2  # the two kernel rows


def test_cost_model_rates_are_the_benchmarks() -> None:
    """The rates validate uses are the JSON's numbers, recomputed here from the JSON itself."""
    results = ROOT / "benchmarks" / "results"
    mc = json.loads((results / "cascade_mc.json").read_text())
    ex = json.loads((results / "cascade_exact.json").read_text())
    assert mc["cpu_samples_per_s"] == measured.MC_SAMPLES_PER_CORE_S
    assert mc["cpu_samples_per_s"] == cost.MEASURED_SAMPLES_PER_CORE_S
    per_bin_level = 2 * ex["wall_s"] / (8 * 60 * 2000**2)  # 2 processes, 8 St_L x 60 x 2000^2
    assert abs(cost.EXACT_CORE_S_PER_BIN_LEVEL / per_bin_level - 1) < 1e-12


def test_sweep_comments_say_what_validate_says() -> None:
    """A sweep's generated cost comment is cascade validate's estimate for that file."""
    sweep = ROOT / "sweeps" / "paper-table2-deep.toml"
    comment = " ".join(
        line.lstrip("# ").strip() for line in sweep.read_text().splitlines() if line.startswith("#")
    )
    for line in cost.describe(cost.estimate_cost(load_spec(sweep))):
        assert " ".join(line.split()) in " ".join(comment.split())


def test_check_reports_a_stale_file(tmp_path: Path) -> None:
    """A changed JSON makes the rendered files differ from the ones on disk."""
    results = tmp_path / "results"
    shutil.copytree(ROOT / "benchmarks" / "results", results)
    data = json.loads((results / "paper_inner.json").read_text())
    data["wall_s"] = 999.0
    (results / "paper_inner.json").write_text(json.dumps(data))
    rendered = readme_table.render_all(results)
    readme = ROOT / "README.md"
    assert "999 s" in rendered[readme] and rendered[readme] != readme.read_text()
    # the sweep's own comment follows too
    inner = ROOT / "sweeps" / "paper-inner.toml"
    assert "999 s" in rendered[inner]


def test_replace_block_needs_its_markers() -> None:
    text = "a\n<!-- generated:x:begin -->\nold\n<!-- generated:x:end -->\nb\n"
    assert readme_table.replace_block(text, "x", "new") == (
        "a\n<!-- generated:x:begin -->\nnew\n<!-- generated:x:end -->\nb\n"
    )
    try:
        readme_table.replace_block("no markers", "x", "new")
    except SystemExit as err:
        assert "'x'" in str(err)
    else:
        raise AssertionError("a missing block must stop the generator")


def test_check_mode_exit_status() -> None:
    """``readme_table.py --check`` exits 0 on the committed tree (and names nothing stale)."""
    import subprocess

    out = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "readme_table.py"), "--check"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    assert "stale" not in out.stdout
