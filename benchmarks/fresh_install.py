"""A newcomer's first `make demo`: clone the repository afresh, run `make demo` and measure its
wall time and the size of the `.venv` it leaves (issue 38: at most half of the 996 MB that an
install of every extra took); optionally the same size for an install of every extra at another
commit (the baseline), with `uv sync --frozen --all-extras` only.

    .venv/bin/python benchmarks/fresh_install.py [--baseline COMMIT] \
        > benchmarks/results/fresh_install.json

The clone is of this checkout's HEAD commit (uncommitted changes are not in it).

The package caches are whatever this machine's uv cache holds (say so when quoting the time:
a cold cache downloads every wheel); the load averages before and after are recorded.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _load() -> list[float]:
    return [float(v) for v in Path("/proc/loadavg").read_text().split()[:3]]


def _du_mb(path: Path) -> int:
    out = subprocess.run(["du", "-sm", str(path)], capture_output=True, text=True, check=True)
    return int(out.stdout.split()[0])


def _largest(venv: Path, n: int = 8) -> dict[str, int]:
    """The ``n`` largest entries of the environment's site-packages [MB]."""
    (site,) = venv.glob("lib/python3*/site-packages")
    sizes = {p.name: _du_mb(p) for p in site.iterdir() if p.is_dir()}
    return dict(sorted(sizes.items(), key=lambda kv: -kv[1])[:n])


def _clone(where: Path, commit: str | None) -> str:
    subprocess.run(["git", "clone", "-q", str(ROOT), str(where)], check=True)
    if commit is not None:
        subprocess.run(["git", "-C", str(where), "checkout", "-q", commit], check=True)
    head = subprocess.run(
        ["git", "-C", str(where), "rev-parse", "HEAD"], capture_output=True, text=True, check=True
    )
    return head.stdout.strip()


def fresh_demo(tmp: Path) -> dict[str, object]:
    """`make demo` in a fresh clone of this checkout's HEAD commit."""
    clone = tmp / "demo"
    here = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True, check=True
    )
    head = _clone(clone, here.stdout.strip())
    before = _load()
    t0 = time.perf_counter()
    done = subprocess.run(["make", "demo"], cwd=clone, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        sys.exit(f"make demo failed ({done.returncode}):\n{done.stderr[-2000:]}")
    # the longest gap between two lines of the demo's output is not measured here: make's
    # stdout and stderr are captured apart (tests/cli/test_progress.py tests the heartbeat)
    return {
        "commit": head,
        "make_demo_wall_s": round(wall, 1),
        "venv_mb": _du_mb(clone / ".venv"),
        "largest_packages_mb": _largest(clone / ".venv"),
        "load_average_before": before,
        "load_average_after": _load(),
    }


def baseline_install(tmp: Path, commit: str) -> dict[str, object]:
    """The environment of every extra at ``commit``: `uv sync --frozen --all-extras` only."""
    clone = tmp / "baseline"
    head = _clone(clone, commit)
    env = {**os.environ, "UV_PYTHON_DOWNLOADS": "never"}
    before = _load()
    t0 = time.perf_counter()
    subprocess.run(
        ["uv", "sync", "--frozen", "--all-extras", "--python", "python3"],
        cwd=clone, capture_output=True, text=True, check=True, env=env,
    )  # fmt: skip
    wall = time.perf_counter() - t0
    return {
        "commit": head,
        "uv_sync_all_extras_wall_s": round(wall, 1),
        "venv_mb": _du_mb(clone / ".venv"),
        "load_average_before": before,
        "load_average_after": _load(),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--baseline", default=None, help="commit whose all-extras install to size")
    a = p.parse_args()
    if shutil.which("uv") is None:
        sys.exit("uv is not on PATH")
    with tempfile.TemporaryDirectory(prefix="fresh-install-") as d:
        tmp = Path(d)
        out: dict[str, object] = {
            "benchmark": "fresh_install",
            "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "machine": {
                "cpus": os.cpu_count(),
                "processor": platform.processor() or platform.machine(),
                "python": platform.python_version(),
                "uv_cache": "warm (this machine's uv cache; a cold cache downloads every wheel)",
            },
            "demo": fresh_demo(tmp),
        }
        if a.baseline:
            out["baseline_all_extras"] = baseline_install(tmp, a.baseline)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
