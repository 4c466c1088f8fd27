"""`cascade concentration` and its Python function (docs/model.md#concentration)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline.model import concentration
from pipeline.model.concentration_query import concentration_at_scale, exact_c_marginal
from pipeline.model.grid import BinGrid
from pipeline.model.multipliers import beta_C
from tests.cli_helpers import in_process
from tests.exact_helpers import exact_level_probabilities

CASCADE = str(Path(sys.executable).with_name("cascade"))


@pytest.mark.parametrize("St_L", [0.16, 0.01, 1e-4])
def test_marginal_equals_the_2d_solver_summed_over_S(St_L: float) -> None:
    grid = BinGrid(120, -6.0, 6.0)
    for N, P in exact_level_probabilities(St_L, 14, grid):
        np.testing.assert_allclose(
            exact_c_marginal(St_L, N, grid), P.sum(axis=1), rtol=1e-9, atol=1e-15
        )


def test_marginal_conserves_mass_and_mean() -> None:
    grid = BinGrid(2000, -10.0, 10.0)
    for N in (1, 10, 30, 60):
        p = exact_c_marginal(0.04, N, grid)
        assert abs(p.sum() - 1.0) < 1e-9
        assert abs((p * 10.0**grid.centers).sum() - 1.0) < 1e-6


def test_answer_is_the_inverse_of_the_mass_weighted_exceedance() -> None:
    out = concentration_at_scale(0.04, 1e-3, "inner", 1000.0, [0.5, 0.1, 0.01], bins=800)
    grid = BinGrid(800, -10.0, 10.0)
    p = exact_c_marginal(0.04, out["level"], grid)
    F = concentration.mass_weighted_exceedance(grid, p)
    # C(F) decreases with F, and F_p at the returned C brackets the requested fraction
    assert out["C"][0] < out["C"][1] < out["C"][2]
    for f, c in zip(out["fractions"], out["C"], strict=True):
        i = np.searchsorted(grid.centers, np.log10(c))
        assert F[min(i, grid.bins - 1)] <= f + 1e-12 <= F[max(i - 2, 0)] + 1e-12
    # the level is the nearest to the requested scale
    assert abs(np.log2(out["requested_ell_km"] / out["ell_km"])) <= 1 / 6 + 1e-12
    assert out["settling_factor"] == pytest.approx(np.sqrt(1 + 0.04 / 1e-3))


def test_tiny_stokes_number_means_no_clustering() -> None:
    out = concentration_at_scale(1e-6, 1e-3, "inner", 5000.0, [0.5, 0.01], bins=2000)
    assert beta_C(1e-6, 0) > 1e5
    assert all(abs(np.log10(c)) < 0.05 for c in out["C"])


def test_cli_json() -> None:
    cmd = [
        CASCADE,
        "concentration",
        "--St-L",
        "0.0025",
        "--alpha",
        "1e-4",
        "--region",
        "inner",
        "--ell-km",
        "700",
        "--fractions",
        "0.5,0.3,0.01",
        "--json",
    ]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    for key in ("St_L", "alpha", "a_au", "level", "ell_km", "fractions", "C"):
        assert key in data
    direct = concentration_at_scale(0.0025, 1e-4, "inner", 700.0, [0.5, 0.3, 0.01])
    assert data["C"] == direct["C"] and data["level"] == direct["level"]
    assert data["a_au"] == 3.0


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--alpha", "-1e-4"], "alpha"),
        (["--fractions", "0.5,1.5"], "fraction"),
        (["--fractions", "0"], "fraction"),
        (["--ell-km", "1e9"], "larger than the largest eddy"),
    ],
)
def test_cli_bad_arguments(args: list[str], needle: str, capsys) -> None:
    base = {
        "--St-L": "0.04",
        "--alpha": "1e-3",
        "--region": "inner",
        "--ell-km": "700",
        "--fractions": "0.5",
    }
    for k, v in zip(args[::2], args[1::2], strict=True):
        base[k] = v
    cmd = [CASCADE, "concentration"] + [x for kv in base.items() for x in kv]
    if args[0] == "--alpha":  # one case through the real console script (as test_cli_json)
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    else:  # the others through main() in this process, what the script calls
        out = in_process(cmd[1:], capsys)
    assert out.returncode == 2
    assert len(out.stderr.strip().splitlines()) == 1 and needle in out.stderr
