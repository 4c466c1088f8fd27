"""Reading the cube at the machine's speed: verify, resume of a complete run, re-evaluation
(issue 28). Prints ONE JSON object on stdout.

Run:

    .venv/bin/python benchmarks/read_speed.py sweeps/paper-inner.toml SCRATCH [--repeats 3] \
        [--reference OTHER.zarr] [--baseline-src DIR] > benchmarks/results/read_speed.json

``SCRATCH`` holds the run (``SCRATCH/<name>.zarr``, solved by this code first when it is not
there: ``solve`` is that end-to-end run), its catalog (``SCRATCH/catalog``) and, while it is
measured, the re-evaluation's store (``SCRATCH/reeval/``, deleted at the end). A store written
by other code cannot stand in: the runner copies a cube only from a run of the same engine.

What it reports (wall and CPU seconds; medians of ``--repeats``, every value in ``_all``):

* ``in_process``: the checks after the imports, alternated A/B/C in each repeat so that they
  see the same load: ``reference`` (``integrity.verify_store``, zarr's reads, what ``cascade
  verify`` ran before), ``full`` (``integrity.verify_run``: the same checks, the shard files
  decoded directly in a thread per core) and ``quick`` (``verify_run(quick=True)``: stored
  bytes against their fingerprints). Each with ``stored_bytes_read`` (bytes of the cube's files
  read), ``decoded_bytes`` (plane values decoded: the inner chunks written; the reference
  decodes the same chunks) and the throughputs in MB/s of each;
* ``cli``: fresh processes, interpreter start and imports included: ``cascade verify``,
  ``cascade verify --quick``, and ``cascade run SPEC`` of the complete run;
* ``reevaluation``: ``cascade run`` of the spec under another name (so the same cube: the
  runner copies it from the registered run and evaluates the copied planes), end to end,
  ``--repeats`` times into a fresh store each (medians, every run in ``_all``), and the largest
  difference of its ``imf`` arrays from the stored run's over the runs (0 means bit-identical:
  the stored run was evaluated from the freshly solved planes);
* ``solved_vs_reference_imf`` (with ``--reference``): the solved run's ``imf`` against another
  store's of the same spec (e.g. one written before these changes);
* ``baseline`` (with ``--baseline-src DIR``, a checkout of the code before, e.g. ``git archive
  7aa2c1a | tar -x -C DIR``): ``cascade verify`` and the resume with that code, once each, last
  (it records its code version in the store), for ratios; and its re-evaluation
  (``baseline.reevaluation``), alternated with this code's run by run, from a store that code
  solves first into ``SCRATCH/baseline/`` (a run copies only from its own engine version),
  with the ratio new/old of each pair (``wall_ratio_new_over_old``: the comparison that holds
  while the machine's speed drifts);
* ``lazy_read`` (``benchmarks/lazy_read.py``) and ``store_bytes``: no regression;
* the runs (``solve``, ``reevaluation``) with the phases ``cascade run`` prints: ``run_s`` is
  the run itself as ``cascade run`` reports it ("complete in"), cluster start and shutdown
  included, without the interpreter start, the imports and the summary printed after it;
  ``run_s - cluster_s`` compares with ``benchmarks/sweep_e2e.py``'s ``wall_s``, which runs on
  a cluster started before it is timed (``benchmarks/results/paper_inner.json``);
* ``calibration`` (``benchmarks/sweep_e2e.py``'s numpy workloads) and the load average before
  and after: the machine is shared.

Fresh processes run with Python's bytecode cache enabled (``PYTHONDONTWRITEBYTECODE`` removed
from their environment), as a user's second run has it: without it every import is compiled
again, seconds of each command on this machine.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import numpy as np  # noqa: E402

from pipeline.store import integrity, zarr_io  # noqa: E402

CASCADE = str(ROOT / ".venv" / "bin" / "cascade")


def _env(src: Path | None = None) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    if src is not None:
        env["PYTHONPATH"] = str(src)
    return env


def _cube_files_bytes(store: Path) -> int:
    """Bytes of the cube's plane and per-level chunk files (what a check reads of the cube)."""
    total = 0
    for p in (store / "cascade").rglob("*"):
        rel = p.relative_to(store / "cascade").parts
        if p.is_file() and len(rel) > 1 and rel[1] == "c" and rel[0] not in ("St_L", "N"):
            total += p.stat().st_size
    return total


def _decoded_bytes_of_reference(store: Path) -> int:
    """The plane bytes zarr decodes: the written inner chunks (the rest is fill)."""
    arr = zarr_io.open_array(store, "cascade/probability", mode="r")
    layout = integrity.plane_layout(arr)
    assert layout is not None
    n = 0
    ci, cj = layout.inner
    for p in (store / "cascade/probability/c").rglob("*"):
        if p.is_file():
            data = p.read_bytes()
            ni, nj = layout.counts
            index = np.frombuffer(data[-4 - ni * nj * 16 : -4], dtype="<u8").reshape(ni, nj, 2)
            n += int((index[..., 0] != 2**64 - 1).sum()) * ci * cj * layout.dtype.itemsize
    return n


def _timed(fn):  # type: ignore[no-untyped-def]
    t, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t, time.process_time() - c


def _summary(samples: list[dict]) -> dict:
    out = {k: statistics.median(s[k] for s in samples) for k in samples[0] if k != "damage"}
    out["_all"] = samples
    return out


def in_process(store: Path, repeats: int) -> dict:
    stored = _cube_files_bytes(store)
    decoded_ref = _decoded_bytes_of_reference(store)
    runs: dict[str, list[dict]] = {"reference": [], "full": [], "quick": []}
    for _ in range(repeats):
        (damage, _), wall, cpu = _timed(lambda: integrity.verify_store(store))
        runs["reference"].append(
            {
                "wall_s": wall,
                "cpu_s": cpu,
                "damage": len(damage),
                "stored_bytes_read": stored,
                "decoded_bytes": decoded_ref,
            }
        )
        for name, quick in (("full", False), ("quick", True)):
            check, wall, cpu = _timed(lambda quick=quick: integrity.verify_run(store, quick=quick))
            runs[name].append(
                {
                    "wall_s": wall,
                    "cpu_s": cpu,
                    "damage": len(check.damage),
                    "stored_bytes_read": check.stored_bytes_read,
                    "decoded_bytes": check.decoded_bytes,
                    "regions_by_fingerprint": len(check.by_fingerprint),
                    "regions_decoded": len(check.decoded),
                }
            )
    out = {}
    for name, samples in runs.items():
        assert all(s["damage"] == 0 for s in samples), f"{name} found damage in {store}"
        s = _summary(samples)
        s["stored_MB_per_s"] = s["stored_bytes_read"] / s["wall_s"] / 1e6
        s["decoded_MB_per_s"] = s["decoded_bytes"] / s["wall_s"] / 1e6
        out[name] = s
    out["full_vs_reference_wall"] = out["full"]["wall_s"] / out["reference"]["wall_s"]
    out["full_vs_reference_cpu"] = out["full"]["cpu_s"] / out["reference"]["cpu_s"]
    return out


def _cli(args: list[str], src: Path | None = None) -> dict:
    cmd = [sys.executable, "-m", "pipeline.cli", *args] if src else [CASCADE, *args]
    t = time.perf_counter()
    proc = subprocess.run(
        cmd,
        cwd=src or ROOT,
        env=_env(src),
        capture_output=True,
        text=True,
        timeout=1800,
    )
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}): {proc.stderr[-2000:]}")
    text = proc.stdout + proc.stderr

    def seconds(pattern: str) -> float | None:
        found = re.search(pattern + r" in ([0-9.]+)s", text)
        return float(found.group(1)) if found else None

    return {
        "wall_s": wall,
        # the phases the command printed (None: not printed)
        "check_s": seconds("checked"),
        "cluster_s": seconds("cluster ready"),
        "compile_s": seconds("kernels ready"),
        "tasks_s": seconds("all tasks done"),
        "run_s": seconds(r"run '[^']+' complete"),
        "cube_copied": "copied from run" in text,
        "output": text.strip().splitlines()[-12:],
    }


def _median_cli(args: list[str], repeats: int) -> dict:
    samples = [_cli(args) for _ in range(repeats)]
    return {
        "wall_s": statistics.median(s["wall_s"] for s in samples),
        "_all_wall_s": [s["wall_s"] for s in samples],
        "output": samples[-1]["output"],
    }


def _reevaluation_run(
    store: Path, scratch: Path, catalog: Path, name: str, spec_text: str, src: Path | None = None
) -> dict:
    """One ``cascade run`` of the spec under another name into a fresh store (the same cube,
    copied from ``store`` and evaluated; ``src``: with that checkout's code), its difference
    from ``store``'s ``imf``; the store and its catalog entry are removed afterwards."""
    reeval_dir = scratch / "reeval"
    reeval_name = f"{name}-reeval"
    shutil.rmtree(reeval_dir, ignore_errors=True)
    (catalog / f"{reeval_name}.toml").unlink(missing_ok=True)
    reeval_dir.mkdir()
    reeval_spec = reeval_dir / "reeval.toml"
    reeval_spec.write_text(
        re.sub(r'^name\s*=\s*"[^"]+"', f'name = "{reeval_name}"', spec_text, flags=re.M)
    )
    sample = _cli(
        ["run", str(reeval_spec), "--store", str(reeval_dir), "--catalog", str(catalog)], src
    )
    sample.update(_imf_difference(store, reeval_dir / f"{reeval_name}.zarr"))
    shutil.rmtree(reeval_dir, ignore_errors=True)
    (catalog / f"{reeval_name}.toml").unlink(missing_ok=True)
    return sample


def _summary_of_runs(samples: list[dict]) -> dict:
    """Medians of the phases of re-evaluation ``samples``, every sample in ``_all``."""
    out: dict = {}
    for key in ("wall_s", "cluster_s", "compile_s", "tasks_s", "run_s"):
        values = [s[key] for s in samples if s[key] is not None]
        out[key] = statistics.median(values) if values else None
    out["cube_copied"] = all(s["cube_copied"] for s in samples)
    out["max_relative_difference"] = max(s["max_relative_difference"] for s in samples)
    out["non_float_arrays_differing"] = sorted(
        {n for s in samples for n in s["non_float_arrays_differing"]}
    )
    out["output"] = samples[-1]["output"]
    out["_all"] = [{k: v for k, v in s.items() if k != "output"} for s in samples]
    return out


def _reevaluation(
    store: Path,
    scratch: Path,
    catalog: Path,
    name: str,
    spec_text: str,
    repeats: int,
    baseline: tuple[Path, Path, Path] | None = None,
) -> tuple[dict, dict | None]:
    """The re-evaluation ``repeats`` times (:func:`_reevaluation_run`); with ``baseline``
    (``(src, its store, its catalog)``: a store solved by that code, which can copy only from
    its own engine version) the old code's re-evaluation after each, alternated A B A B, and
    the ratio new/old of each pair."""
    samples, old = [], []
    for _ in range(repeats):
        samples.append(_reevaluation_run(store, scratch, catalog, name, spec_text))
        if baseline is not None:
            src, old_store, old_catalog = baseline
            old.append(
                _reevaluation_run(old_store, old_store.parent, old_catalog, name, spec_text, src)
            )
    new = _summary_of_runs(samples)
    if baseline is None:
        return new, None
    before = _summary_of_runs(old)
    ratios = [a["wall_s"] / b["wall_s"] for a, b in zip(samples, old, strict=True)]
    before["src"] = str(baseline[0])
    before["wall_ratio_new_over_old"] = statistics.median(ratios)
    before["_all_wall_ratios"] = ratios
    return new, before


def _imf_difference(a: Path, b: Path) -> dict:
    """Largest relative difference of the float ``imf`` arrays, and whether the others equal."""
    ra = zarr_io.open_root(a, mode="r")["imf"]
    rb = zarr_io.open_root(b, mode="r")["imf"]
    worst, unequal = 0.0, []
    for name, arr in ra.arrays():  # type: ignore[union-attr]
        x, y = np.asarray(arr[...]), np.asarray(rb[name][...])  # type: ignore[index]
        if x.dtype.kind == "f":
            both = np.isfinite(x) & np.isfinite(y)
            if not np.array_equal(np.isnan(x), np.isnan(y)):
                unequal.append(name)
            scale = np.maximum(np.abs(x[both]), np.finfo(np.float64).tiny)
            if both.any():
                worst = max(worst, float(np.max(np.abs(x[both] - y[both]) / scale)))
        elif not np.array_equal(x, y):
            unequal.append(name)
    return {"max_relative_difference": worst, "non_float_arrays_differing": unequal}


def portable(value: object, scratch: Path) -> object:
    """``value`` with the absolute paths of the scratch directory and the repository written as
    ``SCRATCH`` and ``.`` (the saved JSON names no path of the machine it ran on)."""
    if isinstance(value, dict):
        return {k: portable(v, scratch) for k, v in value.items()}
    if isinstance(value, list):
        return [portable(v, scratch) for v in value]
    if isinstance(value, str):
        return value.replace(str(scratch), "SCRATCH").replace(str(ROOT), ".")
    return value


def main() -> None:
    import lazy_read
    from sweep_e2e import calibration

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("spec", type=Path, help="an exact sweep's spec file (sweeps/paper-inner.toml)")
    ap.add_argument("scratch", type=Path, help="a directory for the run's stores and catalog")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument(
        "--reference",
        type=Path,
        default=None,
        help="a store of the same spec "
        "written by other code: its imf is compared with the solved one (read only)",
    )
    ap.add_argument("--baseline-src", type=Path, default=None)
    args = ap.parse_args()
    spec_text = args.spec.read_text()
    found = re.search(r'^name\s*=\s*"([^"]+)"', spec_text, re.M)
    assert found, f"{args.spec}: no name"
    name = found.group(1)
    scratch = args.scratch.resolve()
    scratch.mkdir(parents=True, exist_ok=True)
    store, catalog = scratch / f"{name}.zarr", scratch / "catalog"
    run = ["run", str(args.spec), "--store", str(scratch), "--catalog", str(catalog)]
    out: dict = {
        "store": str(store),
        "load_average_before": list(os.getloadavg()),
        "calibration": calibration(),
        "cpus": len(os.sched_getaffinity(0)),
    }
    if not store.exists():  # solved by this code: end to end, as benchmarks/sweep_e2e.py does
        out["solve"] = _cli(run)
    out["store_bytes"] = sum(p.stat().st_size for p in store.rglob("*") if p.is_file())
    out["store_files"] = sum(1 for p in store.rglob("*") if p.is_file())
    out["cube_file_bytes"] = _cube_files_bytes(store)
    if args.reference is not None:
        out["solved_vs_reference_imf"] = _imf_difference(args.reference, store)
    out["in_process"] = in_process(store, args.repeats)
    out["cli"] = {
        "resume_complete": _median_cli(run, args.repeats),
        "verify": _median_cli(["verify", str(store)], args.repeats),
        "verify_quick": _median_cli(["verify", "--quick", str(store)], args.repeats),
    }
    # (before the re-evaluations: their stores' writes and deletions would load the disk)
    out["lazy_read"] = lazy_read.measure(store, st_index=3, n_index=-1, repeats=5)
    out["lazy_read"].pop("store", None)
    baseline = None
    if args.baseline_src is not None:  # the old code's own run: it copies only from its own
        src = args.baseline_src.resolve()
        old_dir = scratch / "baseline"
        old_dir.mkdir(exist_ok=True)
        old_store = old_dir / f"{name}.zarr"
        if not old_store.exists():
            _cli(["run", str(args.spec.resolve()), "--store", str(old_dir), "--catalog",
                  str(old_dir / "catalog")], src)  # fmt: skip
        baseline = (src, old_store, old_dir / "catalog")
    out["reevaluation"], old_reevaluation = _reevaluation(
        store, scratch, catalog, name, spec_text, args.repeats, baseline
    )
    if args.baseline_src is not None:  # last: the old code records its version in the store
        src = args.baseline_src.resolve()
        out["baseline"] = {
            "src": str(src),
            "verify": _cli(["verify", str(store)], src),
            "resume_complete": _cli([*run, "--allow-mixed-versions"], src),
            "reevaluation": old_reevaluation,
        }
    out["load_average_after"] = list(os.getloadavg())
    print(json.dumps(portable(out, scratch), indent=1, default=float))


if __name__ == "__main__":
    main()
