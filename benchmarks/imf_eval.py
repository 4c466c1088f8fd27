"""Benchmark the IMF region integrals (docs/model.md#imf): fast integrator against the brute-force
mask.

Prints ONE JSON object. The fast method is timed for preparing and evaluating K combinations at
each of ``--levels`` levels on a ``--bins`` x ``--bins`` grid; the brute force on a subset
(3 combinations x 2 levels). Both are compared on that subset (asserted to 1e-12 relative).

    .venv/bin/python benchmarks/imf_eval.py [--combinations 640] [--levels 60] [--bins 2000]
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time

import numpy as np

from pipeline.model.grid import BinGrid
from pipeline.model.region_integrals import LevelRegionIntegrator, region_integrals_bruteforce


def synthetic_level(grid: BinGrid, N: int) -> np.ndarray:
    """A realistic-looking P(C, S, l_N): an anticorrelated 2-D Gaussian blob in (log10 C, log10 S)
    whose width grows like sqrt(N) (a few hundred bins across at depth), normalised to 1."""
    c = grid.centers[:, None]
    s = grid.centers[None, :]
    sc = 0.05 + 0.09 * np.sqrt(N)  # decades
    ss = 0.05 + 0.12 * np.sqrt(N)
    rho = -0.4
    q = ((c / sc) ** 2 - 2 * rho * (c / sc) * (s / ss) + (s / ss) ** 2) / (1 - rho**2)
    P = np.exp(-0.5 * q)
    return P / P.sum()


def combinations(rng: np.random.Generator, K: int, N: int) -> tuple[np.ndarray, ...]:
    """K nebula combinations shaped like docs/model.md#thresholds at level N (log-uniform
    factors)."""
    mean_phi = 10.0 ** rng.uniform(-2.0, 0.8, K)  # A H / h_d
    K_0 = 10.0 ** rng.uniform(0.5, 3.5, K)
    f = np.where(rng.random(K) < 0.5, 1.0, 1.0 / 3.0)  # nominal / relaxed
    phi1_over_S = f * 2.0 ** (4 * N / 9) * K_0
    phi2 = f * 2.0 ** (N / 3) * 10.0 ** rng.uniform(0.0, 2.0, K)
    s_min = np.full(K, 2.0 ** (-4 * N / 9))
    return mean_phi, phi1_over_S, phi2, s_min


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--combinations", type=int, default=640)
    ap.add_argument("--levels", type=int, default=60)
    ap.add_argument("--bins", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    grid = BinGrid(args.bins, -10.0, 10.0)
    K, n_levels = args.combinations, args.levels
    rng = np.random.default_rng(args.seed)

    # Compile (or load the numba cache) outside the timings.
    t0 = time.perf_counter()
    small = BinGrid(8, -1.0, 1.0)
    LevelRegionIntegrator(np.ones((8, 8)), small).integrate(1.0, 1.0, 1.0, 0.1)
    compile_s = time.perf_counter() - t0

    brute_levels = {n_levels // 6, (2 * n_levels) // 3}
    fast_prepare_s = 0.0
    fast_eval_s = 0.0
    brute_s = 0.0
    brute_pairs = 0
    max_rel = {"I_P": 0.0, "Phibar": 0.0}
    nonempty = 0
    nbytes = 0
    integrator: LevelRegionIntegrator | None = None
    for N in range(1, n_levels + 1):
        P = synthetic_level(grid, N)
        combos = combinations(rng, K, N)
        t0 = time.perf_counter()
        # One integrator re-prepared per level (reuses its buffer), as a sweep would do.
        if integrator is None:
            integrator = LevelRegionIntegrator(P, grid)
        else:
            integrator.prepare(P)
        t1 = time.perf_counter()
        I_P, Phibar = integrator.integrate(*combos)
        t2 = time.perf_counter()
        fast_prepare_s += t1 - t0
        fast_eval_s += t2 - t1
        nbytes = integrator.nbytes
        nonempty += int(np.count_nonzero(I_P > 0))
        if N in brute_levels:
            sub = [x[:3] for x in combos]
            t0 = time.perf_counter()
            Ib, Phib = region_integrals_bruteforce(P, grid, *sub)
            brute_s += time.perf_counter() - t0
            brute_pairs += 3
            assert np.array_equal(np.isnan(Phibar[:3]), np.isnan(Phib)), "NaN patterns differ"
            np.testing.assert_allclose(I_P[:3], Ib, rtol=1e-12, atol=0)
            np.testing.assert_allclose(Phibar[:3], Phib, rtol=1e-12, atol=0)
            ok = Ib > 0
            if ok.any():
                max_rel["I_P"] = max(
                    max_rel["I_P"], float(np.max(np.abs(I_P[:3][ok] / Ib[ok] - 1.0)))
                )
                max_rel["Phibar"] = max(
                    max_rel["Phibar"], float(np.max(np.abs(Phibar[:3][ok] / Phib[ok] - 1.0)))
                )

    fast_wall_s = fast_prepare_s + fast_eval_s
    fast_per = fast_wall_s / (K * n_levels)
    brute_per = brute_s / brute_pairs
    out = {
        "benchmark": "imf_eval",
        "bins": args.bins,
        "levels": n_levels,
        "combinations": K,
        "fast_wall_s": round(fast_wall_s, 4),
        "fast_prepare_s": round(fast_prepare_s, 4),
        "fast_evaluate_s": round(fast_eval_s, 4),
        "fast_s_per_combination_level": fast_per,
        "brute_wall_s": round(brute_s, 4),
        "brute_combination_levels": brute_pairs,
        "brute_s_per_combination_level": brute_per,
        "ratio": round(brute_per / fast_per, 1),
        "ratio_goal": 100,
        "ratio_evaluate_only": round(brute_per / (fast_eval_s / (K * n_levels)), 1),
        "compile_or_cache_load_s": round(compile_s, 3),
        "prepared_bytes_per_level": nbytes,
        "P_bytes": args.bins * args.bins * 8,
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
        "nonempty_region_fraction": round(nonempty / (K * n_levels), 4),
        "subset_max_rel_diff": max_rel,
    }
    json.dump(out, sys.stdout)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
