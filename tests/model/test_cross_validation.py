"""Monte-Carlo cascade (docs/model.md#monte-carlo) against the exact one-point solver
(docs/model.md#exact-solver).

Statistics
----------
* The exact solution is computed on a 5x finer lattice (0.01 decade, the paper's resolution) with
  the same bin edges and summed onto the 0.05-decade Monte-Carlo grid, so that its lattice
  effects (a lattice value stands for a bin centre, not a bin integral; cloud in cell for the
  kernels narrower than a bin) are far below the sampling error of ~1e7 values per level.
* Values of one cascade are correlated (they share ancestors), so plain multinomial chi-square
  statistics are not chi-square distributed. Every test uses many independent shards and takes
  the standard error, or the design effect, from the spread between shards: chi-square with the
  first-order Rao-Scott correction (``X^2 / mean design effect``), and threshold-region
  probabilities against the per-shard standard error.
* The joint distribution is compared on 4x4 blocks (0.2 decade).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from pipeline.model.grid import BinGrid
from pipeline.model.montecarlo import ShardResult, run_shard, sum_shards
from pipeline.model.parameters import ModelParameters
from tests.exact_helpers import exact_distribution

ST_L = 0.04
LEVELS = 30
PRUNE = 10
SHARDS = 32
CASCADES = 200  # per shard: 6400 cascades, 1.3e7 values per level beyond N_p
GRID = BinGrid(200, -5.0, 5.0)  # narrow enough that S really falls off by level 30
REFINE = 5
FINE = BinGrid(200 * REFINE, -5.0, 5.0)
SEED = 20240607
MIN_EXPECTED = 10.0
P_MIN = 1e-3


@pytest.fixture(scope="module")
def exact() -> dict[str, np.ndarray]:
    res = exact_distribution(ST_L, LEVELS, FINE)
    b = GRID.bins
    coarse = res.probability.reshape(LEVELS, b, REFINE, b, REFINE).sum(axis=(2, 4))
    return {"P": coarse, "lost": res.lost, "off_grid": res.off_grid}


def _shards(levels: int, prune: int, shards: int, cascades: int, tag: int) -> list[ShardResult]:
    seeds = [np.random.SeedSequence(SEED, spawn_key=(tag, k)) for k in range(shards)]
    return [run_shard(ST_L, levels, prune, cascades, GRID, seed) for seed in seeds]


@pytest.fixture(scope="module")
def mc() -> list[ShardResult]:
    return _shards(LEVELS, PRUNE, SHARDS, CASCADES, 0)


@pytest.fixture(scope="module")
def mc_pruning() -> dict[str, list[ShardResult]]:
    """14 levels without pruning (2^N values at level N) and with N_p = 4."""
    return {"full": _shards(14, 14, 24, 12, 1), "pruned": _shards(14, 4, 24, 400, 2)}


# --------------------------------------------------------------------------------------------
# Helpers


I0 = round(-GRID.log10_min / GRID.width)  # first bin above log10 = 0 (C = 1 is an edge)
assert I0 % 4 == 0


def _block_index(bins: int) -> np.ndarray:
    """Blocks of 4 bins, one edge at log10 = 0."""
    return np.arange(bins) // 4


def _categories(p2d: np.ndarray, counts: np.ndarray, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """Category probabilities and counts (last axes) for ``kind`` in C, S, joint."""
    if kind == "C":
        return p2d.sum(axis=1), counts.sum(axis=-1)
    if kind == "S":
        return p2d.sum(axis=0), counts.sum(axis=-2)

    def agg(n: int) -> np.ndarray:
        blk = _block_index(n)
        a = np.zeros((n, int(blk.max()) + 1))
        a[np.arange(n), blk] = 1.0
        return a

    a_c, a_s = agg(p2d.shape[0]), agg(p2d.shape[1])
    p = a_c.T @ p2d @ a_s
    c = a_c.T @ counts @ a_s
    return p.ravel(), c.reshape(*counts.shape[:-2], -1)


def clustered_chi2(
    p: np.ndarray, obs: np.ndarray, n_k: np.ndarray, clustered: bool = True
) -> tuple[float, float, float]:
    """Goodness of fit of shard counts ``obs`` (K, B) to probabilities ``p`` (B,) for clustered
    samples; returns (statistic, dof, p-value).

    ``p`` and ``obs`` must cover all outcomes (they sum to 1 and to ``n_k``). Categories with
    expected count below ``MIN_EXPECTED`` are pooled. The covariance of the category proportions
    comes from the spread between the K independent shards, and Pearson's X^2 gets the
    second-order Rao-Scott (Satterthwaite) correction: under the null
    ``X^2 ~ sum_i lambda_i chi2_1`` with ``lambda_i`` the eigenvalues of ``n D^-1 V`` (``V`` the
    proportions' covariance, ``D = diag(p)``), so ``X^2 / (mean lambda (1 + a^2))`` is referred to
    chi-square with ``(B - 1) / (1 + a^2)`` dof, ``a`` the coefficient of variation of the
    ``lambda_i``. ``clustered=False``: plain Pearson X^2 (independent values).
    """
    n_tot = float(n_k.sum())
    sparse = p * n_tot < MIN_EXPECTED
    pc = np.append(p[~sparse], p[sparse].sum())
    oc = np.concatenate([obs[:, ~sparse], obs[:, sparse].sum(axis=1, keepdims=True)], axis=1)
    if pc[-1] * n_tot < MIN_EXPECTED:  # pool the pooled remainder into the smallest category
        j = int(np.argmin(pc[:-1]))
        pc[j] += pc[-1]
        oc[:, j] += oc[:, -1]
        pc, oc = pc[:-1], oc[:, :-1]
    dof = pc.size - 1
    assert dof >= 1
    k = obs.shape[0]
    nu = k - 1
    prop = oc / n_k[:, None]
    dev = prop - prop.mean(axis=0)
    # mean design effect (sanity check of the shard-based covariance)
    lam_mean = n_tot / k * float((dev**2 / pc).sum()) / nu / dof
    assert 0.1 < lam_mean < 10.0, lam_mean
    e = n_tot * pc
    x2 = float((((oc.sum(axis=0) - e) ** 2) / e).sum())
    if not clustered:
        return x2, float(dof), float(stats.chi2.sf(x2, dof))
    z = dev / np.sqrt(pc)  # (K, B): D^-1/2-scaled deviations
    gram = z @ z.T / nu  # the non-zero spectrum of W = D^-1/2 S D^-1/2
    tr_w = float(np.trace(gram))
    tr_w2 = float((gram**2).sum())
    tr_w2 = (nu / (nu + 1.0)) * (tr_w2 - tr_w**2 / nu)  # bias of a Wishart estimate removed
    scale = n_tot / k  # A = n V / D with V = S / K
    a2 = max(scale**2 * tr_w2 / (dof * lam_mean**2) - 1.0, 0.0)
    stat = x2 / (lam_mean * (1.0 + a2))
    df = dof / (1.0 + a2)
    return stat, df, float(stats.chi2.sf(stat, df))


def _level_test(
    p_grid: np.ndarray, off_grid: float, shards: list[ShardResult], N: int, kind: str
) -> float:
    counts = np.stack([s.dense(N).astype(np.float64) for s in shards])
    n_k = np.array([float(s.n_samples[N - 1]) for s in shards])
    if N == 1:
        # The two level-1 values of a cascade are siblings, ln(2m) and ln(2(1-m)): exactly one
        # lies below C = 1 (and one below S = 1). Keeping only that half gives one independent
        # value per cascade, with probabilities 2 P: a plain multinomial sample (the clustered
        # statistics cannot describe the degenerate pairing well).
        lower = slice(None, I0)
        if kind == "S":
            p_grid, counts = 2.0 * p_grid[:, lower], counts[:, :, lower]
        else:
            p_grid, counts = 2.0 * p_grid[lower, :], counts[:, lower, :]
        assert off_grid < 1e-12
        n_k = counts.sum(axis=(1, 2))
        np.testing.assert_array_equal(n_k, [s.cascades for s in shards])
    p, c = _categories(p_grid, counts, kind)
    # The off-grid outcome (either axis) is a category of its own.
    p = np.append(p, max(off_grid, 0.0))
    c = np.concatenate([c, (n_k - c.sum(axis=1))[:, None]], axis=1)
    _, _, pval = clustered_chi2(p, c, n_k, clustered=N > 1)
    return pval


# --------------------------------------------------------------------------------------------
# Tests


@pytest.mark.parametrize("N", [1, 5, 10, 20, 30])
@pytest.mark.parametrize("kind", ["C", "S", "joint"])
def test_distribution_matches_exact(exact, mc, N: int, kind: str) -> None:
    pval = _level_test(exact["P"][N - 1], exact["off_grid"][N - 1], mc, N, kind)
    assert pval > P_MIN, (N, kind, pval)


def test_chi_square_detects_wrong_gamma(mc) -> None:
    """Power check: an exact solution with the wrong anticorrelation (Gamma = 0.5 instead of 0.3)
    has the right marginals but is rejected on the joint."""
    wrong = exact_distribution(ST_L, 10, FINE, params=ModelParameters(gamma=0.5))
    b = GRID.bins
    p = wrong.probability[9].reshape(b, REFINE, b, REFINE).sum(axis=(1, 3))
    assert _level_test(p, wrong.off_grid[9], mc, 10, "C") > P_MIN
    assert _level_test(p, wrong.off_grid[9], mc, 10, "joint") < 1e-8


@pytest.mark.parametrize(
    ("N", "c0", "s0", "d"),
    [(5, 0.3, -1.5, 0.0), (10, 0.3, -1.5, 0.0), (20, 0.3, -1.5, 0.0), (30, 0.3, -1.5, 0.0),
     (20, 1.0, -3.0, 0.0), (30, 1.0, -3.0, 0.0)],
)  # fmt: skip
def test_threshold_region_probability(exact, mc, N: int, c0: float, s0: float, d: float) -> None:
    """I_P of a region cut like the planetesimal thresholds (docs/model.md#imf, on bin centres)."""
    lc, ls = np.meshgrid(GRID.centers, GRID.centers, indexing="ij")
    region = (ls <= lc + d) & (lc >= c0) & (ls >= s0)
    i_exact = float(exact["P"][N - 1][region].sum())
    frac = np.array([s.dense(N)[region].sum() / float(s.n_samples[N - 1]) for s in mc])
    se = frac.std(ddof=1) / np.sqrt(frac.size)
    assert i_exact > 1e-3 and se > 0.0
    assert abs(frac.mean() - i_exact) < 4.0 * se, (frac.mean(), i_exact, se)
    assert se < 0.1 * i_exact  # the comparison is meaningful


@pytest.mark.parametrize("N", [20, 30])
def test_off_grid_rates_match_lost_probability(exact, mc, N: int) -> None:
    n_k = np.array([float(s.n_samples[N - 1]) for s in mc])
    for axis in (0, 1):
        for side, name in ((0, "underflow"), (1, "overflow")):
            frac = np.array([getattr(s, name)[N - 1, axis] for s in mc], dtype=np.float64) / n_k
            p = float(exact["lost"][N - 1, axis, side])
            if p * n_k.sum() < 1.0:  # nothing expected: at most a handful of values
                assert frac.sum() * n_k[0] <= 5
                continue
            se = frac.std(ddof=1) / np.sqrt(frac.size)
            assert abs(frac.mean() - p) < 4.0 * se + 1e-12, (axis, side, frac.mean(), p, se)
    # S does fall off this grid by level 30, and the test saw it.
    assert float(exact["lost"][29, 1, 0]) * n_k.sum() > 100


@pytest.mark.parametrize("N", [8, 14])
@pytest.mark.parametrize("kind", ["C", "S", "joint"])
def test_pruned_and_unpruned_agree_with_exact(exact, mc_pruning, N: int, kind: str) -> None:
    """Pruning (docs/model.md#monte-carlo) does not bias one-point statistics: both runs match the
    exact
    solution (which does not depend on N_max), hence each other."""
    for runs in mc_pruning.values():
        pval = _level_test(exact["P"][N - 1], exact["off_grid"][N - 1], runs, N, kind)
        assert pval > P_MIN, (N, kind, pval, runs[0].prune_level)


def test_same_key_same_counts_different_key_different_counts() -> None:
    def run(key: tuple[int, int]) -> ShardResult:
        return run_shard(ST_L, 12, 6, 50, GRID, np.random.SeedSequence(SEED, spawn_key=key))

    a, b, c = run((3, 1)), run((3, 1)), run((3, 2))
    for N in range(1, 13):
        np.testing.assert_array_equal(a.dense(N), b.dense(N))
    np.testing.assert_array_equal(a.n_samples, b.n_samples)
    np.testing.assert_array_equal(a.underflow, b.underflow)
    np.testing.assert_array_equal(a.overflow, b.overflow)
    assert any(not np.array_equal(a.dense(N), c.dense(N)) for N in range(1, 13))
    np.testing.assert_array_equal(a.n_samples, c.n_samples)  # same sizes, different values
    both = sum_shards([a, c])
    np.testing.assert_array_equal(both.dense(12), a.dense(12) + c.dense(12))


# --------------------------------------------------------------------------------------------
# Non-default model parameters: both engines take them, and still agree


OTHER = ModelParameters(gamma=0.7, beta_2=5.0)  # Gamma on the other side of 1/2; wider beta_2
OTHER_LEVELS = 20


@pytest.fixture(scope="module")
def exact_other() -> dict[str, np.ndarray]:
    b = GRID.bins
    out = {}
    for name, params in (("other", OTHER), ("default", ModelParameters())):
        res = exact_distribution(ST_L, OTHER_LEVELS, FINE, params=params)
        coarse = res.probability.reshape(OTHER_LEVELS, b, REFINE, b, REFINE).sum(axis=(2, 4))
        out[name] = {"P": coarse, "off_grid": res.off_grid}
    return out


@pytest.fixture(scope="module")
def mc_other() -> list[ShardResult]:
    seeds = [np.random.SeedSequence(SEED, spawn_key=(7, k)) for k in range(SHARDS)]
    return [
        run_shard(ST_L, OTHER_LEVELS, PRUNE, 100, GRID, seed, params=OTHER) for seed in seeds
    ]


@pytest.mark.parametrize("N", [1, 5, 12, 20])
@pytest.mark.parametrize("kind", ["C", "S", "joint"])
def test_engines_agree_at_non_default_gamma_and_beta_2(exact_other, mc_other, N, kind) -> None:  # type: ignore[no-untyped-def]
    e = exact_other["other"]
    pval = _level_test(e["P"][N - 1], e["off_grid"][N - 1], mc_other, N, kind)
    assert pval > P_MIN, (N, kind, pval)


def test_non_default_parameters_are_detected(exact_other, mc_other) -> None:  # type: ignore[no-untyped-def]
    """Power check: the default-parameter solution is rejected by the same statistics, on the
    joint (Gamma) and on the deep C marginal (beta_2), so the agreement above means something."""
    d = exact_other["default"]
    assert _level_test(d["P"][4], d["off_grid"][4], mc_other, 5, "joint") < 1e-8
    assert _level_test(d["P"][19], d["off_grid"][19], mc_other, 20, "C") < 1e-8
