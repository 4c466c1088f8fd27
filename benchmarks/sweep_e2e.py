"""End-to-end sweep benchmarks (issues 4 and 14). Prints one JSON object on stdout.

    python benchmarks/sweep_e2e.py demo          # sweeps/quickstart.toml on 2 workers
    python benchmarks/sweep_e2e.py paper-inner   # sweeps/paper-inner.toml end to end + evaluate
    python benchmarks/sweep_e2e.py scaling       # one Monte-Carlo sweep on 1 and on 2 workers

Every run goes to a fresh temporary store (``--tmp DIR``, default the system's), deleted at the
end. Peak memory is each worker process's peak RSS. ``wall_s`` is the whole ``run_sweep``
(template, cascade, evaluate, consolidation) on 2 workers; ``evaluate_wall_s`` re-runs the
evaluate stage alone on the finished cube.

Stage times are the seconds the workers spent, summed over both, in the exact solver
(``solve``), writing cube planes (``write``: float32 rounding, compression, files), reading
them back (``read``), evaluating (``evaluate``, without the reads) and writing the ``imf``
regions (``imf_write``), measured by wrapping those functions in the workers: ``stages_s`` by
the wall clock, ``stages_cpu_s`` by the worker process's CPU time (``time.process_time``, which
leaves out time spent waiting for a core on a loaded machine).
``calibration`` times fixed numpy/scipy workloads in this process (an FFT convolution like the
one the solver used for long kernel tails before its recursion, and a cumulative sum like the
evaluation's) so that runs on different or loaded machines can be compared; ``load_average``
is ``os.getloadavg()`` before and after.

``paper-inner`` also reports the store's size and file count, the largest relative difference of
every ``imf`` variable from ``--reference`` (a store of the same sweep written before, e.g. with
another encoding), the largest relative difference between the stored ``imf`` and a
re-evaluation of the stored cube, and a lazy read of one plane (``benchmarks/lazy_read.py``).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.store import cube, results, zarr_io  # noqa: E402
from pipeline.sweep.runner import dask_client, run_sweep  # noqa: E402
from pipeline.sweep.spec import load_spec, parse_spec  # noqa: E402


def _peak_rss_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2


def _spin(n: int) -> float:
    t = time.perf_counter()
    x = 0
    for i in range(n):
        x += i * i % 7
    return time.perf_counter() - t


def machine_speedup(n: int = 10_000_000) -> float:
    """How much faster this machine does two equal CPU-bound jobs in 2 processes than in 1.

    The baseline for the sweep's speedup: on a machine whose 2 vCPUs share one physical core the
    answer is ~1.0 and no code can scale past it.
    """
    from multiprocessing import get_context

    # best of three for each: the machine is shared and a single timing is easily disturbed
    serial = 2 * min(_spin(n) for _ in range(3))
    with get_context("spawn").Pool(2) as pool:
        pool.map(_spin, [1000, 1000])  # start both processes first
        parallel = min(max(pool.map(_spin, [n, n])) for _ in range(3))  # timed in-process
    return serial / parallel


def calibration() -> dict:
    """Seconds of fixed numpy/scipy workloads (best of 3), to compare machines and loads."""
    from scipy import fft as sfft

    rng = np.random.default_rng(0)
    a = rng.random((2000, 4096))
    k = rng.random(4096)

    def convolve() -> None:
        sfft.irfft(sfft.rfft(a, axis=1) * sfft.rfft(k), axis=1)

    def cumsum() -> None:
        np.cumsum(a[:, ::-1], axis=0)

    out = {}
    for name, fn in (("fft_convolution_2000x4096_s", convolve), ("cumsum_2000x4096_s", cumsum)):
        times = []
        for _ in range(3):
            t = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t)
        out[name] = min(times)
    return out


def _install_stage_timers() -> None:
    """In a worker: wrap the solver, cube I/O, evaluation and imf writes to sum their time."""
    import time as _time

    import pipeline.model.exact as exact_mod
    import pipeline.sweep.runner as runner_mod
    import pipeline.sweep.tasks as tasks_mod
    from pipeline.store import cube as cube_mod
    from pipeline.store import results as results_mod

    if getattr(runner_mod, "_stage_seconds", None) is not None:
        return
    stages = ("solve", "write", "read", "evaluate", "imf_write")
    seconds = {k: 0.0 for k in stages} | {f"cpu_{k}": 0.0 for k in stages}
    runner_mod._stage_seconds = seconds

    def start(inner: tuple[str, ...]) -> tuple[float, float, float, float]:
        return (
            _time.perf_counter(),
            _time.process_time(),
            sum(seconds[k] for k in inner),
            sum(seconds[f"cpu_{k}"] for k in inner),
        )

    def add(stage: str, started: tuple[float, float, float, float], inner: tuple[str, ...]) -> None:
        """Charge the time since ``started`` to ``stage``, less what the ``inner`` stages were
        charged meanwhile (the evaluation pulls the cube's reads, or the exact writer's planes
        and so the solver's)."""
        t, c, before, cpu_before = started
        seconds[stage] += _time.perf_counter() - t - (sum(seconds[k] for k in inner) - before)
        seconds[f"cpu_{stage}"] += (
            _time.process_time() - c - (sum(seconds[f"cpu_{k}"] for k in inner) - cpu_before)
        )

    def timed(fn, stage, *inner):  # type: ignore[no-untyped-def]
        def wrapper(*args, **kwargs):  # type: ignore[no-untyped-def]
            started = start(inner)
            try:
                return fn(*args, **kwargs)
            finally:
                add(stage, started, inner)

        return wrapper

    def timed_iter(fn, stage, *inner):  # type: ignore[no-untyped-def]
        """A generator ``fn`` timed item by item."""

        def wrapper(*args, **kwargs):  # type: ignore[no-untyped-def]
            it = iter(fn(*args, **kwargs))
            while True:
                started = start(inner)
                try:
                    item = next(it)
                except StopIteration:
                    add(stage, started, inner)
                    return
                add(stage, started, inner)
                yield item

        return wrapper

    # tasks.py imports exact_levels from the package at call time, so patching it there counts
    exact_mod.exact_levels = timed_iter(exact_mod.exact_levels, "solve")
    cube_mod.write_exact_levels = timed_iter(cube_mod.write_exact_levels, "write", "solve")
    cube_mod.write_counts = timed(cube_mod.write_counts, "write")
    cube_mod.level_probabilities = timed_iter(cube_mod.level_probabilities, "read")
    evaluate = tasks_mod.evaluate_stokes
    tasks_mod.evaluate_stokes = timed(evaluate, "evaluate", "read", "write", "solve")
    results_mod.write_evaluation = timed(results_mod.write_evaluation, "imf_write")


def _stage_seconds() -> dict:
    import pipeline.sweep.runner as runner_mod

    return dict(getattr(runner_mod, "_stage_seconds", None) or {})


def _reset_stage_seconds() -> None:
    import pipeline.sweep.runner as runner_mod

    for k in getattr(runner_mod, "_stage_seconds", {}) or {}:
        runner_mod._stage_seconds[k] = 0.0


def _sum_stages(per_worker: dict, cpu: bool = False) -> dict:
    """Stage seconds summed over the workers: wall clock, or (``cpu``) process CPU time."""
    total: dict[str, float] = {}
    for stages in per_worker.values():
        for k, v in stages.items():
            if k.startswith("cpu_") == cpu:
                name = k.removeprefix("cpu_")
                total[name] = total.get(name, 0.0) + v
    return total


def timed_run(spec, workers: int, store_dir: Path) -> dict:
    with dask_client(None, workers, 1, None) as client:
        client.run(_install_stage_timers)
        load_before = os.getloadavg()
        t0 = time.perf_counter()
        report = run_sweep(spec, store_dir, catalog_dir=store_dir / "catalog", client=client)
        wall = time.perf_counter() - t0
        out = {
            "wall_s": wall,
            "store": str(report.store),
            "shards": report.shards_executed,
            "stages_s": _sum_stages(stage_seconds := client.run(_stage_seconds)),
            "stages_cpu_s": _sum_stages(stage_seconds, cpu=True),
            "load_average_before": load_before,
            "load_average_after": os.getloadavg(),
        }
        client.run(_reset_stage_seconds)
        if results.has_error_variables(report.store):
            # a Monte-Carlo error estimate needs the shard files, gone once the run is complete:
            # the evaluate stage cannot be re-run alone (benchmarks/error_bars.py times it)
            out["peak_rss_gb_per_worker"] = sorted(client.run(_peak_rss_gb).values())
            return out
        # evaluate stage alone: forget the imf completion flags and resume (cube is complete)
        for st in spec.cascade.St_L:
            zarr_io.mark_incomplete(report.store, results.GROUP, st)
        t1 = time.perf_counter()
        again = run_sweep(spec, store_dir, catalog_dir=store_dir / "catalog", client=client)
        out["evaluate_wall_s"] = time.perf_counter() - t1
        out["evaluate_stages_s"] = _sum_stages(stage_seconds := client.run(_stage_seconds))
        out["evaluate_stages_cpu_s"] = _sum_stages(stage_seconds, cpu=True)
        assert again.cascade_tasks == 0 and again.evaluate_tasks == len(spec.cascade.St_L)
        rss = client.run(_peak_rss_gb)
        out["peak_rss_gb_per_worker"] = sorted(rss.values())
        assert zarr_io.completed_flags(report.store, cube.GROUP).all()
    return out


def _max_rel_diff(a: np.ndarray, b: np.ndarray) -> float:
    """Largest ``|a - b| / |b|`` over finite pairs (0 where both are 0); inf if NaNs differ."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if not np.array_equal(np.isnan(a), np.isnan(b)):
        return float("inf")
    ok = ~np.isnan(b)
    d = np.abs(a[ok] - b[ok])
    scale = np.abs(b[ok])
    rel = np.where(d == 0, 0.0, d / np.where(scale == 0, np.inf, scale))
    rel = np.where((d > 0) & (scale == 0), np.inf, rel)
    return float(rel.max(initial=0.0))


def store_checks(store: Path, reference: Path | None) -> dict:
    """Size, imf agreement with a reference store and with a re-evaluation, lazy read."""
    import lazy_read
    import xarray as xr

    from pipeline.model.evaluation import evaluate_stokes
    from pipeline.sweep.plan import combination_grid, make_plan

    files = [p for p in store.rglob("*") if p.is_file()]
    out: dict = {
        "store_bytes": sum(p.stat().st_size for p in files),
        "store_files": len(files),
        "cube_bytes": sum(p.stat().st_size for p in files if "cascade" in p.parts),
    }
    imf = xr.open_zarr(store, group="imf", chunks=None)
    float_vars = [v for v in imf.data_vars if imf[v].dtype.kind == "f"]
    other_vars = [v for v in imf.data_vars if imf[v].dtype.kind != "f"]
    if reference is not None:
        ref = xr.open_zarr(reference, group="imf", chunks=None)
        # by label: a reference written before the coordinates were made ascending is reordered
        shared_f = [v for v in float_vars if v in ref]
        shared_o = [v for v in other_vars if v in ref]
        # the one intended change since such references were written: I_P_peak is NaN where
        # nothing forms (it was 0), so the reference is compared in that convention
        ref["I_P_peak"] = ref["I_P_peak"].where(ref["forms_planetesimals"])
        out["imf_max_rel_diff_vs_reference"] = {
            v: _max_rel_diff(imf[v].values, ref[v].reindex_like(imf[v]).values) for v in shared_f
        }
        out["imf_identical_vs_reference"] = {
            v: bool(np.array_equal(imf[v].values, ref[v].reindex_like(imf[v]).values))
            for v in shared_o
        }
    spec = load_spec(ROOT / "sweeps" / "paper-inner.toml")
    plan, combos = make_plan(spec), combination_grid(spec)
    worst: dict[str, float] = {}
    t = time.perf_counter()
    order = results.store_order(store, combos)  # evaluation (spec) order -> store order
    for st in plan.St_L:
        ev = evaluate_stokes(
            st, cube.level_probabilities(store, st), plan.grid, combos, params=spec.model
        )
        for v in ("I_P", "Phibar", "D_km", "D_peak_km", "Mdot_ratio"):
            values = np.asarray(getattr(ev, v))
            for axis, index in enumerate(order):
                values = np.take(values, index, axis=axis)
            stored = imf[v].sel(St_L=st).values
            worst[v] = max(worst.get(v, 0.0), _max_rel_diff(stored, values))
    out["reevaluation_max_rel_diff"] = worst
    out["reevaluation_s"] = time.perf_counter() - t
    cas = xr.open_zarr(store, group="cascade", chunks=None)
    if "stored_mass" in cas:
        mass = cas.stored_mass.values
        out["max_abs_stored_mass_plus_off_grid_minus_1"] = float(
            np.abs(mass + cas.off_grid_probability.values - 1.0).max()
        )
    out["lazy_read"] = lazy_read.measure(store, st_index=3, n_index=-1, repeats=5)
    out["lazy_read"].pop("store", None)
    return out


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("what", choices=("demo", "paper-inner", "scaling"))
    p.add_argument("--tmp", default=None, help="directory for the temporary stores")
    p.add_argument("--reference", type=Path, default=None, help="store to compare imf with")
    args = p.parse_args()
    calib = calibration()
    with tempfile.TemporaryDirectory(dir=args.tmp) as tmp:
        d = Path(tmp)
        if args.what == "demo":
            spec = load_spec(ROOT / "sweeps" / "quickstart.toml")
            out = {"benchmark": "demo", **timed_run(spec, 2, d)}
        elif args.what == "paper-inner":
            spec = load_spec(ROOT / "sweeps" / "paper-inner.toml")
            out = {"benchmark": "paper-inner", **timed_run(spec, 2, d)}
            out.update(store_checks(Path(out["store"]), args.reference))
        else:
            # the quickstart's Monte-Carlo sweep, in 16 shards per St_L for an even split
            text = (ROOT / "sweeps" / "quickstart.toml").read_text()
            text = text.replace("shards = 8 ", "shards = 16")
            spec = parse_spec(text)
            one = timed_run(spec, 1, d / "one")
            two = timed_run(spec, 2, d / "two")
            machine = machine_speedup()
            out = {
                "benchmark": "scaling",
                "machine_speedup_2_processes": machine,
                "cascades_per_St_L": spec.cascade.cascades,
                "wall_s_1_worker": one["wall_s"],
                "wall_s_2_workers": two["wall_s"],
                "speedup": one["wall_s"] / two["wall_s"],
                "speedup_relative_to_machine": one["wall_s"] / two["wall_s"] / machine,
            }
        out.pop("store", None)
    out["calibration"] = calib
    print(json.dumps(out))


if __name__ == "__main__":
    main()
