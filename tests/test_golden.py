"""The quickstart sweep's stored values are bit-identical to those recorded before the refactor.

``tests/data/quickstart_golden.json`` holds :func:`tests.golden.reference_digest` of the
quickstart store written by main at 9516044 (before the architecture refactor), with the one
intended change applied (``I_P_peak`` NaN where nothing forms). Values are compared after
aligning by coordinate labels and variable names, so a reordering of axes or variables is not a
difference; any changed value, coordinate or dtype is.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline.store.results import ERROR_VARIABLES
from pipeline.sweep.runner import run_sweep
from pipeline.sweep.spec import load_spec
from tests.golden import store_digest

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "data" / "quickstart_golden.json"
# Variables added since the reference was recorded (every recorded value must stay identical):
# cascade/off_grid, the either-axis off-grid count of the mass identity (issue 9).
ADDED = {"cascade": {"off_grid"}, "imf": set()}


@pytest.mark.slow
def test_quickstart_store_is_bit_identical_to_the_recorded_reference(tmp_path, dask_client):
    spec = load_spec(ROOT / "sweeps" / "quickstart.toml")
    report = run_sweep(spec, tmp_path / "r", catalog_dir=tmp_path / "catalog", client=dask_client)
    expected = json.loads(GOLDEN.read_text())
    got = store_digest(report.store)
    assert set(got) == set(expected)
    for group in expected:
        # Issue 13 adds the Monte-Carlo error variables to a Monte-Carlo run's imf group.
        added = ADDED[group] | (set(ERROR_VARIABLES) if group == "imf" else set())
        assert sorted(got[group]) == sorted(set(expected[group]) | added), group
        differing = [k for k in expected[group] if got[group][k] != expected[group][k]]
        assert not differing, f"{group}: values differ from the reference in {differing}"
