"""Sensitivity across runs: provenance of the model parameters and ``pipeline.open_runs``."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import dask.array as da
import numpy as np
import pytest
import xarray as xr

import pipeline
from pipeline.analysis.sensitivity import RunsDifferError
from pipeline.model.parameters import DEFAULT_PARAMETERS, ModelParameters
from pipeline.sweep.runner import run_sweep
from pipeline.sweep.spec import parse_spec

TINY_EXACT = """
name = "{name}"
[cascade]
method = "exact"
St_L = [0.04, 0.01]
levels = 12
bins = 40
log10_range = [-5.0, 5.0]
[nebula]
region = "inner"
alpha = [{alpha}]
F_rho = [3, 10]
A_ratio = [3, 10]
F_beta = [1, 0.1]
thresholds = ["nominal", "relaxed"]
"""


def tiny_text(name: str, model: str = "", alpha: str = "1e-4, 1e-3") -> str:
    text = textwrap.dedent(TINY_EXACT).format(name=name, alpha=alpha)
    return text + (f"\n[model]\n{model}\n" if model else "")


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory, dask_inproc) -> dict[str, Path]:
    """Tiny exact runs: three We*, one Gamma, one other alpha grid, one copy under another name."""
    root = tmp_path_factory.mktemp("sensitivity")
    texts = {
        "we3": tiny_text("we3", "We_star = 3.0"),
        "we1": tiny_text("we1"),
        "we10": tiny_text("we10", "We_star = 10"),
        "we3-gamma": tiny_text("we3-gamma", "We_star = 3.0\ngamma = 0.4"),
        "we3-alpha": tiny_text("we3-alpha", "We_star = 3.0", alpha="3e-4, 1e-3"),
        "we3-copy": tiny_text("we3-copy", "We_star = 3.0"),
    }
    stores = {}
    for name, text in texts.items():
        report = run_sweep(
            parse_spec(text), root / "results", catalog_dir=root / "catalog", client=dask_inproc
        )
        stores[name] = report.store
    stores["catalog"] = root / "catalog"
    return stores


def test_provenance_and_imf_attributes_record_the_model_parameters(runs: dict[str, Path]) -> None:
    tree = xr.open_datatree(str(runs["we3"]), engine="zarr")
    recorded = json.loads(tree.attrs["model_parameters"])
    assert recorded == ModelParameters(We_star=3.0).as_dict()
    imf = tree["imf"].attrs
    assert imf["model_We_star"] == 3.0
    assert imf["model_gamma"] == DEFAULT_PARAMETERS.gamma
    assert imf["phi_limit"] == DEFAULT_PARAMETERS.phi_limit
    # a run without [model] records the defaults
    plain = xr.open_datatree(str(runs["we1"]), engine="zarr")
    assert json.loads(plain.attrs["model_parameters"]) == DEFAULT_PARAMETERS.as_dict()
    assert "[model]" not in plain.attrs["spec"]
    assert "We_star = 3.0" in tree.attrs["spec"]


def test_open_runs_stacks_three_weber_runs(runs: dict[str, Path]) -> None:
    names = ["we3", "we10", "we1"]
    ds = pipeline.open_runs(names, catalog_dir=str(runs["catalog"]))
    assert ds.sizes["We_star"] == 3
    np.testing.assert_array_equal(ds["We_star"].values, [1.0, 3.0, 10.0])
    assert ds["We_star"].attrs["model_parameter"] == "We_star"
    assert ds.attrs["sensitivity_parameter"] == "We_star"
    assert ds.attrs["runs"] == ["we1", "we3", "we10"]
    assert "model_We_star" not in ds.attrs  # differs between the runs
    assert ds.attrs["model_gamma"] == DEFAULT_PARAMETERS.gamma  # shared by all three
    assert isinstance(ds["I_P"].data, da.Array)  # lazy
    for we, name in zip((1.0, 3.0, 10.0), ("we1", "we3", "we10"), strict=True):
        own = xr.open_zarr(str(runs[name]), group="imf")
        for var in ("I_P", "D_peak_km", "N_peak", "in_budget"):
            np.testing.assert_array_equal(ds[var].sel(We_star=we).values, own[var].values)
    # Phi_2 falls with We*: I_P never decreases along the new dimension, and somewhere grows
    ip = np.nan_to_num(ds["I_P"].transpose("We_star", ...).values)
    assert np.all(np.diff(ip, axis=0) >= 0.0)
    assert np.any(np.diff(ip, axis=0) > 0.0)


def test_open_runs_takes_paths_and_a_dimension_name_of_the_users(runs: dict[str, Path]) -> None:
    ds = pipeline.open_runs([str(runs["we10"]), str(runs["we1"])], dim="weber")
    np.testing.assert_array_equal(ds["weber"].values, [1.0, 10.0])
    assert ds["weber"].attrs["model_parameter"] == "We_star"
    cascade = pipeline.open_runs([runs["we1"], runs["we3"]], group="cascade")
    assert cascade["probability"].dims[0] == "We_star"


def test_open_runs_refuses_runs_differing_in_two_model_parameters(runs: dict[str, Path]) -> None:
    with pytest.raises(RunsDifferError) as info:
        pipeline.open_runs([str(runs["we1"]), str(runs["we3-gamma"])])
    message = str(info.value)
    assert "model.We_star" in message and "model.gamma" in message


def test_open_runs_refuses_runs_differing_in_anything_else(runs: dict[str, Path]) -> None:
    with pytest.raises(RunsDifferError) as info:
        pipeline.open_runs([str(runs["we1"]), str(runs["we3-alpha"])])
    message = str(info.value)
    assert "nebula.alpha" in message and "model.We_star" in message
    # a run that differs from another only in its name differs in no model parameter
    with pytest.raises(RunsDifferError, match="do not differ"):
        pipeline.open_runs([str(runs["we3"]), str(runs["we3-copy"])])
    with pytest.raises(RunsDifferError, match="twice"):
        pipeline.open_runs([str(runs["we3"]), "we3"], catalog_dir=str(runs["catalog"]))


def test_open_runs_argument_errors(runs: dict[str, Path]) -> None:
    with pytest.raises(ValueError, match="at least two"):
        pipeline.open_runs([str(runs["we1"])])
    with pytest.raises(ValueError, match="group"):
        pipeline.open_runs([str(runs["we1"]), str(runs["we3"])], group="shards")
    with pytest.raises(RunsDifferError, match="the runs share"):
        pipeline.open_runs([str(runs["we1"]), str(runs["we3"])], dim="gamma")
    with pytest.raises(ValueError, match="already a name"):
        pipeline.open_runs([str(runs["we1"]), str(runs["we3"])], dim="alpha")
