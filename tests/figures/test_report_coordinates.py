"""The report's figures are drawn at the run's own coordinates (issue 38, item 3): the
concentration and settling figures of a run use its St_L, alpha and F_rho, not the paper's
(which stay the defaults without a run, and in `cascade paper`)."""

from __future__ import annotations

import pytest

from pipeline.figures.kinds import (
    DEFAULT_ALPHA_PAIR,
    DEFAULT_ALPHAS,
    DEFAULT_ST_L,
    make_figure,
)
from pipeline.store.reader import open_reader


@pytest.mark.parametrize("method", ["exact", "montecarlo"])
def test_concentration_and_settling_of_a_run_use_its_coordinates(figure_runs, method):
    reader = open_reader(figure_runs[method])
    St_L = sorted(float(v) for v in reader.axes["St_L"])
    alpha = sorted(float(v) for v in reader.axes["alpha"])
    F_rho = {float(v) for v in reader.axes["F_rho"]}
    assert set(St_L) != set(DEFAULT_ST_L) and set(alpha) != set(DEFAULT_ALPHA_PAIR)
    drawn = make_figure("concentration", reader, {})
    assert sorted(drawn.chosen["St_L"]) == St_L
    assert sorted(drawn.chosen["alpha"]) == alpha
    drawn = make_figure("settling", reader, {})
    assert sorted(drawn.chosen["alpha"]) == alpha
    assert drawn.chosen["F_rho"] in F_rho


def test_without_a_run_the_paper_defaults_stay():
    drawn = make_figure("concentration", None, {})
    assert list(drawn.chosen["St_L"]) == list(DEFAULT_ST_L)
    assert list(drawn.chosen["alpha"]) == list(DEFAULT_ALPHA_PAIR)
    drawn = make_figure("settling", None, {})
    assert list(drawn.chosen["alpha"]) == list(DEFAULT_ALPHAS) and drawn.chosen["F_rho"] == 10.0


def test_the_samples_table_is_a_few_rows():
    """Levels whose samples double (before the prune level) or stay the same (after it) are
    one row each, not one row per level (the demo's table had 30)."""
    from pipeline.figures.report import level_runs

    doubling = [[40_000 * 2**k, 20_000 * 2**k] for k in range(11)]
    flat = [[40_960_000, 20_480_000]] * 19
    assert level_runs(doubling + flat) == [(0, 10, 2), (11, 29, 1)]
    assert level_runs([[5, 5]]) == [(0, 0, 1)]
    # different growth per St_L, or none that is an integer: one row per level
    assert level_runs([[1, 1], [2, 3], [4, 9]]) == [(0, 0, 1), (1, 1, 1), (2, 2, 1)]
    assert level_runs([[2], [3]]) == [(0, 0, 1), (1, 1, 1)]


def test_the_report_samples_table_of_a_run(figure_runs):
    import re

    from pipeline.figures.report import _samples

    reader = open_reader(figure_runs["montecarlo"])
    table = _samples(reader)
    rows = re.findall(r"<tr>", table)
    levels = len(reader.levels)
    assert 2 <= len(rows) - 1 < levels  # (the header row is a <tr> too)
    assert "per level)" in table or " each" in table
