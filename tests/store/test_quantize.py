"""The exact cube's float32 encoding (pipeline.store.quantize): its tail-sum bound, checked
directly against float64 sums, on solver planes and on adversarial ones."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.model.exact import exact_levels
from pipeline.model.grid import BinGrid
from pipeline.model.region_integrals import LevelRegionIntegrator
from pipeline.store import quantize

TOL = quantize.SUFFIX_TOLERANCE
GRID = BinGrid(160, -4.0, 4.0)


def _tail_sums(p: np.ndarray, weight: np.ndarray | None = None) -> np.ndarray:
    """sum_{i >= t} w_i P[i, j] for every (t, j), in float64 (reverse cumulative sum)."""
    p = np.asarray(p, dtype=np.float64)
    if weight is not None:
        p = p * weight[:, None]
    return np.cumsum(p[::-1], axis=0)[::-1]


def _assert_tail_bound(p: np.ndarray, q: np.ndarray, weight: np.ndarray | None = None) -> None:
    want, got = _tail_sums(p, weight), _tail_sums(q, weight)
    err = np.abs(got - want)
    # the bound is relative; 1e-15 of the column total covers float64 summation order
    slack = 1e-15 * want[0][None, :]
    assert (err <= TOL * want + slack).all(), float((err / np.maximum(want, 1e-300)).max())


@pytest.fixture(scope="module")
def solver_planes() -> list[np.ndarray]:
    levels = list(exact_levels(0.02, 12, GRID))
    return [lev.probability for lev in levels]


def _adversarial(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    """Values over 30 decades in random order, a few columns dominated by one cell, some zeros."""
    p = rng.random(shape) * 10.0 ** rng.uniform(-30, 0, shape)
    p[rng.random(shape) < 0.2] = 0.0
    p[:, 3] = 0.0
    p[shape[0] // 2, 3] = 0.5  # a column that is one cell
    p[:, 5] = 10.0 ** -np.linspace(1, 29, shape[0])  # steep geometric tail towards high C
    return p


def test_every_column_tail_sum_within_the_tolerance(solver_planes) -> None:
    rng = np.random.default_rng(1)
    planes = solver_planes[2::3] + [_adversarial(rng, (200, 40)) for _ in range(3)]
    c = 10.0**GRID.centers
    for p in planes:
        q = quantize.quantize_plane(p)
        assert q.dtype == np.float32
        _assert_tail_bound(p, q)
        if p.shape[0] == GRID.bins:
            # a non-decreasing weight (C, C^2) keeps the same bound (Abel summation)
            _assert_tail_bound(p, q, c)
            _assert_tail_bound(p, q, c**2)
        assert quantize.worst_suffix_error(p, q) <= TOL


def test_region_integrals_from_the_stored_plane(solver_planes) -> None:
    """I_P and Phibar over random threshold regions move by at most TOL and 2 TOL."""
    rng = np.random.default_rng(2)
    n = 64
    mean_phi = 10.0 ** rng.uniform(-1, 1, n)
    phi1_over_s = 10.0 ** rng.uniform(-1, 2, n)
    phi2 = 10.0 ** rng.uniform(-1, 2, n)
    s_min = 10.0 ** rng.uniform(-3, 0, n)
    for p in solver_planes[5:]:
        q = quantize.quantize_plane(p).astype(np.float64)
        exact = LevelRegionIntegrator(p, GRID).integrate(mean_phi, phi1_over_s, phi2, s_min)
        stored = LevelRegionIntegrator(q, GRID).integrate(mean_phi, phi1_over_s, phi2, s_min)
        i_exact, i_stored = exact[0], stored[0]
        assert (i_exact > 0).sum() > n // 4  # the regions are not all empty
        assert (np.abs(i_stored - i_exact) <= TOL * i_exact * (1 + 1e-9)).all()
        phibar_exact, phibar_stored = exact[1], stored[1]
        ok = i_exact > 0
        rel = np.abs(phibar_stored[ok] / phibar_exact[ok] - 1)
        assert (rel <= 2 * TOL * (1 + 1e-6)).all()


def test_values_within_cell_bits_and_zeros_only_in_low_c_runs(solver_planes) -> None:
    rng = np.random.default_rng(3)
    for p in [*solver_planes[::2], _adversarial(rng, (120, 30))]:
        q = quantize.quantize_plane(p)
        kept = q > 0
        assert (p[kept] > 0).all()  # nothing appears where the solver has 0
        rel = np.abs(q[kept].astype(np.float64) / p[kept] - 1)
        assert rel.max() <= 2.0**-quantize.CELL_BITS
        dropped = (p > 0) & ~kept
        for j in np.flatnonzero(dropped.any(axis=0)):
            # in each column the values stored as 0 are the bottom rows (lowest C) ...
            last = np.flatnonzero(dropped[:, j]).max()
            assert not kept[: last + 1, j].any()
            # ... holding at most (1 - ROUNDING_SHARE) TOL of the mass above them
            above = p[last + 1 :, j].sum()
            assert p[: last + 1, j].sum() <= (1 - quantize.ROUNDING_SHARE) * TOL * above * (
                1 + 1e-12
            )


def test_encoding_saves_bits_on_a_solver_plane(solver_planes) -> None:
    """The point of the encoding: zeroed low-C runs and cleared low mantissa bits."""
    p = solver_planes[-1]
    q = quantize.quantize_plane(p)
    plain = p.astype(np.float32)
    assert (q > 0).sum() < 0.9 * (plain > 0).sum()
    low = np.uint32((1 << (23 - quantize.CELL_BITS)) - 1)  # the mantissa bits it may clear
    assert ((q.view(np.uint32)[q > 0] & low) == 0).mean() > 0.3  # plain float32: 1/128
    assert ((plain.view(np.uint32)[plain > 0] & low) == 0).mean() < 0.05


def test_deterministic_and_plain_rounding_would_fail_the_bound(solver_planes) -> None:
    p = solver_planes[-1]
    a, b = quantize.quantize_plane(p), quantize.quantize_plane(p.copy())
    assert a.tobytes() == b.tobytes()
    # truncating every value to 16 mantissa bits (no error feedback) breaks the bound: the
    # check is not vacuous
    truncated = (p.astype(np.float32).view(np.uint32) & np.uint32(~0x7F & 0xFFFFFFFF)).view(
        np.float32
    )
    assert quantize.worst_suffix_error(p, truncated) > TOL


@pytest.mark.parametrize(
    ("plane", "message"),
    [
        (np.full((3, 3), -1e-3), "non-negative"),
        (np.full((3, 3), np.nan), "finite"),
        (np.zeros(4), "2-d"),
    ],
)
def test_bad_planes_are_refused(plane: np.ndarray, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        quantize.quantize_plane(plane)


def test_integrator_takes_a_stored_float32_plane_as_its_float64_copy(solver_planes) -> None:
    """The exact task evaluates the float32 planes it stores; that must give the numbers an
    evaluation of the cube read back (widened to float64) gives, to the bit."""
    q = quantize.quantize_plane(solver_planes[-1])
    rng = np.random.default_rng(4)
    args = [10.0 ** rng.uniform(lo, hi, 32) for lo, hi in ((-1, 1), (-1, 2), (-1, 2), (-3, 0))]
    a = LevelRegionIntegrator(q, GRID).integrate(*args)
    b = LevelRegionIntegrator(q.astype(np.float64), GRID).integrate(*args)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert (a[0] > 0).any()
