"""The reader's helpers without a run: one combination and its label (pipeline.store.combination),
tables of combinations (pipeline.store.peak_tables)."""

from __future__ import annotations

import numpy as np
import xarray as xr

from pipeline.model import nebula
from pipeline.store.combination import Combination, nearest_label
from pipeline.store.peak_tables import combination_table, with_selector_dims
from pipeline.store.vocabulary import SELECTOR_DIMS


def test_combination_selectors_and_label() -> None:
    c = Combination(nebula.region("inner"), 0.04, 1e-3, 10.0, 3.0, 1.0, "relaxed", 0.5, 2.0)
    assert list(c.selectors()) == list(SELECTOR_DIMS)
    assert c.selectors() == {
        "St_L": 0.04,
        "alpha": 1e-3,
        "F_rho": 10.0,
        "A_ratio": 3.0,
        "F_beta": 1.0,
        "threshold": "relaxed",
    }
    assert c.label() == "St_L=0.04 alpha=0.001 F_rho=10 A/A_o=3 F_beta=1 relaxed"


def test_nearest_label_matches_decimal_input_only_up_to_rel() -> None:
    values = [1e-4, 1e-3, 0.1 + 0.2]
    assert nearest_label(values, 0.3) == 0.1 + 0.2
    assert nearest_label(values, 0.001) == 1e-3
    assert nearest_label(values, 0.0011) is None
    assert nearest_label(values, 0.3 * (1 + 1e-6), rel=1e-9) is None


def _dataset() -> xr.Dataset:
    coords = {
        "St_L": [0.01, 0.04],
        "alpha": [1e-4],
        "F_rho": [1.0, 10.0],
        "A_ratio": [3.0],
        "F_beta": [1.0],
        "threshold": np.array(["nominal", "low"], dtype=object),
    }
    shape = tuple(len(v) for v in coords.values())
    value = np.arange(np.prod(shape), dtype=np.float64).reshape(shape)
    return xr.Dataset({"v": (tuple(coords), value)}, coords=coords)


def test_combination_table_keeps_the_selected_rows_selector_columns_first() -> None:
    ds = _dataset()
    keep = ds["v"] % 3 == 0
    frame = combination_table(ds, keep)
    assert list(frame.columns) == [*SELECTOR_DIMS, "v"]
    assert sorted(frame["v"]) == [v for v in ds["v"].values.ravel() if v % 3 == 0]
    assert frame["threshold"].map(type).eq(str).all()
    for _, row in frame.iterrows():
        sel = {d: row[d] for d in SELECTOR_DIMS}
        assert float(ds["v"].sel(sel)) == row["v"]


def test_with_selector_dims_restores_dimensions_dropped_by_a_label() -> None:
    one = _dataset().sel(St_L=0.04, threshold="low")
    assert "St_L" not in one.dims
    back = with_selector_dims(one)
    assert back.sizes["St_L"] == 1 and back.sizes["threshold"] == 1
    frame = combination_table(back, back["v"] >= 0)
    assert set(frame["St_L"]) == {0.04} and set(frame["threshold"]) == {"low"}
    assert len(frame) == 2  # the two F_rho
