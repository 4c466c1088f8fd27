"""Helpers for tests that need a store as older code wrote it."""

from __future__ import annotations

import json
from pathlib import Path

from pipeline.store import integrity, zarr_io


def drop_manifest_attr(store: Path, attr: str) -> None:
    """Remove ``attr`` from ``integrity/zarr.json`` and from its consolidated copy."""
    for path, keys in (
        (store / "integrity" / "zarr.json", ("attributes",)),
        (store / "zarr.json", ("consolidated_metadata", "metadata", "integrity", "attributes")),
    ):
        data = json.loads(path.read_text())
        node = data
        for key in keys:  # (a root rewritten since its consolidation has no copy)
            node = node.get(key) or {}
        node.pop(attr, None)
        path.write_text(json.dumps(data))


def as_older_store(store: Path, *, layout: bool = False) -> None:
    """``store`` as code before the provenance record and the declaration of a store's records
    wrote it (with ``layout``: before the layout checksums too). Such a store cannot be told
    from one whose records were removed, and is reported as older."""
    drop_manifest_attr(store, integrity.PROVENANCE_ATTR)
    if layout:
        drop_manifest_attr(store, integrity.LAYOUT_ATTR)
    root = zarr_io.open_root(store, mode="r+")
    root.attrs.pop("integrity_records", None)
    zarr_io.consolidate(store)
