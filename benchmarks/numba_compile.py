"""What numba's kernel compilation costs a fresh clone (issue 34), and whether concurrent
compilation into an empty cache is safe.

The package's kernels are ``@njit(cache=True)``: numba writes each compiled kernel into the
``__pycache__`` directory beside its module (``*.nbi`` index, ``*.nbc`` code). A fresh clone has
no such files, so the first process that runs a kernel compiles it; every later process loads it.
A ``cascade run`` starts a cluster of worker processes that all warm their kernels at once
(:mod:`pipeline.sweep.warmup`), so in a fresh clone they compile concurrently into the same empty
cache.

Here the ``pipeline`` package is copied without any ``__pycache__`` into a temporary directory
(the working tree's own cache is never touched) and fresh interpreters import the copy and run
:func:`pipeline.sweep.tasks.warm_kernels` for both methods (every kernel a worker runs: the
Monte-Carlo engine, the exact solver, the float32 encoding and the evaluation):

* ``empty_cache``: one process, empty cache (what the first process of a fresh clone pays);
* ``warm_cache``: one process, the cache the first one wrote (every later process);
* ``concurrent_empty_cache``: ``--workers`` processes started together on a new empty cache, as a
  ``cascade run``'s workers are; each one's seconds, whether all succeeded, and the cache files.

Prints ONE JSON object on stdout, with the conditions (date, load average before and after, CPU
count); ``--out FILE`` also writes it. Run: ``.venv/bin/python benchmarks/numba_compile.py``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Run in a fresh interpreter with the copy first on sys.path: import, then warm both methods.
CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import pipeline
from pipeline.sweep.plan import make_plan
from pipeline.sweep.spec import parse_spec
from pipeline.sweep.tasks import warm_kernels
t_import = time.perf_counter() - t0
assert pipeline.__file__.startswith(sys.argv[1]), pipeline.__file__
out = {"import_s": round(t_import, 3)}
for method in ("montecarlo", "exact"):
    mc = "prune_level = 4\ncascades = 8\nshards = 1\nseed = 1\n"
    extra = mc if method == "montecarlo" else ""
    spec = parse_spec(
        f'name = "warm"\n[cascade]\nmethod = "{method}"\nSt_L = [0.04]\nlevels = 6\n{extra}'
        'bins = 16\nlog10_range = [-4.0, 4.0]\n[nebula]\nregion = "inner"\nalpha = [1e-4]\n'
        'F_rho = [1]\nA_ratio = [1]\nF_beta = [1]\nthresholds = ["nominal"]\n'
    )
    out[f"warm_{method}_s"] = round(warm_kernels(method, make_plan(spec).combinations), 3)
out["total_s"] = round(time.perf_counter() - t0, 3)
out["cpu_s"] = round(time.process_time(), 3)  # this process's CPU time: less load-dependent
print(json.dumps(out))
"""


def _copy_package(dest: Path) -> Path:
    shutil.copytree(
        ROOT / "pipeline", dest / "pipeline", ignore=shutil.ignore_patterns("__pycache__")
    )
    return dest


def _cache_files(root: Path) -> dict[str, int]:
    return {
        "nbi": sum(1 for _ in root.rglob("*.nbi")),
        "nbc": sum(1 for _ in root.rglob("*.nbc")),
    }


def _start(root: Path) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(root)}
    env.pop("NUMBA_CACHE_DIR", None)  # numba's default: __pycache__ beside each module
    return subprocess.Popen(
        [sys.executable, "-c", CHILD, str(root)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=root,
    )


def _finish(proc: subprocess.Popen[str], t0: float) -> dict[str, object]:
    out, err = proc.communicate(timeout=900)
    wall = time.perf_counter() - t0
    result: dict[str, object] = {"returncode": proc.returncode, "wall_s": round(wall, 3)}
    if proc.returncode == 0:
        result.update(json.loads(out.strip().splitlines()[-1]))
    result["stderr_tail"] = err.strip().splitlines()[-3:]
    return result


def _one(root: Path) -> dict[str, object]:
    t0 = time.perf_counter()
    return _finish(_start(root), t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2, help="concurrent processes (default 2)")
    ap.add_argument("--out", type=Path, help="also write the JSON here")
    ap.add_argument("--note", default="", help="conditions: what else the machine was running")
    args = ap.parse_args()
    load_before = os.getloadavg()
    started = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    with tempfile.TemporaryDirectory(prefix="numba-compile-") as tmp:
        first = _copy_package(Path(tmp) / "sequential")
        empty = _one(first)
        cache_after_first = _cache_files(first)
        warm = _one(first)
        second = _copy_package(Path(tmp) / "concurrent")
        t0 = time.perf_counter()
        procs = [_start(second) for _ in range(args.workers)]
        concurrent = [_finish(p, t0) for p in procs]
        cache_after_concurrent = _cache_files(second)
        warm_after_concurrent = _one(second)
    result = {
        "benchmark": "numba_compile",
        "date_utc": started,
        "machine": f"{os.cpu_count()} CPUs",
        "conditions": args.note,
        "load_average_before": [round(x, 2) for x in load_before],
        "load_average_after": [round(x, 2) for x in os.getloadavg()],
        "empty_cache": empty,
        "cache_files_written": cache_after_first,
        "warm_cache": warm,
        "concurrent_empty_cache": {
            "processes": concurrent,
            "all_succeeded": all(p["returncode"] == 0 for p in concurrent),
            "cache_files_written": cache_after_concurrent,
            "next_process_warm": warm_after_concurrent,
        },
    }
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
