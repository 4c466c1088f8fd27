"""Compare two runs over their common coordinates: ``cascade compare RUN_A RUN_B``.

:func:`compare_runs` reads both runs' ``imf`` groups through the one door into a run
(:class:`pipeline.store.reader.RunReader`) and returns a typed :class:`Comparison`; the verdicts
are pure functions of the arrays (:func:`combination_verdicts`, :func:`row_verdict`,
:func:`worst_verdict`); :mod:`pipeline.analysis.comparison` holds the result's types,
:mod:`pipeline.analysis.compare_text` renders the human table and :meth:`Comparison.as_dict`
the JSON of ``cascade compare --json``.

Typical use: a Monte-Carlo run against the exact run of the same grid, to see where the
Monte-Carlo run has enough samples. Two runs may differ only in the cascade method and how it is
sampled and binned (``method``, ``cascades``, ``shards``, ``seed``, ``prune_level``,
``error_groups``, ``bins``, ``log10_range``) and in their coordinates (``St_L``, ``levels``
and the nebula axes, which are aligned on their common values); any other difference of the
canonical specs (region, particle density, drag law, the factors of a threshold variant both
runs use, or any setting added later) is a different physical model and is refused.

For each ``(St_L, threshold)`` the comparison covers the combinations inside the budget of both
runs and reports: how many form planetesimals in each run, the largest ``|Delta log10 D_peak|``
and ``|Delta log10 Mdot_ratio|`` over combinations that form in both, the largest ``|z|`` of
both where a standard error exists (``z = Delta / sqrt(SE_A^2 + SE_B^2)``; an exact run has
SE = 0), how many peaks are resolved, and for each Monte-Carlo run the deepest level whose
forming region still holds at least ``k`` samples in some combination.

Verdict rules, per combination (``resolved``: every Monte-Carlo run of the pair has at least
``k`` samples inside the forming region at its peak; exact runs are always resolved):

* it **disagrees** when it is resolved, forms in both and ``|z| > z_max`` for ``D_peak`` or
  ``Mdot_ratio`` (with no standard error in either run: ``|Delta log10| > tolerance_dex``), or
  when it forms, resolved, in a run while an exact run finds no forming region at any level;
* it is **undersampled** when the two runs differ for it (a nonzero difference, or it forms in
  one run only) and it is not resolved;
* otherwise it **agrees** (identical, or within the errors where both are resolved).

A row, and a ``St_L`` over its thresholds, takes the worst verdict of its combinations
(``disagrees`` over ``undersampled`` over ``agrees``). A run compared with itself agrees
everywhere with zero differences.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pipeline.analysis.compare_text import format_comparison  # re-exported for the CLI
from pipeline.analysis.compared_runs import (
    ComparedRun,
    check_same_physics,
    common_coordinates,
    jsonable,
    load_run,
    open_compared,
    read_spec,
)
from pipeline.analysis.comparison import (  # re-exported: the result's types and its error
    CompareError,
    CompareSettings,
    Comparison,
    ComparisonRow,
    RunDescription,
)
from pipeline.store.location import as_path
from pipeline.store.vocabulary import (
    COMBINATION_DIMS,
    LEVEL_DIM,
    ST_L_DIM,
    THRESHOLD_DIM,
)

if TYPE_CHECKING:
    pass

__all__ = [
    "VERDICTS",
    "CompareError",
    "CompareSettings",
    "Comparison",
    "ComparisonRow",
    "RunDescription",
    "combination_verdicts",
    "compare_runs",
    "format_comparison",
    "row_verdict",
    "worst_verdict",
]

VERDICTS = ("agrees", "undersampled", "disagrees")
"""From best to worst; a row or a St_L takes the worst verdict of its combinations."""

# --------------------------------------------------------------------------------------------
# Pure verdicts


def worst_verdict(x: str, y: str) -> str:
    """The worse of two verdicts (:data:`VERDICTS` runs from best to worst)."""
    return x if VERDICTS.index(x) >= VERDICTS.index(y) else y


def row_verdict(disagree: np.ndarray, undersampled: np.ndarray) -> str:
    """A row's verdict: the worst of its combinations' (``disagrees`` over ``undersampled``
    over ``agrees``)."""
    return "disagrees" if disagree.any() else "undersampled" if undersampled.any() else "agrees"


def combination_verdicts(
    differs: np.ndarray,
    resolved: np.ndarray,
    decisive: np.ndarray,
    out_of_errors: np.ndarray,
    unmatched_by_exact: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """``(disagree, undersampled)`` per combination (bool arrays of one shape).

    ``differs``: the runs differ for it; ``resolved``: every Monte-Carlo run of the pair
    resolves its peak; ``decisive``: it forms, resolved, in both and a difference can be
    judged; ``out_of_errors``: the difference is beyond ``z_max`` (or the tolerance);
    ``unmatched_by_exact``: it forms, resolved, in one run while an exact run finds no forming
    region. It disagrees when decisive and out of errors, or unmatched by exact; it is
    undersampled when it differs, is not resolved and does not disagree.
    """
    disagree = (decisive & out_of_errors) | unmatched_by_exact
    undersampled = differs & ~resolved & ~disagree
    return disagree, undersampled


def compare_runs(
    store_a: str | Path,
    store_b: str | Path,
    *,
    min_samples: int = 10,
    z_max: float = 3.0,
    tolerance_dex: float = 0.01,
) -> Comparison:
    """Compare two run stores (paths); returns a :class:`Comparison` (see module docstring).

    ``min_samples`` is ``k``, the samples a forming region needs to count as resolved;
    ``z_max`` the largest ``|z|`` that still agrees; ``tolerance_dex`` the largest
    ``|Delta log10|`` that still agrees when neither run has a standard error.
    Raises :class:`CompareError` when the runs cannot be compared.
    """
    if min_samples < 1:
        raise CompareError(f"--min-samples must be >= 1, got {min_samples}")
    if not z_max > 0:
        raise CompareError(f"--z-max must be > 0, got {z_max}")
    if not tolerance_dex >= 0:
        raise CompareError(f"--tolerance-dex must be >= 0, got {tolerance_dex}")
    # (as_path: a local path as before, an S3Path for a run in a bucket)
    path_a, path_b = as_path(store_a), as_path(store_b)
    readers = [open_compared(path_a)]
    try:
        readers.append(open_compared(path_b))
        specs = [read_spec(r) for r in readers]
        check_same_physics(specs[0], specs[1], path_a, path_b)
        common = common_coordinates(readers[0], readers[1])
        runs = [
            load_run(label, reader, spec, common)
            for label, reader, spec in zip(("A", "B"), readers, specs, strict=True)
        ]
    finally:
        for reader in readers:
            reader.close()
    a, b = runs
    rows = []
    verdict_by_st: dict[str, str] = {}
    for i, st in enumerate(common[ST_L_DIM]):
        for t, thr in enumerate(common[THRESHOLD_DIM]):
            row = _compare_row(a, b, i, t, float(st), str(thr), min_samples, z_max, tolerance_dex)
            rows.append(row)
            key = f"{float(st):g}"
            verdict_by_st[key] = worst_verdict(verdict_by_st.get(key, "agrees"), row.verdict)
    return Comparison(
        run_a=_describe(a),
        run_b=_describe(b),
        common={
            ST_L_DIM: [float(x) for x in common[ST_L_DIM]],
            LEVEL_DIM: [int(x) for x in common[LEVEL_DIM]],
            **{d: [jsonable(x) for x in common[d]] for d in COMBINATION_DIMS},
        },
        settings=CompareSettings(int(min_samples), float(z_max), float(tolerance_dex)),
        notes=tuple(_notes(a, b)),
        rows=tuple(rows),
        verdicts=verdict_by_st,
    )


# --------------------------------------------------------------------------------------------
# One (St_L, threshold)


def _compare_row(
    a: ComparedRun,
    b: ComparedRun,
    i: int,
    t: int,
    St_L: float,
    threshold: str,
    k: int,
    z_max: float,
    tol: float,
) -> ComparisonRow:
    def take(run: ComparedRun, name: str) -> np.ndarray:
        return run.data[name][i, ..., t]  # (alpha, F_rho, A_ratio, F_beta)

    def take_levels(run: ComparedRun, name: str) -> np.ndarray:
        return run.data[name][i, ..., t, :]

    compared = take(a, "in_budget").astype(bool) & take(b, "in_budget").astype(bool)
    # "forms": forming as everywhere (docs/thresholds.md#forming), each run with its own band
    forms = [take(r, "forming").astype(bool) & compared for r in (a, b)]
    both = forms[0] & forms[1]
    with np.errstate(divide="ignore", invalid="ignore"):
        dlog = {
            name: np.abs(np.log10(take(a, name)) - np.log10(take(b, name)))
            for name in ("D_peak_km", "Mdot_ratio")
        }
        mc_runs = [r for r in (a, b) if r.method != "exact"]
        # z needs the error of every Monte-Carlo run of the pair (an exact run has none)
        with_z = bool(mc_runs) and all(r.has_stderr for r in mc_runs)
        z: dict[str, np.ndarray | None] = {}
        for name in ("D_peak_km", "Mdot_ratio"):
            if not with_z:
                z[name] = None
                continue
            var = sum(take(r, f"{name}_stderr") ** 2 for r in mc_runs)
            diff = np.abs(take(a, name) - take(b, name))
            z[name] = np.where(diff == 0, 0.0, diff / np.sqrt(var))
    resolved = np.ones(compared.shape, dtype=bool)
    same_level = take(a, "N_peak") == take(b, "N_peak")
    for r in mc_runs:
        if not r.has_samples:
            resolved &= False  # a Monte-Carlo run without region sample counts never resolves
            continue
        resolved &= take(r, "n_region_samples") >= k
        # The jackknife error of a peak quantity does not cover a jump of the peak to another
        # level of nearly the same I_P (the peak is an argmax, not a smooth statistic). Where
        # the runs' peaks are at different levels, the Monte-Carlo run must tell the two levels
        # apart: I_P at its own peak above I_P at the other run's peak level by more than
        # z_max standard errors, with k samples at that level too.
        other = take(b if r is a else a, "N_peak")
        own = take(r, "N_peak")
        ip, se, n_in = (
            take_levels(r, name) for name in ("I_P_levels", "I_P_stderr_levels", "region_samples")
        )
        pos_own = np.clip(np.searchsorted(r.levels, own), 0, len(r.levels) - 1)[..., None]
        pos_other = np.clip(np.searchsorted(r.levels, other), 0, len(r.levels) - 1)[..., None]
        gap = (np.take_along_axis(ip, pos_own, -1) - np.take_along_axis(ip, pos_other, -1))[..., 0]
        gap_se = np.hypot(
            np.take_along_axis(se, pos_own, -1), np.take_along_axis(se, pos_other, -1)
        )[..., 0]
        samples_other = np.take_along_axis(n_in, pos_other, -1)[..., 0] >= k
        with np.errstate(invalid="ignore"):
            apart = (gap > z_max * gap_se) & samples_other
        resolved &= same_level | (apart & (other >= 0))

    # per combination verdicts
    differs = (forms[0] != forms[1]) | (
        both & ((take(a, "D_peak_km") != take(b, "D_peak_km"))
                | (take(a, "Mdot_ratio") != take(b, "Mdot_ratio")))
    )  # fmt: skip
    decisive = both & resolved
    if not mc_runs:
        out_of_errors = (dlog["D_peak_km"] > tol) | (dlog["Mdot_ratio"] > tol)
    elif z["D_peak_km"] is None or z["Mdot_ratio"] is None:
        decisive = np.zeros_like(decisive)  # no error to judge a difference by
        out_of_errors = decisive
    else:
        out_of_errors = (np.nan_to_num(z["D_peak_km"], nan=np.inf) > z_max) | (
            np.nan_to_num(z["Mdot_ratio"], nan=np.inf) > z_max
        )
    unmatched_by_exact = np.zeros(compared.shape, dtype=bool)
    for x, y in ((a, b), (b, a)):
        fx, fy = (forms[0], forms[1]) if x is a else (forms[1], forms[0])
        if y.method == "exact":
            # the exact run finds no forming region at any level where x resolves one
            if x.method == "exact":
                x_resolved = np.ones(compared.shape, dtype=bool)
            elif x.has_samples:
                x_resolved = take(x, "n_region_samples") >= k
            else:
                x_resolved = np.zeros(compared.shape, dtype=bool)
            unmatched_by_exact |= fx & ~fy & x_resolved
    disagree, undersampled = combination_verdicts(
        differs, resolved, decisive, out_of_errors, unmatched_by_exact
    )

    def max_of(values: np.ndarray | None, where: np.ndarray) -> float | None:
        if values is None or not where.any():
            return None
        v = values[where]
        v = v[~np.isnan(v)]
        return float(v.max()) if v.size else None

    return ComparisonRow(
        St_L=St_L,
        threshold=threshold,
        compared=int(compared.sum()),
        forming_a=int(forms[0].sum()),
        forming_b=int(forms[1].sum()),
        forming_both=int(both.sum()),
        max_abs_dlog10_D_peak=max_of(dlog["D_peak_km"], both),
        max_abs_dlog10_Mdot_ratio=max_of(dlog["Mdot_ratio"], both),
        max_abs_z_D_peak=max_of(z["D_peak_km"], decisive),
        max_abs_z_Mdot_ratio=max_of(z["Mdot_ratio"], decisive),
        resolved_peaks=int((both & resolved).sum()),
        deepest_resolved_N_a=_deepest_resolved(a, take_levels, compared, k),
        deepest_resolved_N_b=_deepest_resolved(b, take_levels, compared, k),
        n_disagree=int(disagree.sum()),
        n_undersampled=int(undersampled.sum()),
        verdict=row_verdict(disagree, undersampled),
    )


def _deepest_resolved(
    run: ComparedRun,
    take_levels: Callable[[ComparedRun, str], np.ndarray],
    compared: np.ndarray,
    k: int,
) -> int | None:
    """Deepest common level whose forming region holds >= k samples in some compared
    combination (Monte-Carlo runs with an error estimate; None otherwise)."""
    if not run.has_samples:
        return None
    counts = take_levels(run, "region_samples")[compared]  # (combinations, N)
    ok = (counts >= k).any(axis=0)
    if not ok.any():
        return 0
    return int(run.levels[np.flatnonzero(ok)[-1]])


def _describe(run: ComparedRun) -> RunDescription:
    c = run.spec.get("cascade", {})
    montecarlo = run.method == "montecarlo"
    return RunDescription(
        store=str(run.path),
        name=run.spec.get("name"),
        method=run.method,
        St_L=len(run.coords[ST_L_DIM]),
        levels=int(c.get("levels", 0)),
        bins=int(c.get("bins", 0)),
        has_stderr=run.has_stderr,
        peaks_over_common_levels=run.repeaked,
        cascades=int(c.get("cascades", 0)) if montecarlo else None,
        shards=int(c.get("shards", 0)) if montecarlo else None,
    )


def _notes(a: ComparedRun, b: ComparedRun) -> list[str]:
    notes = []
    ca, cb = a.spec.get("cascade", {}), b.spec.get("cascade", {})
    for key in ("bins", "log10_range"):
        if ca.get(key) != cb.get(key):
            notes.append(f"cascade.{key} differs ({ca.get(key)!r} vs {cb.get(key)!r})")
    for r in (a, b):
        if r.repeaked:
            notes.append(
                f"run {r.label} has levels beyond the common N {int(r.levels[0])}.."
                f"{int(r.levels[-1])}: its peaks are taken again over the common levels"
                + (" (its standard errors do not apply to them)" if r.has_samples else "")
            )
        if r.method == "montecarlo" and not r.has_stderr:
            notes.append(
                f"run {r.label} is Monte-Carlo without standard errors for these peaks: its "
                "differences count as undersampled"
            )
    return notes
