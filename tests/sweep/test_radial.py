"""Radial sweeps: the ``[nebula.radial]`` table, particles given by radius, and the ``radial``
results group (issue 36; docs/regions.md#radial, docs/model.md#radial-rule, docs/spec.md#radial).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.model import drag, radial
from pipeline.model.constants import AU
from pipeline.sweep.spec import SpecError, parse_spec

BASE = """
name = "{name}"
[cascade]
method = "exact"
{st_l}
levels = 12
bins = 100
log10_range = [-10.0, 10.0]
[nebula]
region = "inner"
alpha = [1e-4, 1e-3]
F_rho = [1, 10]
A_ratio = [1, 3]
F_beta = [1, 0.1]
thresholds = ["nominal", "relaxed"]
[nebula.radial]
{radial}
"""

INNER_AREA = math.pi * 12.0  # the 2-4 AU ring [AU^2]
#: the inner preset's budget and goal per unit area of its ring: at 3 AU the rule gives them back
INNER_RULE = (
    f"solids_mass_min_earth_per_au2 = {5 / INNER_AREA!r}\n"
    f"solids_mass_max_earth_per_au2 = {250 / INNER_AREA!r}\n"
    f"M_goal_earth_per_au2 = {2 / INNER_AREA!r}\n"
)


def spec_text(radial_lines: str, st_l: str = "St_L = [0.04, 0.01]", name: str = "rad") -> str:
    return BASE.format(name=name, st_l=st_l, radial=radial_lines)


def test_a_radial_table_round_trips_and_has_its_own_identity() -> None:
    spec = parse_spec(spec_text("a_au = [1, 3, 10]"))
    assert spec.nebula.radial == radial.RadialRule((1.0, 3.0, 10.0))
    assert parse_spec(spec.canonical_toml()) == spec
    without = parse_spec(spec_text("").replace("[nebula.radial]", ""))
    assert without.nebula.radial is None and "[nebula.radial]" not in without.canonical_toml()
    assert spec.spec_hash != without.spec_hash
    # the cube is the same: a one-region run's cubes serve a radial sweep
    assert spec.cube_identity == without.cube_identity


def test_particles_by_radius_derive_the_cubes() -> None:
    spec = parse_spec(spec_text("a_au = [1, 3, 10]\nr_p_cm = [0.1, 1]", st_l=""))
    rule = spec.nebula.radial
    assert rule is not None and rule.r_p_cm == (0.1, 1.0)
    st = [
        float(drag.stokes_number_of_radius(r, a * AU, f))
        for r in (0.1, 1.0)
        for a in (1, 3, 10)
        for f in (1, 10)
    ]
    k = np.rint(8 * np.log10(st))
    assert spec.cascade.St_L == tuple(10.0 ** (np.arange(k.max(), k.min() - 1, -1) / 8))
    text = spec.canonical_toml()
    assert "St_L = " not in text.split("[nebula]")[0] and "r_p_cm = [0.1, 1.0]" in text
    assert parse_spec(text) == spec


@pytest.mark.parametrize(
    ("st_l", "radial_lines", "key", "reason"),
    [
        ("St_L = [0.04]", "a_au = []", "nebula.radial.a_au", "non-empty list"),
        ("St_L = [0.04]", "a_au = [3, 1]", "nebula.radial.a_au[1]", "must be ascending"),
        ("St_L = [0.04]", "a_au = [1, 1]", "nebula.radial.a_au[1]", "duplicate"),
        ("St_L = [0.04]", "a_au = [1, -3]", "nebula.radial.a_au[1]", "> 0"),
        ("St_L = [0.04]", "a_au = [1, inf]", "nebula.radial.a_au[1]", "finite"),
        ("St_L = [0.04]", "", "nebula.radial.a_au", "required"),
        (
            "St_L = [0.04]",
            "a_au = [1]\nr_p_cm = [1]",
            "cascade.St_L",
            "either cascade.St_L or nebula.radial.r_p_cm",
        ),
        ("", "a_au = [1]\nr_p_cm = [1, 0.5]", "nebula.radial.r_p_cm[1]", "ascending"),
        (
            "",
            "a_au = [1, 30]\nr_p_cm = [1, 100]",
            "nebula.radial.r_p_cm[1]",
            "radius 100.0 cm at a = 30.0 AU",
        ),
        (
            "St_L = [0.04]",
            "a_au = [1]\nSt_L_per_decade = 4",
            "nebula.radial.St_L_per_decade",
            "only",
        ),
        (
            "St_L = [0.04]",
            "a_au = [1]\nsolids_mass_min_earth_per_au2 = 2\nsolids_mass_max_earth_per_au2 = 1",
            "nebula.radial.solids_mass_max_earth_per_au2",
            ">= solids_mass_min",
        ),
        ("St_L = [0.04]", "a_au = [1]\nM_goal_earth_per_au2 = 0", "nebula.radial.M_goal", "> 0"),
        ("St_L = [0.04]", "a_au = [1]\nr_p = [1]", "nebula.radial.r_p", "unknown"),
    ],
)
def test_bad_radial_input_is_one_line_naming_the_key(
    st_l: str, radial_lines: str, key: str, reason: str
) -> None:
    with pytest.raises(SpecError) as err:
        parse_spec(spec_text(radial_lines, st_l=st_l))
    message = str(err.value)
    assert "\n" not in message
    assert err.value.key.startswith(key), message
    assert reason in message, message


@pytest.fixture(scope="module")
def radial_store(tmp_path_factory, dask_inproc):
    """A finished tiny radial run whose rule at 3 AU is the inner preset (ring, budget, goal)."""
    from pipeline.sweep.runner import run_sweep

    root = tmp_path_factory.mktemp("radial")
    spec = parse_spec(spec_text("a_au = [1, 3, 10]\n" + INNER_RULE))
    report = run_sweep(spec, root, catalog_dir=root / "catalog", client=dask_inproc)
    return report


def test_radial_at_3_au_equals_the_inner_region(radial_store) -> None:
    """Where the rule gives the inner region's ring, budget and goal (3 AU), the radial results
    are the one-region ``imf`` group's, bit for bit (the same evaluation of the same cube;
    the goal ``(2/area) area`` happens to round back to 2 M_earth exactly)."""
    import xarray as xr

    store = radial_store.store
    ds = xr.open_zarr(str(store), group="radial", chunks=None)
    imf = xr.open_zarr(str(store), group="imf", chunks=None)
    at3 = ds.sel(a_au=3.0)
    names = ["D_peak_km", "Mdot_pa", "Mdot_ratio", "I_P", "Phibar", "N_peak", "in_budget"]
    names += ["has_admissible_peak", "forming", "D_km"]
    for name in names:
        mine = at3[name].values
        theirs = imf[name].transpose(*at3[name].dims).values
        assert np.array_equal(mine, theirs, equal_nan=True), name
    assert int(np.asarray(imf["in_budget"]).sum()) > 0
    # other distances differ (their thresholds, rings and rates are their own)
    assert not np.array_equal(
        ds["Mdot_pa"].sel(a_au=10.0).values, at3["Mdot_pa"].values, equal_nan=True
    )
    assert radial_store.radial["distances"] == 3 and radial_store.radial["goal_defined"]


def test_the_radial_store_verifies_and_reruns_as_complete(radial_store, dask_inproc) -> None:
    """The extra group leaves the store's records intact, and a rerun computes nothing."""
    from pipeline.store import integrity
    from pipeline.sweep.runner import run_sweep

    damage, _ = integrity.verify_store(radial_store.store)
    assert not damage
    assert not integrity.verify_records(radial_store.store).damage
    spec = parse_spec(spec_text("a_au = [1, 3, 10]\n" + INNER_RULE))
    again = run_sweep(
        spec,
        radial_store.store.parent,
        catalog_dir=radial_store.store.parent / "catalog",
        client=dask_inproc,
    )
    assert again.cascade_tasks == 0 and again.evaluate_tasks == 0


def test_formation_time_is_the_ring_mass_over_the_rate(radial_store) -> None:
    import xarray as xr

    from pipeline.model import nebula

    ds = xr.open_zarr(str(radial_store.store), group="radial", chunks=None)
    sel = ds.sel(a_au=10.0, F_rho=10.0, A_ratio=3.0)
    a_in, a_out = radial.ring_au(10.0)
    mass = float(nebula.solids_mass(a_in * AU, a_out * AU, 10.0, 3.0))
    assert float(sel["M_solids_g"]) == pytest.approx(mass, rel=1e-15)
    rate = sel["Mdot_pa"].values
    ok = np.isfinite(rate) & (rate > 0)
    assert ok.any()
    np.testing.assert_allclose(sel["formation_time_s"].values[ok], mass / rate[ok], rtol=1e-15)


def test_without_a_goal_rule_the_ratio_is_nan_and_said_so(tmp_path, dask_inproc) -> None:
    import xarray as xr

    from pipeline.sweep.runner import run_sweep

    spec = parse_spec(spec_text("a_au = [2, 20]\nr_p_cm = [0.3, 3]", st_l="", name="rad-r"))
    report = run_sweep(spec, tmp_path, catalog_dir=tmp_path / "catalog", client=dask_inproc)
    ds = xr.open_zarr(str(report.store), group="radial", chunks=None)
    assert ds.attrs["goal"].startswith("undefined")
    assert np.isnan(ds["Mdot_ratio"].values).all() and not ds["forming"].values.any()
    assert np.isnan(ds["Mdot_goal_g_per_s"].values).all()
    assert (ds["Mdot_pa"].values[ds["has_admissible_peak"].values] > 0).all()
    # indexed by radius; each particle's St_L and the cube it was evaluated on are stored
    assert list(ds["r_p_cm"].values) == [0.3, 3.0]
    own = ds["St_L_particle"].sel(a_au=20.0, r_p_cm=3.0, F_rho=10.0).item()
    assert own == pytest.approx(float(drag.stokes_number_of_radius(3.0, 20 * AU, 10.0)), rel=1e-14)
    cube = ds["St_L"].sel(a_au=20.0, r_p_cm=3.0, F_rho=10.0).item()
    assert abs(math.log10(cube / own)) <= 0.5 / 8 + 1e-12
    assert cube in spec.cascade.St_L
    assert report.radial is not None and report.radial["cubes_used"] >= 2


def test_thresholds_at_each_distance_follow_threshold_location(tmp_path, dask_inproc) -> None:
    """With ``threshold_location = "reference"`` the radial results at 3 AU are again the inner
    region's (the same model parameters reach both), and differ from the local ones away
    from 1 AU (docs/thresholds.md#threshold-location)."""
    import xarray as xr

    from pipeline.sweep.runner import run_sweep

    text = spec_text("a_au = [3, 10]\n" + INNER_RULE, name="rad-ref")
    text += '\n[model]\nthreshold_location = "reference"\n'
    report = run_sweep(parse_spec(text), tmp_path, catalog_dir=tmp_path / "c", client=dask_inproc)
    ds = xr.open_zarr(str(report.store), group="radial", chunks=None)
    imf = xr.open_zarr(str(report.store), group="imf", chunks=None)
    at3 = ds.sel(a_au=3.0)
    for name in ("I_P", "D_peak_km", "Mdot_pa"):
        theirs = imf[name].transpose(*at3[name].dims).values
        assert np.array_equal(at3[name].values, theirs, equal_nan=True), name
    assert ds.attrs["model_threshold_location"] == "reference"
    local = parse_spec(spec_text("a_au = [3, 10]\n" + INNER_RULE, name="rad-loc"))
    other = run_sweep(local, tmp_path, catalog_dir=tmp_path / "c", client=dask_inproc)
    ds_local = xr.open_zarr(str(other.store), group="radial", chunks=None)
    assert not np.array_equal(
        ds_local["I_P"].sel(a_au=10.0).values, ds["I_P"].sel(a_au=10.0).values, equal_nan=True
    )
