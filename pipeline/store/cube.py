"""The cascade cube: per-(St_L, N) joint histograms of log10 C and log10 S (docs/variables.md).

Group ``cascade`` of a run store holds either ``counts`` (uint64, Monte-Carlo) or ``probability``
(float64, exact solver) over ``(St_L, N, log10_C, log10_S)``, one zarr chunk per ``(St_L, N)``,
plus ``n_samples``, ``underflow`` and ``overflow`` (Monte-Carlo) or ``off_grid_probability``
(exact). The Monte-Carlo probability ``counts / n_samples`` is not stored (it would add 8 bytes
per bin to the exact integer counts): :func:`probability` derives it, and ``pipeline.open_run``
adds it as ``probability``, so readers see one name whatever the method. ``St_L`` is stored
ascending; every writer and reader here finds a ``St_L`` by its label. Completion of each
``St_L`` is the group attribute ``complete_St_L`` (:mod:`pipeline.store.zarr_io`).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import dask.array as da
import numpy as np
import xarray as xr

from pipeline.model.grid import BinGrid
from pipeline.store import zarr_io

GROUP = "cascade"
AXES = ("log10_C", "log10_S")
SYMBOLS = {"log10_C": "C", "log10_S": "S"}
MEANING = {
    "log10_C": "C = Phi/<Phi>, the particle concentration factor",
    "log10_S": "S = omega^2/<omega^2>, the local enstrophy factor",
}


def _attrs(long_name: str, description: str, units: str | None = "1") -> dict[str, str]:
    """Short ``long_name`` (an axis label), the detail in ``description``."""
    out = {"long_name": long_name, "description": description}
    return out if units is None else {"units": units, **out}


def create_cube(
    store: Path, method: str, St_L: Sequence[float], levels: Sequence[int], grid: BinGrid
) -> None:
    """Write the cube's template (metadata, coordinates, no data) into ``store``."""
    n_st, n_lev, b = len(St_L), len(levels), grid.bins
    dims4 = ("St_L", "N", "log10_C", "log10_S")
    chunks4 = (1, 1, b, b)
    data_vars: dict[str, tuple] = {}
    if method == "montecarlo":
        data_vars["counts"] = (
            dims4,
            da.zeros((n_st, n_lev, b, b), dtype=np.uint64, chunks=chunks4),
            _attrs(
                "samples per bin",
                "Monte-Carlo values of level N in each (log10 C, log10 S) bin; "
                "probability = counts / n_samples (docs/model.md#monte-carlo)",
            ),
        )
        data_vars["n_samples"] = (
            ("St_L", "N"),
            da.zeros((n_st, n_lev), dtype=np.uint64, chunks=(1, n_lev)),
            _attrs("samples per level", "values generated at level N, binned or off the grid"),
        )
        for name, what in (("underflow", "below"), ("overflow", "at or above")):
            data_vars[name] = (
                ("St_L", "N", "axis"),
                da.zeros((n_st, n_lev, 2), dtype=np.uint64, chunks=(1, n_lev, 2)),
                _attrs(f"samples {what} the grid", f"values {what} the grid on each axis"),
            )
    elif method == "exact":
        data_vars["probability"] = (
            dims4,
            da.zeros((n_st, n_lev, b, b), dtype=np.float64, chunks=chunks4),
            _attrs(
                "probability per bin",
                "probability of each (log10 C, log10 S) bin at level N, exact solver "
                "(docs/model.md#exact-solver)",
            ),
        )
        data_vars["off_grid_probability"] = (
            ("St_L", "N"),
            da.zeros((n_st, n_lev), dtype=np.float64, chunks=(1, n_lev)),
            _attrs("off-grid probability", "probability outside the grid on either axis"),
        )
    else:
        raise ValueError(f"unknown cascade method {method!r}")
    centers = grid.centers
    coords: dict[str, tuple[Any, ...]] = {
        "St_L": zarr_io.st_l_coordinate(St_L),
        "N": zarr_io.level_coordinate(levels),
        "axis": (
            "axis",
            np.array(list(AXES), dtype=object),
            _attrs("histogram axis", "axis of underflow and overflow", units=None),
        ),
    }
    for ax in AXES:
        coords[ax] = (
            ax,
            centers,
            {
                **_attrs(
                    f"log10 {SYMBOLS[ax]}",
                    f"bin centre of log10 of {MEANING[ax]}; bins are left-closed "
                    "(docs/model.md#binning)",
                ),
                "bounds": f"{ax}_bounds",
            },
        )
        coords[f"{ax}_bounds"] = (
            (ax, "nv"),
            zarr_io.bounds(grid.edges),
            _attrs(f"log10 {SYMBOLS[ax]} bin edges", f"bin edges of {ax}, [lower, upper)"),
        )
    ds = xr.Dataset(data_vars, coords=coords)
    ds.attrs.update(
        bins=int(grid.bins),
        log10_min=float(grid.log10_min),
        log10_max=float(grid.log10_max),
        method=method,
        **{zarr_io.COMPLETE_ATTR: []},
    )
    zarr_io.write_template(ds, store, GROUP)


def write_counts(
    store: Path,
    St_L: float,
    level_count_arrays: Iterator[tuple[int, np.ndarray]],
    n_samples: np.ndarray,
    underflow: np.ndarray,
    overflow: np.ndarray,
) -> None:
    """Write all levels of the ``St_L`` label (its own region: whole chunks only)."""
    i = zarr_io.st_l_position(store, GROUP, St_L)
    counts = zarr_io.open_array(store, f"{GROUP}/counts")
    for N_index, dense in level_count_arrays:
        counts[i, N_index] = dense
    zarr_io.open_array(store, f"{GROUP}/n_samples")[i] = n_samples
    zarr_io.open_array(store, f"{GROUP}/underflow")[i] = underflow
    zarr_io.open_array(store, f"{GROUP}/overflow")[i] = overflow


def write_probability_level(
    store: Path, St_L: float, N_index: int, probability: np.ndarray
) -> None:
    """Write one exact-solver level of the ``St_L`` label (one whole chunk)."""
    i = zarr_io.st_l_position(store, GROUP, St_L)
    zarr_io.open_array(store, f"{GROUP}/probability")[i, N_index] = probability


def write_off_grid(store: Path, St_L: float, off_grid: np.ndarray) -> None:
    i = zarr_io.st_l_position(store, GROUP, St_L)
    zarr_io.open_array(store, f"{GROUP}/off_grid_probability")[i] = off_grid


def level_probabilities(store: Path, St_L: float) -> Iterator[tuple[int, np.ndarray]]:
    """Yield ``(N, P_N)`` for the ``St_L`` label, one level at a time (float64 per bin).

    Monte-Carlo counts are divided by the samples generated at that level
    (docs/model.md#monte-carlo).
    """
    root = zarr_io.open_root(store, mode="r")
    i = zarr_io.st_l_position(store, GROUP, St_L)
    levels = np.asarray(zarr_io.member_array(root, f"{GROUP}/N")[:])
    method = root[GROUP].attrs["method"]
    if method == "montecarlo":
        counts = zarr_io.member_array(root, f"{GROUP}/counts")
        n = np.asarray(zarr_io.member_array(root, f"{GROUP}/n_samples")[i], dtype=np.float64)
        for k, N in enumerate(levels):
            dense = np.asarray(counts[i, k], dtype=np.float64)
            yield int(N), dense / n[k] if n[k] > 0 else dense
    else:
        prob = zarr_io.member_array(root, f"{GROUP}/probability")
        for k, N in enumerate(levels):
            yield int(N), np.asarray(prob[i, k], dtype=np.float64)


PROBABILITY_ATTRS = _attrs(
    "probability per bin",
    "probability of each (log10 C, log10 S) bin at level N; Monte-Carlo: counts / n_samples, "
    "derived on reading, not stored (docs/variables.md#probability)",
)


def probability(cube: xr.Dataset) -> xr.DataArray:
    """The per-bin probability of a ``cascade`` dataset, whatever its method (lazy if ``cube``
    is). Exact: the stored ``probability``. Monte-Carlo: ``counts / n_samples`` in float64 (the
    same division the evaluation uses), NaN where a level holds no samples (not yet written)."""
    if "probability" in cube.data_vars:
        return cube["probability"]
    n = cube["n_samples"].astype(np.float64)
    p = cube["counts"].astype(np.float64) / n.where(n > 0)
    p.attrs = dict(PROBABILITY_ATTRS)
    return p.rename("probability")
