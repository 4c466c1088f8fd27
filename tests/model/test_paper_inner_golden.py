"""Default model parameters reproduce recorded paper-inner ``imf`` values.

``tests/data/paper_inner_golden.npz`` holds the ``imf`` variables of ``St_L = 0.16`` from
``sweeps/paper-inner.toml`` at full resolution (exact engine, N = 60, 2000 x 2000 bins, all 360
in-budget combinations), computed by main at 04639d2: the per-level variables at every tenth level,
the rest whole. Those values are bit for bit the ones main wrote at 9516044, before the model
parameters became a ``[model]`` table (their sha256 digests were this test's golden file until
then). Since 04639d2 the solver applies long kernel tails by recursion instead of FFT, which moved
these values by at most 2.2e-13 (relative); the test allows 1e-11, and integer and boolean
variables and the NaN pattern must be identical. One St_L keeps the test to ~10-30 s; the whole
sweep is the benchmark ``benchmarks/sensitivity.py`` (whose baseline run is this spec).

The golden values are of evaluation version 1 (docs/thresholds.md#versions). Version 2 changed
the defaults (``threshold_location = "local"``) and the peak of a combination whose levels are all
over the mass-loading limit (no admissible peak; the old peak is the unrestricted one). The test
therefore evaluates with ``threshold_location = "reference"`` and checks that version 2
reproduces version 1 exactly everywhere else, and there through the ``*_unrestricted`` values:
the change of version is only the change it documents.

Regenerate (only for an intended change of the results, with its reason in the commit):

    .venv/bin/python -m tests.test_paper_inner_golden "why"
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pipeline.model.evaluation import evaluate_stokes
from pipeline.model.parameters import DEFAULT_PARAMETERS
from pipeline.sweep.plan import combination_grid
from pipeline.sweep.spec import load_spec
from tests.exact_helpers import exact_level_probabilities

ROOT = Path(__file__).resolve().parents[2]
GOLDEN = ROOT / "tests" / "data" / "paper_inner_golden.npz"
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


GOLDEN_LEVELS = slice(9, None, 10)  # N = 10, 20, ..., 60 of the per-level variables
RTOL = 1e-11


def _values(name: str, values: np.ndarray) -> np.ndarray:
    a = np.asarray(values)
    return a[..., GOLDEN_LEVELS] if a.ndim == 6 else a  # (..., N) per-level variables


#: version-1 peak variable -> the version-2 variable that holds it where over_mass_limit
UNRESTRICTED = {
    "D_peak_km": "D_peak_unrestricted_km",
    "N_peak": "N_peak_unrestricted",
    "Phibar_peak": "Phibar_peak_unrestricted",
    "Mdot_ratio": "Mdot_ratio_unrestricted",
}
#: version-1 peak variables without an unrestricted counterpart: compared where not over the limit
PEAK_ONLY = ("I_P_peak", "M_peak_g", "Mdot_pa")


def _evaluate() -> dict[str, np.ndarray]:
    """The evaluation with version 1's thresholds, in version 1's variables."""
    spec = load_spec(SPEC)
    c = spec.cascade
    params = replace(spec.model, threshold_location="reference")
    levels = exact_level_probabilities(ST_L, c.levels, c.grid, params=params)
    ev = evaluate_stokes(ST_L, levels, c.grid, combination_grid(spec), params=params)
    over = ev.over_mass_limit
    # (forms_planetesimals is not an evaluation variable since version 3: set below)
    out = {
        name: _values(name, getattr(ev, name))
        for name in VARIABLES
        if name != "forms_planetesimals"
    }
    for name, unrestricted in UNRESTRICTED.items():
        out[name] = np.where(over, getattr(ev, unrestricted), out[name])
    out["forms_planetesimals"] = ev.has_forming_probability  # its version-1 meaning
    return out


@pytest.mark.slow
def test_default_parameters_reproduce_recorded_paper_inner_imf() -> None:
    spec = load_spec(SPEC)
    assert spec.model == DEFAULT_PARAMETERS
    with np.load(GOLDEN) as f:
        expected = {k: f[k] for k in f.files}
    assert float(expected["St_L"]) == ST_L and str(expected["spec_hash"]) == spec.spec_hash
    got = _evaluate()
    over = got["over_mass_limit"]
    assert over.any()  # the test exercises the changed peak
    for name in VARIABLES:
        want, have = expected[name], got[name]
        if name in PEAK_ONLY:  # version 2 has no value where every level is over the limit
            assert np.isnan(have[over]).all() if name != "Mdot_pa" else (have[over] == 0).all()
            want, have = np.where(over, np.nan, want), np.where(over, np.nan, have)
        assert have.shape == want.shape and have.dtype == want.dtype, name
        if want.dtype.kind != "f":
            assert np.array_equal(have, want), name
            continue
        assert np.array_equal(np.isnan(have), np.isnan(want)), name
        finite = np.isfinite(want)
        np.testing.assert_allclose(have[finite], want[finite], rtol=RTOL, atol=0, err_msg=name)


def _record(reason: str) -> None:
    import subprocess

    revision = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT
    ).stdout.strip()
    spec = load_spec(SPEC)
    GOLDEN.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        GOLDEN,
        St_L=np.float64(ST_L),
        spec_hash=np.str_(spec.spec_hash),
        source=np.str_(f"computed on main at {revision}: {reason}"),
        **_evaluate(),
    )


if __name__ == "__main__":
    _record(sys.argv[1])
