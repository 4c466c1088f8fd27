"""`cascade paper` with the claims x choices matrix (docs/paper.md#choices, issue 37 item 3):
one run from an empty catalog (both paper sweeps computed, the page with the matrix), then two
runs on the catalog it made, with and without the matrix (``--no-choices``), so the matrix's
extra time is measured twice: as the page reports it and as the difference of the warm runs.
Goals: the cold run within 600 s, the matrix within 300 s, on the 2-core machine. Prints one JSON
object on stdout, with the load average before and after (the machine may be shared).

    nice -n 10 python benchmarks/paper_choices.py > benchmarks/results/paper_choices.json
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GOALS = {"cold_wall_s": 600.0, "matrix_s": 300.0}


def run_paper(catalog: Path, store: Path, out: Path, *extra: str) -> tuple[float, str]:
    cmd = [sys.executable, "-m", "pipeline.cli", "paper", "--catalog", str(catalog),
           "--store", str(store), "--out", str(out), *extra]  # fmt: skip
    t0 = time.perf_counter()
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"cascade paper failed ({done.returncode}): {done.stderr[-2000:]}")
    return wall, (out / "paper.html").read_text()


def matrix_seconds(page: str) -> float | None:
    """The matrix's own time, as the page prints it below the matrix."""
    section = page.split('<h2 id="choices">', 1)[-1]
    found = re.search(r"Computed in ([0-9.]+) s", section)
    return float(found.group(1)) if found else None


def main() -> None:
    result: dict = {
        "command": "nice -n 10 python benchmarks/paper_choices.py",
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "load_average_before": list(os.getloadavg()),
        "cpus": os.cpu_count(),
        "goals": GOALS,
    }
    with tempfile.TemporaryDirectory(prefix="bench-paper-choices-") as tmp:
        work = Path(tmp)
        catalog, store = work / "catalog", work / "results"
        cold, page = run_paper(catalog, store, work / "cold")
        result["cold_wall_s"] = cold
        result["cold_matrix_s"] = matrix_seconds(page)
        result["cold_verdicts"] = re.search(r"Verdicts: ([^.]*)\.", page).group(1)  # type: ignore[union-attr]
        warm_with, page = run_paper(catalog, store, work / "warm")
        warm_without, _ = run_paper(catalog, store, work / "warm-no", "--no-choices")
        result["warm_wall_s"] = warm_with
        result["warm_matrix_s"] = matrix_seconds(page)
        result["warm_no_choices_wall_s"] = warm_without
        result["matrix_extra_s_from_warm_runs"] = warm_with - warm_without
    result["load_average_after"] = list(os.getloadavg())
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
