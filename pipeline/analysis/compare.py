"""Compare two runs over their common coordinates: ``cascade compare RUN_A RUN_B``.

:func:`compare_runs` reads both runs' ``imf`` groups through the store's reader
(:func:`pipeline.store.reader.open_results`) and returns a typed :class:`Comparison`; the verdicts
are pure functions of the arrays (:func:`combination_verdicts`, :func:`row_verdict`,
:func:`worst_verdict`); :mod:`pipeline.analysis.compare_text` renders the human table and
:meth:`Comparison.as_dict` the JSON of ``cascade compare --json``.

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

import dataclasses
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pipeline.analysis.compare_text import format_comparison  # re-exported for the CLI
from pipeline.model.imf import imf_peak
from pipeline.store import imf_attrs, run_store
from pipeline.store.reader import open_results
from pipeline.store.vocabulary import (
    COMBINATION_DIMS,
    COMPLETE_ATTR,
    LEVEL_DIM,
    ST_L_DIM,
    THRESHOLD_DIM,
    stored_spec,
)

if TYPE_CHECKING:
    import xarray as xr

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

#: Keys of ``[nebula]`` that are coordinates (aligned) or masks (``in_budget`` covers them).
COORDINATE_KEYS = frozenset({"alpha", "F_rho", "A_ratio", "F_beta", "thresholds", "restrict"})

_PEAK_VARIABLES = ("D_peak_km", "Mdot_ratio", "forms_planetesimals", "in_budget", "N_peak")


class CompareError(ValueError):
    """Two runs cannot be compared; the message is one line naming what is wrong."""


# --------------------------------------------------------------------------------------------
# The result


@dataclass(frozen=True)
class RunDescription:
    """One compared run: its store, name, method and how it was sampled and binned."""

    store: str
    name: str | None
    method: str
    St_L: int  # how many St_L the run has
    levels: int
    bins: int
    has_stderr: bool  # standard errors of the compared peaks
    peaks_over_common_levels: bool  # peaks taken again over the common levels
    cascades: int | None = None  # Monte-Carlo runs only
    shards: int | None = None  # Monte-Carlo runs only

    def as_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        if self.method != "montecarlo":
            del out["cascades"], out["shards"]
        return out


@dataclass(frozen=True)
class CompareSettings:
    """``k`` (samples a forming region needs to count as resolved), the largest ``|z|`` that
    agrees, and the largest ``|Delta log10|`` that agrees without standard errors."""

    min_samples: int
    z_max: float
    tolerance_dex: float


@dataclass(frozen=True)
class ComparisonRow:
    """One ``(St_L, threshold)``: counts, largest differences and its verdict (module docstring).

    The maxima are ``None`` where no combination qualifies; ``deepest_resolved_N_*`` is ``None``
    for a run without region sample counts.
    """

    St_L: float
    threshold: str
    compared: int
    forming_a: int
    forming_b: int
    forming_both: int
    max_abs_dlog10_D_peak: float | None
    max_abs_dlog10_Mdot_ratio: float | None
    max_abs_z_D_peak: float | None
    max_abs_z_Mdot_ratio: float | None
    resolved_peaks: int
    deepest_resolved_N_a: int | None
    deepest_resolved_N_b: int | None
    n_disagree: int
    n_undersampled: int
    verdict: str


@dataclass(frozen=True)
class Comparison:
    """What :func:`compare_runs` found: both runs, their common coordinates, the settings, notes,
    one row per ``(St_L, threshold)`` and the worst verdict per ``St_L`` (keyed ``f"{St_L:g}"``).
    """

    run_a: RunDescription
    run_b: RunDescription
    common: dict[str, list[Any]]  # St_L, N and every combination dimension
    settings: CompareSettings
    notes: tuple[str, ...]
    rows: tuple[ComparisonRow, ...]
    verdicts: dict[str, str]

    def as_dict(self) -> dict[str, Any]:
        """The JSON-serialisable form (``cascade compare --json``), keys in this order."""
        return {
            "run_a": self.run_a.as_dict(),
            "run_b": self.run_b.as_dict(),
            "common": {k: list(v) for k, v in self.common.items()},
            "settings": dataclasses.asdict(self.settings),
            "notes": list(self.notes),
            "rows": [dataclasses.asdict(r) for r in self.rows],
            "verdicts": dict(self.verdicts),
        }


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


# --------------------------------------------------------------------------------------------
# The runs


@dataclass(frozen=True)
class _Run:
    label: str
    path: Path
    spec: dict[str, Any]
    method: str
    data: dict[str, np.ndarray]  # over (St_L, alpha, F_rho, A_ratio, F_beta, threshold[, N])
    coords: dict[str, np.ndarray]  # the run's own coordinates
    levels: np.ndarray  # the common levels N, the last axis of data["region_samples"]
    has_samples: bool  # region_samples / n_region_samples (Monte-Carlo with an error estimate)
    has_stderr: bool  # standard errors of the compared peaks
    repeaked: bool  # peaks recomputed over the common levels (the run has more levels)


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
    specs = [_read_spec(Path(p)) for p in (store_a, store_b)]
    _check_same_physics(specs[0], specs[1], Path(store_a), Path(store_b))
    common = _common_coordinates(Path(store_a), Path(store_b))
    runs = [
        _load(label, Path(p), spec, common)
        for label, p, spec in zip(("A", "B"), (store_a, store_b), specs, strict=True)
    ]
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
            **{d: [_jsonable(x) for x in common[d]] for d in COMBINATION_DIMS},
        },
        settings=CompareSettings(int(min_samples), float(z_max), float(tolerance_dex)),
        notes=tuple(_notes(a, b)),
        rows=tuple(rows),
        verdicts=verdict_by_st,
    )


# --------------------------------------------------------------------------------------------
# Reading and checking


def _read_spec(store: Path) -> dict[str, Any]:
    try:
        attrs = run_store.read_attrs(store)
    except run_store.RunStoreError as err:
        raise CompareError(str(err)) from None
    try:
        return stored_spec(attrs)
    except (KeyError, tomllib.TOMLDecodeError) as err:
        raise CompareError(f"{store}: the run's spec attribute is unreadable: {err}") from None


def _check_same_physics(a: dict[str, Any], b: dict[str, Any], path_a: Path, path_b: Path) -> None:
    """Refuse two specs that differ in anything but sampling and coordinates."""

    def fail(key: str, va: object, vb: object) -> None:
        raise CompareError(
            f"{path_a} and {path_b} differ in {key} ({va!r} vs {vb!r}): only the cascade method, "
            "its sampling and the coordinates may differ between compared runs"
        )

    def walk(x: dict[str, Any], y: dict[str, Any], prefix: str) -> None:
        for key in sorted(set(x) | set(y)):
            dotted = f"{prefix}{key}"
            if dotted == "name":
                continue
            if dotted == "cascade":
                # every [cascade] key says how the one-point distribution is computed, sampled
                # or binned (or which coordinates exist): all may differ
                continue
            if prefix == "nebula." and key in COORDINATE_KEYS:
                continue
            if dotted == "nebula.threshold_variants":
                vx, vy = x.get(key, {}), y.get(key, {})
                for name in sorted(set(vx) & set(vy)):
                    if list(vx[name]) != list(vy[name]):
                        fail(f"{dotted}.{name}", vx[name], vy[name])
                continue
            if key not in x or key not in y:
                fail(dotted, x.get(key, "<absent>"), y.get(key, "<absent>"))
            if isinstance(x[key], dict) and isinstance(y[key], dict):
                walk(x[key], y[key], f"{dotted}.")
            elif x[key] != y[key]:
                fail(dotted, x[key], y[key])

    walk(a, b, "")


def _open_imf(store: Path) -> xr.Dataset:
    try:
        return open_results(store)
    except (OSError, KeyError, ValueError) as err:
        raise CompareError(f"{store}: no readable imf group ({err})") from None


def _common_coordinates(store_a: Path, store_b: Path) -> dict[str, np.ndarray]:
    """Values present in both runs along every results dimension, in run A's order; only St_L
    whose evaluation is complete in both."""
    ds = [_open_imf(store_a), _open_imf(store_b)]
    out: dict[str, np.ndarray] = {}
    for dim in (ST_L_DIM, LEVEL_DIM, *COMBINATION_DIMS):
        va, vb = (np.asarray(d[dim].values) for d in ds)
        common = np.array([v for v in va if v in set(vb.tolist())], dtype=va.dtype)
        if common.size == 0:
            raise CompareError(
                f"{store_a} and {store_b} share no {dim} values "
                f"({_short(va)} vs {_short(vb)}): nothing to compare"
            )
        out[dim] = common
    done = [{float(s) for s in d.attrs.get(COMPLETE_ATTR, [])} for d in ds]
    keep = np.array([float(s) in done[0] and float(s) in done[1] for s in out[ST_L_DIM]])
    if not keep.any():
        raise CompareError(
            f"{store_a} and {store_b} have no common St_L whose evaluation is complete in both"
        )
    out[ST_L_DIM] = out[ST_L_DIM][keep]
    return out


def _load(label: str, store: Path, spec: dict[str, Any], common: dict[str, np.ndarray]) -> _Run:
    ds = _open_imf(store)
    sub = ds.sel({d: common[d] for d in (ST_L_DIM, *COMBINATION_DIMS)})
    has_samples = "D_peak_km_stderr" in ds
    names = list(_PEAK_VARIABLES)
    if has_samples:
        names += ["D_peak_km_stderr", "Mdot_ratio_stderr", "n_region_samples"]
    data = {n: np.asarray(sub[n].values) for n in names}
    if has_samples:
        levels = sub.sel(N=common[LEVEL_DIM])
        data["region_samples"] = np.asarray(levels["region_samples"].values)
        data["I_P_levels"] = np.asarray(levels["I_P"].values)
        data["I_P_stderr_levels"] = np.asarray(levels["I_P_stderr"].values)
    repeaked = len(ds[LEVEL_DIM]) != len(common[LEVEL_DIM])
    if repeaked:
        _peaks_over_common_levels(
            data,
            sub,
            common[LEVEL_DIM],
            float(ds.attrs["phi_limit"]),
            imf_attrs.model_parameters_of(dict(ds.attrs)).peak_rule,  # the run's own rule
        )
    return _Run(
        label=label,
        path=store,
        spec=spec,
        method=str(spec.get("cascade", {}).get("method", "?")),
        data=data,
        coords={d: np.asarray(ds[d].values) for d in (ST_L_DIM, LEVEL_DIM, *COMBINATION_DIMS)},
        levels=np.asarray(common[LEVEL_DIM]),
        has_samples=has_samples,
        has_stderr=has_samples and not repeaked,
        repeaked=repeaked,
    )


def _peaks_over_common_levels(
    data: dict[str, np.ndarray],
    sub: xr.Dataset,
    levels: np.ndarray,
    phi_limit: float,
    rule: str = "levels",
) -> None:
    """Replace the peak variables of ``data`` by the peak over ``levels`` only (docs/model.md#imf).

    The peak of a run with more levels is taken over levels the other run does not have; over
    the common levels it is found again with :func:`pipeline.model.imf.imf_peak`. ``Mdot_ratio``
    is proportional to ``I_P Phibar`` at the peak level, with a factor per combination that
    does not depend on the level, taken from the run's own peak.
    """
    lv = sub.sel(N=levels)
    I_P = np.asarray(lv["I_P"].values)
    Phibar = np.asarray(lv["Phibar"].values)
    D_km = np.asarray(lv["D_km"].values)
    peak = imf_peak(np.nan_to_num(I_P), Phibar, phi_limit=phi_limit, rule=rule)
    found = (peak.index >= 0) & data["in_budget"].astype(bool)
    idx = np.where(found, peak.index, 0)[..., None]
    with np.errstate(divide="ignore", invalid="ignore"):
        own = data["Mdot_ratio"] / (
            np.asarray(sub["I_P_peak"].values) * np.asarray(sub["Phibar_peak"].values)
        )
        rate = own * peak.I_P_peak * peak.Phibar_peak
    data["forms_planetesimals"] = found
    data["D_peak_km"] = np.where(found, np.take_along_axis(D_km, idx, -1)[..., 0], np.nan)
    data["Mdot_ratio"] = np.where(found, rate, np.where(data["in_budget"], 0.0, np.nan))
    data["N_peak"] = np.where(found, levels[idx[..., 0]], -1)
    if "region_samples" in data:
        at_peak = np.take_along_axis(data["region_samples"], idx, -1)[..., 0]
        data["n_region_samples"] = np.where(found, at_peak, 0)


# --------------------------------------------------------------------------------------------
# One (St_L, threshold)


def _compare_row(
    a: _Run,
    b: _Run,
    i: int,
    t: int,
    St_L: float,
    threshold: str,
    k: int,
    z_max: float,
    tol: float,
) -> ComparisonRow:
    def take(run: _Run, name: str) -> np.ndarray:
        return run.data[name][i, ..., t]  # (alpha, F_rho, A_ratio, F_beta)

    def take_levels(run: _Run, name: str) -> np.ndarray:
        return run.data[name][i, ..., t, :]

    compared = take(a, "in_budget").astype(bool) & take(b, "in_budget").astype(bool)
    forms = [take(r, "forms_planetesimals").astype(bool) & compared for r in (a, b)]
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
        gap = (
            np.take_along_axis(ip, pos_own, -1) - np.take_along_axis(ip, pos_other, -1)
        )[..., 0]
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
    run: _Run, take_levels: Callable[[_Run, str], np.ndarray], compared: np.ndarray, k: int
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


def _describe(run: _Run) -> RunDescription:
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


def _notes(a: _Run, b: _Run) -> list[str]:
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


def _jsonable(x: object) -> object:
    return x.item() if isinstance(x, np.generic) else x


def _short(values: np.ndarray) -> str:
    shown = ", ".join(f"{_jsonable(v)}" for v in values[:4])
    return f"[{shown}{', ...' if values.size > 4 else ''}]"
