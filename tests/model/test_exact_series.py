"""The exact solver's far tails by recursion (docs/model.md#exact-solver): the series expansion of a
sampled negative part, the two recursive convolution passes against plain convolution, and the
solver with them against the solver with every tap applied directly."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.model.exact import exact_levels, increment_kernels
from pipeline.model.exact import solver as exact_solver
from pipeline.model.exact.convolution import _series_cols_into, _series_rows_into
from pipeline.model.exact.lattice import (
    SERIES_REL_TOL,
    LatticeKernel,
    TailSeries,
    tail_series,
)
from pipeline.model.grid import BinGrid

LN10 = math.log(10.0)
H_DEFAULT = BinGrid().width * LN10  # 0.01-decade bins


def series_weights(s: TailSeries) -> np.ndarray:
    """The kernel a series stands for, ``sum_q amplitude[q] ratio[q]^(size - 1 - t)``."""
    u = (s.size - 1 - np.arange(s.size))[:, None]
    return (s.amplitude[None, :] * s.ratio[None, :] ** u).sum(axis=1)


def far_tail(beta: float, delta: float, near_taps: int, h: float = H_DEFAULT) -> LatticeKernel:
    _, negative = increment_kernels(beta, h, delta)
    _, far = exact_solver._split_far(negative, near_taps)
    assert far is not None, (beta, negative.weights.size)
    return far


def series_of(beta: float, delta: float, near_taps: int) -> TailSeries:
    """The series of the far tail beyond ``near_taps`` taps (which must have one)."""
    s = tail_series(far_tail(beta, delta, near_taps))
    assert s is not None, (beta, delta, near_taps)
    return s


# --------------------------------------------------------------------------------------------
# The expansion


@pytest.mark.parametrize("beta", [1.0, 1.7, 3.0, 5.129, 14.45, 21.9])
@pytest.mark.parametrize("delta", [0.0, 0.5, 0.3])
def test_series_reproduces_every_weight_of_a_sampled_tail(beta: float, delta: float) -> None:
    far = far_tail(beta, delta, 64)
    s = tail_series(far)
    assert s is not None
    assert s.size == far.weights.size
    rel = np.abs(series_weights(s) / far.weights - 1.0)
    assert rel.max() <= SERIES_REL_TOL


@pytest.mark.parametrize(("beta", "terms"), [(1.0, 1), (2.0, 2), (3.0, 3)])
def test_whole_number_beta_is_a_finite_sum(beta: float, terms: int) -> None:
    """``(1 - e^x/2)^(beta - 1)`` is a polynomial of degree ``beta - 1`` in ``e^x``."""
    s = series_of(beta, 0.0, 8)
    assert s.ratio.size == terms
    # successive sequences decay one more factor e^-h per tap
    np.testing.assert_allclose(s.ratio[1:] / s.ratio[:-1], math.exp(-H_DEFAULT), rtol=1e-14)


def test_series_is_refused_where_it_would_not_hold() -> None:
    far = far_tail(5.129, 0.0, 64)
    assert tail_series(far) is not None
    # no closed form: a cloud-in-cell kernel, or a kernel without its density
    assert tail_series(LatticeKernel(far.start, far.weights)) is None
    _, cic = increment_kernels(5.129, H_DEFAULT, 0.0, method="cic")
    assert cic.density is None
    # a weight that is not the density's
    bent = far.weights.copy()
    bent[far.weights.size // 2] *= 1.0 + 1e-9
    assert tail_series(LatticeKernel(far.start, bent, far.density)) is None
    # a tail that reaches x = 0, where the series (in e^x / 2 -> 1/2) does not converge in time
    assert tail_series(far_tail(5.129, 0.0, 1)) is None


# --------------------------------------------------------------------------------------------
# The recursive passes against plain convolution


def test_the_test_plane_has_what_the_checks_need(rng_p: np.ndarray) -> None:
    """The fixture's plane is what the checks below need: many decades, zero runs, a spike."""
    assert rng_p.max() / rng_p[rng_p > 0].min() > 1e20 and (rng_p == 0).sum() > 100


@pytest.fixture
def rng_p() -> np.ndarray:
    rng = np.random.default_rng(20261213)
    p = rng.random((37, 211)) ** 12  # values over ~30 decades
    p[:, 50:90] = 0.0  # runs of zeros, where a window holds only far neighbours
    p[5:9] = 0.0
    p[20, 120] = 1.0  # a spike far above its neighbours
    return p


def reference_rows(p: np.ndarray, k: np.ndarray) -> np.ndarray:
    """``out[i + t, :] = sum k[t] p[i, :]``, every product summed directly."""
    out = np.zeros((p.shape[0] + k.size - 1, p.shape[1]))
    for t, w in enumerate(k):
        out[t : t + p.shape[0]] += w * p
    return out


def assert_close_per_cell(got: np.ndarray, ref: np.ndarray, what: str) -> None:
    """Errors relative to each cell's own value (not to the plane's maximum, as with an FFT,
    ~1e-16 of it) down to values 1e-18 of the largest; below that within 1e-28 of it (the
    cut-off's subtraction leaves ~1e-30 of it where a window holds only tiny values)."""
    big = ref >= 1e-18 * ref.max()
    rel = np.abs(got[big] / ref[big] - 1.0)
    assert rel.max() < 1e-11, (what, rel.max())
    assert np.abs(got[~big] - ref[~big]).max() <= 1e-28 * ref.max(), what


@pytest.mark.parametrize(("beta", "near"), [(3.0, 8), (5.129, 64), (1.7, 64)])
def test_series_rows_pass_equals_direct_convolution(
    rng_p: np.ndarray, beta: float, near: int
) -> None:
    s = series_of(beta, 0.0, near)
    k = series_weights(s)
    p = rng_p[:, :64]  # rows are the convolved axis here; keep the columns few
    n0, n1 = p.shape
    pad = 3
    out1 = np.zeros((pad + n0 + s.size - 1 + pad, n1))
    out2 = np.zeros_like(out1)
    args = (s.amplitude, s.ratio, s.beyond, s.size)
    _series_rows_into(p, n1, *args, out1, 0.7, out2, 1.3, pad)
    ref = reference_rows(p, k)
    assert_close_per_cell(out1[pad : pad + ref.shape[0]], 0.7 * ref, "rows, out1")
    assert_close_per_cell(out2[pad : pad + ref.shape[0]], 1.3 * ref, "rows, out2")
    for out in (out1, out2):
        assert not out[:pad].any() and not out[pad + ref.shape[0] :].any()
    # the pass adds to what is there
    _series_rows_into(p, n1, *args, out1, 0.7, out2, 1.3, pad)
    assert_close_per_cell(out1[pad : pad + ref.shape[0]], 1.4 * ref, "rows, added")


@pytest.mark.parametrize(("beta", "near"), [(3.0, 8), (5.129, 64), (1.0, 64)])
def test_series_cols_pass_equals_direct_convolution(
    rng_p: np.ndarray, beta: float, near: int
) -> None:
    s = series_of(beta, 0.5, near)
    k = series_weights(s)
    p = rng_p
    n0, n1 = p.shape
    pad = 2
    out = np.zeros((n0, pad + n1 + s.size - 1 + pad))
    _series_cols_into(p, n1, s.amplitude, s.ratio, s.beyond, s.size, out, pad)
    ref = reference_rows(p.T, k).T
    assert_close_per_cell(out[:, pad : pad + ref.shape[1]], ref, "cols")
    assert not out[:, :pad].any() and not out[:, pad + ref.shape[1] :].any()


def test_series_pass_only_reads_the_first_n1_columns(rng_p: np.ndarray) -> None:
    """The solver's B2 is wider than the line it holds (FFT padding): what lies beyond ``n1``
    must not leak in."""
    s = series_of(3.0, 0.0, 8)
    n1 = 150
    clean = np.ascontiguousarray(rng_p[:, :n1])
    dirty = rng_p.copy()
    dirty[:, n1:] = 1e9
    args = (s.amplitude, s.ratio, s.beyond, s.size)
    a = np.zeros((clean.shape[0], n1 + s.size - 1))
    b = np.zeros_like(a)
    _series_cols_into(clean, n1, *args, a, 0)
    _series_cols_into(dirty, n1, *args, b, 0)
    assert np.array_equal(a, b)


# --------------------------------------------------------------------------------------------
# The solver


def test_recursion_matches_the_all_direct_solver_to_rounding_in_every_cell() -> None:
    """At 0.01-decade bins the beta_S = 3 tails span ~600 taps and the beta_C tails up to ~600 at
    St_L = 0.01: the solver with recursion agrees with every tap applied directly to ~1e-14 in
    every cell above 1e-28 (where an FFT is good to ~1e-16 of a line's maximum only)."""
    grid = BinGrid()
    St_L = 0.01
    used = {"series": 0, "fft": 0, "longest": 0}
    split = exact_solver._split_negative

    def counting(k: LatticeKernel, near_taps: int):  # type: ignore[no-untyped-def]
        near, far, series = split(k, near_taps)
        if far is not None:
            used["series" if series is not None else "fft"] += 1
            used["longest"] = max(used["longest"], far.weights.size)
        return near, far, series

    levels = 14
    a = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(exact_solver, "_split_negative", counting)
        a = list(exact_levels(St_L, levels, grid))
    b = exact_levels(St_L, levels, grid, fft_min_taps=10**9)
    assert used["series"] >= levels // 2 and used["fft"] == 0 and used["longest"] > 500
    for la, lb in zip(a, b, strict=True):
        mask = lb.probability >= 1e-28
        rel = np.abs(la.probability[mask] / lb.probability[mask] - 1.0)
        assert rel.max() < 1e-12, (la.N, rel.max())
        assert np.abs(la.probability[~mask] - lb.probability[~mask]).max() < 1e-40
        # E[e^x] of a series is right to ~3e-16 a level (its mass exactly): 1e-14 by level 14
        np.testing.assert_allclose(la.mean, lb.mean, rtol=2e-14)
        np.testing.assert_allclose(la.lost, lb.lost, rtol=1e-12, atol=1e-30)
        assert la.truncated == pytest.approx(lb.truncated, rel=1e-6)
    assert mask.sum() > 10**5
