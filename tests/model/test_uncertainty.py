"""Monte-Carlo standard errors (pipeline.model.uncertainty, docs/model.md#monte-carlo).

Statistics
----------
* Calibration: the exact solver (summed from a 5x finer lattice onto the Monte-Carlo grid, as
  in test_cross_validation) is the truth. With G = 16 groups the studentised error
  ``(I_P_mc - I_P_exact) / SE`` follows Student's t with 15 degrees of freedom, so about 93.6%
  of the pairs fall within 2 SE. Pairs of one run share the run's noise (neighbouring regions
  overlap), so the fraction is taken over 12 independent seeds (21465 pairs; 93.2% measured).
  The band 88-97% (inside the 85-99% the issue asks for) fails for an SE scaled by 1.3 (97.8%)
  or by 0.77 (85.1%), both checked by hand.
* Scaling: the median over well-sampled pairs of SE(n) / SE(4 n) is 2 for a 1/sqrt(n) error.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.model import nebula, thresholds
from pipeline.model.combinations import CombinationGrid
from pipeline.model.evaluation import evaluate_stokes
from pipeline.model.grid import BinGrid
from pipeline.model.montecarlo import ShardResult, run_shard, sum_shards
from pipeline.model.region_integrals import region_integrals_bruteforce
from pipeline.model.thresholds import ThresholdVariant
from pipeline.model.uncertainty import (
    GroupRegionSums,
    SampleGroup,
    jackknife_stderr,
    leave_one_out,
    region_sample_sums,
)
from tests.exact_helpers import exact_distribution

ST_L = 0.04
LEVELS = 16
PRUNE = 8
BINS = 100
REFINE = 5
GRID = BinGrid(BINS, -5.0, 5.0)
FINE = BinGrid(BINS * REFINE, -5.0, 5.0)
GROUPS = 16


def _combos(*thresholds: tuple[str, float]) -> CombinationGrid:
    """The tests' nebula grid with these threshold variants (name, factor on both thresholds)."""
    return CombinationGrid(
        region=nebula.region("inner"),
        alpha=(1e-4, 3e-4, 1e-3, 3e-3),
        F_rho=(1.0, 3.0, 10.0, 30.0),
        A_ratio=(1.0, 3.0, 10.0),
        F_beta=(1.0, 0.1),
        thresholds=tuple(ThresholdVariant(name, f, f) for name, f in thresholds),
    )


# Threshold factors well below the paper's, so that levels <= 16 have sizeable forming regions.
COMBOS = _combos(("f0.1", 0.1), ("f0.01", 0.01), ("f0.001", 0.001), ("f0.0001", 0.0001))
# Closer to the paper's thresholds: regions stay a small part of the distribution, so I_P never
# reaches 1 at two levels (a tie that float rounding, not the counts, would break).
COMBOS_PEAKS = _combos(
    ("nominal", 1.0), ("relaxed", 0.3333333333333333), ("f0.1", 0.1), ("f0.03", 0.03)
)
WELL_SAMPLED = 50  # samples inside the region and outside it


def groups_of(shards: list[ShardResult]) -> list[SampleGroup]:
    return [
        SampleGroup(r.n_samples, [(lc.row0, lc.col0, lc.counts) for lc in r.level_counts])
        for r in shards
    ]


def cube_levels(total: ShardResult) -> list[tuple[int, np.ndarray]]:
    return [(N, total.dense(N) / float(total.n_samples[N - 1])) for N in range(1, total.levels + 1)]


def mc_evaluation(seed: int, cascades: int, shards: int = GROUPS, combos=COMBOS, levels=LEVELS):
    parts = [
        run_shard(ST_L, levels, PRUNE, cascades, GRID, np.random.SeedSequence(seed, spawn_key=(k,)))
        for k in range(shards)
    ]
    total = sum_shards(parts)
    ev = evaluate_stokes(ST_L, cube_levels(total), GRID, combos, sample_groups=groups_of(parts))
    return ev, parts, total


@pytest.fixture(scope="module")
def exact_ev():
    res = exact_distribution(ST_L, LEVELS, FINE)
    P = res.probability.reshape(LEVELS, BINS, REFINE, BINS, REFINE).sum(axis=(2, 4))
    return evaluate_stokes(ST_L, [(N, P[N - 1]) for N in range(1, LEVELS + 1)], GRID, COMBOS)


def well_sampled(ev, n_per_level: np.ndarray) -> np.ndarray:
    inside = ev.region_samples
    outside = n_per_level - inside
    return ev.in_budget[..., None] & (inside >= WELL_SAMPLED) & (outside >= WELL_SAMPLED)


# --------------------------------------------------------------------------------------------
# Region sums over crop boxes


@pytest.mark.parametrize("seed", range(6))
def test_region_sample_sums_equal_a_bruteforce_mask(seed: int) -> None:
    rng = np.random.default_rng(seed)
    grid = BinGrid(40, -4.0, 4.0)
    nr, nc = rng.integers(0, 30, size=2)
    row0, col0 = rng.integers(0, 40 - nr + 1), rng.integers(0, 40 - nc + 1)
    counts = rng.integers(0, 5, size=(nr, nc)).astype(np.uint16)
    dense = np.zeros((40, 40))
    dense[row0 : row0 + nr, col0 : col0 + nc] = counts
    K = 50
    mean_phi = 10 ** rng.uniform(-1, 1, K)
    phi1 = 10 ** rng.uniform(-1, 2, K)
    phi2 = np.where(rng.random(K) < 0.2, 0.0, 10 ** rng.uniform(-1, 2, K))
    s_min = 10 ** rng.uniform(-3, 1, K)
    n_in, c_sum = region_sample_sums(row0, col0, counts, grid, mean_phi, phi1, phi2, s_min)
    total, phibar = region_integrals_bruteforce(dense, grid, mean_phi, phi1, phi2, s_min)
    np.testing.assert_array_equal(n_in, total)
    expected_c = np.where(total > 0, np.nan_to_num(phibar) * total / mean_phi, 0.0)
    np.testing.assert_allclose(c_sum, expected_c, rtol=1e-12)


def test_region_sample_sums_reject_a_box_off_the_grid() -> None:
    with pytest.raises(ValueError, match="leaves the grid"):
        region_sample_sums(35, 0, np.ones((10, 3), np.uint8), BinGrid(40, -4, 4), 1, 1, 1, 1)


# --------------------------------------------------------------------------------------------
# The jackknife


def test_jackknife_of_a_mean_is_the_standard_error_of_the_mean() -> None:
    x = np.random.default_rng(3).normal(size=(9, 4))
    G = x.shape[0]
    loo = (x.sum(axis=0)[None] - x) / (G - 1)
    np.testing.assert_allclose(
        jackknife_stderr(loo), x.std(axis=0, ddof=1) / np.sqrt(G), rtol=1e-12
    )
    with pytest.raises(ValueError):
        jackknife_stderr(x[:1])


def test_leave_one_out_of_pooled_counts() -> None:
    sums = GroupRegionSums(
        samples=np.array([[[2.0]], [[0.0]], [[6.0]]]),
        c_weighted=np.array([[[4.0]], [[0.0]], [[30.0]]]),
        n_samples=np.array([[10.0], [10.0], [20.0]]),
    )
    I_P, phibar = leave_one_out(sums, mean_phi=np.array([2.0]))
    np.testing.assert_allclose(I_P[:, 0, 0], [6 / 30, 8 / 30, 2 / 20])
    np.testing.assert_allclose(phibar[:, 0, 0], [2 * 30 / 6, 2 * 34 / 8, 2 * 4 / 2])


def test_stderr_equals_an_explicit_leave_one_group_out_evaluation() -> None:
    """The linear shortcut and the per-replicate peaks against G full re-evaluations."""
    ev, parts, _total = mc_evaluation(seed=5, cascades=150, shards=6, combos=COMBOS_PEAKS)
    replicates = []
    for g in range(len(parts)):
        rest = sum_shards([p for k, p in enumerate(parts) if k != g])
        replicates.append(evaluate_stokes(ST_L, cube_levels(rest), GRID, COMBOS_PEAKS))
    # Two levels with the same I_P in exact arithmetic (e.g. 2/600 and 4/1200) are a tie that
    # the counts break towards the shallower level and float probabilities by rounding: leave
    # those combinations out of the peak comparison.
    tie = np.zeros(ev.in_budget.shape, dtype=bool)
    for r in replicates:
        top = np.sort(np.where(r.Phibar <= 100.0, r.I_P, 0.0), axis=-1)
        tie |= (top[..., -1] > 0) & np.isclose(top[..., -1], top[..., -2], rtol=1e-12, atol=0)
    assert tie[ev.in_budget].mean() < 0.15
    for name in ("I_P", "Phibar", "D_peak_km", "Mdot_ratio"):
        ok = ev.in_budget & (~tie if name in ("D_peak_km", "Mdot_ratio") else True)
        reps = np.stack([getattr(r, name)[ok] for r in replicates])
        expected = jackknife_stderr(reps)
        got = getattr(ev, f"{name}_stderr")[ok]
        np.testing.assert_array_equal(np.isnan(got), np.isnan(expected), err_msg=name)
        # Rounding: the replicates above come from float probabilities, ours from counts.
        scale = np.abs(np.nan_to_num(getattr(ev, name)[ok]))
        finite = ~np.isnan(got)
        err = np.abs(got[finite] - expected[finite])
        assert (err <= 1e-9 * (expected[finite] + scale[finite])).all(), name
    # something was actually exercised: finite, non-zero errors at peaks that differ by replicate
    ok = ev.in_budget
    assert (ev.D_peak_km_stderr[ok] > 0).sum() > 30
    assert (ev.Mdot_ratio_stderr[ok] > 0).sum() > 30


def test_region_samples_equal_a_direct_count() -> None:
    """n_region_samples against a mask built from the threshold formulas (docs/model.md#thresholds
    to #imf)."""
    ev, _parts, total = mc_evaluation(seed=9, cascades=20, shards=4)
    mesh = COMBOS.mesh()
    a = COMBOS.region.a_cm
    c = GRID.centers[:, None]
    s = GRID.centers[None, :]
    checked = 0
    for idx in zip(*np.nonzero(ev.in_budget), strict=True):
        m = {k: float(v[idx]) for k, v in mesh.items()}
        N = int(ev.N_peak[idx])
        if N < 0:
            assert ev.n_region_samples[idx] == 0
            continue
        log_mean = np.log10(float(nebula.mean_mass_loading(ST_L, m["alpha"], m["A_ratio"])))
        log_p1 = np.log10(
            float(thresholds.rotation_threshold_coefficient(N, m["F_rho"], a, m["f_1"]))
        )
        log_p2 = np.log10(
            float(
                thresholds.ram_pressure_threshold(
                    N, m["alpha"], m["F_rho"], m["F_beta"], a, m["f_2"]
                )
            )
        )
        log_smin = np.log10(float(thresholds.minimum_enstrophy(N)))
        mask = (log_mean + c >= log_p1 + s) & (log_mean + c >= log_p2) & (s >= log_smin)
        direct = int(total.dense(N)[mask].sum())
        assert ev.n_region_samples[idx] == direct
        assert ev.region_samples[(*idx, N - 1)] == direct
        checked += 1
    assert checked > 100
    assert (ev.n_region_samples[ev.in_budget] > 0).sum() > 100


# --------------------------------------------------------------------------------------------
# Calibration against the exact engine


def test_two_standard_errors_cover_the_exact_I_P_about_95_percent(exact_ev) -> None:
    inside, pairs = 0, 0
    for seed in range(12):
        ev, _parts, total = mc_evaluation(seed=100 + seed, cascades=40)
        w = well_sampled(ev, total.n_samples.astype(np.int64))
        z = (ev.I_P[w] - exact_ev.I_P[w]) / ev.I_P_stderr[w]
        assert np.isfinite(z).all()
        inside += int((np.abs(z) < 2).sum())
        pairs += int(w.sum())
    assert pairs > 10_000
    assert 0.88 <= inside / pairs <= 0.97, inside / pairs


def test_stderr_shrinks_like_one_over_sqrt_samples() -> None:
    ratios = []
    for seed in range(3):
        small, _, n_small = mc_evaluation(seed=200 + seed, cascades=25)
        large, _, n_large = mc_evaluation(seed=300 + seed, cascades=100)
        w = well_sampled(small, n_small.n_samples.astype(np.int64)) & well_sampled(
            large, n_large.n_samples.astype(np.int64)
        )
        ratios.append(small.I_P_stderr[w] / large.I_P_stderr[w])
    r = np.concatenate(ratios)
    assert r.size > 1000
    assert abs(np.median(r) / 2.0 - 1.0) < 0.2, np.median(r)
