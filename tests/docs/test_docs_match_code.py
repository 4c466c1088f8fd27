"""docs/variables.md states what the code writes: every stored variable, coordinate and attribute
is documented, and the masking table holds what the evaluation really produces in each state."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from pipeline.model import nebula
from pipeline.model.evaluation import CombinationGrid, evaluate_stokes
from pipeline.model.grid import BinGrid
from pipeline.model.thresholds import THRESHOLD_VARIANTS
from pipeline.store import cube, results
from pipeline.sweep.plan import make_plan
from pipeline.sweep.spec import parse_spec
from pipeline.sweep.workspace import prepare_store
from tests.conftest import small_spec_text

ROOT = Path(__file__).resolve().parents[2]
VARIABLES_MD = (ROOT / "docs" / "variables.md").read_text(encoding="utf-8")
GRID = BinGrid(80, -8.0, 8.0)


def _documented(name: str) -> bool:
    return f"`{name}`" in VARIABLES_MD


EXACT_SPEC = """
name = "docs-exact"

[cascade]
method = "exact"
St_L = [0.04, 0.01]
levels = 3
bins = 8
log10_range = [-2.0, 2.0]

[nebula]
region = "inner"
alpha = [1e-4, 1e-3]
F_rho = [1, 3]
A_ratio = [1, 10]
F_beta = [1]
thresholds = ["nominal", "relaxed"]
"""


@pytest.mark.parametrize("method", ["montecarlo", "exact"])
def test_every_stored_name_is_documented(tmp_path: Path, method: str) -> None:
    """A store as a run creates it (template only, nothing computed)."""
    text = small_spec_text(name="docs-mc") if method == "montecarlo" else EXACT_SPEC
    spec = parse_spec(text)
    store = tmp_path / f"{spec.name}.zarr"
    prepare_store(make_plan(spec), store, tmp_path / "catalog")
    names = set(xr.open_zarr(store, consolidated=False).attrs)
    for group in (cube.GROUP, results.GROUP):
        ds = xr.open_zarr(store, group=group, consolidated=False)
        names |= set(ds.data_vars) | set(ds.coords) | set(ds.dims) | set(ds.attrs)
    undocumented = sorted(n for n in names if not _documented(n))
    assert not undocumented, f"not in docs/variables.md: {undocumented}"


# ------------------------------------------------------------------------ the masking table


def _levels(n: int) -> list[tuple[int, np.ndarray]]:
    """Probability spread over C from 1e-2 to ~3e2 at S just above 1, plus a low-C cell:
    enough for every state of the table (see the asserts on the states)."""
    c = GRID.centers
    out = []
    for N in range(1, n + 1):
        P = np.zeros((GRID.bins, GRID.bins))
        P[(c > -2.0) & (c < 2.5), 40] = 1.0
        P[GRID.bins // 2 - 5, 38] = 1.0
        out.append((N, P / P.sum()))
    return out


def _table(anchor: str) -> list[list[str]]:
    """The rows (cells stripped) of the first markdown table after ``<a id="anchor">``."""
    text = VARIABLES_MD[VARIABLES_MD.index(f'<a id="{anchor}"></a>') :]
    rows, started = [], False
    for line in text.splitlines():
        if line.startswith("|"):
            started = True
            cells = [cell.strip() for cell in line.strip().strip("|").split("|")]
            if not set("".join(cells)) <= set("-: "):
                rows.append(cells)
        elif started:
            break
    return rows


def _holds(cell: str, name: str, values: np.ndarray, I_P: np.ndarray, levels: np.ndarray) -> bool:
    """Whether ``values`` (one variable, the combinations of one state) match the table cell."""
    if values.size == 0:
        return False
    cell = cell.replace("`", "")
    if cell == "NaN":
        return bool(np.isnan(values).all())
    if cell in ("-1", "0", "1", "2", "3", "4"):
        return bool((values == int(cell)).all())
    if cell == "3 or 4":
        return bool(np.isin(values, (3, 4)).all())
    if cell in ("True", "False"):
        return bool((values == (cell == "True")).all())
    if cell == "True or False":
        return values.dtype == bool
    if cell == "0 at every level":
        return bool((values == 0).all())
    if cell == "value":
        return bool(np.isfinite(values).all())
    if cell == "the peak level":
        return bool(np.isin(values, levels).all())
    if cell == "value; 0 at levels where nothing forms":
        return bool(np.isfinite(values).all() and (values >= 0).all() and (values == 0).any())
    if cell == "value; NaN at levels with I_P = 0":
        return bool(np.array_equal(np.isnan(values), I_P == 0))
    raise AssertionError(f"docs/variables.md#masking: unknown cell {cell!r} for {name}")


def test_masking_table_matches_the_evaluation() -> None:
    combos = CombinationGrid(
        region=nebula.region("inner"),
        alpha=(1e-4, 1e-3),
        F_rho=(1.0, 3.0, 10.0, 1000.0),  # 1000 is outside the budget
        A_ratio=(1.0, 10.0),
        F_beta=(1.0,),
        thresholds=(THRESHOLD_VARIANTS["nominal"], THRESHOLD_VARIANTS["relaxed"]),
    )
    ev = evaluate_stokes(0.04, iter(_levels(8)), GRID, combos)
    b, f, a = ev.in_budget, ev.has_forming_probability, ev.has_admissible_peak
    states = [~b, b & ~f, b & f & ~a, b & a]
    assert all(s.any() for s in states), [int(s.sum()) for s in states]
    np.testing.assert_array_equal(ev.over_mass_limit, b & f & ~a)

    rows = _table("masking")
    header, body = rows[0], rows[1:]
    assert len(header) == 5 and header[0] == "variable"
    checked = set()
    stored = results.stored_values(ev)
    for row in body:
        for name in re.findall(r"`(\w+)`", row[0]):
            assert name in stored, f"{name} is not a stored imf variable"
            data = np.asarray(stored[name])
            for state, cell in zip(states, row[1:], strict=True):
                sel_I_P = ev.I_P[state]
                assert _holds(cell, name, data[state], sel_I_P, ev.levels), (name, cell)
            checked.add(name)
    assert checked == set(stored), sorted(set(stored) ^ checked)


def test_peak_state_codes_are_documented_and_distinct() -> None:
    """Every code of ``peak_state`` has a row in docs/variables.md with its stored name, and
    the codes separate 'outside the budget' from 'no peak' (issue 8)."""
    text = VARIABLES_MD[VARIABLES_MD.index("| `peak_state` | name | meaning |") :]
    documented = dict(re.findall(r"^\| (\d) \| `(\w+)` \|", text, flags=re.MULTILINE))
    assert documented == {str(k): v for k, v in results.PEAK_STATES.items()}
    codes = results.peak_state(
        np.array([False, True, True, True]),
        np.array([False, False, True, True]),
        np.array([False, False, False, True]),
    )
    assert codes.tolist() == [1, 2, 3, 4]


def test_every_variable_has_a_short_long_name_and_a_description(tmp_path: Path) -> None:
    spec = parse_spec(EXACT_SPEC)
    store = tmp_path / f"{spec.name}.zarr"
    prepare_store(make_plan(spec), store, tmp_path / "catalog")
    for group in (cube.GROUP, results.GROUP):
        ds = xr.open_zarr(store, group=group, consolidated=False)
        for name, var in ds.variables.items():
            assert len(var.attrs["long_name"]) <= 30, (name, var.attrs["long_name"])
            assert var.attrs["description"], name
        assert "complete" not in ds.data_vars and ds.attrs["complete_St_L"] == []
