"""Reading the two runs of ``cascade compare`` (:func:`pipeline.analysis.compare.compare_runs`):
their specs (the same physics, or refused), their common coordinates and the compared variables
over them, through the one door into a run (:class:`pipeline.store.reader.RunReader`, which
checks each run before anything in it is read).

A run with more levels than the other has its IMF peaks taken again over the common levels with
the model's :func:`pipeline.model.imf.imf_peak`; what is left here is bookkeeping (the diameter
at that level, the rate scaled from the run's own peak).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pipeline.analysis.comparison import CompareError
from pipeline.model.forming import is_forming
from pipeline.model.imf import imf_peak
from pipeline.store import imf_attrs
from pipeline.store.reader import RunReader, RunReadError
from pipeline.store.vocabulary import (
    COMBINATION_DIMS,
    COMPLETE_ATTR,
    LEVEL_DIM,
    ST_L_DIM,
    stored_spec,
)

if TYPE_CHECKING:
    import xarray as xr

#: Keys of ``[nebula]`` that are coordinates (aligned) or masks (``in_budget`` covers them).
COORDINATE_KEYS = frozenset({"alpha", "F_rho", "A_ratio", "F_beta", "thresholds", "restrict"})

#: The stored variables compared per combination (over St_L and the combination dimensions);
#: ``has_admissible_peak`` (a peak, of any evaluation version: the reader's facts) and
#: ``over_mass_limit`` are read to derive ``forming``.
COMPARED_VARIABLES = (
    "D_peak_km",
    "Mdot_ratio",
    "over_mass_limit",
    "in_budget",
    "N_peak",
)


@dataclass(frozen=True)
class ComparedRun:
    """One run of a comparison: its spec and the compared variables over the common
    coordinates (peaks taken again over the common levels when the run has more)."""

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


def open_compared(store: Path) -> RunReader:
    """The reader of one compared run (checked as :func:`pipeline.open_run` checks it; a run
    still being evaluated is compared over its completed ``St_L``)."""
    try:
        return RunReader(store)
    except RunReadError as err:
        raise CompareError(str(err)) from None


def read_spec(reader: RunReader) -> dict[str, Any]:
    try:
        return stored_spec(reader.attrs)
    except (KeyError, tomllib.TOMLDecodeError) as err:
        raise CompareError(
            f"{reader.store}: the run's spec attribute is unreadable: {err}"
        ) from None


def check_same_physics(a: dict[str, Any], b: dict[str, Any], path_a: Path, path_b: Path) -> None:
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


def common_coordinates(run_a: RunReader, run_b: RunReader) -> dict[str, np.ndarray]:
    """Values present in both runs along every results dimension, in run A's order; only St_L
    whose evaluation is complete in both."""
    store_a, store_b = run_a.store, run_b.store
    ds = [run_a.results(), run_b.results()]
    out: dict[str, np.ndarray] = {}
    for dim in (ST_L_DIM, LEVEL_DIM, *COMBINATION_DIMS):
        va, vb = (np.asarray(d[dim].values) for d in ds)
        common = np.array([v for v in va if v in set(vb.tolist())], dtype=va.dtype)
        if common.size == 0:
            raise CompareError(
                f"{store_a} and {store_b} share no {dim} values "
                f"({short(va)} vs {short(vb)}): nothing to compare"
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


def load_run(
    label: str, reader: RunReader, spec: dict[str, Any], common: dict[str, np.ndarray]
) -> ComparedRun:
    store = reader.store
    ds = reader.results()
    sub = ds.sel({d: common[d] for d in (ST_L_DIM, *COMBINATION_DIMS)})
    has_samples = "D_peak_km_stderr" in ds
    names = list(COMPARED_VARIABLES)
    if has_samples:
        names += ["D_peak_km_stderr", "Mdot_ratio_stderr", "n_region_samples"]
    data = {n: np.asarray(sub[n].values) for n in names}
    # (evaluation version 1 stored no such fact: derived from what it stored, as the reader does)
    data["has_admissible_peak"] = imf_attrs.stored_forming_facts(sub).has_admissible_peak
    if has_samples:
        levels = sub.sel(N=common[LEVEL_DIM])
        data["region_samples"] = np.asarray(levels["region_samples"].values)
        data["I_P_levels"] = np.asarray(levels["I_P"].values)
        data["I_P_stderr_levels"] = np.asarray(levels["I_P_stderr"].values)
    repeaked = len(ds[LEVEL_DIM]) != len(common[LEVEL_DIM])
    if repeaked:
        peaks_over_common_levels(
            data,
            sub,
            common[LEVEL_DIM],
            float(ds.attrs["phi_limit"]),
            imf_attrs.model_parameters_of(dict(ds.attrs)).peak_rule,  # the run's own rule
        )
    # what "forming" means everywhere (docs/thresholds.md#forming): an admissible peak with a
    # rate in the run's own band; a peak of evaluation version 1 flagged over_mass_limit is not
    # admissible (version 2 stores none), a peak found again over the common levels is
    admissible = data["has_admissible_peak"].astype(bool) & data["in_budget"].astype(bool)
    if not repeaked:
        admissible &= ~data["over_mass_limit"].astype(bool)
    band = imf_attrs.model_parameters_of(dict(ds.attrs)).rate_band
    data["forming"] = is_forming(admissible, data["Mdot_ratio"], band)
    return ComparedRun(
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


def peaks_over_common_levels(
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
    data["has_admissible_peak"] = found
    data["D_peak_km"] = np.where(found, np.take_along_axis(D_km, idx, -1)[..., 0], np.nan)
    data["Mdot_ratio"] = np.where(found, rate, np.where(data["in_budget"], 0.0, np.nan))
    data["N_peak"] = np.where(found, levels[idx[..., 0]], -1)
    if "region_samples" in data:
        at_peak = np.take_along_axis(data["region_samples"], idx, -1)[..., 0]
        data["n_region_samples"] = np.where(found, at_peak, 0)


def jsonable(x: object) -> object:
    return x.item() if isinstance(x, np.generic) else x


def short(values: np.ndarray) -> str:
    shown = ", ".join(f"{jsonable(v)}" for v in values[:4])
    return f"[{shown}{', ...' if values.size > 4 else ''}]"
