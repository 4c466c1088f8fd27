"""`cascade paper` end to end: from an empty catalog (both paper sweeps computed) and again with
every run in the catalog (reuse only). Issue 25 goals: <= 600 s cold, <= 60 s warm, on the
2-core machine. Prints one JSON object on stdout.

    python benchmarks/paper.py [--warm-only --catalog DIR] [--repeat N]

Cold runs write their stores to a temporary directory that is removed afterwards. ``--warm-only
--catalog DIR`` times only the reuse path against an existing catalog (read only; the page goes to
a temporary directory). The machine may be shared: every time is also given as a ratio to a
fixed CPU-bound calibration loop measured in the same run, and medians are reported.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GOALS = {"cold_wall_s": 600.0, "warm_wall_s": 60.0}


def calibration_s() -> float:
    """A fixed pure-Python loop: its time tracks how loaded the machine is."""
    t0 = time.perf_counter()
    total = 0
    for i in range(3_000_000):
        total += i * i % 7
    return time.perf_counter() - t0


def run_paper(catalog: Path, store: Path, out: Path) -> float:
    cmd = [sys.executable, "-m", "pipeline.cli", "paper", "--catalog", str(catalog),
           "--store", str(store), "--out", str(out)]  # fmt: skip
    t0 = time.perf_counter()
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"cascade paper failed ({done.returncode}): {done.stderr[-2000:]}")
    return wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--warm-only", action="store_true")
    parser.add_argument("--catalog", default=None, help="existing catalog (with --warm-only)")
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args()
    result: dict = {"machine_note": "shared 2-core machine; compare ratios, not seconds"}
    calib = [calibration_s()]
    with tempfile.TemporaryDirectory(prefix="bench-paper-") as tmp:
        work = Path(tmp)
        if args.warm_only:
            if args.catalog is None:
                raise SystemExit("--warm-only needs --catalog DIR")
            catalog = Path(args.catalog)
        else:
            catalog = work / "catalog"
            result["cold_wall_s"] = run_paper(catalog, work / "results", work / "page-cold")
            calib.append(calibration_s())
        warm = []
        for i in range(args.repeat):
            warm.append(run_paper(catalog, work / "results", work / f"page-warm-{i}"))
            calib.append(calibration_s())
        result["warm_wall_s_all"] = warm
        result["warm_wall_s"] = statistics.median(warm)
        shutil.rmtree(work / "results", ignore_errors=True)
    c = statistics.median(calib)
    result["calibration_s"] = c
    for key in ("cold_wall_s", "warm_wall_s"):
        if key in result:
            result[key.replace("_s", "_per_calibration")] = result[key] / c
    result["goals"] = GOALS
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
