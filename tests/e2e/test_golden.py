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

Evaluation version 2 (docs/thresholds.md#versions) changed the defaults of the thresholds and the
peak of a combination whose every forming level is over the mass-loading limit. The run here
therefore uses ``threshold_location = "reference"`` (version 1's thresholds), the peak variables
are compared in version 1's terms (the unrestricted peak where ``over_mass_limit``, and
``forms_planetesimals`` as ``has_forming_probability``), and the three peak variables without an
unrestricted counterpart (:data:`CHANGED`) are checked to differ only where ``over_mass_limit``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from pipeline.store.results import ERROR_VARIABLES
from pipeline.sweep.runner import run_sweep
from pipeline.sweep.spec import parse_spec
from tests.golden import dataset_digest, store_digest

ROOT = Path(__file__).resolve().parents[2]
GOLDEN = ROOT / "tests" / "data" / "quickstart_golden.json"
# Names added since the reference was recorded (every recorded value must stay identical):
# cascade/off_grid, the either-axis off-grid count of the mass identity (issue 9); the
# threshold factors f_1, f_2 and the peak_state flag (issue 8).
ADDED = {"cascade": {"off_grid"}, "imf": {"f_1", "f_2", "peak_state"}}
# evaluation version 2 (issue 24): the three facts of forming and the unrestricted peak
ADDED["imf"] |= {
    "has_forming_probability",
    "has_admissible_peak",
    "forming",  # stored as rate_in_band by version 2 (renamed in version 3: imf_names)
    "N_peak_unrestricted",
    "D_peak_unrestricted_km",
    "Phibar_peak_unrestricted",
    "Mdot_ratio_unrestricted",
}
#: version-1 variable -> the version-2 variable holding its value where over_mass_limit
AS_VERSION_1 = {
    "D_peak_km": "D_peak_unrestricted_km",
    "N_peak": "N_peak_unrestricted",
    "Phibar_peak": "Phibar_peak_unrestricted",
    "Mdot_ratio": "Mdot_ratio_unrestricted",
}
#: version-1 peak variables that version 2 leaves undefined where over_mass_limit
CHANGED = {"I_P_peak", "M_peak_g", "Mdot_pa"}
REMOVED = {"cascade": {"complete"}, "imf": {"complete"}}  # now the attribute complete_St_L


@pytest.mark.slow
def test_quickstart_store_is_bit_identical_to_the_recorded_reference(tmp_path, dask_client):
    text = (ROOT / "sweeps" / "quickstart.toml").read_text()
    spec = parse_spec(text + '\n[model]\nthreshold_location = "reference"\n')
    report = run_sweep(spec, tmp_path / "r", catalog_dir=tmp_path / "catalog", client=dask_client)
    expected = json.loads(GOLDEN.read_text())
    got = store_digest(report.store)
    v2 = xr.open_zarr(report.store, group="imf").load()
    over = v2["over_mass_limit"]
    assert bool(over.any())  # the test sees the changed peaks
    v1 = v2.copy()
    for name, unrestricted in AS_VERSION_1.items():
        v1[name] = v2[unrestricted].where(over, v2[name]).astype(v2[name].dtype)
    v1["forms_planetesimals"] = v2["has_forming_probability"]
    as_v1 = dataset_digest(v1)
    for name in (*AS_VERSION_1, "forms_planetesimals"):
        got["imf"][name] = as_v1[name]
    for name in CHANGED:  # undefined (0 for the rate) exactly where over the limit
        undefined = (v2[name] == 0) if name == "Mdot_pa" else v2[name].isnull()
        assert bool((undefined | ~over).all())
        got["imf"][name] = expected["imf"][name]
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
            imf.in_budget.values, imf.has_forming_probability.values, imf.over_mass_limit.values
        ),
    )
