"""Both cascade engines take the model parameters (Gamma, the multiplier widths and scales).

docs/model.md#anticorrelation, #multipliers, #exact-solver, #monte-carlo. The agreement of the
two engines at non-default parameters is in tests/model/test_cross_validation.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import special, stats

from pipeline.model.exact import exact_levels
from pipeline.model.grid import BinGrid
from pipeline.model.montecarlo import run_shard
from pipeline.model.multipliers import beta_cdf, split_betas
from pipeline.model.parameters import DEFAULT_PARAMETERS, ModelParameters
from tests.exact_helpers import exact_distribution

LN10 = math.log(10.0)
WIDTHS = ModelParameters(beta_1=6.0, beta_2=4.0, beta_S1=30.0, ell_1=0.25, ell_2=1.0 / 32.0)


def _seed(k: int) -> np.random.SeedSequence:
    return np.random.SeedSequence(20261212, spawn_key=(k,))


# ---------------------------------------------------------------- exact solver


@pytest.mark.parametrize("St_L", [0.04, 0.0025])
@pytest.mark.parametrize("widths", [DEFAULT_PARAMETERS, WIDTHS], ids=["default", "widths"])
def test_gamma_one_half_makes_the_joint_distribution_factorise(
    St_L: float, widths: ModelParameters
) -> None:
    """Gamma = 1/2: the larger C share goes with the larger S share half of the time, so m_C and
    m_S are independent and P_N(C, S) = P_N(C) P_N(S) at every level."""
    grid = BinGrid(200, -13.0, 7.0)  # wide below: S spreads to small values by level 24
    half = ModelParameters(**{**widths.as_dict(), "gamma": 0.5})
    for lev in exact_levels(St_L, 24, grid, params=half):
        p = lev.probability
        product = np.outer(p.sum(axis=1), p.sum(axis=0))
        # on-grid marginals miss what left the grid on the other axis: keep that negligible
        assert lev.off_grid < 1e-13, lev.N
        assert np.max(np.abs(p - product)) < 1e-12, lev.N
    # ... and the default Gamma does not factorise (the check has teeth)
    p = exact_distribution(St_L, 6, grid, params=widths).probability[-1]
    assert np.max(np.abs(p - np.outer(p.sum(axis=1), p.sum(axis=0)))) > 1e-3


def test_exact_cumulants_follow_the_given_multiplier_widths() -> None:
    """E[ln C], Var[ln C] (and of S) at level N are sums over the splits of the beta law's
    cumulants with the widths of ``params``; the default widths give visibly other values."""
    grid = BinGrid(1300, -16.0, 10.0)
    x = grid.centers * LN10
    St_L = 0.04
    levels = 20
    mean, var = np.zeros(2), np.zeros(2)
    for n in range(levels):
        b = np.array(split_betas(St_L, n, WIDTHS), dtype=np.float64)
        mean += special.digamma(b) - special.digamma(2 * b) + math.log(2.0)
        var += special.polygamma(1, b) - special.polygamma(1, 2 * b)
    p = exact_distribution(St_L, levels, grid, params=WIDTHS).probability[-1]
    marg = np.stack([p.sum(axis=1), p.sum(axis=0)])
    m_lat = marg @ x
    v_lat = np.array([marg[i] @ (x - m_lat[i]) ** 2 for i in range(2)])
    np.testing.assert_allclose(m_lat, mean, atol=1e-3)
    np.testing.assert_allclose(v_lat, var, rtol=5e-4)
    default_var = sum(
        special.polygamma(1, b) - special.polygamma(1, 2 * b)
        for b in (np.array(split_betas(St_L, n), dtype=np.float64) for n in range(levels))
    )
    assert np.all(np.abs(default_var / var - 1.0) > 0.05)


# ---------------------------------------------------------------- Monte-Carlo sampler


def _same_sign_pairs(params: ModelParameters, n: int, seed: int) -> int:
    """One-level cascades: the number of splits whose larger-C child got the larger S share."""
    r = run_shard(0.04, 1, 0, n, BinGrid(200), _seed(seed), params=params)
    d = r.dense(1)  # bin 100 starts at log10 = 0 exactly
    same_sign = int(d[100:, 100:].sum() + d[:100, :100].sum())
    assert same_sign % 2 == 0  # a correlated split puts one value in each of (+,+), (-,-)
    return same_sign // 2


@pytest.mark.parametrize("gamma", [0.1, 0.7])
def test_sampler_draws_the_given_gamma(gamma: float) -> None:
    n = 20_000
    k = _same_sign_pairs(ModelParameters(gamma=gamma), n, 1)
    z = (k - gamma * n) / math.sqrt(n * gamma * (1 - gamma))
    assert abs(z) < 4.5, (gamma, k / n)


def test_sampler_gamma_extremes_are_deterministic() -> None:
    n = 5000
    assert _same_sign_pairs(ModelParameters(gamma=0.0), n, 2) == 0
    assert _same_sign_pairs(ModelParameters(gamma=1.0), n, 2) == n


def test_sampler_multipliers_follow_the_given_widths() -> None:
    """Level-1 C values against the beta law with ``params``' beta_C (one value per cascade
    below C = 1, so the counts are multinomial); the default law is rejected."""
    St_L, n, grid = 0.04, 40_000, BinGrid(400, -2.0, 2.0)
    params = ModelParameters(beta_1=4.0, beta_2=2.0, ell_1=1.0, ell_2=0.25)
    r = run_shard(St_L, 1, 0, n, grid, _seed(3), params=params)
    counts = r.dense(1).sum(axis=1)[:200]  # log10 C < 0: the smaller share of each split
    assert counts.sum() == n
    edges = grid.edges[:201]

    def p_value(beta: float) -> float:
        cdf = beta_cdf(0.5 * 10.0**edges, beta)
        expected = 2.0 * n * np.diff(cdf)
        expected[0] += 2.0 * n * cdf[0]  # below the grid: none expected at this beta
        keep = expected > 10.0
        obs = np.append(counts[keep], counts[~keep].sum())
        exp = np.append(expected[keep], expected[~keep].sum())
        exp *= obs.sum() / exp.sum()
        chi2 = float(((obs - exp) ** 2 / exp).sum())
        return float(stats.chi2.sf(chi2, obs.size - 1))

    b_given, _ = split_betas(St_L, 0, params)
    b_default, _ = split_betas(St_L, 0)
    assert p_value(float(b_given)) > 1e-3
    assert p_value(float(b_default)) < 1e-8


def test_sampler_tables_follow_the_parameters_of_each_call() -> None:
    """The quantile tables are cached per beta: switching parameters between shards never
    reuses another parameter set's tables, and the defaults come back bit-identical."""
    grid = BinGrid(64, -6.0, 6.0)
    first = run_shard(0.02, 8, 4, 30, grid, _seed(4))
    other = run_shard(0.02, 8, 4, 30, grid, _seed(4), params=WIDTHS)
    again = run_shard(0.02, 8, 4, 30, grid, _seed(4), params=DEFAULT_PARAMETERS)
    for N in range(1, 9):
        np.testing.assert_array_equal(first.dense(N), again.dense(N))
    assert any(not np.array_equal(first.dense(N), other.dense(N)) for N in range(1, 9))
    gamma_only = run_shard(0.02, 8, 4, 30, grid, _seed(4), params=ModelParameters(gamma=0.6))
    assert any(not np.array_equal(first.dense(N), gamma_only.dense(N)) for N in range(2, 9))
