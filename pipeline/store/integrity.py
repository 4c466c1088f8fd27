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
    return "St_L" not in dims or dims == ("St_L",)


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
