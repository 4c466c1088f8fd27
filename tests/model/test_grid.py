"""BinGrid bookkeeping: left-closed bins, explicit under/overflow (docs/model.md#monte-carlo)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pipeline.model.grid import BinGrid


@given(
    st.integers(2, 5000),
    st.floats(-20, 0, allow_nan=False),
    st.floats(0.01, 20, allow_nan=False),
    st.lists(st.floats(-50, 50, allow_nan=False), min_size=1, max_size=50),
)
def test_index_is_consistent_with_edges(bins: int, lo: float, span: float, xs) -> None:
    g = BinGrid(bins, lo, lo + span)
    x = np.asarray(xs)
    idx = g.index(x)
    e = g.edges
    assert ((idx >= -1) & (idx <= bins)).all()
    assert (idx[x < g.log10_min] == -1).all()
    # left-closed up to the rounding of the edge array itself (one ulp of the range)
    tol = 4 * np.spacing(max(abs(g.log10_min), abs(g.log10_max), 1.0))
    # at or above the upper edge: overflow, except that a value within rounding of the edge
    # may have (x - lo) / width just below bins (the kernels' rule, t < bins), the last bin
    over = x >= g.log10_max
    assert (idx[over & (x > g.log10_max + tol)] == bins).all()
    assert np.isin(idx[over], (bins - 1, bins)).all()
    inside = (idx >= 0) & (idx < bins)
    assert (e[idx[inside]] <= x[inside] + tol).all()
    assert (x[inside] < e[idx[inside] + 1] + tol).all()


def test_default_grid_puts_c_equal_1_at_the_start_of_a_bin() -> None:
    g = BinGrid()
    assert g.index(np.array([0.0]))[0] == 1000
    assert g.edges[1000] == 0.0
    assert g.width == pytest.approx(0.01)


@pytest.mark.parametrize("args", [(1, -1, 1), (10, 1, 1), (10, 0, float("inf")), (2.5, -1, 1)])
def test_rejects_bad_grids(args) -> None:
    with pytest.raises(ValueError):
        BinGrid(*args)
