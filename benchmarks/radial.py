"""``cascade run sweeps/radial.toml`` end to end from nothing, then a radial re-evaluation with
new distances over the solved cubes (docs/regions.md#radial). Prints ONE JSON object (and
writes it with ``--out``).

1. ``cascade validate sweeps/radial.toml``'s prediction (core time over the 2 cores);
2. ``cascade run sweeps/radial.toml`` into an empty store directory and catalog: wall time,
   the store's size, the run's summary lines;
3. the same sweep with other distances between the first's end points (so the same St_L span,
   the same cubes): ``cascade run`` again in the same catalog, which copies every cube; its wall
   time and the summary's copy line.

Both runs are the ``cascade`` console script (the embedded 2-worker cluster), under the
``nice`` of this process; ``os.getloadavg()`` before and after each.

    nice -n 10 .venv/bin/python benchmarks/radial.py --out benchmarks/results/radial.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "sweeps" / "radial.toml"
#: new distances between the shipped sweep's end points 1 and 30 AU (kept: the same St_L span)
NEW_DISTANCES = "a_au = [1, 1.2, 2.5, 6, 12, 17, 28, 30]"
CPU_S: list[float] = []  # per cascade run: the CPU seconds of the process and its workers


def _cascade() -> str:
    return str(Path(sys.executable).with_name("cascade"))


def _children_cpu_s() -> float:
    """CPU seconds of the waited-for children and their descendants (the workers included)."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _run(args: list[str]) -> tuple[float, str, tuple[float, ...], tuple[float, ...]]:
    before = os.getloadavg()
    t0 = time.perf_counter()
    cpu0 = _children_cpu_s()
    done = subprocess.run(args, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    CPU_S.append(_children_cpu_s() - cpu0)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed ({done.returncode}):\n{done.stderr[-3000:]}")
    return wall, done.stdout + done.stderr, before, os.getloadavg()


def _size(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out")
    ap.add_argument("--tmp", default=None)
    ap.add_argument("--keep", action="store_true", help="keep the stores (and print where)")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    from pipeline.sweep.cost import estimate_cost
    from pipeline.sweep.spec import load_spec

    spec = load_spec(SPEC)
    cost = estimate_cost(spec)
    cores = 2
    tmp = Path(tempfile.mkdtemp(prefix="radial-bench-", dir=args.tmp))
    out: dict[str, object] = {
        "benchmark": "radial",
        "spec": "sweeps/radial.toml",
        "spec_hash": spec.spec_hash,
        "cubes": len(spec.cascade.St_L),
        "machine": {"cpu_count": os.cpu_count(), "python": platform.python_version()},
        "validate_prediction": {
            "cpu_s": cost.cpu_s,
            "cpu_total_s": cost.cpu_total_s,
            "wall_s_on_2_cores": cost.cpu_total_s / cores,
        },
        "niceness": os.nice(0),
    }
    try:
        store_dir, catalog = tmp / "results", tmp / "catalog"
        cmd = [_cascade(), "run", str(SPEC), "--store", str(store_dir), "--catalog", str(catalog)]
        wall, text, before, after = _run(cmd)
        store = store_dir / "radial.zarr"
        out["run"] = {
            "wall_s": wall,
            "load_average_before": before,
            "load_average_after": after,
            "store_bytes": _size(store),
            "summary": [ln for ln in text.splitlines() if ln.startswith("  ") or "complete" in ln][
                -12:
            ],
            "prediction_over_measured": (cost.cpu_total_s / cores) / wall,
            # the load-independent comparison: core-seconds used against those predicted
            "cpu_s": CPU_S[-1],
            "predicted_cpu_over_measured_cpu": cost.cpu_total_s / CPU_S[-1],
            "phase_lines": [
                ln.strip() for ln in text.splitlines() if re.search(r" in [0-9.]+ ?s", ln)
            ][-8:],
        }
        again = tmp / "radial-new-distances.toml"
        text_spec = SPEC.read_text()
        text_spec = re.sub(r"^a_au = \[.*\]$", NEW_DISTANCES, text_spec, flags=re.M)
        text_spec = text_spec.replace('name = "radial"', 'name = "radial-new-distances"')
        again.write_text(text_spec)
        new = load_spec(again)
        assert new.cube_identity == spec.cube_identity, "the new distances changed the cubes"
        new_cost = estimate_cost(new)
        cmd2 = [_cascade(), "run", str(again), "--store", str(store_dir), "--catalog", str(catalog)]
        wall2, text2, before2, after2 = _run(cmd2)
        lines = text2.splitlines()
        copied = [ln.strip() for ln in lines if "copied" in ln]
        out["reevaluation_new_distances"] = {
            "distances": NEW_DISTANCES,
            "wall_s": wall2,
            "load_average_before": before2,
            "load_average_after": after2,
            "copy_lines": copied,
            "phase_lines": [ln.strip() for ln in lines if re.search(r" in [0-9.]+ ?s", ln)][-8:],
            "summary": [ln for ln in lines if ln.startswith("  ") or "complete" in ln][-12:],
            "validate_radial_cpu_s": new_cost.cpu_s.get("radial"),
            "validate_cpu_total_s": new_cost.cpu_total_s,
            "cpu_s": CPU_S[-1],
        }
    finally:
        if args.keep:
            out["kept"] = str(tmp)
        else:
            shutil.rmtree(tmp, ignore_errors=True)
    text_out = json.dumps(out, indent=1)
    if args.out:
        Path(args.out).write_text(text_out + "\n")
    print(text_out)


if __name__ == "__main__":
    main()
