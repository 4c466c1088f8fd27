"""Checksums of what a reader gets besides the regions' values: metadata and coordinates."""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import zarr

from pipeline.store import zarr_io
from pipeline.store.integrity.checksums import (
    GROUP,
    DamagedRunError,
    _chunk_file,
    _error,
    content_checksum,
)
from pipeline.store.location import as_path, zarr_store
from pipeline.store.vocabulary import CASCADE_GROUP, IMF_GROUP, ST_L_DIM

log = logging.getLogger(__name__)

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
LAYOUT_GROUPS = (CASCADE_GROUP, IMF_GROUP, GROUP)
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


def _array_metadata_digest(arr: zarr.Array[Any]) -> str:
    return _digest(arr.metadata.to_dict())


def _group_attrs_digest(attrs: Mapping[str, Any]) -> str:
    return _digest({k: v for k, v in attrs.items() if k not in _MUTABLE_GROUP_ATTRS})


def is_written_once(arr: zarr.Array[Any]) -> bool:
    """Whether the template writes ``arr`` whole (a coordinate or other per-axis table): every
    array without a ``St_L`` axis, and the ``St_L`` coordinate itself. The others are filled
    region by region and covered by the per-region checksums."""
    dims = tuple(getattr(arr.metadata, "dimension_names", None) or ())
    # (by name: a per-St_L table such as the stored-bytes fingerprints is filled region by
    # region, like the planes)
    return ST_L_DIM not in dims or (dims == (ST_L_DIM,) and arr.basename == ST_L_DIM)


def _values_digest(values: np.ndarray) -> str:
    return f"{int(content_checksum(values)):016x}"


def layout_checksums(store: Path) -> dict[str, dict[str, str]]:
    """The checksums :func:`record_layout` records, computed from ``store`` as it is now:
    ``{"metadata": {path: digest}, "values": {path: digest}, "groups": {group: digest}}``."""
    root = zarr_io.open_root(as_path(store), mode="r")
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
                out["values"][path] = _values_digest(np.asarray(arr[...]))
    return out


def record_layout(store: Path) -> None:
    """Record the checksums of every array's metadata and written-once values, and of the
    groups' attributes (the template is complete; before consolidating it)."""
    import json

    sums = layout_checksums(store)
    g = zarr_io.open_root(as_path(store), mode="r+")[GROUP]
    g.attrs[LAYOUT_ATTR] = json.dumps(sums, sort_keys=True)


def recorded_layout(store: Path) -> dict[str, dict[str, str]] | None:
    """The recorded layout checksums, or None for a store written before they were recorded."""
    import json

    try:
        g = zarr_io.open_root(as_path(store), mode="r")[GROUP]
    except KeyError:
        return None
    text = g.attrs.get(LAYOUT_ATTR)
    if text is None:
        return None
    record = json.loads(str(text))  # (ValueError for a record that is not JSON)
    if not isinstance(record, dict) or not all(
        isinstance(record.get(k), dict) for k in ("metadata", "values", "groups")
    ):
        raise ValueError("not the metadata, values and groups checksums the template records")
    return {str(k): dict(v) for k, v in record.items()}


def _metadata_file_problem(store: Path, path: str) -> str | None:
    """Why the array at ``path`` has no readable ``zarr.json`` (missing, not JSON), or None."""
    import json

    meta = as_path(store) / path / "zarr.json"
    if not meta.exists():
        return "missing (no zarr.json)"
    try:
        json.loads(meta.read_text())
    except (ValueError, UnicodeDecodeError) as err:
        return f"zarr.json is not valid JSON ({_error(err)})"
    return None


def _open_metadata_all(
    store: Path, paths: Sequence[str]
) -> dict[str, tuple[zarr.Array[Any] | None, str | None]]:
    """Each array of ``paths`` opened from its own metadata, or the reason it cannot be (all
    opened in one trip to zarr's event loop: opening them one by one cost most of an
    ``open_run``)."""
    out: dict[str, tuple[zarr.Array[Any] | None, str | None]] = {}
    for path in paths:
        problem = _metadata_file_problem(store, path)
        if problem is not None:
            out[path] = (None, problem)
    readable = [p for p in paths if p not in out]
    for path, arr in zip(readable, zarr_io.open_arrays(as_path(store), readable), strict=True):
        if isinstance(arr, Exception):  # zarr's own errors for metadata it cannot parse
            out[path] = (None, f"zarr.json cannot be read by zarr ({_error(arr)})")
        else:
            out[path] = (arr, None)
    return out


def _consolidated(store: Path) -> tuple[dict[str, Any] | None, str | None]:
    """The consolidated metadata readers use (path -> metadata), or why it cannot be read.
    ``({}, None)`` when the store has none (readers then use every array's own)."""
    import json

    try:
        root = json.loads((as_path(store) / "zarr.json").read_text())
    except (OSError, ValueError, UnicodeDecodeError) as err:
        return None, f"zarr.json cannot be read ({_error(err)})"
    if not isinstance(root, dict) or root.get("consolidated_metadata") is None:
        return {}, None
    try:
        zarr_io.quiet_consolidated_notice()
        g = zarr.open_group(zarr_store(store, read_only=True), mode="r", use_consolidated=True)
        cm = g.metadata.consolidated_metadata
        return (dict(cm.flattened_metadata) if cm is not None else {}), None
    except Exception as err:
        return None, f"consolidated metadata cannot be read ({_error(err)})"


def _metadata_damage(
    path: str,
    opened: tuple[zarr.Array[Any] | None, str | None],
    recorded: Mapping[str, Mapping[str, str]],
    consolidated: Mapping[str, Any],
) -> list[LayoutDamage]:
    """The damage to one array's own metadata and its consolidated copy."""
    arr, problem = opened
    want = recorded["metadata"][path]
    if arr is None:
        return [LayoutDamage(path, f"metadata {problem}")]
    out: list[LayoutDamage] = []
    if _array_metadata_digest(arr) != want:
        out.append(LayoutDamage(path, "metadata (zarr.json) differs from the one recorded"))
    if consolidated:
        copy = consolidated.get(path)
        if copy is None:
            out.append(LayoutDamage(path, "missing from the consolidated metadata"))
        elif _digest(copy.to_dict()) != want:
            out.append(LayoutDamage(path, "consolidated metadata differs from the one recorded"))
    return out


def _values_damage(
    store: Path, path: str, arr: zarr.Array[Any], values: np.ndarray | Exception, want: str
) -> list[LayoutDamage]:
    """The damage to one written-once array's values (``values``: as read, or why they could
    not be)."""
    if isinstance(values, Exception):
        return [LayoutDamage(path, f"values cannot be decoded ({_error(values)})")]
    if _values_digest(values) == want:
        return []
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
    return [LayoutDamage(path, what)]


def _arrays_damage(
    store: Path,
    paths: Sequence[str],
    recorded: Mapping[str, Mapping[str, str]],
    consolidated: Mapping[str, Any],
) -> list[LayoutDamage]:
    """:func:`verify_array_layout` of each of ``paths``, in that order, with the arrays opened
    and their written-once values read in one trip to zarr's event loop each."""
    opened = _open_metadata_all(store, paths)
    damage = {p: _metadata_damage(p, opened[p], recorded, consolidated) for p in paths}
    # (values only of arrays whose metadata is intact: changed metadata may make a read huge)
    to_read = [p for p in paths if p in recorded["values"] and not damage[p]]
    arrays = [opened[p][0] for p in to_read]
    assert all(a is not None for a in arrays)  # (intact metadata: opened)
    readable = [a for a in arrays if a is not None]
    for path, arr, values in zip(to_read, readable, zarr_io.read_arrays(readable), strict=True):
        damage[path] = _values_damage(store, path, arr, values, recorded["values"][path])
    return [d for p in paths for d in damage[p]]


def verify_array_layout(
    store: Path,
    path: str,
    recorded: Mapping[str, Mapping[str, str]],
    consolidated: Mapping[str, Any],
) -> list[LayoutDamage]:
    """Check one recorded array: its own metadata, its consolidated copy, its written-once
    values (independent of every other array, so arrays can be checked in parallel)."""
    return _arrays_damage(store, [path], recorded, consolidated)


def verify_layout(
    store: Path, recorded: Mapping[str, Mapping[str, str]] | None = None
) -> list[LayoutDamage] | None:
    """Every array's metadata (its own and the consolidated copy), written-once values and the
    groups' attributes against the checksums recorded with the template (or against
    ``recorded``: those of a fresh template of the same spec and code, for a store whose own
    record is missing or damaged); None when there is none to check against (a store created
    before the record, or without it: :func:`pipeline.store.integrity.records.missing_records`
    tells which). Arrays added since are named too."""
    store = as_path(store)
    if recorded is None:
        try:
            recorded = recorded_layout(store)
        except ValueError as err:  # the record itself was changed
            what = f"cannot be read ({_error(err)})"
            return [LayoutDamage(f"{GROUP} attribute {LAYOUT_ATTR!r}", what)]
    if recorded is None:
        return None
    consolidated, problem = _consolidated(store)
    out: list[LayoutDamage] = []
    if consolidated is None:
        out.append(LayoutDamage("zarr.json", str(problem)))
        consolidated = {}
    out += _arrays_damage(store, sorted(recorded["metadata"]), recorded, consolidated)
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
