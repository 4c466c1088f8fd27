"""Integrity of a run: plane-mass identities, a per-chunk checksum manifest, shard-file checks.

Three kinds of damage are caught (and nothing damaged is ever used):

* **Mass.** Every ``(St_L, N)`` plane of the cube obeys an identity, checked when the plane is
  written and again by :func:`verify_store`. Monte-Carlo: ``sum(counts) + off_grid ==
  n_samples`` exactly, where ``off_grid`` counts the values outside the grid on *either* axis
  (a value can be out of range on both axes, so the per-axis ``underflow + overflow`` only bound
  it: ``max over axes of (underflow + overflow) <= off_grid <= their sum over axes``). Exact:
  ``|sum(probability) + off_grid_probability - 1| <= exact_mass_tolerance(dtype)``.
* **Missing or changed chunks.** Zarr returns the fill value for an absent chunk and does not
  write all-fill chunks, so neither chunk existence nor mass proves a plane intact (a far-tail
  plane may hold 1e-12 of the mass). The task that writes a region therefore records a CRC-32C of
  each chunk's content in the store's ``integrity`` group (:data:`GROUP`): one per cube plane
  (covering the plane and its per-level ``n_samples``/``underflow``/``overflow``/``off_grid`` or
  ``off_grid_probability``) and one per ``(St_L, imf variable)``. A chunk that is absent, changed
  or undecodable no longer matches its checksum.
* **Shard files** (:func:`shard_file_problem`): each carries its key, the spec hash, the engine
  version and a checksum of its content; a file that does not match is named and never used.

Checksums are of decoded values in a canonical form (all-fill planes hash as empty, NaN and
``-0.0`` canonicalised) so that a chunk zarr chose not to write hashes like the one it skipped.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import dask.array as da
import google_crc32c
import numpy as np
import xarray as xr
import zarr

from pipeline.store import quantize, zarr_io

log = logging.getLogger(__name__)

GROUP = "integrity"
CASCADE_CHECKSUM = "cascade_checksum"
IMF_CHECKSUM = "imf_checksum"
_RECORDED = np.uint64(1 << 32)  # set in every recorded checksum: 0 means "none recorded"


class IntegrityError(RuntimeError):
    """A region failed its integrity check while being written (a bug, not bad input)."""


class DamagedRunError(RuntimeError):
    """A finished run's data does not match its checksums (see ``cascade verify``)."""


# ---------------------------------------------------------------- checksums


def _canonical_bytes(values: np.ndarray) -> memoryview:
    a = np.ascontiguousarray(values)
    if a.dtype.kind == "f":
        a = np.where(np.isnan(a), np.array(np.nan, dtype=a.dtype), a + a.dtype.type(0))
    elif a.dtype.kind in "OT":  # objects, numpy's variable-width strings: as fixed-width text
        a = np.array([str(x) for x in a.ravel()], dtype=str).reshape(a.shape)
    return np.ascontiguousarray(a).data.cast("B")


def _extend(crc: int, a: np.ndarray, canonical: bool) -> int:
    crc = google_crc32c.extend(crc, f"{a.dtype.str}{a.shape}".encode())
    if a.size == 0:  # (a memoryview of an empty array cannot be cast to bytes)
        return crc
    if canonical:
        return google_crc32c.extend(crc, _canonical_bytes(a))
    return google_crc32c.extend(crc, np.ascontiguousarray(a).data.cast("B"))


def content_checksum(*arrays: np.ndarray) -> np.uint64:
    """CRC-32C of the arrays' values (dtype, shape and canonical bytes), marked as recorded."""
    crc = 0
    for a in arrays:
        crc = _extend(crc, np.asarray(a), canonical=True)
    return _RECORDED | np.uint64(crc)


def plane_checksum(plane: np.ndarray, *per_level: np.ndarray) -> np.uint64:
    """Checksum of one cube plane and its per-level values.

    A plane without any non-zero value hashes as empty: zarr skips writing it and reads it back
    as fill (zero), and ``-0.0`` must not differ from the ``0.0`` read back. A plane with a
    non-zero value is written as it is, so its raw bytes are hashed (no canonical copy: a plane
    is up to 32 MB, hashed at several GB/s).
    """
    plane = np.asarray(plane)
    crc = _extend(0, plane if plane.any() else plane[:0, :0], canonical=False)
    for a in per_level:
        crc = _extend(crc, np.asarray(a), canonical=True)
    return _RECORDED | np.uint64(crc)


# ---------------------------------------------------------------- mass identities


def exact_mass_tolerance(dtype: np.dtype | type) -> float:
    """Allowed ``|sum(probability) + off_grid - 1|`` of an exact plane stored as ``dtype``.

    float64: 1e-9 (the solver's bookkeeping holds to ~1e-15; its truncated tail is < 1e-18 per
    level). float32: the cube's encoding keeps the column sums, hence the plane's sum, within
    ``quantize.SUFFIX_TOLERANCE`` of the solver's (:mod:`pipeline.store.quantize`); twice that
    leaves headroom for the summation. (Stores written before that encoding rounded each value
    to nearest, which moves the sum by at most ``finfo(float32).eps / 2``, inside the same
    bound.) Another float: ``finfo(dtype).eps``, for rounding to nearest.
    """
    dt = np.dtype(dtype)
    if dt == np.float64:
        return 1e-9
    if dt.kind != "f":
        raise ValueError(f"exact planes are stored as floats, not {dt}")
    if dt == np.float32:
        return 2.0 * quantize.SUFFIX_TOLERANCE
    return max(1e-9, float(np.finfo(dt).eps))


def montecarlo_plane_problem(
    counts_sum: int,
    n_samples: int,
    off_grid: int | None,
    underflow: Sequence[int] | np.ndarray,
    overflow: Sequence[int] | np.ndarray,
) -> str | None:
    """Why a Monte-Carlo plane's numbers are inconsistent, or None when they are consistent.

    ``underflow``/``overflow`` are per axis (log10 C, log10 S). With ``off_grid`` (values off
    the grid on either axis) the identity is exact; without it (stores written before it was
    recorded) only its bounds can be checked.
    """
    counts_sum, n_samples = int(counts_sum), int(n_samples)
    per_axis = [int(underflow[a]) + int(overflow[a]) for a in range(2)]
    low, high = max(per_axis), sum(per_axis)
    if off_grid is None:
        if not n_samples - high <= counts_sum <= n_samples - low:
            return (
                f"sum(counts) = {counts_sum} is outside [n_samples - off-grid bounds] = "
                f"[{n_samples - high}, {n_samples - low}]"
            )
        return None
    off_grid = int(off_grid)
    if counts_sum + off_grid != n_samples:
        return (
            f"sum(counts) + off_grid = {counts_sum} + {off_grid} = {counts_sum + off_grid} "
            f"!= n_samples = {n_samples}"
        )
    if not low <= off_grid <= high:
        return f"off_grid = {off_grid} outside the per-axis bounds [{low}, {high}]"
    return None


def exact_plane_problem(
    probability_sum: float, off_grid: float, dtype: np.dtype | type
) -> str | None:
    """Why an exact plane's mass is wrong, or None."""
    total = float(probability_sum) + float(off_grid)
    tol = exact_mass_tolerance(dtype)
    if not abs(total - 1.0) <= tol:
        return f"sum(probability) + off_grid_probability = {total!r}, not 1 within {tol:g}"
    return None


# ---------------------------------------------------------------- the manifest group


def create_manifest(
    store: Path, St_L: Sequence[float], levels: Sequence[int], imf_variables: Sequence[str]
) -> None:
    """Write the ``integrity`` group's template (no checksum recorded yet)."""
    n_st, n_lev, n_var = len(St_L), len(levels), len(imf_variables)
    ds = xr.Dataset(
        {
            CASCADE_CHECKSUM: (
                ("St_L", "N"),
                da.zeros((n_st, n_lev), dtype=np.uint64, chunks=(1, n_lev)),
                {"long_name": "CRC-32C (+2^32) of each cube plane and its per-level values"},
            ),
            IMF_CHECKSUM: (
                ("St_L", "imf_variable"),
                da.zeros((n_st, n_var), dtype=np.uint64, chunks=(1, n_var)),
                {"long_name": "CRC-32C (+2^32) of each imf variable's St_L region"},
            ),
        },
        coords={
            # ascending, as in the cube and imf groups: one position per St_L label in all three
            "St_L": ("St_L", np.sort(np.asarray(St_L, dtype=np.float64)), {"units": "1"}),
            "N": ("N", np.asarray(levels, dtype=np.int64), {"units": "1"}),
            "imf_variable": (
                "imf_variable",
                np.array(list(imf_variables), dtype=object),
                {"long_name": "variable of the imf group"},
            ),
        },
    )
    ds.attrs["description"] = (
        "written by the task that writes each region; `cascade verify` compares them"
    )
    zarr_io.write_template(ds, store, GROUP)


def replace_imf_manifest(store: Path, imf_variables: Sequence[str]) -> None:
    """Replace the ``imf`` part of the manifest (variable names, no checksum recorded) for a
    re-evaluated ``imf`` group of another variable set
    (:func:`pipeline.sweep.reuse.reevaluate_store`); the cube's checksums are kept."""
    import zarr

    root = zarr_io.open_root(Path(store), mode="r+")
    group = root[GROUP]
    assert isinstance(group, zarr.Group)
    cascade_sums = group[CASCADE_CHECKSUM]
    assert isinstance(cascade_sums, zarr.Array)
    n_st = int(cascade_sums.shape[0])
    for name in (IMF_CHECKSUM, "imf_variable"):
        if name in group:
            del group[name]
    names = group.create_array(
        "imf_variable", shape=(len(imf_variables),), dtype=str, dimension_names=("imf_variable",)
    )
    names[:] = np.array(list(imf_variables), dtype=str)
    names.attrs["long_name"] = "variable of the imf group"
    checksum = group.create_array(
        IMF_CHECKSUM,
        shape=(n_st, len(imf_variables)),
        chunks=(1, len(imf_variables)),
        dtype=np.uint64,
        fill_value=0,
        dimension_names=("St_L", "imf_variable"),
    )
    checksum.attrs["long_name"] = "CRC-32C (+2^32) of each imf variable's St_L region"


def has_manifest(store: Path) -> bool:
    return (Path(store) / GROUP / CASCADE_CHECKSUM / "zarr.json").exists()


def record_cascade_checksums(store: Path, st_index: int, checksums: np.ndarray) -> None:
    """Record the plane checksums of one ``St_L`` (its own chunk of the manifest)."""
    arr = zarr_io.open_array(store, f"{GROUP}/{CASCADE_CHECKSUM}")
    arr[st_index] = np.asarray(checksums, dtype=np.uint64)


def record_imf_checksums(store: Path, st_index: int, checksums: dict[str, np.uint64]) -> None:
    """Record the checksum of each imf variable's region of one ``St_L``."""
    names = [str(v) for v in np.asarray(_read(store, f"{GROUP}/imf_variable")[:]).ravel()]
    arr = zarr_io.open_array(store, f"{GROUP}/{IMF_CHECKSUM}")
    arr[st_index] = np.array([checksums[n] for n in names], dtype=np.uint64)


# ---------------------------------------------------------------- verification


@dataclass(frozen=True)
class Damage:
    """One damaged region: ``group`` (``cascade`` or ``imf``), its St_L and what is wrong."""

    group: str
    st_index: int
    St_L: float
    N: int | None
    what: str

    def describe(self) -> str:
        where = f"{self.group} St_L[{self.st_index}] = {self.St_L:g}"
        if self.N is not None:
            where += f", N = {self.N}"
        return f"{where}: {self.what}"


def _read(store: Path, path: str) -> zarr.Array:
    return zarr_io.open_array(store, path, mode="r")


def _chunk_file(store: Path, array_path: str, arr: zarr.Array, coords: tuple[int, ...]) -> Path:
    return Path(store) / array_path / arr.metadata.encode_chunk_key(coords)


def _content_problem(store: Path, array_path: str, arr: zarr.Array, coords: tuple[int, ...]) -> str:
    if not _chunk_file(store, array_path, arr, coords).exists():
        key = arr.metadata.encode_chunk_key(coords)
        return f"{array_path}: chunk {key} is missing (reads as fill values)"
    return f"{array_path}: content differs from the checksum recorded when it was written"


def verify_cascade_region(store: Path, st_index: int) -> list[Damage]:
    """Mass identity and checksum of every plane of one ``St_L`` of the cube."""
    store = Path(store)
    St_L = float(np.asarray(_read(store, "cascade/St_L")[st_index]))
    levels = np.asarray(_read(store, "cascade/N")[:])
    method = zarr_io.open_root(store, mode="r")["cascade"].attrs["method"]
    manifest = has_manifest(store)
    out: list[Damage] = []

    def damage(k: int | None, what: str) -> None:
        out.append(Damage("cascade", st_index, St_L, None if k is None else int(levels[k]), what))

    recorded = None
    n_samples = under = over = off = np.zeros(0)
    has_off = True
    try:
        if manifest:
            recorded = np.asarray(_read(store, f"{GROUP}/{CASCADE_CHECKSUM}")[st_index])
        if method == "montecarlo":
            name = "cascade/counts"
            n_samples = np.asarray(_read(store, "cascade/n_samples")[st_index])
            under = np.asarray(_read(store, "cascade/underflow")[st_index])
            over = np.asarray(_read(store, "cascade/overflow")[st_index])
            # stores written before off_grid was counted: only its bounds can be checked
            has_off = (store / "cascade" / "off_grid" / "zarr.json").exists()
            if has_off:
                off = np.asarray(_read(store, "cascade/off_grid")[st_index])
            per_level = [n_samples, under, over] + ([off] if has_off else [])
        else:
            name = "cascade/probability"
            off = np.asarray(_read(store, "cascade/off_grid_probability")[st_index])
            per_level = [off]
        data = _read(store, name)
    except Exception as err:  # an undecodable per-St_L array: the whole region is damaged
        damage(None, f"cannot read the region's per-level arrays ({type(err).__name__}: {err})")
        return out
    for k in range(levels.size):
        try:
            plane = np.asarray(data[st_index, k])
        except Exception as err:
            damage(k, f"{name}: chunk cannot be decoded ({type(err).__name__}: {err})")
            continue
        if method == "montecarlo":
            problem = montecarlo_plane_problem(
                int(plane.sum(dtype=np.uint64)),
                int(n_samples[k]),
                int(off[k]) if has_off else None,
                under[k],
                over[k],
            )
        else:
            problem = exact_plane_problem(
                float(plane.sum(dtype=np.float64)), float(off[k]), plane.dtype
            )
        if problem:
            damage(k, problem)
        if recorded is not None:
            if recorded[k] == 0:
                damage(k, f"no checksum recorded in {GROUP}/{CASCADE_CHECKSUM}")
            elif plane_checksum(plane, *(p[k] for p in per_level)) != recorded[k]:
                damage(k, _content_problem(store, name, data, (st_index, k, 0, 0)))
    return out


def verify_imf_region(store: Path, st_index: int) -> list[Damage]:
    """Checksum of every imf variable's region of one ``St_L``."""
    return _verify_imf_regions(Path(store), [int(st_index)])


def _verify_imf_regions(store: Path, st_indices: Sequence[int]) -> list[Damage]:
    """Checksums of the imf regions ``st_indices``: each array is opened once and read in one
    call for all of them (``open_run`` verifies every region; opening and reading per region
    cost several times the checksums), per region only where that read fails."""
    if not has_manifest(store) or not len(st_indices):
        return []
    St_L = np.asarray(_read(store, "imf/St_L")[:])
    names = [str(v) for v in np.asarray(_read(store, f"{GROUP}/imf_variable")[:]).ravel()]
    recorded = np.asarray(_read(store, f"{GROUP}/{IMF_CHECKSUM}")[:])
    out = []
    for j, name in enumerate(names):
        path = f"imf/{name}"
        try:
            arr = _read(store, path)
        except Exception as err:  # its metadata is unreadable: every region of it is damaged
            what = f"{path}: cannot be opened ({_error(err)})"
            out += [Damage("imf", i, float(St_L[i]), None, what) for i in st_indices]
            continue
        try:
            whole: np.ndarray | None = np.asarray(arr[:])
        except Exception:  # some chunk is undecodable: find which, region by region
            whole = None
        for i in st_indices:
            want = recorded[i, j]
            if want == 0:
                out.append(Damage("imf", i, float(St_L[i]), None, f"{path}: no checksum recorded"))
                continue
            try:
                values = whole[i] if whole is not None else np.asarray(arr[i])
            except Exception as err:
                what = f"{path}: chunk cannot be decoded ({type(err).__name__}: {err})"
                out.append(Damage("imf", i, float(St_L[i]), None, what))
                continue
            if content_checksum(values) != want:
                coords = (i,) + (0,) * (arr.ndim - 1)
                what = _content_problem(store, path, arr, coords)
                out.append(Damage("imf", i, float(St_L[i]), None, what))
    # in region order, as verifying them one by one reports them
    return sorted(out, key=lambda d: d.st_index)


def raise_if_imf_damaged(store: Path) -> None:
    """Raise DamagedRunError naming every damaged completed region of the ``imf`` group."""
    store = Path(store)
    if not has_manifest(store):
        return
    done = zarr_io.completed_flags(store, "imf")
    damage = _verify_imf_regions(store, [int(i) for i in np.flatnonzero(done)])
    if damage:
        raise DamagedRunError(
            f"{store}: damaged: "
            + "; ".join(d.describe() for d in damage)
            + ". `cascade run` of its spec recomputes them (or open with verify=False)"
        )


def verify_store(store: Path) -> tuple[list[Damage], dict[str, np.ndarray]]:
    """Check every completed region of a run; return ``(damage, completion flags per group)``."""
    store = Path(store)
    done = {g: zarr_io.completed_flags(store, g) for g in ("cascade", "imf")}
    damage: list[Damage] = []
    for i in np.flatnonzero(done["cascade"]):
        damage += verify_cascade_region(store, int(i))
    damage += _verify_imf_regions(store, [int(i) for i in np.flatnonzero(done["imf"])])
    return damage, done


# ---------------------------------------------------------------- metadata and coordinates
#
# What a reader receives besides the regions' values: every array's metadata (dtype, shape,
# chunking, codecs, fill value and attributes such as ``scale_factor``, ``add_offset``,
# ``_FillValue`` or ``units``, which change the values xarray decodes), the same metadata in
# the consolidated copy that readers use, the groups' attributes, and the values of the arrays
# the template writes whole (coordinates, cell bounds, thresholds). All of them are fixed when
# the template is written, so their checksums are recorded then, as attributes of the manifest
# group: one entry per array (or group), each checked on its own.

LAYOUT_ATTR = "layout_checksums"
LAYOUT_GROUPS = ("cascade", "imf", GROUP)
_MUTABLE_GROUP_ATTRS = frozenset({zarr_io.COMPLETE_ATTR})  # written as regions complete


@dataclass(frozen=True)
class LayoutDamage:
    """One array or group whose metadata or written-once values differ from those recorded."""

    path: str
    what: str
    repairable: bool = True  # a re-run can rewrite it from the spec's template

    def describe(self) -> str:
        return f"{self.path}: {self.what}"


def _digest(obj: Any) -> str:
    import hashlib
    import json

    text = json.dumps(obj, sort_keys=True, default=str, allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def _array_metadata_digest(arr: zarr.Array) -> str:
    return _digest(arr.metadata.to_dict())


def _group_attrs_digest(attrs: Mapping[str, Any]) -> str:
    return _digest({k: v for k, v in attrs.items() if k not in _MUTABLE_GROUP_ATTRS})


def is_written_once(arr: zarr.Array) -> bool:
    """Whether the template writes ``arr`` whole (a coordinate or other per-axis table): every
    array without a ``St_L`` axis, and the ``St_L`` coordinate itself. The others are filled
    region by region and covered by the per-region checksums."""
    dims = tuple(getattr(arr.metadata, "dimension_names", None) or ())
    # (by name: a per-St_L table such as the stored-bytes fingerprints is filled region by
    # region, like the planes)
    return "St_L" not in dims or (dims == ("St_L",) and arr.basename == "St_L")


def _values_digest(arr: zarr.Array) -> str:
    return f"{int(content_checksum(np.asarray(arr[...]))):016x}"


def layout_checksums(store: Path) -> dict[str, dict[str, str]]:
    """The checksums :func:`record_layout` records, computed from ``store`` as it is now:
    ``{"metadata": {path: digest}, "values": {path: digest}, "groups": {group: digest}}``."""
    root = zarr_io.open_root(Path(store), mode="r")
    out: dict[str, dict[str, str]] = {"metadata": {}, "values": {}, "groups": {}}
    for group in LAYOUT_GROUPS:
        g = root[group]
        assert isinstance(g, zarr.Group)
        if group != GROUP:  # (the manifest group's own attributes hold these checksums)
            out["groups"][group] = _group_attrs_digest(g.attrs.asdict())
        for name, arr in g.arrays():
            path = f"{group}/{name}"
            out["metadata"][path] = _array_metadata_digest(arr)
            if is_written_once(arr):
                out["values"][path] = _values_digest(arr)
    return out


def record_layout(store: Path) -> None:
    """Record the checksums of every array's metadata and written-once values, and of the
    groups' attributes (the template is complete; before consolidating it)."""
    import json

    sums = layout_checksums(store)
    g = zarr_io.open_root(Path(store), mode="r+")[GROUP]
    g.attrs[LAYOUT_ATTR] = json.dumps(sums, sort_keys=True)


def recorded_layout(store: Path) -> dict[str, dict[str, str]] | None:
    """The recorded layout checksums, or None for a store written before they were recorded."""
    import json

    try:
        g = zarr_io.open_root(Path(store), mode="r")[GROUP]
    except KeyError:
        return None
    text = g.attrs.get(LAYOUT_ATTR)
    if text is None:
        return None
    return dict(json.loads(str(text)))


def _error(err: BaseException) -> str:
    return f"{type(err).__name__}: {' '.join(str(err).split())[:200]}"


def _open_metadata(store: Path, path: str) -> tuple[zarr.Array | None, str | None]:
    """The array at ``path`` opened from its own metadata, or the reason it cannot be."""
    meta = Path(store) / path / "zarr.json"
    if not meta.exists():
        return None, "missing (no zarr.json)"
    try:
        import json

        json.loads(meta.read_text())
    except (ValueError, UnicodeDecodeError) as err:
        return None, f"zarr.json is not valid JSON ({_error(err)})"
    try:
        return zarr_io.open_array(Path(store), path, mode="r"), None
    except Exception as err:  # zarr's own errors for metadata it cannot parse
        return None, f"zarr.json cannot be read by zarr ({_error(err)})"


def _consolidated(store: Path) -> tuple[dict[str, Any] | None, str | None]:
    """The consolidated metadata readers use (path -> metadata), or why it cannot be read.
    ``({}, None)`` when the store has none (readers then use every array's own)."""
    import json
    import warnings

    try:
        root = json.loads((Path(store) / "zarr.json").read_text())
    except (OSError, ValueError, UnicodeDecodeError) as err:
        return None, f"zarr.json cannot be read ({_error(err)})"
    if not isinstance(root, dict) or root.get("consolidated_metadata") is None:
        return {}, None
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*[Cc]onsolidated metadata.*")
            g = zarr.open_group(str(store), mode="r", use_consolidated=True)
        cm = g.metadata.consolidated_metadata
        return (dict(cm.flattened_metadata) if cm is not None else {}), None
    except Exception as err:
        return None, f"consolidated metadata cannot be read ({_error(err)})"


def verify_array_layout(
    store: Path,
    path: str,
    recorded: Mapping[str, Mapping[str, str]],
    consolidated: Mapping[str, Any],
) -> list[LayoutDamage]:
    """Check one recorded array: its own metadata, its consolidated copy, its written-once
    values (independent of every other array, so arrays can be checked in parallel)."""
    out: list[LayoutDamage] = []
    arr, problem = _open_metadata(store, path)
    want = recorded["metadata"][path]
    if arr is None:
        return [LayoutDamage(path, f"metadata {problem}")]
    if _array_metadata_digest(arr) != want:
        out.append(LayoutDamage(path, "metadata (zarr.json) differs from the one recorded"))
    if consolidated:
        copy = consolidated.get(path)
        if copy is None:
            out.append(LayoutDamage(path, "missing from the consolidated metadata"))
        elif _digest(copy.to_dict()) != want:
            out.append(LayoutDamage(path, "consolidated metadata differs from the one recorded"))
    if path in recorded["values"] and not out:
        try:
            ok = _values_digest(arr) == recorded["values"][path]
        except Exception as err:
            out.append(LayoutDamage(path, f"values cannot be decoded ({_error(err)})"))
        else:
            if not ok:
                missing = [
                    arr.metadata.encode_chunk_key(c)
                    for c in np.ndindex(*arr.cdata_shape)
                    if not _chunk_file(store, path, arr, tuple(c)).exists()
                ]
                what = (
                    f"chunk {', '.join(missing)} missing (reads as fill values)"
                    if missing
                    else "values differ from those recorded when the template was written"
                )
                out.append(LayoutDamage(path, what))
    return out


def verify_layout(store: Path) -> list[LayoutDamage] | None:
    """Every array's metadata (its own and the consolidated copy), written-once values and the
    groups' attributes against the checksums recorded with the template; None when the store
    records none (written by an older version). Arrays added since are named too."""
    store = Path(store)
    recorded = recorded_layout(store)
    if recorded is None:
        return None
    consolidated, problem = _consolidated(store)
    out: list[LayoutDamage] = []
    if consolidated is None:
        out.append(LayoutDamage("zarr.json", str(problem)))
        consolidated = {}
    for path in sorted(recorded["metadata"]):
        out += verify_array_layout(store, path, recorded, consolidated)
    root = zarr_io.open_root(store, mode="r")
    for group, want in sorted(recorded["groups"].items()):
        try:
            g = root[group]
            got = _group_attrs_digest(g.attrs.asdict())
        except Exception as err:
            out.append(LayoutDamage(group, f"group cannot be read ({_error(err)})"))
            continue
        if got != want:
            out.append(LayoutDamage(group, "group attributes differ from those recorded"))
        if consolidated and group in consolidated:
            attrs = dict(getattr(consolidated[group], "attributes", {}) or {})
            if _group_attrs_digest(attrs) != want:
                out.append(
                    LayoutDamage(group, "consolidated group attributes differ from those recorded")
                )
        # (listed from the directory, not by zarr, which would parse every member's metadata)
        for member in sorted((store / group).iterdir()):
            path, name = f"{group}/{member.name}", member.name
            known = path in recorded["metadata"] or name == "complete"  # (older layout's flags)
            if (member / "zarr.json").is_file() and not known:
                what = "an array the run did not create"
                out.append(LayoutDamage(path, what, repairable=False))
    return out


def raise_if_layout_damaged(store: Path) -> None:
    """Raise DamagedRunError naming every array whose metadata or coordinates were changed."""
    damage = verify_layout(store)
    if damage:
        raise DamagedRunError(
            f"{store}: damaged: "
            + "; ".join(d.describe() for d in damage)
            + ". `cascade run` of its spec rewrites them from its template (or open with "
            "verify=False)"
        )


# ---------------------------------------------------------------- shard files


SHARD_CHECKSUM_FIELDS = (
    "spec_hash",
    "st_index",
    "shard_index",
    "engine_version",
    "St_L",
    "levels",
    "prune_level",
    "cascades",
    "grid",
    "boxes",
    "flat_counts",
    "n_samples",
    "underflow",
    "overflow",
    "off_grid",
)
"""The members of a shard file covered by its ``checksum`` member, in this order."""


def shard_checksum(arrays: Mapping[str, Any]) -> np.uint64:
    """Checksum of a shard file's members (those of :data:`SHARD_CHECKSUM_FIELDS` present)."""
    return content_checksum(*(np.asarray(arrays[k]) for k in SHARD_CHECKSUM_FIELDS if k in arrays))


class ShardFileError(ValueError):
    """A shard file that must not be used: unreadable, changed, of another key, spec or engine.

    ``problem`` is the reason alone; ``foreign`` is true for a file of another spec (never
    moved aside: it belongs to another run).
    """

    def __init__(self, path: Path, problem: str, foreign: bool = False) -> None:
        super().__init__(f"{path}: {problem}")
        self.path = Path(path)
        self.problem = problem
        self.foreign = foreign


def load_shard_arrays(
    path: Path,
    st_index: int | None,
    shard_index: int | None,
    spec_hash: str | None,
    engine_versions: Sequence[str] | None,
) -> dict[str, np.ndarray]:
    """The members of shard file ``path``, after every check; the one way a shard file is read.

    The whole file is read and checked: readable, its checksum matches its content, and it
    carries key ``(st_index, shard_index)``, ``spec_hash`` and one of ``engine_versions``
    (a check given as None is skipped: only the checksum is always checked). Raises
    :class:`ShardFileError` naming the file and the reason; a file of another spec gives a
    reason starting with ``"spec "`` and :attr:`ShardFileError.foreign` set.
    """
    try:
        # our own handle: np.load leaks the one it opens when the file is not a zip archive
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except PermissionError:
        raise  # the environment's problem (exit 1), not the file's
    except FileNotFoundError:
        raise ShardFileError(path, "missing") from None
    except Exception as err:  # BadZipFile, EOFError, zlib.error, a bad CRC...: a damaged file
        raise ShardFileError(path, f"unreadable ({type(err).__name__}: {err})") from None
    if not isinstance(arrays, dict) or "checksum" not in arrays:
        raise ShardFileError(path, "no checksum (written by an older version)")
    try:
        intact = shard_checksum(arrays) == np.uint64(arrays["checksum"])
        owner = str(arrays["spec_hash"])
        key = (int(arrays["st_index"]), int(arrays["shard_index"]))
        engine = str(arrays["engine_version"])
    except (KeyError, TypeError, ValueError) as err:
        raise ShardFileError(path, f"malformed ({type(err).__name__}: {err})") from None
    if not intact:
        raise ShardFileError(path, "content does not match its checksum")
    if spec_hash is not None and owner != spec_hash:
        raise ShardFileError(
            path, f"spec {owner[:12]}, not this spec {spec_hash[:12]}", foreign=True
        )
    want = (st_index, shard_index)
    if st_index is not None and shard_index is not None and key != want:
        raise ShardFileError(path, f"holds shard (St_L index, shard index) = {key}, not {want}")
    if engine_versions is not None and engine not in engine_versions:
        raise ShardFileError(
            path, f"written by engine {engine}, not by a version recorded in the store"
        )
    return arrays


def shard_file_problem(
    path: Path,
    st_index: int,
    shard_index: int,
    spec_hash: str,
    engine_versions: Sequence[str],
) -> str | None:
    """Why shard file ``path`` cannot be used for key ``(st_index, shard_index)``, or None
    (:func:`load_shard_arrays`; a file of another spec gives a reason starting ``"spec "``)."""
    try:
        load_shard_arrays(path, st_index, shard_index, spec_hash, engine_versions)
    except ShardFileError as err:
        return err.problem
    return None


def damaged_shard_files(
    work_dir: Path, spec_hash: str, engine_versions: Sequence[str]
) -> list[tuple[Path, str]]:
    """Every shard file in ``work_dir`` that a resume would not use, with the reason."""
    work_dir = Path(work_dir)
    if not work_dir.is_dir():
        return []
    out = []
    for path in sorted(work_dir.glob("st*-shard*.npz")):
        try:
            st_part, shard_part = path.stem.split("-")
            key = (int(st_part.removeprefix("st")), int(shard_part.removeprefix("shard")))
        except ValueError:
            out.append((path, "not a shard file name"))
            continue
        problem = shard_file_problem(path, *key, spec_hash, engine_versions)
        if problem is not None:
            out.append((path, problem))
    return out


def quarantine(path: Path) -> Path:
    """Move a damaged file aside (``.NAME.damaged``) so it is never read again; return where."""
    path = Path(path)
    target = path.with_name(f".{path.name}.damaged")
    os.replace(path, target)
    return target


# ---------------------------------------------------------------- fast checks
# (docs/integrity-checks.md)
#
# Two additions that make the checks above cost what reading the store costs, not more:
#
# * Decoding in parallel (:func:`verify_run`): the cube's planes are read as whole shard files
#   and their inner chunks decoded by blosc directly (it releases the GIL), in a thread pool,
#   with the same mass identity and checksum per plane as :func:`verify_cascade_region`, which
#   decodes through zarr one inner chunk at a time. Only the written inner chunks are decoded
#   (the rest of a plane is the fill value); a layout other than the cube's goes through zarr.
# * Stored-bytes fingerprints: a CRC-32C of each plane's shard file as stored (no decoding),
#   and one of each region's per-level chunk files, recorded in the ``integrity`` group under
#   keys of their own (:data:`STORED_BYTES`, :data:`LEVEL_STORED_BYTES`) by the task that wrote
#   the region, right after writing it, or by a resume after it has decoded and checked a region
#   that had none. A region whose files still have the recorded fingerprints holds the bytes
#   that were checked; checking that reads the files once at disk speed. Anything else is
#   decoded and checked as above, so a fingerprint never hides damage, it only saves decoding.

STORED_BYTES = "cascade_stored_bytes"
LEVEL_STORED_BYTES = "cascade_level_stored_bytes"
_ABSENT_FILE = np.uint64(1 << 33)  # the fingerprint of "no file" (a plane all at fill)
_EMPTY_INDEX = 2**64 - 1  # a shard index entry of an inner chunk that is not written
_LEVEL_ARRAYS = {
    "montecarlo": ("n_samples", "underflow", "overflow", "off_grid"),
    "exact": ("off_grid_probability", "stored_mass"),
}


def file_fingerprint(data: bytes | None) -> np.uint64:
    """Fingerprint of a file's stored bytes (``None``: the file does not exist)."""
    if data is None:
        return _ABSENT_FILE
    return _RECORDED | np.uint64(google_crc32c.value(data))


def _read_file(path: Path) -> bytes | None:
    try:
        return path.read_bytes()
    except FileNotFoundError:
        return None


def has_fingerprints(store: Path) -> bool:
    """Whether the store has the stored-bytes fingerprint arrays (stores before them do not)."""
    g = Path(store) / GROUP
    return (g / STORED_BYTES / "zarr.json").exists() and (
        g / LEVEL_STORED_BYTES / "zarr.json"
    ).exists()


def create_fingerprints(store: Path, n_St_L: int, n_levels: int) -> None:
    """Add the (empty) fingerprint arrays to the ``integrity`` group of ``store``.

    Separate from :func:`create_manifest` (its arrays are not touched): a store written before
    the fingerprints existed gets them when it is next resumed, a new one with its template.
    """
    group = zarr.open_group(str(store), path=GROUP, mode="r+", use_consolidated=False)
    group.create_array(
        STORED_BYTES,
        shape=(n_St_L, n_levels),
        chunks=(1, n_levels),
        dtype=np.uint64,
        fill_value=0,
        dimension_names=("St_L", "N"),
        attributes={
            "long_name": "CRC-32C (+2^32) of each cube plane's shard file as stored; "
            "2^33: no file (the plane is all fill); 0: none recorded",
        },
        overwrite=True,
    )
    group.create_array(
        LEVEL_STORED_BYTES,
        shape=(n_St_L,),
        chunks=(1,),
        dtype=np.uint64,
        fill_value=0,
        dimension_names=("St_L",),
        attributes={
            "long_name": "CRC-32C (+2^32) of each St_L's per-level cascade chunk files as "
            "stored; 0: none recorded",
        },
        overwrite=True,
    )


def _cascade_method(store: Path) -> str:
    return str(zarr_io.open_root(store, mode="r")["cascade"].attrs["method"])


def _plane_name(method: str) -> str:
    return "cascade/counts" if method == "montecarlo" else "cascade/probability"


@dataclass(frozen=True)
class _CubeFiles:
    """Where a cube region's files are (the arrays opened once for all regions)."""

    store: Path
    method: str
    name: str  # the plane variable's path
    plane: zarr.Array
    level_arrays: tuple[tuple[str, zarr.Array], ...]  # the per-level arrays the store has

    @classmethod
    def of(cls, store: Path) -> _CubeFiles:
        store = Path(store)
        method = _cascade_method(store)
        name = _plane_name(method)
        level_arrays = tuple(
            (n, _read(store, f"cascade/{n}"))
            for n in _LEVEL_ARRAYS[method]
            # (off_grid: not in stores written before it was counted)
            if (store / "cascade" / n / "zarr.json").exists()
        )
        return cls(store, method, name, _read(store, name), level_arrays)

    def plane_paths(self, st_index: int) -> list[Path]:
        n_levels = self.plane.shape[1]
        return [
            _chunk_file(self.store, self.name, self.plane, (st_index, k, 0, 0))
            for k in range(n_levels)
        ]

    def level_fingerprint(self, st_index: int) -> tuple[np.uint64, int]:
        """Fingerprint of the region's per-level chunk files, and the bytes read."""
        crc, read = 0, 0
        for name, arr in self.level_arrays:
            coords = (st_index,) + (0,) * (arr.ndim - 1)
            data = _read_file(_chunk_file(self.store, f"cascade/{name}", arr, coords))
            crc = google_crc32c.extend(crc, f"{name}\0{data is not None}\0".encode())
            if data is not None:
                crc = google_crc32c.extend(crc, data)
                read += len(data)
        return _RECORDED | np.uint64(crc), read


def stored_fingerprints(store: Path, st_index: int) -> tuple[np.ndarray, np.uint64]:
    """The fingerprints of one cascade region's files as they are on disk now: one per plane,
    and one of its per-level chunk files."""
    files = _CubeFiles.of(store)
    paths = files.plane_paths(st_index)
    planes = np.array([file_fingerprint(_read_file(p)) for p in paths], dtype=np.uint64)
    return planes, files.level_fingerprint(st_index)[0]


def record_fingerprints(
    store: Path, st_index: int, fingerprints: tuple[np.ndarray, np.uint64] | None = None
) -> None:
    """Record the stored-bytes fingerprints of cascade region ``st_index`` (by default those of
    its files now). Only the writer of the region, or a client holding the store's lock after
    checking the region by decoding it, may call this: it declares those bytes checked."""
    store = Path(store)
    planes, level = (
        fingerprints if fingerprints is not None else stored_fingerprints(store, st_index)
    )
    zarr_io.open_array(store, f"{GROUP}/{STORED_BYTES}")[st_index] = np.asarray(
        planes, dtype=np.uint64
    )
    zarr_io.open_array(store, f"{GROUP}/{LEVEL_STORED_BYTES}")[st_index] = np.uint64(level)


def record_written_region(store: Path, st_index: int) -> None:
    """For the cube's writers, after a region is written: record its fingerprints when the store
    has the fingerprint arrays (a store of an older template is fingerprinted on resume)."""
    if has_fingerprints(store):
        record_fingerprints(store, st_index)


class ShardDecodeError(ValueError):
    """A shard file that cannot be decoded (its index or an inner chunk is damaged)."""


@dataclass(frozen=True)
class PlaneLayout:
    """How the cube stores a plane, when it can be decoded without zarr: one shard file per
    ``(St_L, N)`` plane (index at the end, protected by a CRC-32C), inner chunks of
    ``inner x inner`` values (little-endian bytes compressed by blosc)."""

    bins: tuple[int, int]  # the plane's shape
    shard: tuple[int, int]  # the shard's (whole inner chunks; may hang over the plane)
    inner: tuple[int, int]
    dtype: np.dtype

    @property
    def counts(self) -> tuple[int, int]:
        return (self.shard[0] // self.inner[0], self.shard[1] // self.inner[1])


def plane_layout(arr: zarr.Array) -> PlaneLayout | None:
    """The :class:`PlaneLayout` of a ``(St_L, N, bins, bins)`` array, or None when it is stored
    otherwise (then it is read through zarr)."""
    from zarr.codecs import BloscCodec, BytesCodec, Crc32cCodec, ShardingCodec
    from zarr.codecs.sharding import ShardingCodecIndexLocation

    def little(codec: object) -> bool:
        return isinstance(codec, BytesCodec) and (
            codec.endian is None or codec.endian.value == "little"
        )

    meta = arr.metadata
    if meta.zarr_format != 3 or arr.ndim != 4 or arr.shards is None or len(meta.codecs) != 1:
        return None
    sharding = meta.codecs[0]
    if not isinstance(sharding, ShardingCodec):
        return None
    if sharding.index_location != ShardingCodecIndexLocation.end:
        return None
    ix, inner = sharding.index_codecs, sharding.codecs
    if not (len(ix) == 2 and little(ix[0]) and isinstance(ix[1], Crc32cCodec)):
        return None
    if not (len(inner) == 2 and little(inner[0]) and isinstance(inner[1], BloscCodec)):
        return None
    dtype = np.dtype(arr.dtype)
    shards, chunks, shape = tuple(arr.shards), tuple(arr.chunks), tuple(arr.shape)
    if dtype.kind not in "biuf" or arr.fill_value != 0 or shards[:2] != (1, 1):
        return None
    if chunks[:2] != (1, 1) or any(s < n for s, n in zip(shards[2:], shape[2:], strict=True)):
        return None
    if any(s % c for s, c in zip(shards[2:], chunks[2:], strict=True)):
        return None
    return PlaneLayout(
        (int(shape[2]), int(shape[3])),
        (int(shards[2]), int(shards[3])),
        (int(chunks[2]), int(chunks[3])),
        dtype.newbyteorder("<"),
    )


def decode_plane(data: bytes | None, layout: PlaneLayout) -> tuple[np.ndarray, list[np.ndarray]]:
    """The plane stored in shard file bytes ``data`` (``None``: no file, all fill), and views of
    the parts of it that were written (every other value is the fill value 0).

    Reads what zarr reads (the same values), without zarr's per-chunk machinery. Raises
    :class:`ShardDecodeError` for a damaged index (its CRC-32C does not match, or an entry
    points outside the file) or an inner chunk blosc cannot decode to the chunk's size.
    """
    from numcodecs import blosc

    plane = np.zeros(layout.shard, dtype=layout.dtype)
    cropped = plane[: layout.bins[0], : layout.bins[1]]
    if data is None:
        return cropped, []
    (ni, nj), (ci, cj) = layout.counts, layout.inner
    index_nbytes = ni * nj * 16
    body = len(data) - index_nbytes - 4
    if body < 0:
        raise ShardDecodeError(f"{len(data)} bytes, shorter than the shard index")
    index_bytes = data[body : body + index_nbytes]
    if google_crc32c.value(index_bytes) != int.from_bytes(data[-4:], "little"):
        raise ShardDecodeError("the shard index does not match its CRC-32C")
    index = np.frombuffer(index_bytes, dtype="<u8").reshape(ni, nj, 2)
    chunk_nbytes = ci * cj * layout.dtype.itemsize
    written = []
    chunk = np.empty((ci, cj), dtype=layout.dtype)
    for i in range(ni):
        for j in range(nj):
            offset, nbytes = (int(v) for v in index[i, j])
            if offset == _EMPTY_INDEX and nbytes == _EMPTY_INDEX:
                continue
            if offset + nbytes > body or nbytes < 16:
                raise ShardDecodeError(f"inner chunk ({i}, {j}) lies outside the file")
            src = data[offset : offset + nbytes]
            # blosc header: decoded size at bytes 4..8, compressed size at 12..16
            if int.from_bytes(src[4:8], "little") != chunk_nbytes or int.from_bytes(
                src[12:16], "little"
            ) != len(src):
                raise ShardDecodeError(f"inner chunk ({i}, {j}): blosc header of another size")
            try:
                blosc.decompress(src, chunk)
            except RuntimeError as err:
                raise ShardDecodeError(f"inner chunk ({i}, {j}): {err}") from None
            target = plane[i * ci : (i + 1) * ci, j * cj : (j + 1) * cj]
            target[...] = chunk
            part = cropped[i * ci : (i + 1) * ci, j * cj : (j + 1) * cj]
            if part.size:
                written.append(part)
    return cropped, written


def _checksum_of_plane(
    plane: np.ndarray, nonzero: bool, per_level: Sequence[np.ndarray]
) -> np.uint64:
    """:func:`plane_checksum` when whether the plane has a non-zero value is already known."""
    crc = _extend(0, plane if nonzero else plane[:0, :0], canonical=False)
    for a in per_level:
        crc = _extend(crc, np.asarray(a), canonical=True)
    return _RECORDED | np.uint64(crc)


@dataclass(frozen=True)
class _Region:
    """What checking one cascade region's planes needs, read once by the calling thread."""

    st_index: int
    St_L: float
    levels: np.ndarray
    method: str
    name: str
    data: zarr.Array
    layout: PlaneLayout
    recorded: np.ndarray | None
    per_level: list[np.ndarray]
    n_samples: np.ndarray
    under: np.ndarray
    over: np.ndarray
    off: np.ndarray
    has_off: bool
    paths: list[Path]


@dataclass(frozen=True)
class _PlaneResult:
    k: int
    damage: tuple[str, ...]
    fingerprint: np.uint64
    stored_bytes: int
    decoded_bytes: int


def _region_context(store: Path, st_index: int) -> _Region | list[Damage] | None:
    """The region's per-level arrays and layout; Damage when they cannot be read; None when
    its planes are not stored in the :class:`PlaneLayout` (checked through zarr instead)."""
    St_L = float(np.asarray(_read(store, "cascade/St_L")[st_index]))
    levels = np.asarray(_read(store, "cascade/N")[:])
    method = _cascade_method(store)
    name = _plane_name(method)
    n_samples = under = over = off = np.zeros(0)
    has_off = True
    try:
        recorded = (
            np.asarray(_read(store, f"{GROUP}/{CASCADE_CHECKSUM}")[st_index])
            if has_manifest(store)
            else None
        )
        if method == "montecarlo":
            n_samples = np.asarray(_read(store, "cascade/n_samples")[st_index])
            under = np.asarray(_read(store, "cascade/underflow")[st_index])
            over = np.asarray(_read(store, "cascade/overflow")[st_index])
            has_off = (store / "cascade" / "off_grid" / "zarr.json").exists()
            if has_off:
                off = np.asarray(_read(store, "cascade/off_grid")[st_index])
            per_level = [n_samples, under, over] + ([off] if has_off else [])
        else:
            off = np.asarray(_read(store, "cascade/off_grid_probability")[st_index])
            per_level = [off]
        data = _read(store, name)
    except Exception as err:  # as verify_cascade_region reports it
        what = f"cannot read the region's per-level arrays ({type(err).__name__}: {err})"
        return [Damage("cascade", st_index, St_L, None, what)]
    layout = plane_layout(data)
    if layout is None:
        return None
    paths = [_chunk_file(store, name, data, (st_index, k, 0, 0)) for k in range(levels.size)]
    return _Region(
        st_index, St_L, levels, method, name, data, layout, recorded, per_level,
        n_samples, under, over, off, has_off, paths,
    )  # fmt: skip


def _check_plane(store: Path, r: _Region, k: int) -> _PlaneResult:
    """Mass identity and checksum of plane ``k`` of region ``r`` (run in a worker thread), with
    the messages :func:`verify_cascade_region` gives."""
    raw = _read_file(r.paths[k])
    fingerprint = file_fingerprint(raw)
    stored = 0 if raw is None else len(raw)
    try:
        plane, written = decode_plane(raw, r.layout)
    except ShardDecodeError as err:
        what = f"{r.name}: chunk cannot be decoded ({type(err).__name__}: {err})"
        return _PlaneResult(k, (what,), fingerprint, stored, 0)
    out = []
    total: float | int
    if r.method == "montecarlo":
        total = sum(int(w.sum(dtype=np.uint64)) for w in written)
        problem = montecarlo_plane_problem(
            total,
            int(r.n_samples[k]),
            int(r.off[k]) if r.has_off else None,
            r.under[k],
            r.over[k],
        )
    else:
        total = float(sum(float(w.sum(dtype=np.float64)) for w in written))
        problem = exact_plane_problem(total, float(r.off[k]), plane.dtype)
    if problem:
        out.append(problem)
    if r.recorded is not None:
        if r.recorded[k] == 0:
            out.append(f"no checksum recorded in {GROUP}/{CASCADE_CHECKSUM}")
        else:
            # a non-zero sum has a non-zero value; only a zero sum needs the values looked at
            nonzero = total != 0 or any(bool(w.any()) for w in written)
            got = _checksum_of_plane(plane, nonzero, [p[k] for p in r.per_level])
            if got != r.recorded[k]:
                out.append(_content_problem(store, r.name, r.data, (r.st_index, k, 0, 0)))
    decoded = sum(w.nbytes for w in written)
    return _PlaneResult(k, tuple(out), fingerprint, stored, decoded)


@dataclass
class RunCheck:
    """What :func:`verify_run` found and did."""

    damage: list[Damage]
    done: dict[str, np.ndarray]  # completion flags per group, as verify_store returns them
    by_fingerprint: list[int]  # cascade regions whose stored bytes match their fingerprints
    decoded: list[int]  # cascade regions checked by decoding every plane
    #: the stored-bytes fingerprints of the decoded regions found intact (for
    #: :func:`record_fingerprints`, by a caller holding the store's lock)
    fingerprints: dict[int, tuple[np.ndarray, np.uint64]]
    stored_bytes_read: int = 0
    decoded_bytes: int = 0  # bytes of plane values decoded (written inner chunks)
    seconds: float = 0.0


def _fingerprints_match(
    files: _CubeFiles, st_index: int, planes_want: np.ndarray, level_want: np.uint64
) -> tuple[bool, int]:
    """Whether cascade region ``st_index`` still has the stored bytes its recorded fingerprints
    say (False when none are recorded), and the bytes read to tell."""
    if level_want == 0 or not planes_want.all():
        return False, 0
    level, read = files.level_fingerprint(st_index)
    if level != level_want:
        return False, read
    for path, want in zip(files.plane_paths(st_index), planes_want, strict=True):
        data = _read_file(path)
        read += 0 if data is None else len(data)
        if file_fingerprint(data) != want:
            return False, read
    return True, read


def verify_run(store: Path, *, quick: bool = False, threads: int | None = None) -> RunCheck:
    """Check every completed region of a run, as :func:`verify_store` does, at the speed of
    reading the store (the same damage, described alike, in the same order).

    ``quick``: a cascade region whose files match the stored-bytes fingerprints recorded when it
    was written is not decoded (those bytes were checked); every other completed region is
    decoded and checked (mass identity and checksum of every plane). ``threads`` decode planes
    in parallel (default: one per usable core). The ``imf`` regions are always decoded and
    checked against their checksums (a few MB). Read-only.
    """
    import time
    from concurrent.futures import ThreadPoolExecutor

    t0 = time.perf_counter()
    store = Path(store)
    done = {g: zarr_io.completed_flags(store, g) for g in ("cascade", "imf")}
    regions = [int(i) for i in np.flatnonzero(done["cascade"])]
    check = RunCheck([], done, [], [], {})
    if threads is None:
        threads = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 2
    per_region: dict[int, list[Damage]] = {}
    with ThreadPoolExecutor(max_workers=max(1, threads)) as pool:
        to_decode = regions
        if quick and has_fingerprints(store) and regions:
            files = _CubeFiles.of(store)
            planes_want = np.asarray(_read(store, f"{GROUP}/{STORED_BYTES}")[:])
            level_want = np.asarray(_read(store, f"{GROUP}/{LEVEL_STORED_BYTES}")[:])
            matches = pool.map(
                lambda i: _fingerprints_match(files, i, planes_want[i], level_want[i]), regions
            )
            to_decode = []
            for i, (match, read) in zip(regions, matches, strict=True):
                check.stored_bytes_read += read
                (check.by_fingerprint if match else to_decode).append(i)
        futures = {}
        through_zarr = {}
        contexts = {}
        for i in to_decode:
            ctx = _region_context(store, i)
            if isinstance(ctx, list):
                per_region[i] = ctx
            elif ctx is None:
                through_zarr[i] = pool.submit(verify_cascade_region, store, i)
            else:
                contexts[i] = ctx
                futures[i] = [
                    pool.submit(_check_plane, store, ctx, k) for k in range(len(ctx.paths))
                ]
        for i in to_decode:
            if i in through_zarr:
                per_region[i] = through_zarr[i].result()
            elif i in futures:
                ctx = contexts[i]
                results = [f.result() for f in futures[i]]
                per_region[i] = [
                    Damage("cascade", i, ctx.St_L, int(ctx.levels[r.k]), what)
                    for r in results
                    for what in r.damage
                ]
                check.stored_bytes_read += sum(r.stored_bytes for r in results)
                check.decoded_bytes += sum(r.decoded_bytes for r in results)
                if not per_region[i]:
                    planes = np.array([r.fingerprint for r in results], dtype=np.uint64)
                    level, read = _CubeFiles.of(store).level_fingerprint(i)
                    check.stored_bytes_read += read
                    check.fingerprints[i] = (planes, level)
            check.decoded.append(i)
    for i in regions:
        check.damage += per_region.get(i, [])
    check.damage += _verify_imf_regions(store, [int(i) for i in np.flatnonzero(done["imf"])])
    check.seconds = time.perf_counter() - t0
    return check


def record_checked_regions(store: Path, check: RunCheck) -> None:
    """Record the fingerprints of the regions ``check`` decoded and found intact (adding the
    fingerprint arrays to a store written before them). The caller holds the store's lock."""
    store = Path(store)
    # (a store without a checksum manifest has only its mass identities checked: not sealed)
    if not check.fingerprints or not has_manifest(store):
        return
    if not has_fingerprints(store):
        shape = _read(store, _plane_name(_cascade_method(store))).shape
        create_fingerprints(store, int(shape[0]), int(shape[1]))
        zarr_io.consolidate(store)
    for i, fingerprints in sorted(check.fingerprints.items()):
        record_fingerprints(store, i, fingerprints)
