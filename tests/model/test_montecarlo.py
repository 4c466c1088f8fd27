"""Tests of the Monte-Carlo shard kernel (pipeline.model.montecarlo; docs/model.md#multipliers,
#monte-carlo).

References used: scipy's beta distribution (quantiles, cdf), the analytic small-m tail of the
incomplete beta function, exact identities of the cascade (mass conservation per cascade on
complete levels, sample counts), a second grid binning the same samples, and an independent
plain-numpy implementation (``reference_shard_numpy``). Sizes are small: the whole file runs in
well under a minute once the kernel is compiled (numba ``cache=True``).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import special, stats

from pipeline.model.constants import GAMMA_CORRELATION
from pipeline.model.grid import BinGrid
from pipeline.model.montecarlo import (
    LevelCounts,
    ShardResult,
    ShardSum,
    expected_samples_per_level,
    run_shard,
    sum_shards,
)
from pipeline.model.montecarlo.kernels import _next
from pipeline.model.montecarlo.reference import reference_shard_numpy
from pipeline.model.multipliers import beta_C, beta_cdf, beta_S, split_betas
from pipeline.model.parameters import ModelParameters
from tests.mc_helpers import draw_splits, sample_log10_shares, uniform_of_words

BIN_WIDTH_2000 = BinGrid().width  # 0.01 decades: the production resolution


def _seed(*key: int) -> np.random.SeedSequence:
    return np.random.SeedSequence(20200120, spawn_key=key)


def _assert_same(a: ShardResult, b: ShardResult) -> None:
    assert a.levels == b.levels and a.cascades == b.cascades
    np.testing.assert_array_equal(a.n_samples, b.n_samples)
    np.testing.assert_array_equal(a.underflow, b.underflow)
    np.testing.assert_array_equal(a.overflow, b.overflow)
    for N in range(1, a.levels + 1):
        np.testing.assert_array_equal(a.dense(N), b.dense(N))


def _hotelling_p(a: np.ndarray, b: np.ndarray) -> float:
    """Two-sample Hotelling T^2 test p-value for mean vectors (rows are independent units)."""
    n1, n2, p = a.shape[0], b.shape[0], a.shape[1]
    d = a.mean(axis=0) - b.mean(axis=0)
    pooled = ((n1 - 1) * np.cov(a, rowvar=False) + (n2 - 1) * np.cov(b, rowvar=False)) / (
        n1 + n2 - 2
    )
    t2 = n1 * n2 / (n1 + n2) * d @ np.linalg.solve(pooled, d)
    f = (n1 + n2 - p - 1) / (p * (n1 + n2 - 2)) * t2
    return float(stats.f.sf(f, p, n1 + n2 - p - 1))


def test_xoshiro256starstar_matches_a_pure_python_implementation() -> None:
    # guards the uint64 arithmetic in numba (no silent promotion to float64)
    mask = (1 << 64) - 1

    def rotl(x: int, k: int) -> int:
        return ((x << k) | (x >> (64 - k))) & mask

    state = [0x0123456789ABCDEF, 0xFEDCBA9876543210, 0x0F1E2D3C4B5A6978, 0x8796A5B4C3D2E1F0]
    s = [np.uint64(v) for v in state]
    for _ in range(100):
        out = rotl((state[1] * 5) & mask, 7) * 9 & mask
        t = (state[1] << 17) & mask
        state[2] ^= state[0]
        state[3] ^= state[1]
        state[1] ^= state[2]
        state[0] ^= state[3]
        state[2] ^= t
        state[3] = rotl(state[3], 45)
        # (numba boxes returned uint64 tuple items as Python ints, possibly negative)
        got, *nxt = (int(v) & mask for v in _next(*s))
        assert got == out
        assert nxt == state
        s = [np.uint64(v) for v in nxt]
    # the published first output of xoshiro256** from the state (1, 2, 3, 4)
    assert int(_next(np.uint64(1), np.uint64(2), np.uint64(3), np.uint64(4))[0]) == 11520


# ----------------------------------------------------------------------------------------------
# Multiplier sampler: quantile table accuracy, tail, KS
# ----------------------------------------------------------------------------------------------


def _test_words(rng: np.random.Generator, n: int) -> np.ndarray:
    """Random words plus words whose 52-bit uniform sits in the extreme tail."""
    powers = np.left_shift(np.uint64(1), np.arange(52, dtype=np.uint64))
    tail_k = np.concatenate([np.arange(0, 4096, dtype=np.uint64), powers, powers - np.uint64(1)])
    return np.concatenate(
        [rng.integers(0, 2**64, size=n, dtype=np.uint64), tail_k << np.uint64(12)]
    )


@pytest.mark.parametrize("beta", [2.8, 2.8309, 3.0, 30.0, 3.0e3, 1.0e5, 1.0e6])
def test_table_quantiles_match_scipy_to_a_tiny_fraction_of_a_bin(beta: float) -> None:
    # docs/model.md#multipliers: the sampled log10(2m) must be exact to well below the 0.01-decade
    # bins, including the smallest uniforms the generator can produce (u = 2^-54).
    words = _test_words(np.random.default_rng(1), 100_000)
    u = uniform_of_words(words)
    assert u.min() == 2.0**-54 and u.max() < 0.5
    got = sample_log10_shares(beta, words)
    m = special.betaincinv(beta, beta, u)
    exact_small = np.log10(2.0 * m)
    exact_large = np.log10(2.0) + np.log1p(-m) / np.log(10.0)
    err = max(np.max(np.abs(got[:, 0] - exact_small)), np.max(np.abs(got[:, 1] - exact_large)))
    assert err < 1e-4 * BIN_WIDTH_2000
    assert np.all(got[:, 0] < 0.0) and np.all(got[:, 1] > 0.0)


@pytest.mark.parametrize("beta", [2.8309, 3.0])
def test_extreme_tail_matches_analytic_small_m_expansion(beta: float) -> None:
    # For small m, I_m(b, b) = m^b / (b B(b,b)) [1 - b(b-1)/(b+1) m + O(m^2)], so
    # m = m0 (1 + (b-1)/(b+1) m0 + O(m0^2)) with m0 = (u b B(b,b))^(1/b): independent of scipy's
    # inverse. The deepest octaves (k < 64) fall on exact table nodes.
    k = np.arange(0, 64, dtype=np.uint64)
    u = (k.astype(np.float64) + 0.5) * 2.0**-53
    got = sample_log10_shares(beta, k << np.uint64(12))[:, 0]
    m0 = np.exp((np.log(u * beta) + special.betaln(beta, beta)) / beta)
    m = m0 * (1.0 + (beta - 1.0) / (beta + 1.0) * m0)
    assert m.max() < 1e-4  # deep tail: log10(2m) < -3.7 in a single split
    np.testing.assert_allclose(got, np.log10(2.0 * m), rtol=0, atol=1e-9)


@pytest.mark.parametrize("beta", [3.0, 30.0, 3.0e3, 1.0e5, 1.0e6])
def test_sampled_multipliers_pass_ks_against_scipy_beta(beta: float) -> None:
    rng = np.random.default_rng(int(beta) % 1000 + 7)
    n = 20_000
    shares = sample_log10_shares(beta, rng.integers(0, 2**64, size=n, dtype=np.uint64))
    pick_large = rng.random(n) < 0.5
    m = 0.5 * 10.0 ** np.where(pick_large, shares[:, 1], shares[:, 0])
    res = stats.kstest(m, lambda x: beta_cdf(x, beta))
    assert res.pvalue > 1e-3


def test_kernel_split_path_multipliers_pass_ks() -> None:
    # The kernel's own split code (followed child): m_C ~ Beta(beta_C), m_S ~ Beta(beta_S) with
    # the parent-level betas of docs/model.md#parent-scale.
    St_L, N = 0.04, 3
    b_c, b_s = split_betas(St_L, N)
    inc = draw_splits(St_L, N, 20_000, _seed(1))
    for col, b in ((0, b_c), (1, b_s)):
        m = 0.5 * 10.0 ** inc[:, col]
        assert stats.kstest(m, lambda x, b=b: beta_cdf(x, b)).pvalue > 1e-3
    # the two children share the content: m + (1 - m) = 1
    # (up to the table's interpolation error, ~1e-8 in log10)
    np.testing.assert_allclose(10.0 ** inc[:, 0] + 10.0 ** inc[:, 2], 2.0, rtol=1e-7)
    np.testing.assert_allclose(10.0 ** inc[:, 1] + 10.0 ** inc[:, 3], 2.0, rtol=1e-7)


def test_gamma_rule_and_fair_pruning_choice() -> None:
    n = 200_000
    inc = draw_splits(0.04, 0, n, _seed(2))
    larger_c_is_kept = inc[:, 0] > inc[:, 2]
    larger_s_is_kept = inc[:, 1] > inc[:, 3]
    same = np.mean(larger_c_is_kept == larger_s_is_kept)  # larger-C child has larger S
    sigma = np.sqrt(GAMMA_CORRELATION * (1 - GAMMA_CORRELATION) / n)
    assert abs(same - GAMMA_CORRELATION) < 4.5 * sigma
    assert abs(larger_c_is_kept.mean() - 0.5) < 4.5 * np.sqrt(0.25 / n)
    # m_C and m_S are drawn independently: the S share size is independent of the C share size
    r = stats.spearmanr(np.abs(inc[:, 0] - inc[:, 2]), np.abs(inc[:, 1] - inc[:, 3]))
    assert abs(r.statistic) < 4.5 / np.sqrt(n)


def test_gamma_rule_in_one_level_cascades() -> None:
    n = 20_000
    r = run_shard(0.04, 1, 0, n, BinGrid(200), _seed(3))
    d = r.dense(1)  # bin 100 starts at log10 = 0 exactly
    same_sign = int(d[100:, 100:].sum() + d[:100, :100].sum())
    assert same_sign % 2 == 0  # each correlated split puts one value in each of (+,+), (-,-)
    k = same_sign // 2
    z = (k - GAMMA_CORRELATION * n) / np.sqrt(n * GAMMA_CORRELATION * (1 - GAMMA_CORRELATION))
    assert abs(z) < 4.5


# ----------------------------------------------------------------------------------------------
# Level-1 marginals against the exact beta law
# ----------------------------------------------------------------------------------------------


def _chi2_p(observed: np.ndarray, expected: np.ndarray) -> float:
    """Pearson chi-square p-value after merging neighbouring cells to expected >= 10."""
    obs_m, exp_m = [], []
    o_acc = e_acc = 0.0
    for o, e in zip(observed, expected, strict=True):
        o_acc += o
        e_acc += e
        if e_acc >= 10.0:
            obs_m.append(o_acc)
            exp_m.append(e_acc)
            o_acc = e_acc = 0.0
    obs_m[-1] += o_acc
    exp_m[-1] += e_acc
    obs_a, exp_a = np.array(obs_m), np.array(exp_m)
    exp_a *= obs_a.sum() / exp_a.sum()
    chi2 = np.sum((obs_a - exp_a) ** 2 / exp_a)
    return float(stats.chi2.sf(chi2, obs_a.size - 1))


def test_level1_marginals_match_beta_cdf() -> None:
    St_L, n = 0.04, 20_000
    grid = BinGrid(2000, -1.0, 1.0)  # 0.001-decade bins
    r = run_shard(St_L, 1, 5, n, grid, _seed(4))
    assert r.n_samples[0] == 2 * n
    assert r.underflow.sum() == 0 and r.overflow.sum() == 0
    d = r.dense(1)
    edges = grid.edges
    half = grid.bins // 2  # bins below log10 = 0 hold the smaller share: one per cascade
    b_c, b_s = split_betas(St_L, 0)
    for marginal, b in ((d.sum(axis=1), b_c), (d.sum(axis=0), b_s)):
        obs = marginal[:half].astype(np.float64)
        assert obs.sum() == n
        cdf = beta_cdf(0.5 * 10.0 ** edges[: half + 1], b)
        expected = 2.0 * n * np.diff(cdf)
        assert abs(expected.sum() - n) < 1e-6 * n
        assert _chi2_p(obs, expected) > 1e-3


# ----------------------------------------------------------------------------------------------
# Bookkeeping: sample counts, out-of-range accounting, determinism, combining
# ----------------------------------------------------------------------------------------------


def test_expected_samples_per_level_formula() -> None:
    got = expected_samples_per_level(30, 10, 1)
    want = [2**N if N <= 10 else 2**11 for N in range(1, 31)]
    np.testing.assert_array_equal(got, np.array(want, dtype=np.uint64))
    assert got.dtype == np.uint64
    # docs/model.md#monte-carlo: HC20's 256e6 cascades at N_max = 30, N_p = 10 give "about 1e13"
    # samples
    assert 1.0e13 < float(got.sum()) * 256e6 < 1.2e13
    np.testing.assert_array_equal(expected_samples_per_level(5, 9, 3), 3 * 2 ** np.arange(1, 6))
    np.testing.assert_array_equal(expected_samples_per_level(4, 0, 2), [4, 4, 4, 4])


@pytest.mark.parametrize(("levels", "prune"), [(6, 0), (6, 2), (7, 7), (5, 9)])
def test_n_samples_counted_by_kernel_equal_expected(levels: int, prune: int) -> None:
    grid = BinGrid(400, -40.0, 40.0)  # wide: nothing leaves the grid at these depths
    r = run_shard(0.02, levels, prune, 13, grid, _seed(5, levels, prune))
    np.testing.assert_array_equal(r.n_samples, expected_samples_per_level(levels, prune, 13))
    assert r.underflow.sum() == 0 and r.overflow.sum() == 0
    for N in range(1, levels + 1):
        assert r.level_counts[N - 1].total == r.n_samples[N - 1]


def test_out_of_range_accounting_against_a_wider_grid() -> None:
    # Same seed, same samples: a narrow grid aligned with a wide one must see exactly the wide
    # grid's counts inside its box, and the rest as under/overflow per axis.
    wide = BinGrid(400, -20.0, 20.0)
    narrow = BinGrid(8, -0.5, 0.3)
    off, nb = 195, 8  # (-0.5 - -20) / 0.1
    levels = 8
    rw = run_shard(0.04, levels, 4, 60, wide, _seed(6))
    rn = run_shard(0.04, levels, 4, 60, narrow, _seed(6))
    assert rw.underflow.sum() == 0 and rw.overflow.sum() == 0
    np.testing.assert_array_equal(rw.n_samples, rn.n_samples)
    assert np.all(rn.underflow.sum(axis=0) > 0) and np.all(rn.overflow.sum(axis=0) > 0)
    for N in range(1, levels + 1):
        w = rw.dense(N)
        box = w[off : off + nb, off : off + nb]
        np.testing.assert_array_equal(rn.dense(N), box)
        k = N - 1
        assert rn.underflow[k, 0] == w[:off, :].sum()
        assert rn.overflow[k, 0] == w[off + nb :, :].sum()
        assert rn.underflow[k, 1] == w[:, :off].sum()
        assert rn.overflow[k, 1] == w[:, off + nb :].sum()
        # a value out on both axes is counted on both, but only once in n_samples
        assert rn.n_samples[k] - rn.level_counts[k].total == w.sum() - box.sum()


def test_same_seed_bit_identical_whatever_batch_and_flush() -> None:
    args = (0.04, 9, 4, 23, BinGrid(120), _seed(7))
    ref = run_shard(*args)
    _assert_same(ref, run_shard(*args, _batch_cascades=1))
    _assert_same(ref, run_shard(*args, _batch_cascades=5))
    # forced mid-run flushes into growing uint64 boxes
    _assert_same(ref, run_shard(*args, _batch_cascades=2, _flush_values=70))
    other = run_shard(0.04, 9, 4, 23, BinGrid(120), _seed(8))
    assert not np.array_equal(ref.dense(9), other.dense(9))


def test_uint8_carry_counts_exact_in_hot_bins() -> None:
    # A coarse grid puts thousands of values in one bin: counts go through the uint8 carry.
    grid = BinGrid(4, -20.0, 20.0)  # 10-decade bins; everything lands in the two centre bins
    r = run_shard(0.04, 6, 3, 500, grid, _seed(9))
    for N in range(1, 7):
        assert r.level_counts[N - 1].total == r.n_samples[N - 1]
        assert r.dense(N).max() > 255


def test_shard_sum_is_an_exact_order_free_sum() -> None:
    grid = BinGrid(100)
    parts = [run_shard(0.02, 7, 3, 9 + k, grid, _seed(10, k)) for k in range(3)]
    total = sum_shards(parts)
    assert total.cascades == sum(p.cascades for p in parts)
    _assert_same(total, sum_shards(parts[::-1]))
    for N in range(1, 8):
        np.testing.assert_array_equal(total.dense(N), sum(p.dense(N) for p in parts))
    np.testing.assert_array_equal(total.n_samples, expected_samples_per_level(7, 3, 30))
    with pytest.raises(ValueError, match="St_L"):
        sum_shards([parts[0], run_shard(0.04, 7, 3, 2, grid, _seed(11))])
    with pytest.raises(ValueError, match="grid"):
        sum_shards([parts[0], run_shard(0.02, 7, 3, 2, BinGrid(50), _seed(11))])
    # Incremental: shards added one at a time, the sum so far readable in between.
    acc = ShardSum()
    acc.add(parts[1])
    np.testing.assert_array_equal(acc.result().dense(5), parts[1].dense(5))
    acc.add(parts[0])
    acc.add(parts[2])
    _assert_same(acc.result(), total)
    with pytest.raises(ValueError, match="at least one"):
        ShardSum().result()


def test_result_api_boxes_and_empty_levels() -> None:
    grid = BinGrid(10, 5.0, 10.0)  # above every C reachable in 3 levels (C <= 2^3)
    r = run_shard(0.04, 3, 1, 4, grid, _seed(12))
    for lc in r.level_counts:
        assert isinstance(lc, LevelCounts) and lc.counts.shape == (0, 0)
        assert lc.counts.dtype == np.uint64
    np.testing.assert_array_equal(r.underflow[:, 0], r.n_samples)
    assert r.dense(2).shape == (10, 10) and r.dense(2).sum() == 0
    out = np.zeros((10, 10), dtype=np.uint64)
    r.add_into(1, out)
    with pytest.raises(ValueError):
        r.add_into(1, np.zeros((10, 10), dtype=np.int64))
    with pytest.raises(ValueError):
        r.dense(4)


def test_crop_boxes_are_small_and_hold_every_count() -> None:
    grid = BinGrid(2000)
    levels = 10
    r = run_shard(0.04, levels, 5, 20, grid, _seed(13))
    dense_bytes = levels * grid.bins**2 * 8
    assert r.nbytes < dense_bytes / 50
    for N, lc in enumerate(r.level_counts, start=1):
        assert lc.counts.dtype == np.uint64
        assert lc.total == r.n_samples[N - 1]  # nothing out of range at these depths
        nr, nc = lc.counts.shape
        assert lc.row0 >= 0 and lc.row0 + nr <= grid.bins and lc.col0 + nc <= grid.bins
        # the box is tight: its first/last rows and columns are occupied
        assert lc.counts[0].any() and lc.counts[-1].any()
        assert lc.counts[:, 0].any() and lc.counts[:, -1].any()


def test_argument_validation() -> None:
    g = BinGrid(10)
    with pytest.raises(ValueError, match="levels"):
        run_shard(0.04, 0, 0, 1, g, _seed())
    with pytest.raises(ValueError, match="prune_level"):
        run_shard(0.04, 3, -1, 1, g, _seed())
    with pytest.raises(ValueError, match="cascades"):
        run_shard(0.04, 3, 1, -2, g, _seed())
    with pytest.raises(ValueError, match="St_L"):
        run_shard(0.0, 3, 1, 1, g, _seed())
    with pytest.raises(TypeError, match="SeedSequence"):
        run_shard(0.04, 3, 1, 1, g, 5)
    with pytest.raises(ValueError, match="live values"):
        run_shard(0.04, 30, 25, 1, g, _seed())
    with pytest.raises(ValueError, match="_batch_cascades"):
        run_shard(0.04, 3, 1, 4, g, _seed(), _batch_cascades=0)
    r = run_shard(0.04, 3, 1, 0, g, _seed())
    assert r.n_samples.sum() == 0 and r.cascades == 0


# ----------------------------------------------------------------------------------------------
# Statistics of whole cascades
# ----------------------------------------------------------------------------------------------


def _level_means(r: ShardResult) -> tuple[np.ndarray, np.ndarray]:
    """Sample means of C and S per level from bin centres (values must all be in range)."""
    c = r.grid.centers
    mc, ms = [], []
    for k, lc in enumerate(r.level_counts):
        nr, nc = lc.counts.shape
        w = lc.counts.astype(np.float64)
        mc.append(w.sum(axis=1) @ 10.0 ** c[lc.row0 : lc.row0 + nr] / r.n_samples[k])
        ms.append(w.sum(axis=0) @ 10.0 ** c[lc.col0 : lc.col0 + nc] / r.n_samples[k])
    return np.array(mc), np.array(ms)


def test_mass_conservation_mean_C_and_S_equal_one() -> None:
    # On complete levels the children's C (and S) sum to twice the parent's in every split, so
    # the mean over the 2^N cells is exactly 1 per cascade; only the bin-centre rounding blurs
    # it (a value's offset in its 0.01-decade bin changes 10^x by up to +-1.15%, rms 0.66%).
    # Below N_p the mean is 1 in expectation: checked against the spread between shards.
    grid = BinGrid(2000)
    levels, prune = 12, 6
    shards = [run_shard(0.04, levels, prune, 12, grid, _seed(14, k)) for k in range(16)]
    means = np.array([_level_means(r) for r in shards])  # (shard, C|S, level)
    assert all(r.underflow.sum() == 0 and r.overflow.sum() == 0 for r in shards)
    n = shards[0].n_samples[:prune].astype(np.float64)
    rounding = grid.width * np.log(10.0) / np.sqrt(12.0) / np.sqrt(n)
    assert np.all(np.abs(means[:, :, :prune] - 1.0) < 5.0 * rounding + 1e-4)
    avg = means.mean(axis=0)
    se = means.std(axis=0, ddof=1) / np.sqrt(len(shards))
    z = (avg[:, prune:] - 1.0) / se[:, prune:]
    assert np.max(np.abs(z)) < 5.0
    # the check has teeth: a 1% bias per split would be many standard errors at level 12
    assert np.all(se[:, -1] < 0.01)


def _per_cascade_fractions(
    results: list[ShardResult], N: int, row_groups: np.ndarray, col_split: int | None
) -> np.ndarray:
    """Per cascade, the fraction of level-N values in coarse cells (last cell dropped)."""
    out = []
    for r in results:
        d = r.dense(N).astype(np.float64) / float(r.n_samples[N - 1])
        rows = np.add.reduceat(d, row_groups, axis=0)
        if col_split is None:
            cells = rows.sum(axis=1)
        else:
            cells = np.stack([rows[:, :col_split].sum(axis=1), rows[:, col_split:].sum(axis=1)])
            cells = cells.ravel()
        out.append(cells[:-1])
    return np.array(out)


def test_pruned_and_unpruned_cascades_agree_in_distribution() -> None:
    # Values within a cascade are correlated, so the independent unit is the cascade: compare
    # the per-cascade coarse log10 C histograms at a deep level with a Hotelling T^2 test.
    grid = BinGrid(100)  # 0.2-decade bins
    levels, n = 12, 120
    full = [run_shard(0.04, levels, levels, 1, grid, _seed(15, k)) for k in range(n)]
    pruned = [run_shard(0.04, levels, 5, 1, grid, _seed(16, k)) for k in range(n)]
    pooled = sum(r.dense(levels) for r in full).sum(axis=1)
    cdf = np.cumsum(pooled) / pooled.sum()
    row_groups = np.unique(np.searchsorted(cdf, [0.0, 0.1, 0.3, 0.5, 0.7, 0.9]))
    fa = _per_cascade_fractions(full, levels, row_groups, None)
    fb = _per_cascade_fractions(pruned, levels, row_groups, None)
    assert fa.shape[1] >= 4
    assert _hotelling_p(fa, fb) > 1e-3
    # the same test does detect a different model at the same depth
    other = [run_shard(0.01, levels, 5, 1, grid, _seed(17, k)) for k in range(n)]
    fo = _per_cascade_fractions(other, levels, row_groups, None)
    assert _hotelling_p(fb, fo) < 1e-3


def test_kernel_agrees_with_independent_numpy_reference() -> None:
    # Joint (C, S) coarse cells at level 8, including the sign of log10 S, so that the Gamma
    # rule and the parent-scale betas propagate into the comparison.
    grid = BinGrid(100)
    levels, prune, n = 8, 4, 150
    kern = [run_shard(0.02, levels, prune, 1, grid, _seed(18, k)) for k in range(n)]
    rng = np.random.default_rng(19)
    ref = [reference_shard_numpy(0.02, levels, prune, 1, grid, rng) for _ in range(n)]
    for r in ref:
        np.testing.assert_array_equal(r.n_samples, expected_samples_per_level(levels, prune, 1))
    pooled = sum(r.dense(levels) for r in kern).sum(axis=1)
    cdf = np.cumsum(pooled) / pooled.sum()
    row_groups = np.unique(np.searchsorted(cdf, [0.0, 0.3, 0.7]))
    fk = _per_cascade_fractions(kern, levels, row_groups, 50)  # column 50: log10 S = 0
    fr = _per_cascade_fractions(ref, levels, row_groups, 50)
    assert fk.shape[1] >= 4
    assert _hotelling_p(fk, fr) > 1e-3
    # power: the same comparison rejects a reference with the wrong correlation (0.5, not 0.3)
    half = ModelParameters(gamma=0.5)
    wrong = [
        reference_shard_numpy(0.02, levels, prune, 1, grid, rng, params=half) for _ in range(n)
    ]
    assert _hotelling_p(fk, _per_cascade_fractions(wrong, levels, row_groups, 50)) < 1e-3


def test_parent_scale_betas_used_per_level() -> None:
    # docs/model.md#parent-scale: the split of level N uses split_betas(St_L, N); at St_L = 0.04 the
    # level-0 C multiplier has beta 83.25 and the level-12 one 2.83 (check values of
    # docs/model.md#multiplier-check-values).
    np.testing.assert_allclose(beta_C(0.04, 0), 83.254, rtol=1e-4)
    np.testing.assert_allclose(beta_S(12), 3.0, rtol=1e-12)
    inc0 = draw_splits(0.04, 0, 5000, _seed(20))
    inc12 = draw_splits(0.04, 12, 5000, _seed(21))
    # var of log10(2m) for Beta(b, b) is (psi'(b) - psi'(2b)) / ln(10)^2
    for inc, N in ((inc0, 0), (inc12, 12)):
        b_c, b_s = split_betas(0.04, N)
        for col, b in ((0, b_c), (1, b_s)):
            v = (special.polygamma(1, b) - special.polygamma(1, 2 * b)) / np.log(10.0) ** 2
            assert abs(np.var(inc[:, col]) / v - 1.0) < 0.1
