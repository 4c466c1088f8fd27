"""Evaluation version 3 renames stored variables and changes no value (docs/thresholds.md#forming).

``tests/data/quickstart_v2_golden.json`` is :func:`tests.golden.store_digest` of the quickstart
sweep (``sweeps/quickstart.toml``, unchanged since) written by main at 962eeca, evaluation
version 2, before the rename. A digest is of each variable's dims, shape, dtype and values,
not of its name, so a renamed variable keeps its digest. The run here, with this code, must
give every cube and ``imf`` value of that store again: each variable under its own name, apart
from the rename of :mod:`pipeline.store.imf_names` (``rate_in_band`` is now ``forming``) and
``forms_planetesimals``, no longer written, which held ``has_admissible_peak``.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline.model.forming import EVALUATION_VERSION
from pipeline.store import imf_names
from pipeline.sweep.runner import run_sweep
from pipeline.sweep.spec import parse_spec
from tests.golden import store_digest

ROOT = Path(__file__).resolve().parents[2]
GOLDEN = ROOT / "tests" / "data" / "quickstart_v2_golden.json"


@pytest.mark.slow
def test_quickstart_results_are_version_2_s_apart_from_the_renamed_variables(
    tmp_path, dask_inproc
) -> None:
    expected = json.loads(GOLDEN.read_text())
    recorded = expected.pop("_recorded")
    assert recorded["evaluation_version"] == 2 < EVALUATION_VERSION
    spec = parse_spec((ROOT / "sweeps" / "quickstart.toml").read_text())
    report = run_sweep(spec, tmp_path, catalog_dir=tmp_path / "catalog", client=dask_inproc)
    got = store_digest(report.store)
    assert got["cascade"] == expected["cascade"]
    old = dict(expected["imf"])
    for retired in imf_names.RETIRED:
        assert retired not in got["imf"]
    # forms_planetesimals held has_admissible_peak in version 2 (imf_names.RETIRED)
    assert old.pop("forms_planetesimals") == old["has_admissible_peak"]
    renamed = {
        imf_names.STORED_FACTS[fact]: imf_names.VERSION_2_FACTS[fact]
        for fact in imf_names.STORED_FACTS
    }
    as_version_2 = {renamed.get(name, name): digest for name, digest in got["imf"].items()}
    assert set(as_version_2) == set(old)
    differing = sorted(k for k in old if as_version_2[k] != old[k])
    assert not differing, f"imf values differ from version 2's in {differing}"
    assert "forming" in got["imf"] and "rate_in_band" not in got["imf"]
