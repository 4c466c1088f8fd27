"""Small zarr v3 helpers shared by the cube and the results writers."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import dask.array as da
import numpy as np
import xarray as xr
import zarr


def write_template(ds: xr.Dataset, store: Path, group: str) -> None:
    """Write ``ds``'s metadata and coordinates (not its lazy data) as ``group`` of ``store``.

    Data variables must be lazy (dask) so that ``compute=False`` writes no chunk: each task later
    fills its own region (DESIGN.md: template first, then regions).
    """
    ds.to_zarr(str(store), group=group, mode="w-", compute=False, zarr_format=3, consolidated=False)


def consolidate(store: Path) -> None:
    """Consolidate the store's metadata so plain ``xr.open_zarr`` opens it quickly and quietly.

    Zarr warns that consolidated metadata is not yet part of the v3 specification; xarray reads it
    and falls back (with a warning) without it, so we keep it current and silence that one notice.
    """
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*[Cc]onsolidated metadata.*")
        zarr.consolidate_metadata(str(store))


Mode = Literal["r", "r+", "a", "w", "w-"]


def open_array(store: Path, path: str, mode: Mode = "r+") -> zarr.Array:
    """Open one array of the store by its path inside the store (e.g. ``cascade/counts``)."""
    return zarr.open_array(str(store), path=path, mode=mode)


def open_root(store: Path, mode: Mode = "r+") -> zarr.Group:
    """Open the store's root group, without reading consolidated metadata (it may be stale)."""
    return zarr.open_group(str(store), mode=mode, use_consolidated=False)


def member_array(group: zarr.Group, path: str) -> zarr.Array:
    """The array at ``path`` inside ``group`` (``TypeError`` if it is a group)."""
    member = group[path]
    if not isinstance(member, zarr.Array):
        raise TypeError(f"{path} is a group, not an array")
    return member


# The coordinates both groups share, defined once.


def st_l_coordinate(St_L: Sequence[float]) -> tuple[str, np.ndarray, dict[str, str]]:
    return (
        "St_L",
        np.asarray(St_L, dtype=np.float64),
        {"units": "1", "long_name": "Stokes number at the largest eddy scale L"},
    )


def level_coordinate(levels: Sequence[int]) -> tuple[str, np.ndarray, dict[str, str]]:
    return (
        "N",
        np.asarray(levels, dtype=np.int64),
        {"units": "1", "long_name": "cascade level (l_N = 2^(-N/3) L)"},
    )


def bounds(edges: np.ndarray) -> np.ndarray:
    """CF-style cell bounds ``(n, 2)`` from ``n + 1`` edges."""
    return np.stack([edges[:-1], edges[1:]], axis=1)


# Completion of each St_L region is recorded explicitly (zarr skips all-zero chunks, so chunk
# existence proves nothing), in a ``complete`` array per group written only by the run's client.


def completion_variable(n_st: int, what: str) -> tuple:
    """The template entry of a group's ``complete`` array (one flag per ``St_L``)."""
    return (
        ("St_L",),
        da.zeros((n_st,), dtype=bool, chunks=(n_st,)),
        {"long_name": f"all {what} of this St_L are written"},
    )


def mark_complete(store: Path, group: str, st_index: int) -> None:
    """Record that ``St_L`` number ``st_index`` of ``group`` is fully written (client only)."""
    arr = open_array(store, f"{group}/complete")
    flags = np.asarray(arr[:], dtype=bool)
    flags[st_index] = True
    arr[:] = flags


def mark_incomplete(store: Path, group: str, st_index: int) -> None:
    """Clear the completion of one ``St_L`` of ``group`` (a damaged region to recompute)."""
    arr = open_array(store, f"{group}/complete")
    flags = np.asarray(arr[:], dtype=bool)
    flags[st_index] = False
    arr[:] = flags


def completed(store: Path, group: str) -> np.ndarray:
    """Completion flags per ``St_L`` of ``group``."""
    return np.asarray(open_array(store, f"{group}/complete", mode="r")[:], dtype=bool)
