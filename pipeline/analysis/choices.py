"""Which inferred choices decide the verdicts (docs/paper.md#choices): both paper runs evaluated
again, in memory, under every combination of the model choices HC20 leaves open, and every
run-dependent claim checked under each.

The choices are the ``[model]`` keys of :data:`CHOICE_KEYS` (each with the values of
:data:`pipeline.model.parameters.CHOICE_PARAMETERS`): 2^4 = 16 sets. Each run's cube is read
once for all of them (:func:`pipeline.analysis.reevaluation.reevaluate_in_memory`); nothing is
solved or written. The claims that need no run (§3.5's concentrations) do not depend on these
choices and are left out of the matrix.
"""

from __future__ import annotations

import itertools
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import xarray as xr

from pipeline.analysis.claim_helpers import ClaimResult, Runs
from pipeline.analysis.reevaluation import ABOVE_LIMIT, reevaluate_in_memory, with_results
from pipeline.model.parameters import CHOICE_PARAMETERS, ModelParameters

log = logging.getLogger(__name__)

#: The inferred choices of the matrix, in the order its columns vary them (slowest first).
CHOICE_KEYS: tuple[str, ...] = ("threshold_location", "peak_rule", "T_pa", "layer_beta")


def choice_sets() -> list[dict[str, str]]:
    """Every combination of the values of :data:`CHOICE_KEYS` (the defaults first)."""
    values = [CHOICE_PARAMETERS[k] for k in CHOICE_KEYS]
    return [dict(zip(CHOICE_KEYS, combo, strict=True)) for combo in itertools.product(*values)]


@dataclass(frozen=True)
class ChoicesMatrix:
    """The verdicts of the run-dependent claims under every choice set."""

    choices: tuple[dict[str, str], ...]  # one per column
    claims: tuple[str, ...]  # claim ids, one per row
    verdicts: dict[str, tuple[str, ...]]  # claim id -> one verdict per column
    own: int  # the column of the runs' own choices (-1: none, the runs disagree)
    seconds: float  # wall time of the whole matrix
    above_limit: dict[str, xr.DataArray]  # by role: the own column's I_P above the limit

    def decided_by(self, claim: str) -> list[str]:
        """The choices whose value alone (the others fixed) changes ``claim``'s verdict for some
        setting of the others."""
        out = []
        for key in CHOICE_KEYS:
            flips = False
            for i, a in enumerate(self.choices):
                for j, b in enumerate(self.choices):
                    if a[key] != b[key] and all(a[k] == b[k] for k in CHOICE_KEYS if k != key):
                        flips |= self.verdicts[claim][i] != self.verdicts[claim][j]
            if flips:
                out.append(key)
        return out

    def reproduced(self, column: int) -> int:
        return sum(v[column] == "reproduced" for v in self.verdicts.values())


def run_claims() -> list[Callable[[Runs], ClaimResult]]:
    """The claims that depend on the runs (the matrix's rows)."""
    from pipeline.analysis.claims import CLAIMS, RUN_FREE_CLAIMS

    return [c for c in CLAIMS if c not in RUN_FREE_CLAIMS]


def choices_matrix(
    runs: Runs, claims: Sequence[Callable[[Runs], ClaimResult]] | None = None
) -> ChoicesMatrix:
    """Every run-dependent claim (or ``claims``) under every choice set of :func:`choice_sets`,
    both runs re-evaluated from their cubes in memory. Raises ``ValueError`` when a run cannot
    be re-evaluated so (a Monte-Carlo run, an incomplete cube)."""
    from pipeline.analysis.claims import check_claims

    t0 = time.perf_counter()
    sets = choice_sets()
    readers = {role: r for role, r in (("inner", runs.inner), ("outer", runs.outer)) if r}
    evaluated = {
        role: reevaluate_in_memory(
            r, [_with_choices(r.model_parameters, c) for c in sets], level_variables=("I_P",)
        )
        for role, r in readers.items()
    }
    chosen = list(claims) if claims is not None else run_claims()
    columns: list[list[ClaimResult]] = []
    for k in range(len(sets)):
        again = {role: with_results(readers[role], evaluated[role][k].results) for role in readers}
        above = {role: evaluated[role][k].results[ABOVE_LIMIT] for role in readers}
        runs_k = Runs(inner=again.get("inner"), outer=again.get("outer"), above_limit=above)
        columns.append(check_claims(runs_k, chosen))
    ids = tuple(c.id for c in columns[0])
    verdicts = {cid: tuple(col[i].verdict for col in columns) for i, cid in enumerate(ids)}
    own = _own_column(sets, [r.model_parameters for r in readers.values()])
    above_own = (
        {role: evaluated[role][own].results[ABOVE_LIMIT] for role in readers} if own >= 0 else {}
    )
    seconds = time.perf_counter() - t0
    log.info("choices matrix: %d claims x %d choice sets in %.1f s", len(ids), len(sets), seconds)
    return ChoicesMatrix(tuple(sets), ids, verdicts, own, seconds, above_own)


def _with_choices(params: ModelParameters, choices: dict[str, str]) -> ModelParameters:
    """``params`` with the choices of one column (every other parameter the run's own)."""
    return replace(params, **choices)  # type: ignore[arg-type]  # (the choice keys are str)


def _own_column(sets: list[dict[str, str]], params: Sequence[ModelParameters]) -> int:
    """The column whose choices are every run's own (-1 if the runs were evaluated with
    different choices)."""
    mine = {tuple(getattr(p, k) for k in CHOICE_KEYS) for p in params}
    if len(mine) != 1:
        return -1
    (values,) = mine
    for k, s in enumerate(sets):
        if tuple(s[key] for key in CHOICE_KEYS) == values:
            return k
    return -1


__all__ = [
    "CHOICE_KEYS",
    "ChoicesMatrix",
    "choice_sets",
    "choices_matrix",
    "run_claims",
]
