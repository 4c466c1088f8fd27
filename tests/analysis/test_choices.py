"""The claims x choices matrix (pipeline.analysis.choices) and the in-memory re-evaluation behind
it (pipeline.analysis.reevaluation), on the session's small exact run."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from pipeline.analysis.choices import CHOICE_KEYS, ChoicesMatrix, choice_sets, choices_matrix
from pipeline.analysis.claims import Runs, check_claims
from pipeline.analysis.reevaluation import ABOVE_LIMIT, reevaluate_in_memory, with_results
from pipeline.model.parameters import CHOICE_PARAMETERS
from pipeline.store.reader import open_reader
from pipeline.store.results import VARIABLES


@pytest.fixture(scope="module")
def exact_reader(figure_runs):
    return open_reader(figure_runs["exact"])


def test_every_combination_of_the_four_choices_once():
    sets = choice_sets()
    assert len(sets) == math.prod(len(CHOICE_PARAMETERS[k]) for k in CHOICE_KEYS) == 16
    assert len({tuple(s.values()) for s in sets}) == 16
    assert sets[0] == {k: CHOICE_PARAMETERS[k][0] for k in CHOICE_KEYS}  # the defaults first


def test_reevaluated_under_its_own_choices_a_run_gives_its_stored_results(exact_reader):
    (again,) = reevaluate_in_memory(exact_reader, [exact_reader.model_parameters])
    stored = exact_reader.results().load()
    for name in VARIABLES:
        np.testing.assert_array_equal(again.results[name].values, stored[name].values, name)
    assert ABOVE_LIMIT in again.results
    # a reader serving them answers as the store's does
    served = with_results(exact_reader, again.results)
    np.testing.assert_array_equal(
        served.peaks()["forming"].values, exact_reader.peaks()["forming"].values
    )


def test_the_orbit_period_divides_every_rate_by_two_pi(exact_reader):
    """T_pa = 2 pi / Omega instead of 1 / Omega: the same peaks (the peak takes no T_pa), every
    production rate 2 pi times smaller (HC20 §2.4's Mdot_pa is proportional to 1 / T_pa)."""
    base = exact_reader.model_parameters
    one, orbit = reevaluate_in_memory(
        exact_reader, [replace(base, T_pa="inverse_omega"), replace(base, T_pa="orbit")]
    )
    a, b = one.results["Mdot_ratio"].values, orbit.results["Mdot_ratio"].values
    np.testing.assert_array_equal(one.results["N_peak"].values, orbit.results["N_peak"].values)
    peaked = np.isfinite(a) & (a > 0)
    assert peaked.any()
    np.testing.assert_allclose(b[peaked], a[peaked] / (2 * math.pi), rtol=1e-12)


def test_the_matrix_column_of_the_runs_own_choices_is_the_pages_verdicts(exact_reader):
    runs = Runs(inner=exact_reader)
    matrix = choices_matrix(runs)
    assert len(matrix.choices) == 16 and matrix.own == 0
    assert "C16" not in matrix.claims and "C1" in matrix.claims  # run-free claims left out
    page = {r.id: r.verdict for r in check_claims(runs)}
    for cid in matrix.claims:
        assert matrix.verdicts[cid][matrix.own] == page[cid], cid
    assert matrix.seconds > 0 and set(matrix.above_limit) == {"inner"}


def test_decided_by_names_the_choices_whose_value_alone_flips_a_verdict():
    sets = tuple(choice_sets())
    # C1 flips with T_pa only; C2 never; C3 with threshold_location where peak_rule is "peak"
    verdicts = {
        "C1": tuple("differs" if s["T_pa"] == "orbit" else "reproduced" for s in sets),
        "C2": tuple("reproduced" for _ in sets),
        "C3": tuple(
            "differs"
            if s["threshold_location"] == "reference" and s["peak_rule"] == "peak"
            else "reproduced"
            for s in sets
        ),
    }
    m = ChoicesMatrix(sets, tuple(verdicts), verdicts, 0, 1.0, {})
    assert m.decided_by("C1") == ["T_pa"]
    assert m.decided_by("C2") == []
    assert m.decided_by("C3") == ["threshold_location", "peak_rule"]
    assert m.reproduced(0) == 3 and m.reproduced(len(sets) - 1) == 1


def test_a_monte_carlo_run_is_not_reevaluated_in_memory(figure_runs):
    with pytest.raises(ValueError, match="only exact cubes"):
        reevaluate_in_memory(open_reader(figure_runs["montecarlo"]), [])
