"""Small zarr v3 helpers shared by the cube and the results writers."""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import zarr

from pipeline.store import location, vocabulary
from pipeline.store.vocabulary import LEVEL_DIM, ST_L_DIM

if TYPE_CHECKING:  # (xarray only writes templates: the checks that read a store never load it)
    import xarray as xr


def write_template(ds: xr.Dataset, store: Path, group: str) -> None:
    """Write ``ds``'s metadata and coordinates (not its lazy data) as ``group`` of ``store``.

    Data variables must be lazy (dask) so that ``compute=False`` writes no chunk: each task later
    fills its own region (docs/README.md#data-flow: template first, then regions).
    """
    ds.to_zarr(
        location.zarr_store(store),
        group=group,
        mode="w-",
        compute=False,
        zarr_format=3,
        consolidated=False,
    )


def consolidate(store: Path) -> None:
    """Consolidate the store's metadata so plain ``xr.open_zarr`` opens it quickly and quietly.

    Zarr warns that consolidated metadata is not yet part of the v3 specification; xarray reads it
    and falls back (with a warning) without it, so we keep it current and silence that one notice.
    """
    quiet_consolidated_notice()
    zarr.consolidate_metadata(location.zarr_store(store))


def quiet_consolidated_notice() -> None:
    """Silence zarr's notice that consolidated metadata is not yet part of the v3 specification
    (the store keeps it on purpose: :func:`consolidate`), for this process from now on.

    Not ``warnings.catch_warnings()`` around the call: that context manager swaps the process's
    whole filter list and puts the old one back on exit, so two threads using it at once (tasks of
    a threaded Dask worker) restore each other's filters and the notice escapes. Adding the one
    filter again is idempotent (``warnings.filterwarnings`` replaces an identical entry)."""
    warnings.filterwarnings("ignore", message=".*[Cc]onsolidated metadata.*")


Mode = Literal["r", "r+", "a", "w", "w-"]


def open_array(store: Path, path: str, mode: Mode = "r+") -> zarr.Array[Any]:
    """Open one array of the store by its path inside the store (e.g. ``cascade/counts``)."""
    return zarr.open_array(location.zarr_store(store, read_only=mode == "r"), path=path, mode=mode)


# Each synchronous zarr call is one trip to zarr's event-loop thread and back: ~1 ms on an idle
# machine, several on a loaded one, more than opening or reading a small array costs. The checks
# that open or read dozens of small arrays (docs/integrity-checks.md: every open_run makes them)
# do it in one trip with these two.


def open_arrays(store: Path, paths: Sequence[str]) -> list[zarr.Array[Any] | Exception]:
    """Open the arrays at ``paths`` read-only, concurrently in one trip to zarr's event loop;
    for an array zarr cannot open, the exception :func:`open_array` would raise."""
    import asyncio

    import zarr.api.asynchronous as zarr_async
    from zarr.core.sync import sync
    from zarr.storage import LocalStore

    where = location.zarr_store(store, read_only=True)
    local = LocalStore(where, read_only=True) if isinstance(where, str) else where

    async def open_all() -> list[Any]:
        return await asyncio.gather(
            *(zarr_async.open_array(store=local, path=p, mode="r") for p in paths),
            return_exceptions=True,
        )

    return [_array_or_error(r) for r in sync(open_all())]


def read_arrays(arrays: Sequence[zarr.Array[Any]]) -> list[np.ndarray | Exception]:
    """Every value of each array (as ``arr[...]`` reads them), concurrently in one trip to
    zarr's event loop; for an array that cannot be read, the exception reading it raised."""
    import asyncio

    from zarr.core.sync import sync

    async def read_all() -> list[Any]:
        return await asyncio.gather(
            *(a.async_array.getitem(...) for a in arrays), return_exceptions=True
        )

    return [r if isinstance(r, Exception) else np.asarray(r) for r in _reraise(sync(read_all()))]


def _reraise(results: list[Any]) -> list[Any]:
    # (gather returns KeyboardInterrupt, cancellation and the like too: those are not damage)
    for r in results:
        if isinstance(r, BaseException) and not isinstance(r, Exception):
            raise r
    return results


def _array_or_error(result: Any) -> zarr.Array[Any] | Exception:
    if isinstance(result, BaseException):
        _reraise([result])
        assert isinstance(result, Exception)
        return result
    if not isinstance(result, zarr.AsyncArray):
        return TypeError(f"{result!r} is not an array")
    return zarr.Array(result)


def open_root(store: Path, mode: Mode = "r+") -> zarr.Group:
    """Open the store's root group, without reading consolidated metadata (it may be stale)."""
    return zarr.open_group(
        location.zarr_store(store, read_only=mode == "r"), mode=mode, use_consolidated=False
    )


def member_array(group: zarr.Group, path: str) -> zarr.Array[Any]:
    """The array at ``path`` inside ``group`` (``TypeError`` if it is a group)."""
    member = group[path]
    if not isinstance(member, zarr.Array):
        raise TypeError(f"{path} is a group, not an array")
    return member


# The coordinates both groups share, defined once. Both are stored ascending (St_L sorted here,
# whatever order the spec lists it in): writers and readers find a St_L by its label, never by
# its position in the spec (:func:`st_l_position`).


def st_l_coordinate(St_L: Sequence[float]) -> tuple[str, np.ndarray, dict[str, str]]:
    return (
        ST_L_DIM,
        np.sort(np.asarray(St_L, dtype=np.float64)),
        {
            "units": "1",
            "long_name": "St_L",
            "description": "Stokes number of the particles at the largest eddy scale L "
            "(docs/model.md#constants)",
        },
    )


def level_coordinate(levels: Sequence[int]) -> tuple[str, np.ndarray, dict[str, str]]:
    return (
        LEVEL_DIM,
        np.sort(np.asarray(levels, dtype=np.int64)),
        {
            "units": "1",
            "long_name": "cascade level N",
            "description": "cascade level; the cell size is l_N = 2^(-N/3) L "
            "(docs/model.md#levels)",
        },
    )


def st_l_position(store: Path, group: str, St_L: float) -> int:
    """Position of the ``St_L`` label in ``group``'s ``St_L`` coordinate (exact match)."""
    values = np.asarray(open_array(store, f"{group}/{ST_L_DIM}", mode="r")[:], dtype=np.float64)
    hits = np.flatnonzero(values == float(St_L))
    if hits.size != 1:
        raise KeyError(f"{store}/{group}: no St_L = {St_L!r} in the store ({values.tolist()})")
    return int(hits[0])


def bounds(edges: np.ndarray) -> np.ndarray:
    """CF-style cell bounds ``(n, 2)`` from ``n + 1`` edges."""
    return np.stack([edges[:-1], edges[1:]], axis=1)


# Completion of each St_L region is recorded explicitly (zarr skips all-zero chunks, so chunk
# existence proves nothing). It is bookkeeping, not science: it lives in the group attribute
# ``complete_St_L`` (the St_L labels whose region is fully written), not among the data
# variables, and only the run's client writes it, after the task that wrote a region returned.

COMPLETE_ATTR = vocabulary.COMPLETE_ATTR  # re-exported: the writers and readers use it here


def _complete_labels(attrs: Mapping[str, Any]) -> set[float]:
    value = attrs.get(COMPLETE_ATTR, [])
    return {float(v) for v in value} if isinstance(value, list) else set()


def mark_complete(store: Path, group: str, St_L: float) -> None:
    """Record that the ``St_L`` region of ``group`` is fully written (client only)."""
    g = open_root(store, mode="r+")[group]
    done = _complete_labels(g.attrs)
    done.add(float(St_L))
    g.attrs[COMPLETE_ATTR] = sorted(done)
    # Keep the consolidated metadata (what plain xarray reads) as current as the attribute.
    consolidate(store)


def mark_incomplete(store: Path, group: str, St_L: float) -> None:
    """Clear the completion of one ``St_L`` of ``group`` (a damaged region to recompute)."""
    g = open_root(store, mode="r+")[group]
    done = _complete_labels(g.attrs)
    done.discard(float(St_L))
    g.attrs[COMPLETE_ATTR] = sorted(done)
    if isinstance(g, zarr.Group) and "complete" in g:  # a store of the older layout
        flags = np.asarray(member_array(g, "complete")[:], dtype=bool)
        labels = np.asarray(member_array(g, ST_L_DIM)[:], dtype=np.float64)
        flags[labels == float(St_L)] = False
        open_array(store, f"{group}/complete")[:] = flags
    consolidate(store)


def completed(store: Path, group: str) -> frozenset[float]:
    """The ``St_L`` labels whose region of ``group`` is recorded complete.

    Stores written before the attribute existed kept a boolean ``complete`` array per group;
    its flags still count, so such a run resumes without recomputing finished regions.
    """
    g = open_root(store, mode="r")[group]
    done = _complete_labels(g.attrs)
    if isinstance(g, zarr.Group) and "complete" in g:
        flags = np.asarray(member_array(g, "complete")[:], dtype=bool)
        labels = np.asarray(member_array(g, ST_L_DIM)[:], dtype=np.float64)
        done |= {float(v) for v, f in zip(labels, flags, strict=True) if f}
    return frozenset(done)


def completed_flags(store: Path, group: str) -> np.ndarray:
    """Completion per stored ``St_L`` position of ``group`` (bool, the coordinate's order)."""
    labels = np.asarray(open_array(store, f"{group}/{ST_L_DIM}", mode="r")[:], dtype=np.float64)
    done = completed(store, group)
    return np.array([float(v) in done for v in labels], dtype=bool)
