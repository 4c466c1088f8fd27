"""A newcomer's first `make demo`: clone the repository afresh, run `make demo` and measure its
wall time and the size of the `.venv` it leaves (issue 38: at most half of the 996 MB that an
install of every extra took); optionally the same size for an install of every extra at another
commit (the baseline), with `uv sync --frozen --all-extras` only.

    .venv/bin/python benchmarks/fresh_install.py [--baseline COMMIT] \
        > benchmarks/results/fresh_install.json

The clone is of this checkout's HEAD commit (uncommitted changes are not in it).

The package caches are whatever this machine's uv cache holds (say so when quoting the time:
a cold cache downloads every wheel); the load averages before and after are recorded.

`make demo` runs with ``PYTHONDONTWRITEBYTECODE`` removed from its environment, as in a
newcomer's shell: Python then writes the bytecode of every module the demo imports into the
``__pycache__`` folders of ``.venv`` (``pycache_mb``), which is part of what the user's disk
holds. Per distribution (``distributions_mb``, from each one's ``RECORD``) says what the size is
made of; ``venv_mb_hardlinked`` is the part that uv linked from its cache (the same files, no
second copy on that file system: ``du`` counts them all the same).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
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


def _mib(nbytes: int) -> float:
    return round(nbytes / 2**20, 1)


def _distributions(venv: Path, n: int = 16) -> dict[str, float]:
    """The ``n`` largest installed distributions [MiB, as ``du -sm``], each the files its
    ``RECORD`` lists (bytecode written later not included)."""
    (site,) = venv.glob("lib/python3*/site-packages")
    sizes: dict[str, float] = {}
    for info in site.glob("*.dist-info"):
        total = 0
        with (info / "RECORD").open(newline="") as f:
            for row in csv.reader(f):
                with contextlib.suppress(OSError):  # a RECORD line of a file not installed
                    total += (site / row[0]).resolve().stat().st_blocks * 512
        sizes[info.name.split("-")[0]] = _mib(total)
    return dict(sorted(sizes.items(), key=lambda kv: -kv[1])[:n])


def _pycache_and_hardlinked(venv: Path) -> tuple[float, float]:
    """[MiB] of the ``__pycache__`` folders of ``venv``, and of its files with more than one
    link (uv's hard links into its cache)."""
    pycache = hardlinked = 0
    for path in venv.rglob("*"):
        if path.is_symlink() or not path.is_file():
            continue
        st = path.stat()
        if "__pycache__" in path.parts:
            pycache += st.st_blocks * 512
        if st.st_nlink > 1:
            hardlinked += st.st_blocks * 512
    return _mib(pycache), _mib(hardlinked)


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
    # as in a newcomer's shell: Python writes bytecode (this machine's environment may say not to)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    before = _load()
    t0 = time.perf_counter()
    done = subprocess.run(["make", "demo"], cwd=clone, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        sys.exit(f"make demo failed ({done.returncode}):\n{done.stderr[-2000:]}")
    # the longest gap between two lines of the demo's output is not measured here: make's
    # stdout and stderr are captured apart (tests/cli/test_progress.py tests the heartbeat)
    after = _load()
    pycache, hardlinked = _pycache_and_hardlinked(clone / ".venv")
    return {
        "commit": head,
        "make_demo_wall_s": round(wall, 1),
        "venv_mb": _du_mb(clone / ".venv"),
        "pycache_mb": pycache,
        "venv_mb_hardlinked": hardlinked,
        "largest_packages_mb": _largest(clone / ".venv"),
        "distributions_mb": _distributions(clone / ".venv"),
        "load_average_before": before,
        "load_average_after": after,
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
                # started under `nice`, the time is not an idle machine's even at a low load
                "niceness": os.nice(0),
            },
            "demo": fresh_demo(tmp),
        }
        if a.baseline:
            out["baseline_all_extras"] = baseline_install(tmp, a.baseline)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
