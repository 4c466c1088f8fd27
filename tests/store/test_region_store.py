"""Stores of explicit regions and other nebula laws (issue 36; docs/spec.md#region,
docs/variables.md#imf-group): what they record, and that a preset written as a table gives
the preset's store bit for bit."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import xarray as xr

from pipeline.model import nebula
from pipeline.store.reader import RunReader
from pipeline.sweep.runner import run_sweep
from pipeline.sweep.spec import parse_spec
from tests.golden import store_digest

TINY = """
name = "{name}"
[cascade]
method = "exact"
St_L = [0.04]
levels = 10
bins = 64
log10_range = [-6.0, 6.0]
[nebula]
{region}
{law}
alpha = [1e-4, 1e-3]
F_rho = [1, 3, 10]
A_ratio = [1, 3]
F_beta = [1, 0.1]
thresholds = ["nominal", "relaxed"]
"""

INNER_INLINE = (
    "region = { a_au = 3, a_in_au = 2, a_out_au = 4, solids_mass_min_earth = 5, "
    "solids_mass_max_earth = 250, M_goal_earth = 2 }"
)
CUSTOM_INLINE = (
    "region = { a_au = 10, a_in_au = 8, a_out_au = 12, solids_mass_min_earth = 1, "
    "solids_mass_max_earth = 500, M_goal_earth = 5 }"
)


def _run(root: Path, client, name: str, region: str, law: str = "") -> Path:
    spec = parse_spec(TINY.format(name=name, region=region, law=law))
    return Path(run_sweep(spec, root, catalog_dir=root / "catalog", client=client).store)


@pytest.mark.slow
def test_preset_written_as_a_table_gives_the_same_store(tmp_path: Path, dask_client) -> None:
    a = _run(tmp_path / "a", dask_client, "t", 'region = "inner"')
    b = _run(tmp_path / "b", dask_client, "t", INNER_INLINE)
    assert a.name == b.name  # the same identity, so the same store name
    assert store_digest(a) == store_digest(b)
    attrs = dict(xr.open_zarr(b, group="imf").attrs)
    assert attrs["region"] == "inner"
    assert not [k for k in attrs if k.startswith(("region_", "nebula_"))]


@pytest.mark.slow
def test_a_custom_region_and_law_are_recorded_and_read_back(tmp_path: Path, dask_client) -> None:
    law = "M_star_msun = 0.7\nT_o_K = 250"
    store = _run(tmp_path, dask_client, "custom", CUSTOM_INLINE, law)
    spec = parse_spec(TINY.format(name="custom", region=CUSTOM_INLINE, law=law))
    expected = spec.nebula.region_model
    assert expected.name == nebula.CUSTOM_REGION_NAME
    assert expected.law.M_star_msun == 0.7 and expected.law.T_o_K == 250.0
    reader = RunReader(store)
    assert reader.region == expected
    attrs = dict(xr.open_zarr(store, group="imf").attrs)
    assert attrs["a_au"] == 10.0 and attrs["annulus_au"] == [8.0, 12.0]
    assert attrs["region_M_goal_earth"] == 5.0 and attrs["nebula_M_star_msun"] == 0.7
    # the goal rate is the region's: 5 M_earth over 2 Myr
    assert math.isclose(attrs["Mdot_goal_g_per_s"], 5 * 5.972e27 / (2e6 * 3.156e7), rel_tol=1e-12)
    summary = RunReader(store).summary()
    mesh_ok = nebula.in_mass_budget(
        expected,
        xr.DataArray([1.0, 3.0, 10.0]).values[:, None],
        xr.DataArray([1.0, 3.0]).values[None, :],
    )
    # every (F_rho, A_ratio) pair outside the budget is counted for each alpha, F_beta, variant
    outside = int((~mesh_ok).sum()) * 2 * 2 * 2
    assert summary["outside_mass_budget"] == outside
