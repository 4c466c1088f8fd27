"""Sensitivity sweeps of sweeps/sensitivity/: wall time and what the parameter changes.

    python benchmarks/sensitivity.py we      # inner-baseline, inner-We3, inner-We10
    python benchmarks/sensitivity.py gamma   # inner-gamma0.2, inner-baseline, inner-gamma0.4
    python benchmarks/sensitivity.py all     # both series (the baseline is run once)
        [--store DIR]   stores and catalog under DIR (default: a temporary directory, removed)
        [--workers 2]
        [--reference REF.zarr]   compare the baseline run's cascade and imf groups with a
                                 paper-inner store written before the [model] table existed

Each run is a plain ``run_sweep`` with its own embedded LocalCluster, as ``cascade run`` does it,
so the wall times are what a user waits for. Then the runs of each series are stacked with
``pipeline.open_runs`` and summarised; prints one JSON object. The machine may be shared: the
load averages before and after are part of the output.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import pipeline  # noqa: E402
from pipeline.sweep.runner import run_sweep  # noqa: E402
from pipeline.sweep.spec import load_spec  # noqa: E402

SENSITIVITY = ROOT / "sweeps" / "sensitivity"
SERIES = {
    "we": ("We_star", ("inner-baseline", "inner-We3", "inner-We10")),
    "gamma": ("gamma", ("inner-gamma0.2", "inner-baseline", "inner-gamma0.4")),
}


def _f(x: float) -> float | None:
    return None if not np.isfinite(x) else float(x)


def summarise(ds, dim: str) -> list[dict]:
    """Per value of ``dim``: how many combinations form planetesimals, their peak diameters and
    production rates, and the smallest St_L at which anything forms (all thresholds)."""
    out = []
    base = None
    for value in ds[dim].values:
        d = ds.sel({dim: value})
        # (the stores this reads are this code's: forms_planetesimals is has_admissible_peak)
        forms = np.asarray(d["has_admissible_peak"].values, dtype=bool)
        evaluated = np.asarray(d["in_budget"].values, dtype=bool)
        D = np.asarray(d["D_peak_km"].values)
        ratio = np.asarray(d["Mdot_ratio"].values)
        trusted = forms & ~np.asarray(d["over_mass_limit"].values, dtype=bool)
        st_axis = d["D_peak_km"].dims.index("St_L")
        any_forms = forms.any(axis=tuple(i for i in range(forms.ndim) if i != st_axis))
        St_L = np.asarray(d["St_L"].values)
        nominal = np.asarray(d["threshold"].values) == "nominal"
        thr_axis = d["D_peak_km"].dims.index("threshold")
        forms_nominal = np.compress(nominal, forms, axis=thr_axis)
        D_nominal = np.compress(nominal, D, axis=thr_axis)[forms_nominal]
        row = {
            dim: float(value),
            "evaluated": int(evaluated.sum()),
            "forming": int(forms.sum()),
            "forming_below_mass_limit": int(trusted.sum()),
            "Mdot_ratio_ge_1": int((np.nan_to_num(ratio) >= 1.0).sum()),
            "smallest_forming_St_L": _f(St_L[any_forms].min()) if any_forms.any() else None,
            "D_peak_km_nominal_median": _f(np.median(D_nominal)) if D_nominal.size else None,
            "D_peak_km_nominal_min": _f(D_nominal.min()) if D_nominal.size else None,
            "D_peak_km_nominal_max": _f(D_nominal.max()) if D_nominal.size else None,
        }
        if base is None:
            base = (forms, D)
        else:
            both = base[0] & forms
            row["D_peak_ratio_to_first_median"] = (
                _f(np.median(D[both] / base[1][both])) if both.any() else None
            )
        out.append(row)
    return out


def compare_with_reference(store: Path, reference: Path) -> dict:
    """Variables of the baseline run that differ from a reference paper-inner store (bitwise,
    NaN equal to NaN), chunk by chunk (a cascade cube is 15 GB in memory). The reference
    predates ``I_P_peak`` being NaN where nothing forms: its ``I_P_peak`` is compared with that
    change applied."""
    import dask
    import xarray as xr

    out: dict = {}
    for group in ("cascade", "imf"):
        got = xr.open_zarr(str(store), group=group, chunks={})
        ref = xr.open_zarr(str(reference), group=group, chunks={})
        if group == "imf":
            ref["I_P_peak"] = ref["I_P_peak"].where(ref["forms_planetesimals"])
        names = sorted(str(n) for n in ref.data_vars)
        missing = [n for n in names if n not in got]
        checks = {}
        for n in names:
            if n in missing:
                continue
            g, r = got[n].data, ref[n].data
            same = g == r
            if got[n].dtype.kind == "f":
                same = same | ((g != g) & (r != r))
            checks[n] = (~same).any()
        with dask.config.set(scheduler="threads", num_workers=2):
            (flags,) = dask.compute(checks)
        out[group] = {
            "compared": len(names),
            "differing": missing + [n for n in sorted(flags) if bool(flags[n])],
        }
    return out


def loadavg() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("what", choices=("we", "gamma", "all"))
    p.add_argument("--store", default=None)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--reference", default=None)
    args = p.parse_args()
    series = ("we", "gamma") if args.what == "all" else (args.what,)
    names: list[str] = []
    for s in series:
        names += [n for n in SERIES[s][1] if n not in names]
    with tempfile.TemporaryDirectory(dir=args.store) as tmp:
        d = Path(tmp)
        catalog_dir = d / "catalog"
        out: dict = {"benchmark": f"sensitivity-{args.what}", "loadavg_before": loadavg()}
        walls = {}
        t_all = time.perf_counter()
        for name in names:
            spec = load_spec(SENSITIVITY / f"{name}.toml")
            t0 = time.perf_counter()
            run_sweep(spec, d / "results", catalog_dir=catalog_dir, workers=args.workers)
            walls[name] = round(time.perf_counter() - t0, 1)
        out["wall_s"] = walls
        out["wall_s_total"] = round(time.perf_counter() - t_all, 1)
        out["loadavg_after"] = loadavg()
        if args.reference:
            baseline = d / "results" / "inner-baseline.zarr"
            out["baseline_vs_reference"] = compare_with_reference(baseline, Path(args.reference))
        for s in series:
            dim, members = SERIES[s]
            ds = pipeline.open_runs(list(members), catalog_dir=str(catalog_dir))
            out[dim] = summarise(ds, dim)
            out[f"{dim}_wall_s_total"] = round(sum(walls[n] for n in members), 1)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
