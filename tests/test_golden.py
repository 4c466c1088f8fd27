"""The quickstart sweep's stored values are bit-identical to those recorded before the refactor.

``tests/data/quickstart_golden.json`` holds :func:`tests.golden.reference_digest` of the
quickstart store written by main at 9516044 (before the architecture refactor), with the one
intended change applied (``I_P_peak`` NaN where nothing forms). Values are compared after
aligning by coordinate labels and variable names, so a reordering of axes or variables is not a
difference; any changed value, coordinate or dtype is.

The data-model changes of issue 8 change names, not values, and are declared here
(:data:`REMOVED`, :data:`ADDED`): the ``complete`` arrays became the group attribute
``complete_St_L``; ``imf`` gained the coordinates ``f_1``, ``f_2`` and the flag ``peak_state``,
each checked against what it is derived from.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from pipeline.store.results import ERROR_VARIABLES
from pipeline.sweep.runner import run_sweep
from pipeline.sweep.spec import load_spec
from tests.golden import store_digest

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "data" / "quickstart_golden.json"
# Names added since the reference was recorded (every recorded value must stay identical):
# cascade/off_grid, the either-axis off-grid count of the mass identity (issue 9); the
# threshold factors f_1, f_2 and the peak_state flag (issue 8).
ADDED = {"cascade": {"off_grid"}, "imf": {"f_1", "f_2", "peak_state"}}
REMOVED = {"cascade": {"complete"}, "imf": {"complete"}}  # now the attribute complete_St_L


@pytest.mark.slow
def test_quickstart_store_is_bit_identical_to_the_recorded_reference(tmp_path, dask_client):
    spec = load_spec(ROOT / "sweeps" / "quickstart.toml")
    report = run_sweep(spec, tmp_path / "r", catalog_dir=tmp_path / "catalog", client=dask_client)
    expected = json.loads(GOLDEN.read_text())
    got = store_digest(report.store)
    assert set(got) == set(expected)
    for group in expected:
        kept = set(expected[group]) - REMOVED[group]
        # Issue 13 adds the Monte-Carlo error variables to a Monte-Carlo run's imf group.
        added = ADDED[group] | (set(ERROR_VARIABLES) if group == "imf" else set())
        assert set(got[group]) == kept | added, group
        differing = [k for k in kept if got[group][k] != expected[group][k]]
        assert not differing, f"{group}: values differ from the reference in {differing}"
    # What replaced or joined the reference's names holds what it is derived from.
    from pipeline.store.results import peak_state

    for group in expected:
        ds = xr.open_zarr(report.store, group=group)
        assert sorted(ds.attrs["complete_St_L"]) == sorted(spec.cascade.St_L)
        for dim in ds.indexes:
            if ds[dim].dtype.kind == "f":
                assert bool((ds[dim].diff(dim) > 0).all()), f"{group}/{dim} not ascending"
    imf = xr.open_zarr(report.store, group="imf").load()
    variants = {v.name: (v.f_1, v.f_2) for v in spec.nebula.threshold_variants}
    for name, f_1, f_2 in zip(imf.threshold.values, imf.f_1.values, imf.f_2.values, strict=True):
        assert variants[str(name)] == (f_1, f_2)
    np.testing.assert_array_equal(
        imf.peak_state.values,
        peak_state(
            imf.in_budget.values, imf.forms_planetesimals.values, imf.over_mass_limit.values
        ),
    )
