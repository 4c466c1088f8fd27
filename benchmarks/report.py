"""`cascade report` and every `cascade plot` kind on a finished run: wall time, peak memory and
bytes read (issue 10 goals: report <= 60 s and <= 2 GB, each plot <= 10 s). Prints one JSON
object on stdout.

    python benchmarks/report.py [STORE]     # default results/paper-inner.zarr

STORE is only read; the report and the figures go to a temporary directory. Each command runs in
a fresh process (as a user runs it) that records its own peak RSS and the bytes it read through
read(2) (``/proc/self/io`` ``rchar``: the store's chunks it touched, page cache or not). The
machine may be shared: times are also given as a ratio to a fixed CPU-bound calibration loop
measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

KINDS = ("joint-pdf", "imf", "peaks", "concentration", "settling", "diameter")
GOALS = {"report_wall_s": 60.0, "report_peak_rss_gb": 2.0, "plot_wall_s": 10.0}

# Runs one `cascade` command in this fresh process, then records what it cost.
CHILD = """
import json, resource, sys, time
t0 = time.perf_counter()
from pipeline.cli import main
code = main(sys.argv[2:])
wall = time.perf_counter() - t0
io = dict(line.split(": ") for line in open("/proc/self/io").read().splitlines())
json.dump({"exit": code, "wall_s": wall, "rchar": int(io["rchar"]),
           "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2},
          open(sys.argv[1], "w"))
"""


def _spin(n: int = 5_000_000) -> float:
    t = time.perf_counter()
    x = 0
    for i in range(n):
        x += i * i % 7
    return time.perf_counter() - t


def calibration_s() -> float:
    """Best of three of a fixed pure-Python loop: how fast this machine is right now."""
    return min(_spin() for _ in range(3))


def run_cascade(args: list[str], scratch: Path) -> dict:
    record = scratch / "record.json"
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, str(record), *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    outer = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"cascade {' '.join(args)} failed: {proc.stderr.strip()}")
    out = json.loads(record.read_text())
    out["process_wall_s"] = outer  # interpreter start and imports included
    out["read_gb"] = out.pop("rchar") / 1e9
    out["stdout"] = proc.stdout.strip().splitlines()
    return out


def store_size_gb(store: Path) -> float:
    return sum(p.stat().st_size for p in store.rglob("*") if p.is_file()) / 1e9


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("store", nargs="?", default="results/paper-inner.zarr")
    args = p.parse_args()
    store = Path(args.store).resolve()
    if not (store / "zarr.json").exists():
        sys.exit(f"benchmarks/report.py: {store} is not a run store (run the sweep first)")
    calib_before = calibration_s()
    with tempfile.TemporaryDirectory(prefix="cascade-report-bench-") as tmp:
        scratch = Path(tmp)
        report = run_cascade(["report", str(store), "-o", str(scratch / "report.html")], scratch)
        report["html_mb"] = (scratch / "report.html").stat().st_size / 1e6
        plots = {}
        for kind in KINDS:
            plots[kind] = run_cascade(
                ["plot", kind, str(store), "-o", str(scratch / f"{kind}.png")], scratch
            )
    calib_after = calibration_s()
    calib = min(calib_before, calib_after)
    slowest_plot = max(v["process_wall_s"] for v in plots.values())
    result = {
        "benchmark": "report",
        "store": str(store),
        "store_size_gb": store_size_gb(store),
        "machine": {
            "cpus": os.cpu_count(),
            "load_average_1min": os.getloadavg()[0],
            "calibration_loop_s": calib,
            "calibration_before_after_s": [calib_before, calib_after],
        },
        "report": report,
        "plots": plots,
        "report_wall_over_calibration": report["process_wall_s"] / calib,
        "slowest_plot_wall_over_calibration": slowest_plot / calib,
        "goals": GOALS,
        "met": {
            "report_wall_s": report["process_wall_s"] <= GOALS["report_wall_s"],
            "report_peak_rss_gb": report["peak_rss_gb"] <= GOALS["report_peak_rss_gb"],
            "plot_wall_s": slowest_plot <= GOALS["plot_wall_s"],
        },
    }
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
