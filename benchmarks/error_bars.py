"""Cost of the Monte-Carlo error estimate (issue 13 goals). Prints one JSON object on stdout.

    python benchmarks/error_bars.py sweeps [--sweep quickstart] [--sweep paper-table2-small]
                                           [--keep DIR]
    python benchmarks/error_bars.py memory

``sweeps``: each sweep end to end on a fresh embedded LocalCluster (2 workers x 1 thread), once
as shipped (``cascade.error_groups`` defaults to ``min(shards, 8)``) and once with
``error_groups = 1`` (no estimate), alternating, ``--repeat`` times each; the goal is at most
25% more wall time. The CPU time of the workers and the client is reported next to the wall
time: on a shared machine it is the steadier measure of the work added. ``--keep DIR`` keeps
the stores of the last repetition (with and without errors) under ``DIR``.

``memory``: one evaluate task of paper-table2-small's scale (2000^2 bins, 30 levels, 8 shards of
3200 cascades of St_L = 0.16, its largest crop boxes) in a fresh process, with and without the
error estimate: peak RSS of that process (goal: at most 1.5x) and the task's wall time.
The machine is shared: compare the ratios, not the absolute numbers.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.sweep.runner import dask_client, run_sweep  # noqa: E402
from pipeline.sweep.spec import load_spec, parse_spec  # noqa: E402


def _peak_rss_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2


def without_errors(spec_path: Path):  # type: ignore[no-untyped-def]
    """The same sweep with ``error_groups = 1`` (and another name: another identity)."""
    text = spec_path.read_text()
    spec = load_spec(spec_path)
    text = text.replace(f'name = "{spec.name}"', f'name = "{spec.name}-noerr"')
    text = text.replace("[cascade]\n", "[cascade]\nerror_groups = 1\n", 1)
    out = parse_spec(text)
    assert out.cascade == dataclasses.replace(spec.cascade, error_groups=1)
    return out


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def timed_run(spec, store_dir: Path) -> dict:  # type: ignore[no-untyped-def]
    """Wall time, and CPU time of the workers and this client: on a shared machine the wall
    time mostly measures the other users, the CPU time measures the work."""
    with dask_client(None, 2, 1, None) as client:
        client.run(lambda: None)
        cpu0 = sum(client.run(_cpu_s).values()) + _cpu_s()
        t0 = time.perf_counter()
        report = run_sweep(spec, store_dir, catalog_dir=store_dir / "catalog", client=client)
        wall = time.perf_counter() - t0
        cpu = sum(client.run(_cpu_s).values()) + _cpu_s() - cpu0
        rss = sorted(client.run(_peak_rss_gb).values())
    return {
        "wall_s": wall,
        "cpu_s": cpu,
        "peak_rss_gb_per_worker": rss,
        "store": str(report.store),
    }


def bench_sweeps(names: list[str], repeat: int, keep: Path | None) -> dict:
    out: dict = {"benchmark": "error_bars_sweeps", "workers": 2, "repeat": repeat}
    for name in names:
        path = ROOT / "sweeps" / f"{name}.toml"
        spec = load_spec(path)
        plain = without_errors(path)
        runs: dict[str, list[dict]] = {"with": [], "without": []}
        for r in range(repeat):
            last = r == repeat - 1
            for label, s in (("without", plain), ("with", spec)):
                base = keep if (keep is not None and last) else Path(tempfile.mkdtemp())
                res = timed_run(s, base / label)
                runs[label].append(res)
                if not (keep is not None and last):
                    shutil.rmtree(base)
        best = {k: min(x["wall_s"] for x in v) for k, v in runs.items()}
        cpu = {k: min(x["cpu_s"] for x in v) for k, v in runs.items()}
        out[name] = {
            "error_groups": spec.cascade.error_groups,
            "wall_s_without_errors": [x["wall_s"] for x in runs["without"]],
            "wall_s_with_errors": [x["wall_s"] for x in runs["with"]],
            "wall_overhead_best_of": best["with"] / best["without"] - 1.0,
            "cpu_s_without_errors": [x["cpu_s"] for x in runs["without"]],
            "cpu_s_with_errors": [x["cpu_s"] for x in runs["with"]],
            "cpu_overhead_best_of": cpu["with"] / cpu["without"] - 1.0,
            "peak_rss_gb_per_worker_without": runs["without"][-1]["peak_rss_gb_per_worker"],
            "peak_rss_gb_per_worker_with": runs["with"][-1]["peak_rss_gb_per_worker"],
        }
        if keep is not None:
            out[name]["stores"] = [runs["with"][-1]["store"], runs["without"][-1]["store"]]
    return out


_CHILD = """
import dataclasses, json, resource, sys, time
sys.path.insert(0, {root!r})
from pipeline.sweep.plan import EvaluateTask, make_plan
from pipeline.sweep.spec import parse_spec
from pipeline.sweep.tasks import execute
from pipeline.sweep.workspace import Workspace
spec = parse_spec({text!r})
plan = make_plan(spec)
task = next(t for t in plan.tasks if isinstance(t, EvaluateTask))
if not {errors}:
    task = dataclasses.replace(task, error_groups=())
t0 = time.perf_counter()
execute(task, Workspace({store!r}, {work!r}, spec.spec_hash))
wall = time.perf_counter() - t0
print(json.dumps({{"wall_s": wall,
                   "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2}}))
"""


def bench_memory() -> dict:
    from pipeline.sweep.plan import ReduceTask, ShardTask, make_plan
    from pipeline.sweep.tasks import execute
    from pipeline.sweep.workspace import Workspace, prepare_store, store_paths

    text = (ROOT / "sweeps" / "paper-table2-small.toml").read_text()
    text = text.replace('name = "paper-table2-small"', 'name = "bench-errbars-memory"')
    text = text.replace("St_L = [0.16, 0.08, 0.04, 0.02, 0.01, 0.005, 0.0025]", "St_L = [0.16]")
    spec = parse_spec(text)
    plan = make_plan(spec)
    c = spec.cascade
    with tempfile.TemporaryDirectory() as tmp:
        store, work = store_paths(spec, Path(tmp))
        prepare_store(plan, store, Path(tmp) / "catalog")
        ws = Workspace(str(store), str(work), spec.spec_hash)
        t0 = time.perf_counter()
        for t in plan.tasks:
            if isinstance(t, ShardTask):
                execute(t, ws)
        shard_s = time.perf_counter() - t0
        execute(next(t for t in plan.tasks if isinstance(t, ReduceTask)), ws)

        def child(errors: bool) -> dict:
            code = _CHILD.format(
                root=str(ROOT), text=text, errors=errors, store=str(store), work=str(work)
            )
            res = subprocess.run(
                [sys.executable, "-c", code], capture_output=True, text=True, check=True
            )
            return json.loads(res.stdout)

        child(True)  # compile and cache the numba kernels before anything is measured
        runs = {"without": [], "with": []}
        for _ in range(2):
            runs["without"].append(child(False))
            runs["with"].append(child(True))
    rss = {k: min(x["peak_rss_gb"] for x in v) for k, v in runs.items()}
    wall = {k: min(x["wall_s"] for x in v) for k, v in runs.items()}
    return {
        "benchmark": "error_bars_memory",
        "bins": c.bins,
        "levels": c.levels,
        "shards": c.shards,
        "error_groups": c.error_groups,
        "cascades_per_shard": c.cascades // c.shards,
        "shard_stage_s_one_process": shard_s,
        "evaluate_peak_rss_gb_without": rss["without"],
        "evaluate_peak_rss_gb_with": rss["with"],
        "memory_ratio": rss["with"] / rss["without"],
        "evaluate_wall_s_without": wall["without"],
        "evaluate_wall_s_with": wall["with"],
        "evaluate_time_ratio": wall["with"] / wall["without"],
    }


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("what", choices=("sweeps", "memory"))
    p.add_argument("--sweep", action="append", default=None)
    p.add_argument("--repeat", type=int, default=1)
    p.add_argument("--keep", type=Path, default=None)
    args = p.parse_args()
    if args.what == "sweeps":
        out = bench_sweeps(args.sweep or ["quickstart"], args.repeat, args.keep)
    else:
        out = bench_memory()
    print(json.dumps(out))


if __name__ == "__main__":
    main()
