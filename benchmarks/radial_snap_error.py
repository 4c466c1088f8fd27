"""The error of snapping a particle's St_L to the radial sweep's St_L grid
(docs/model.md#radial-rule): the IMF peak and the production rate evaluated on the cube of the
snapped grid point against a direct exact solve at the particle's own St_L.

For each base St_L and each offset (half a grid step of 8, 6 and 4 points per decade, both
ways) the exact cube is solved at ``St_L* = base 10^offset`` and at ``base``; every nebula
combination of the radial sweep's grid is evaluated at ``a`` (the radial rule's ring, no budget)
on both, each with its own St_L (what the radial evaluation does with the snapped cube).
Prints ONE JSON object (and writes it with ``--out``): per (base, offset) the median and the
largest |log10| ratio of D_peak and of Mdot_pa over combinations with an admissible peak in
both, and the fraction whose peak existence differs.

    nice -n 10 .venv/bin/python benchmarks/radial_snap_error.py \
        --out benchmarks/results/radial_snap_error.json
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import replace

import numpy as np

from pipeline.model import radial
from pipeline.model.combinations import CombinationGrid
from pipeline.model.evaluation import evaluate_stokes
from pipeline.model.exact import exact_levels
from pipeline.model.grid import BinGrid
from pipeline.model.thresholds import THRESHOLD_VARIANTS


def evaluate(St_L: float, levels: int, grid: BinGrid, combos: CombinationGrid):
    stream = (
        (lev.N, lev.probability.astype(np.float32)) for lev in exact_levels(St_L, levels, grid)
    )
    return evaluate_stokes(St_L, stream, grid, combos)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", type=int, default=60)
    ap.add_argument("--bins", type=int, default=2000)
    ap.add_argument("--bases", type=float, nargs="+", default=[1e-3, 0.03, 0.3])
    ap.add_argument("--a-au", type=float, default=10.0)
    ap.add_argument("--out")
    args = ap.parse_args()
    grid = BinGrid(args.bins, -10.0, 10.0)
    rule = radial.RadialRule((args.a_au,))
    combos = CombinationGrid(
        region=radial.region_at(args.a_au, rule),
        alpha=(1e-4, 3e-4, 1e-3, 3e-3),
        F_rho=(1.0, 3.0, 10.0),
        A_ratio=(1.0, 3.0, 10.0),
        F_beta=(1.0, 0.3, 0.1, 0.03, 0.01),
        thresholds=tuple(THRESHOLD_VARIANTS.values()),
    )
    t0 = time.perf_counter()
    load_before = os.getloadavg()
    rows = []
    for base in args.bases:
        snapped = evaluate(base, args.levels, grid, combos)
        for per_decade in (8, 6, 4):
            for sign in (+1, -1):
                offset = sign * 0.5 / per_decade
                own = base * 10.0**offset
                direct = evaluate(own, args.levels, grid, replace(combos))
                both = snapped.has_admissible_peak & direct.has_admissible_peak
                d = np.abs(np.log10(snapped.D_peak_km[both] / direct.D_peak_km[both]))
                m = np.abs(np.log10(snapped.Mdot_pa[both] / direct.Mdot_pa[both]))
                differ = snapped.has_admissible_peak != direct.has_admissible_peak
                rows.append(
                    {
                        "St_L_grid_point": base,
                        "St_L_particle": own,
                        "per_decade": per_decade,
                        "offset_decades": offset,
                        "peaks_compared": int(both.sum()),
                        "D_peak_abs_log10_ratio_median": float(np.median(d)) if d.size else None,
                        "D_peak_abs_log10_ratio_max": float(d.max()) if d.size else None,
                        "Mdot_abs_log10_ratio_median": float(np.median(m)) if m.size else None,
                        "Mdot_abs_log10_ratio_max": float(m.max()) if m.size else None,
                        "peak_existence_differs_fraction": float(differ.mean()),
                    }
                )
    summary = {}
    for per_decade in (8, 6, 4):
        sel = [r for r in rows if r["per_decade"] == per_decade and r["peaks_compared"]]
        summary[str(per_decade)] = {
            "D_peak_factor_median": 10
            ** float(np.median([r["D_peak_abs_log10_ratio_median"] for r in sel])),
            "D_peak_factor_max": 10 ** max(r["D_peak_abs_log10_ratio_max"] for r in sel),
            "Mdot_factor_median": 10
            ** float(np.median([r["Mdot_abs_log10_ratio_median"] for r in sel])),
            "Mdot_factor_max": 10 ** max(r["Mdot_abs_log10_ratio_max"] for r in sel),
            "peak_existence_differs_max_fraction": max(
                r["peak_existence_differs_fraction"] for r in sel
            ),
        }
    out = {
        "benchmark": "radial_snap_error",
        "config": {
            "levels": args.levels,
            "bins": args.bins,
            "a_au": args.a_au,
            "bases": args.bases,
        },
        "wall_s": time.perf_counter() - t0,
        "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
        "summary_worst_case_half_step": summary,
        "rows": rows,
    }
    text = json.dumps(out, indent=1)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
