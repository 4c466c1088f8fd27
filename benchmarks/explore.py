"""`cascade explore` on finished runs: page size, write time and Chromium render time (issue 26
goals for paper-inner: <= 15 MB, written in <= 20 s, rendered in <= 3 s). Prints one JSON object.

    python benchmarks/explore.py [STORE ...]     # default results/paper-inner.zarr

Each STORE is only read; the pages go to a temporary directory. `cascade explore` runs in a fresh
process (as a user runs it), which records its wall time, its CPU time (user + system, every
thread: nearly independent of how busy a shared machine is) and its peak RSS. The page is then
opened ``--loads`` times in Debian's headless Chromium (Playwright, the system browser, a fresh
profile): the render time is ``performance.now()`` (milliseconds since navigation started) when
the Bokeh document is first idle, i.e. every plot and widget is drawn. The same is measured for
a trivial static page as the browser's own floor. Medians are quoted; the machine may be shared,
so a fixed CPU-bound calibration loop measured in the same run is given too.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GOALS = {"html_mb": 15.0, "write_wall_s": 20.0, "render_s": 3.0}
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]

# Runs `cascade explore` in this fresh process, then records what it cost.
CHILD = """
import json, resource, sys, time
t0 = time.perf_counter()
from pipeline.cli import main
code = main(sys.argv[2:])
wall = time.perf_counter() - t0
ru = resource.getrusage(resource.RUSAGE_SELF)
json.dump({"exit": code, "wall_s": wall, "cpu_s": ru.ru_utime + ru.ru_stime,
           "peak_rss_gb": ru.ru_maxrss / 1024**2}, open(sys.argv[1], "w"))
"""

IDLE_AT = """() => (window.Bokeh && Bokeh.documents.length > 0 && Bokeh.documents[0].is_idle)
  ? performance.now() : false"""


def _spin(n: int = 5_000_000) -> float:
    t = time.perf_counter()
    x = 0
    for i in range(n):
        x += i * i % 7
    return time.perf_counter() - t


def calibration_s() -> float:
    """Best of three of a fixed pure-Python loop: how fast this machine is right now."""
    return min(_spin() for _ in range(3))


def write_page(store: Path, out: Path, scratch: Path) -> dict:
    record = scratch / "record.json"
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, str(record), "explore", str(store), "-o", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=1200,
    )
    outer = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"cascade explore {store} failed: {proc.stderr.strip()}")
    result = json.loads(record.read_text())
    result["process_wall_s"] = outer  # interpreter start and imports included
    result["html_mb"] = out.stat().st_size / 1e6
    return result


def render_times_s(
    pages: list[tuple[Path, bool]], loads: int, timeout_s: float = 120.0
) -> list[list[float]]:
    """Per ``(page, is_bokeh)``, ``loads`` render times in one headless Chromium (a fresh tab
    each): until the Bokeh document is idle, or until the load event of a static page."""
    from playwright.sync_api import sync_playwright

    binary = shutil.which("chromium") or shutil.which("chromium-browser")
    if binary is None:
        raise SystemExit("benchmarks/explore.py: chromium is not installed")
    profile = tempfile.mkdtemp(prefix="cascade-explore-bench-")
    out: list[list[float]] = []
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch_persistent_context(
                profile, executable_path=binary, headless=True, args=CHROMIUM_ARGS,
                viewport={"width": 1400, "height": 1300},
            )  # fmt: skip
            try:
                for page_path, is_bokeh in pages:
                    times = []
                    for _ in range(loads):
                        page = browser.new_page()
                        page.goto(page_path.as_uri())
                        if is_bokeh:
                            handle = page.wait_for_function(
                                IDLE_AT, polling="raf", timeout=timeout_s * 1000
                            )
                            times.append(float(handle.json_value()) / 1000.0)
                        else:
                            times.append(float(page.evaluate("() => performance.now()")) / 1000.0)
                        page.close()
                    out.append(times)
            finally:
                browser.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("stores", nargs="*", default=["results/paper-inner.zarr"])
    p.add_argument("--loads", type=int, default=5, help="page loads per page (default 5)")
    args = p.parse_args()
    stores = [Path(s).resolve() for s in args.stores]
    for store in stores:
        if not (store / "zarr.json").exists():
            sys.exit(f"benchmarks/explore.py: {store} is not a run store (run the sweep first)")
    calib_before = calibration_s()
    load_before = os.getloadavg()[0]
    runs = {}
    with tempfile.TemporaryDirectory(prefix="cascade-explore-bench-") as tmp:
        scratch = Path(tmp)
        static = scratch / "static.html"
        static.write_text("<!DOCTYPE html><html><body><p>static baseline</p></body></html>")
        pages = []
        for store in stores:
            out = scratch / f"{store.stem}-explore.html"
            runs[store.stem] = {"store": store.name, "write": write_page(store, out, scratch)}
            pages.append(out)
        times = render_times_s([(static, False)] + [(q, True) for q in pages], args.loads)
    calib_after = calibration_s()
    static_s = statistics.median(times[0])
    for run, t in zip(runs.values(), times[1:], strict=True):
        render = statistics.median(t)
        w = run["write"]
        run["render_s"] = {"median": render, "all": t, "over_static_page": render / static_s}
        run["met"] = {
            "html_mb": w["html_mb"] <= GOALS["html_mb"],
            "write_wall_s": w["process_wall_s"] <= GOALS["write_wall_s"],
            "write_cpu_s": w["cpu_s"] <= GOALS["write_wall_s"],
            "render_s": render <= GOALS["render_s"],
        }
    result = {
        "benchmark": "explore",
        "machine": {
            "cpus": os.cpu_count(),
            "load_average_1min_before_after": [load_before, os.getloadavg()[0]],
            "calibration_loop_s_before_after": [calib_before, calib_after],
        },
        "static_page_render_s": {"median": static_s, "all": times[0]},
        "runs": runs,
        "goals": GOALS,
    }
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
