"""Tests of the exact one-point solver (docs/model.md#exact-solver): kernels, conservation, FFT
against a direct
reference, limits, Gamma dependence and off-grid bookkeeping."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, special

from pipeline.model.constants import GAMMA_CORRELATION
from pipeline.model.exact import (
    SAMPLE_MIN_SIGMA,
    direct_reference_levels,
    exact_levels,
    increment_kernels,
    origin_position,
)
from pipeline.model.exact import solver as exact_solver
from pipeline.model.grid import BinGrid
from pipeline.model.multipliers import beta_C, beta_pdf, split_betas
from pipeline.model.parameters import ModelParameters
from tests.exact_helpers import exact_distribution, exact_level_probabilities

LN10 = math.log(10.0)
# Wide enough below (S drifts down) that nothing falls off by level 60 (lost < 1e-14).
WIDE = BinGrid(bins=520, log10_min=-16.0, log10_max=10.0)


def tilted_halves(beta: float) -> tuple[float, float]:
    """``(E[2m; m > 1/2], E[2m; m < 1/2])`` for ``m ~ Beta(beta, beta)`` in closed form.

    ``E|m - 1/2| = 1 / (4^beta beta B(beta, beta))``, so ``E[2m; m > 1/2] = 1/2 + E|m - 1/2|``.
    Independent of the incomplete beta functions the solver uses.
    """
    d = math.exp(-beta * math.log(4.0) - math.log(beta) - special.betaln(beta, beta))
    return 0.5 + d, 0.5 - d


def lattice_x(k, h, delta):
    return (np.arange(k.start, k.stop) - delta) * h


# --------------------------------------------------------------------------------------------
# Kernels


@pytest.mark.parametrize("beta", [2.8309, 3.0, 22.65, 83.254, 1.0e3, 27989.0, 1.1e5])
@pytest.mark.parametrize("delta", [0.0, 0.5])
@pytest.mark.parametrize("width", [0.01, 0.1])
@pytest.mark.parametrize("method", ["auto", "cic"])
def test_kernel_mass_and_exp_moment_exact(
    beta: float, delta: float, width: float, method: str
) -> None:
    h = width * LN10
    pos, neg = increment_kernels(beta, h, delta, method=method)
    t_pos, t_neg = tilted_halves(beta)
    assert np.all(pos.weights >= 0.0) and np.all(neg.weights >= 0.0)
    assert pos.weights.sum() == pytest.approx(0.5, abs=1e-15)
    assert neg.weights.sum() == pytest.approx(0.5, abs=1e-15)
    xp, xn = lattice_x(pos, h, delta), lattice_x(neg, h, delta)
    e_pos = float(np.sum(pos.weights * np.exp(xp)))
    e_neg = float(np.sum(neg.weights * np.exp(xn)))
    assert e_pos + e_neg == pytest.approx(1.0, abs=1e-15)  # E[C] and E[S] are kept
    # Variance of x = ln 2m against psi'(b) - psi'(2b).
    x = np.concatenate([xp, xn])
    w = np.concatenate([pos.weights, neg.weights])
    var = float(w @ (x - w @ x) ** 2)
    var_true = float(special.polygamma(1, beta) - special.polygamma(1, 2 * beta))
    sampled = method == "auto" and math.sqrt(var_true) >= SAMPLE_MIN_SIGMA * h
    if sampled:
        # trapezoidal sampling: variance kept to a small fraction of h^2 (CIC adds ~h^2/6)
        assert abs(var - var_true) < 0.16 * h**2
        if width == 0.01:
            assert abs(var - var_true) < 0.03 * h**2
        # each part's E[e^x] only to O(h^2 f(0)) (the density jumps at the cut x = 0)
        f0 = 0.5 * float(beta_pdf(0.5, beta))
        assert e_pos == pytest.approx(t_pos, abs=0.25 * h**2 * f0)
    else:
        # cloud in cell: each part's E[e^x] is exact, the variance grows by at most h^2/4
        assert e_pos == pytest.approx(t_pos, rel=1e-13)
        assert e_neg == pytest.approx(t_neg, rel=1e-13)
        assert -1e-12 * h**2 < var - var_true < 0.26 * h**2
    # The positive part never reaches beyond ln 2 (m <= 1): one lattice point above at most.
    assert xp[-1] < math.log(2.0) + h
    assert xp[0] >= -h and xn[-1] <= h  # parts stay on their side (up to one point)


@pytest.mark.parametrize("beta", [3.0, 22.65, 300.0])
def test_sampled_kernel_is_the_density_on_the_lattice(beta: float) -> None:
    """Away from 0 the sampled weights are h f(x_k) up to a tiny common exponential tilt."""
    h = 0.01 * LN10
    pos, neg = increment_kernels(beta, h, 0.0, method="sampled")
    for part in (pos, neg):
        x = lattice_x(part, h, 0.0)
        m = 0.5 * np.exp(x)
        dens = h * beta_pdf(m, beta) * m
        keep = (np.abs(x) > 1.5 * h) & (dens > 1e-12)
        log_ratio = np.log(part.weights[keep] / dens[keep])
        slope, intercept = np.polyfit(x[keep], log_ratio, 1)  # normalisation and tilt
        assert abs(slope) < 1e-4 and abs(intercept) < 1e-3
        np.testing.assert_allclose(log_ratio, intercept + slope * x[keep], atol=1e-9)


@pytest.mark.parametrize("beta", [3.0, 44.434])
@pytest.mark.parametrize("delta", [0.0, 0.5])
def test_kernel_weights_match_quadrature_of_cloud_in_cell(beta: float, delta: float) -> None:
    """Brute force: integrate the density of x = ln 2m against each lattice point's
    cloud-in-cell weight function, part by part."""
    h = 0.1 * LN10
    pos, neg = increment_kernels(beta, h, delta, method="cic")

    def density(x: float) -> float:
        m = 0.5 * math.exp(x)
        return float(beta_pdf(m, beta)) * m  # dm/dx = m

    for part, lo, hi in ((pos, 0.0, math.log(2.0)), (neg, -40.0, 0.0)):
        xs = lattice_x(part, h, delta)
        for t, w in enumerate(part.weights):
            xk = xs[t]
            total = 0.0
            for a, b, up in ((xk - h, xk, True), (xk, xk + h, False)):
                a2, b2 = max(a, lo), min(b, hi)
                if b2 <= a2:
                    continue
                ea, eb = math.exp(a), math.exp(b)
                if up:  # xk is the upper point of [a, b]

                    def f(x: float, ea: float = ea, eb: float = eb) -> float:
                        return density(x) * (math.exp(x) - ea) / (eb - ea)
                else:

                    def f(x: float, ea: float = ea, eb: float = eb) -> float:
                        return density(x) * (eb - math.exp(x)) / (eb - ea)

                total += integrate.quad(f, a2, b2, epsabs=1e-16, epsrel=1e-12, limit=200)[0]
            assert w == pytest.approx(total, rel=1e-8, abs=1e-15), (t, w, total)


def test_origin_position() -> None:
    assert origin_position(BinGrid()) == (999, 0.5)  # C = 1 on the edge between 999 and 1000
    assert origin_position(BinGrid(201, -10.05, 10.05)) == (100, 0.0)  # on a centre
    i0, d = origin_position(BinGrid(100, -2.0, 8.0))
    assert (i0, d) == (19, 0.5)


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="levels"):
        next(exact_levels(0.04, 0, WIDE))
    with pytest.raises(ValueError, match="gamma"):
        next(exact_levels(0.04, 3, WIDE, params=ModelParameters(gamma=1.5)))
    with pytest.raises(ValueError, match="beta"):
        increment_kernels(-1.0, 0.1)
    with pytest.raises(ValueError, match="method"):
        increment_kernels(3.0, 0.1, method="spline")
    with pytest.raises(ValueError, match="narrow"):
        increment_kernels(1e6, 0.1, 0.5, method="sampled")


# --------------------------------------------------------------------------------------------
# Conservation


@pytest.mark.parametrize(
    ("St_L", "grid"),
    [
        (1.0e-4, WIDE),  # beta_C ~ 1e5 at shallow levels: kernel far narrower than a bin
        (0.01, WIDE),
        (0.04, WIDE),
        (0.16, BinGrid(1300, -16.0, 10.0)),  # beta_C ~ 3e4 at deep levels, 0.02-decade bins
    ],
)
def test_probability_and_means_conserved_to_level_60(St_L: float, grid: BinGrid) -> None:
    c = np.power(10.0, grid.centers)
    narrow_levels = 0
    for lev in exact_levels(St_L, 60, grid):
        p = lev.probability
        assert p.min() >= 0.0
        total = p.sum() + lev.off_grid + lev.truncated
        assert abs(total - 1.0) < 1e-9, (lev.N, total)
        assert lev.off_grid < 1e-12 and lev.lost.max() < 1e-12
        assert lev.truncated < 1e-12
        mean_c = float(p.sum(axis=1) @ c)
        mean_s = float(p.sum(axis=0) @ c)
        assert abs(mean_c - 1.0) < 1e-6 and abs(mean_s - 1.0) < 1e-6, (lev.N, mean_c, mean_s)
        np.testing.assert_allclose(lev.mean, 1.0, atol=1e-6)
        bc, _ = split_betas(St_L, lev.N - 1)
        # std of ln(2m) ~ (2 beta)^-1/2 against the lattice spacing in ln C
        if (2.0 * bc) ** -0.5 < 0.1 * grid.width * LN10:
            narrow_levels += 1
    if St_L in (1.0e-4, 0.16):
        assert narrow_levels >= 3  # the narrow-kernel regime was exercised
    assert beta_C(0.16, 45) > 2e4


def test_cross_moment_E_CS_exact_for_any_gamma() -> None:
    """E[C S] depends on Gamma. Per split E[e^(x+y)] = 2G (T+c T+s + T-c T-s)
    + 2(1-G) (T+c T-s + T-c T+s) with T+- = E[2m; m >< 1/2]: the cloud-in-cell lattice keeps
    every T+- and hence E[C S] exactly. (The sampled kernels keep T+- only to O(h^2 f(0)), so
    E[C S], which is dominated by the upper tails, only to about a per cent.)"""
    St_L, levels = 0.04, 40
    grid = BinGrid(300, -16.0, 14.0)
    c = np.power(10.0, grid.centers)
    for gamma in (GAMMA_CORRELATION, 1.0, 0.0):
        expected = 1.0
        params = ModelParameters(gamma=gamma)
        for lev in exact_levels(St_L, levels, grid, params=params, kernel_method="cic"):
            bc, bs = split_betas(St_L, lev.N - 1)
            cp, cm = tilted_halves(float(bc))
            sp, sm = tilted_halves(float(bs))
            expected *= 2 * gamma * (cp * sp + cm * sm) + 2 * (1 - gamma) * (cp * sm + cm * sp)
            got = float(c @ lev.probability @ c)
            assert got == pytest.approx(expected, rel=1e-9), (gamma, lev.N)
        if gamma == 1.0:
            assert expected > 1.5  # same-sign pairing raises E[CS] well above 1
        if gamma == 0.0:
            assert expected < 0.8


@pytest.mark.parametrize("gamma", [GAMMA_CORRELATION, 0.8])
def test_level_1_sign_quadrants_carry_gamma(gamma: float) -> None:
    """With resolved (sampled) kernels the first split puts each part strictly on its side of
    C = 1 and S = 1 (bin edges), so the quadrant probabilities are exactly Gamma/2 (same sign)
    and (1 - Gamma)/2 (opposite signs), docs/model.md#anticorrelation."""
    grid = BinGrid()
    p = exact_distribution(0.04, 1, grid, params=ModelParameters(gamma=gamma)).probability[0]
    up = slice(1000, None)  # bins above C = 1 (S = 1)
    lo = slice(None, 1000)
    quad = np.array([[p[up, up].sum(), p[up, lo].sum()], [p[lo, up].sum(), p[lo, lo].sum()]])
    np.testing.assert_allclose(
        quad, [[gamma / 2, (1 - gamma) / 2], [(1 - gamma) / 2, gamma / 2]], atol=1e-14
    )


def test_cumulants_of_log_C_and_log_S_match_analytic_sums() -> None:
    """E[ln C] and Var[ln C] at level N are sums over splits of psi(b) - psi(2b) + ln 2 and
    psi'(b) - psi'(2b). The sampled kernels keep them; cloud in cell widens by ~h^2/6 per split."""
    grid = BinGrid(1300, -16.0, 10.0)  # 0.02-decade bins
    x = grid.centers * LN10
    St_L = 0.04
    errors = {}
    for method in ("auto", "cic"):
        mean, var = np.zeros(2), np.zeros(2)
        for lev in exact_levels(St_L, 30, grid, kernel_method=method):
            b = np.array(split_betas(St_L, lev.N - 1), dtype=np.float64)
            mean += special.digamma(b) - special.digamma(2 * b) + math.log(2.0)
            var += special.polygamma(1, b) - special.polygamma(1, 2 * b)
        p = lev.probability
        marg = np.stack([p.sum(axis=1), p.sum(axis=0)])
        m_lat = marg @ x
        v_lat = np.array([marg[i] @ (x - m_lat[i]) ** 2 for i in range(2)])
        errors[method] = (m_lat - mean, v_lat / var - 1.0)
    m_err, v_err = errors["auto"]
    assert np.all(np.abs(m_err) < 1e-3) and np.all(np.abs(v_err) < 5e-4)
    h = grid.width * LN10
    # cloud in cell: about 30 h^2 / 6 more variance, a factor > 10 worse
    assert np.all(errors["cic"][1] > 10 * np.abs(v_err))
    assert errors["cic"][1][1] == pytest.approx(30 * h**2 / 6 / var[1], rel=0.5)


# --------------------------------------------------------------------------------------------
# FFT against the direct reference


def fft_far_tails(mp: pytest.MonkeyPatch) -> None:
    """Send every far tail through the FFT fall-back (as if none had a closed form)."""
    mp.setattr(exact_solver, "tail_series", lambda k: None)


@pytest.mark.parametrize("far_tail", ["auto", "fft"])
@pytest.mark.parametrize("St_L", [0.04, 0.0025, 0.16])
def test_split_solver_matches_direct_2d_reference(St_L: float, far_tail: str) -> None:
    grid = BinGrid(100, -10.0, 10.0)
    margin = 40
    ref = direct_reference_levels(St_L, 30, grid, margin_bins=margin)
    with pytest.MonkeyPatch.context() as mp:
        if far_tail == "fft":
            fft_far_tails(mp)
        # fft_min_taps=4 sends every negative part longer than 4 taps through a far-tail path.
        fast = list(exact_levels(St_L, 30, grid, margin_bins=margin, fft_min_taps=4))
    # On this coarse grid the narrow cloud-in-cell kernels go by FFT either way, good to ~1e-16
    # of a line's maximum (the recursion alone: tests/model/test_exact_series.py).
    compared = 0
    for (N, r), lev in zip(ref, fast, strict=True):
        assert lev.N == N
        mask = r >= 1e-12
        compared += int(mask.sum())
        rel = np.abs(lev.probability[mask] / r[mask] - 1.0)
        assert rel.max() < 1e-2, (N, rel.max())
        # and nothing sizeable appears where the reference is negligible
        assert np.abs(lev.probability[~mask] - r[~mask]).max() < 1e-13
    assert compared > 20000


def test_direct_path_matches_reference_to_rounding() -> None:
    grid = BinGrid(100, -10.0, 10.0)
    ref = direct_reference_levels(0.01, 20, grid, margin_bins=40)
    fast = exact_levels(0.01, 20, grid, margin_bins=40, fft_min_taps=10**9)
    for (_, r), lev in zip(ref, fast, strict=True):
        mask = r >= 1e-20  # far below, pruning at 1e-30 shows
        np.testing.assert_allclose(lev.probability[mask], r[mask], rtol=1e-10)


def test_default_grid_fft_path_consistent_with_pure_direct() -> None:
    """At 0.01-decade bins the beta = 3 tails span ~600 taps; through the FFT fall-back, compare a
    few levels with the solver forced to direct convolutions only (the recursion, which these
    tails normally take: tests/model/test_exact_series.py)."""
    grid = BinGrid()
    St_L = 0.01
    with pytest.MonkeyPatch.context() as mp:
        fft_far_tails(mp)
        a = list(exact_levels(St_L, 16, grid))
    b = exact_levels(St_L, 16, grid, fft_min_taps=10**9)
    for la, lb in zip(a, b, strict=True):
        mask = lb.probability >= 1e-12
        rel = np.abs(la.probability[mask] / lb.probability[mask] - 1.0)
        assert rel.max() < 1e-2, (la.N, rel.max())
    assert la.N == 16 and mask.sum() > 10**5


# --------------------------------------------------------------------------------------------
# Limits and symmetry


def test_huge_beta_concentrates_around_origin() -> None:
    grid = BinGrid()  # C = 1 lies on the edge between bins 999 and 1000
    bc, _ = split_betas(1.0e-4, 0)
    assert bc > 1e5
    res = exact_distribution(1.0e-4, 1, grid)
    pc = res.probability[0].sum(axis=1)
    assert pc[999] + pc[1000] > 1.0 - 1e-6
    # A delta at the edge maps onto the two centres +-h/2 with E[C] = 1 and total mass 1:
    # weight 1 / (1 + e^(h/2)) above.
    h = grid.width * LN10
    assert pc[1000] / (pc[999] + pc[1000]) == pytest.approx(1.0 / (1.0 + math.exp(h / 2)), rel=1e-5)
    # S has beta_S(0) = 44.4: spread over many bins, but still centred near 0.
    ps = res.probability[0].sum(axis=0)
    assert ps[999] + ps[1000] < 0.2
    assert abs(float(ps @ grid.centers)) < 0.05


def test_C_marginal_independent_of_gamma_and_equal_to_1d_chain() -> None:
    grid = BinGrid(260, -16.0, 10.0)
    St_L, levels = 0.04, 30
    runs = {
        g: exact_distribution(St_L, levels, grid, params=ModelParameters(gamma=g))
        for g in (0.3, 0.0, 1.0)
    }
    for g in (0.0, 1.0):
        for axis in (1, 2):  # sum over S -> C marginal; over C -> S marginal
            np.testing.assert_allclose(
                runs[g].probability.sum(axis=axis),
                runs[0.3].probability.sum(axis=axis),
                rtol=1e-9,
                atol=1e-16,
            )
        # ... while the joint does depend on Gamma.
        assert np.abs(runs[g].probability - runs[0.3].probability).max() > 1e-3
    # Independent 1-D chain: ln C is a sum of increments with density f = f+ + f-.
    h = grid.width * LN10
    i0, delta = origin_position(grid)
    p, start = np.ones(1), i0
    for N in range(1, levels + 1):
        bc, _ = split_betas(St_L, N - 1)
        pos, neg = increment_kernels(float(bc), h, delta if N == 1 else 0.0)
        f = np.zeros(pos.stop - neg.start)
        f[: neg.weights.size] += neg.weights
        f[pos.start - neg.start :] += pos.weights
        p, start = np.convolve(p, f), start + neg.start
        on = np.zeros(grid.bins)
        lo, hi = max(start, 0), min(start + p.size, grid.bins)
        on[lo:hi] = p[lo - start : hi - start]
        np.testing.assert_allclose(
            runs[0.3].probability[N - 1].sum(axis=1), on, rtol=1e-9, atol=1e-25
        )


# --------------------------------------------------------------------------------------------
# Bookkeeping and API


def test_lost_probability_matches_wider_grid() -> None:
    """Probability off a narrow grid equals what a wider grid on the same lattice holds there."""
    narrow = BinGrid(120, -3.0, 3.0)
    wide = BinGrid(520, -16.0, 10.0)  # same 0.05-decade lattice, same origin offset
    off = (-3.0 + 16.0) / 0.05
    k0 = round(off)
    St_L, levels = 0.01, 30
    a = exact_distribution(St_L, levels, narrow, margin_bins=400)
    b = exact_distribution(St_L, levels, wide)
    for k in range(levels):
        pb = b.probability[k]
        np.testing.assert_allclose(
            a.probability[k], pb[k0 : k0 + 120, k0 : k0 + 120], rtol=1e-9, atol=1e-22
        )
        expected = np.array(
            [
                [pb[:k0].sum(), pb[k0 + 120 :].sum()],
                [pb[:, :k0].sum(), pb[:, k0 + 120 :].sum()],
            ]
        )
        np.testing.assert_allclose(a.lost[k], expected, rtol=1e-8, atol=1e-14)
        either = 1.0 - pb[k0 : k0 + 120, k0 : k0 + 120].sum()
        assert a.off_grid[k] == pytest.approx(either, abs=1e-12)
        assert abs(a.probability[k].sum() + a.off_grid[k] + a.truncated[k] - 1.0) < 1e-12
    assert a.lost[-1, 1, 0] > 0.01  # S really does fall off the narrow grid


def test_absorbed_probability_is_counted_as_lost() -> None:
    grid = BinGrid(120, -3.0, 3.0)
    small = exact_distribution(0.01, 40, grid, margin_bins=10)  # hard limit 0.5 decade out
    big = exact_distribution(0.01, 40, grid, margin_bins=400)
    for k in range(40):
        total = small.probability[k].sum() + small.off_grid[k] + small.truncated[k]
        assert abs(total - 1.0) < 1e-12
    # Far below the grid hardly anything comes back, so the on-grid part barely changes.
    np.testing.assert_allclose(small.lost, big.lost, atol=1e-3)
    np.testing.assert_allclose(small.probability, big.probability, atol=1e-5)


def test_streaming_yields_fresh_arrays_equal_to_distribution() -> None:
    grid = BinGrid(200)
    res = exact_distribution(0.04, 12, grid)
    seen = []
    for N, p in exact_level_probabilities(0.04, 12, grid):
        assert p.shape == (200, 200) and p.dtype == np.float64
        seen.append(p)
        np.testing.assert_array_equal(p, res.probability[N - 1])
    assert len(seen) == 12
    assert not any(np.shares_memory(seen[0], s) for s in seen[1:])
    assert res.levels == 12 and res.lost.shape == (12, 2, 2) and res.mean.shape == (12, 2)
