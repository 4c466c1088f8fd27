"""Default model parameters reproduce the paper-inner ``imf`` values recorded before they existed.

``tests/data/paper_inner_golden.json`` holds sha256 digests of the ``imf`` variables of
``St_L = 0.16`` in a ``sweeps/paper-inner.toml`` store written by main at 9516044, before the
model parameters became a ``[model]`` table (full resolution: exact engine, N = 60, 2000 x 2000
bins, all 360 in-budget combinations). ``I_P_peak`` is recorded NaN where nothing forms (the
architecture refactor's one intended change). One St_L keeps the test to ~10-30 s; the whole
sweep is the benchmark ``benchmarks/sensitivity.py`` (whose baseline run is this spec).

Regenerate from a reference store:

    .venv/bin/python -m tests.test_paper_inner_golden REF.zarr
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline.model.evaluation import evaluate_stokes
from pipeline.model.parameters import DEFAULT_PARAMETERS
from pipeline.sweep.plan import combination_grid
from pipeline.sweep.spec import load_spec
from tests.exact_helpers import exact_level_probabilities

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "data" / "paper_inner_golden.json"
SPEC = ROOT / "sweeps" / "paper-inner.toml"
ST_L = 0.16
VARIABLES = (
    "I_P",
    "Phibar",
    "M_g",
    "D_km",
    "D_peak_km",
    "N_peak",
    "I_P_peak",
    "Phibar_peak",
    "M_peak_g",
    "Mdot_pa",
    "Mdot_ratio",
    "r_p_cm",
    "over_mass_limit",
    "forms_planetesimals",
    "in_budget",
)


def digest(values: np.ndarray) -> str:
    """sha256 of dtype, shape and bytes, with every NaN written as one bit pattern."""
    a = np.ascontiguousarray(values)
    if a.dtype.kind == "f":
        a = np.where(np.isnan(a), np.nan, a)
    h = hashlib.sha256(json.dumps({"dtype": a.dtype.str, "shape": list(a.shape)}).encode())
    h.update(a.tobytes())
    return h.hexdigest()


@pytest.mark.slow
def test_default_parameters_reproduce_recorded_paper_inner_imf() -> None:
    spec = load_spec(SPEC)
    assert spec.model == DEFAULT_PARAMETERS
    expected = json.loads(GOLDEN.read_text())
    assert expected["St_L"] == ST_L and expected["spec_hash"] == spec.spec_hash
    c = spec.cascade
    levels = exact_level_probabilities(ST_L, c.levels, c.grid, params=spec.model)
    ev = evaluate_stokes(ST_L, levels, c.grid, combination_grid(spec), params=spec.model)
    got = {name: digest(np.asarray(getattr(ev, name))) for name in VARIABLES}
    differing = [k for k in VARIABLES if got[k] != expected["variables"][k]]
    assert not differing, f"differ from the recorded paper-inner values: {differing}"


def _record(store: str) -> None:
    import xarray as xr

    ds = xr.open_zarr(store, group="imf", chunks=None)
    i = int(np.flatnonzero(ds["St_L"].values == ST_L)[0])
    one = ds.isel(St_L=i)
    one["I_P_peak"] = one["I_P_peak"].where(one["forms_planetesimals"])
    import zarr

    spec_hash = str(zarr.open_group(store, mode="r").attrs["spec_hash"])
    out = {
        "source": "paper-inner store written by main at 9516044",
        "St_L": ST_L,
        "spec_hash": spec_hash,
        "variables": {name: digest(one[name].values) for name in VARIABLES},
    }
    GOLDEN.parent.mkdir(parents=True, exist_ok=True)
    GOLDEN.write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    _record(sys.argv[1])
