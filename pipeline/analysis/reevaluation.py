"""A run's results evaluated again in memory, under other model choices, from its stored cube
(docs/paper.md#choices): evaluation only, nothing solved, nothing written.

:func:`reevaluate_in_memory` reads each ``St_L``'s cube once and evaluates it under every
:class:`~pipeline.model.parameters.ModelParameters` asked for
(:func:`pipeline.model.evaluation.evaluate_stokes_choices`), with the part of each level's
``I_P`` above the mass-loading limit beside it (claim C15). :func:`with_results` gives a reader
that serves such results as the run's own, so the claims of :mod:`pipeline.analysis.claims`
check them unchanged. ``cascade reevaluate`` (:func:`pipeline.sweep.reuse.reevaluate_store`) is
the stored counterpart, for a store another evaluation version wrote.
"""

from __future__ import annotations

import copy
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import xarray as xr

from pipeline.model.combinations import COMBINATION_DIMS
from pipeline.model.parameters import ModelParameters
from pipeline.store.reader import RunReader
from pipeline.store.vocabulary import LEVEL_DIM, ST_L_DIM

log = logging.getLogger(__name__)

#: The name of the per-level part of ``I_P`` above the mass-loading limit.
ABOVE_LIMIT = "I_P_above_limit"


@dataclass(frozen=True)
class Reevaluated:
    """One run's results under one set of model parameters, in memory."""

    params: ModelParameters
    results: xr.Dataset  # the layout of RunReader.results(), with ABOVE_LIMIT added


def reevaluate_in_memory(
    reader: RunReader,
    params_list: Sequence[ModelParameters],
    level_variables: Sequence[str] | None = None,
) -> list[Reevaluated]:
    """``reader``'s run evaluated under each of ``params_list`` from its stored cube, in memory.

    Every ``St_L`` of the run is read once (one plane at a time); the results have the run's
    own coordinates (and so its order) and attributes, with the model parameters of each
    evaluation recorded as a store's are (``model_<key>``). ``level_variables`` keeps only
    those per-level variables (of ``I_P``, ``Phibar``, ``M_g``, ``D_km``; default all) besides
    :data:`ABOVE_LIMIT`, to hold many evaluations in little memory. Raises ``ValueError`` for a
    Monte-Carlo run or one whose cube is incomplete (its error bars and missing levels could
    not be re-evaluated in the same way).
    """
    from pipeline.model.evaluation import evaluate_stokes_choices
    from pipeline.store import cube, results
    from pipeline.store.imf_names import EVALUATION_FIELDS
    from pipeline.store.vocabulary import CASCADE_GROUP, stored_spec_text
    from pipeline.sweep.plan import make_plan
    from pipeline.sweep.spec import parse_spec

    t0 = time.perf_counter()
    if reader.method != "exact":
        raise ValueError(f"{reader.store}: only exact cubes are re-evaluated in memory")
    spec = parse_spec(stored_spec_text(reader.attrs))
    plan = make_plan(spec)
    written = reader.completion()[CASCADE_GROUP]
    if not all(written.get(float(st), False) for st in plan.St_L):
        raise ValueError(f"{reader.store}: the cube is not complete; finish the run first")
    base = reader.results()
    names = [
        name
        for name, (per_level, *_rest) in results.VARIABLES.items()
        if not per_level or level_variables is None or name in level_variables
    ] + [ABOVE_LIMIT]
    # values[k][name][St_L]: each evaluation's arrays kept, the evaluation objects dropped
    values: list[dict[str, dict[float, np.ndarray]]] = [
        {name: {} for name in names} for _ in params_list
    ]
    levels: np.ndarray | None = None
    for St_L in plan.St_L:
        evs = evaluate_stokes_choices(
            St_L, cube.level_probabilities(reader.store, St_L), plan.grid, plan.combinations,
            params_list, above_limit=True,
        )  # fmt: skip
        levels = evs[0].levels
        for k, ev in enumerate(evs):
            for name in names:
                # (a stored name that is not the evaluation's: the one names table)
                field = EVALUATION_FIELDS.get(name, name)
                values[k][name][St_L] = np.asarray(getattr(ev, field))
        del evs
    assert levels is not None
    spec_coords = {d: list(plan.combinations.axis_values(d)) for d in COMBINATION_DIMS}
    out = []
    for k, params in enumerate(params_list):
        data = {}
        for name in names:
            stacked = np.stack([values[k][name][s] for s in reader.St_L])
            per_level = stacked.ndim == 2 + len(COMBINATION_DIMS)
            dims = (ST_L_DIM, *COMBINATION_DIMS) + ((LEVEL_DIM,) if per_level else ())
            coords: dict[str, object] = {ST_L_DIM: list(reader.St_L), **spec_coords}
            if per_level:
                coords[LEVEL_DIM] = [int(n) for n in levels]
            arr = xr.DataArray(stacked, dims=dims, coords=coords)
            # the store's order of every label (the evaluation's is the spec's)
            arr = arr.sel({d: base[d].values for d in dims if d != ST_L_DIM})
            data[name] = arr.drop_vars(list(arr.coords))
        values[k] = {}
        ds = xr.Dataset(data, coords=base.coords)
        ds.attrs = {**dict(base.attrs), **results.model_attrs(params)}
        out.append(Reevaluated(params, ds))
    log.info(
        "%s re-evaluated in memory under %d model choices in %.1f s",
        reader.name, len(params_list), time.perf_counter() - t0,
    )  # fmt: skip
    return out


def with_results(reader: RunReader, imf: xr.Dataset) -> RunReader:
    """A reader of ``reader``'s run that serves ``imf`` as its results (``peaks``,
    ``forming_combinations``, ``results``, ``model_parameters``, ...), the cube and provenance
    still the store's. It shares ``reader``'s lock: close only ``reader``."""
    other = copy.copy(reader)
    other._imf = imf
    # the cached views of the results are the original's: drop them so they are derived anew
    for cached in ("_peaks", "St_L", "axes", "region", "threshold_factors"):
        other.__dict__.pop(cached, None)
    return other


__all__ = ["ABOVE_LIMIT", "Reevaluated", "reevaluate_in_memory", "with_results"]
