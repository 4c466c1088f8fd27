"""The records a store carries besides the regions' checksums, checked in one call by
``cascade verify``, by every resume and by ``open_run`` (docs/integrity-checks.md):

* **provenance**: the root attributes that say which run this is (the canonical spec, its hash,
  the name, the model parameters, the code that created it...). The canonical spec must hash
  to ``spec_hash`` (every store: ``spec_hash`` has always been the sha256 of the stored text),
  and each identity attribute must match the checksum recorded when the store was created
  (:data:`PROVENANCE_ATTR`, stores created since that record exists);
* **which records the store must have** (:func:`required_records`, the one rule): the code
  that creates a store declares in it (root attribute :data:`INTEGRITY_RECORDS_ATTR`) which
  records its template writes. A declared record that is missing is damage, not age; a store
  without the declaration was created before it existed and is reported as older;
* **the layout** (metadata and coordinates, :mod:`~pipeline.store.integrity.layout`);
* **the consolidated metadata** a complete run's readers open it with;
* **the completion record**: a store whose status is ``complete`` records every region of
  both groups complete.
"""

from __future__ import annotations

import hashlib
import json
import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.store import zarr_io
from pipeline.store.integrity.checksums import CASCADE_CHECKSUM, GROUP, DamagedRunError, _error
from pipeline.store.integrity.layout import LAYOUT_ATTR, LayoutDamage, _digest, verify_layout
from pipeline.store.location import as_path
from pipeline.store.vocabulary import (
    CASCADE_GROUP,
    COMPLETE_ATTR,
    IMF_GROUP,
    INTEGRITY_RECORDS_ATTR,
    SPEC_ATTR,
    SPEC_HASH_ATTR,
    ST_L_DIM,
    STATUS_ATTR,
)

log = logging.getLogger(__name__)

#: Attribute of the manifest group: a checksum of each identity attribute of the root group.
PROVENANCE_ATTR = "provenance_checksums"
#: The records this code writes with every new store's template (declared in the store).
MANIFEST_RECORD = "manifest"
LAYOUT_RECORD = "layout"
PROVENANCE_RECORD = "provenance"
WRITTEN_RECORDS = (MANIFEST_RECORD, LAYOUT_RECORD, PROVENANCE_RECORD)

#: The root attributes fixed when a store is created: what the provenance record covers. The
#: others change as the run goes on (status, finished, code_versions, cube_copied_from,
#: reevaluations).
IDENTITY_ATTRS = (
    "name",
    SPEC_ATTR,
    SPEC_HASH_ATTR,
    "model_parameters",
    "seed",
    "package_version",
    "git_revision",
    "library_versions",
    "created",
    "title",
    "references",
    INTEGRITY_RECORDS_ATTR,
)
#: The identity attributes a re-run rewrites from its spec (the spec's hash is the store's, so
#: they are known); the others only the run's creation could say.
DERIVED_ATTRS = frozenset({"name", SPEC_ATTR, "model_parameters", "seed", "title", "references"})

_ROOT = "zarr.json"


def _root_attrs(store: Path) -> dict[str, Any]:
    return dict(zarr_io.open_root(as_path(store), mode="r").attrs)


def _manifest_attrs(store: Path) -> dict[str, Any] | None:
    try:
        return dict(zarr_io.open_root(as_path(store), mode="r")[GROUP].attrs)
    except KeyError:
        return None


# ---------------------------------------------------------------- which records are required


def required_records(attrs: Mapping[str, Any]) -> frozenset[str]:
    """The records the code that created the store declares it writes (empty for a store
    created before the declaration existed: then nothing tells its age from damage)."""
    value = attrs.get(INTEGRITY_RECORDS_ATTR)
    if isinstance(value, str):
        try:
            value = json.loads(value)
        except ValueError:
            return frozenset(WRITTEN_RECORDS)  # (a mangled declaration: assume the most)
    if not isinstance(value, list):
        return frozenset()
    return frozenset(str(v) for v in value)


def declaration() -> str:
    """The value of :data:`INTEGRITY_RECORDS_ATTR` this code writes into a new store."""
    return json.dumps(list(WRITTEN_RECORDS))


def _has_manifest(store: Path) -> bool:
    return (as_path(store) / GROUP / CASCADE_CHECKSUM / "zarr.json").exists()


def missing_records(store: Path, attrs: Mapping[str, Any]) -> list[LayoutDamage]:
    """The declared records the store does not have (each one damage, named)."""
    required = required_records(attrs)
    manifest = _manifest_attrs(store)
    out = []
    present = {
        MANIFEST_RECORD: _has_manifest(store),
        LAYOUT_RECORD: manifest is not None and LAYOUT_ATTR in manifest,
        PROVENANCE_RECORD: manifest is not None and PROVENANCE_ATTR in manifest,
    }
    where = {
        MANIFEST_RECORD: f"{GROUP}/{CASCADE_CHECKSUM}",
        LAYOUT_RECORD: f"{GROUP} attribute {LAYOUT_ATTR!r}",
        PROVENANCE_RECORD: f"{GROUP} attribute {PROVENANCE_ATTR!r}",
    }
    for record in WRITTEN_RECORDS:
        if record in required and not present[record]:
            what = (
                f"missing, though the code that created the store writes it "
                f"({INTEGRITY_RECORDS_ATTR} = {sorted(required)}): removed, not older"
            )
            # a re-run rewrites the layout record from its template (the metadata checked
            # against it first); the checksums of the regions and of the provenance were taken
            # from what was written, which nothing rewritten now can vouch for
            out.append(LayoutDamage(where[record], what, repairable=record == LAYOUT_RECORD))
    return out


# ---------------------------------------------------------------- provenance


def provenance_checksums(attrs: Mapping[str, Any]) -> dict[str, str]:
    """A checksum of each identity attribute (absent ones as absent)."""
    return {k: _digest(attrs.get(k, None)) for k in IDENTITY_ATTRS}


def record_provenance(store: Path) -> None:
    """Record the checksums of the root's identity attributes (a new store, before it is
    consolidated)."""
    sums = provenance_checksums(_root_attrs(store))
    g = zarr_io.open_root(as_path(store), mode="r+")[GROUP]
    g.attrs[PROVENANCE_ATTR] = json.dumps(sums, sort_keys=True)


def recorded_provenance(store: Path) -> dict[str, str] | None:
    """The recorded identity checksums; None when the store has none; raises ValueError for a
    record that is not a mapping of checksums."""
    manifest = _manifest_attrs(store)
    if manifest is None or PROVENANCE_ATTR not in manifest:
        return None
    record = json.loads(str(manifest[PROVENANCE_ATTR]))
    if not isinstance(record, dict) or not all(isinstance(v, str) for v in record.values()):
        raise ValueError("not a mapping of attribute names to checksums")
    return {str(k): str(v) for k, v in record.items()}


def spec_text_hash(text: str) -> str:
    """The hash of a stored canonical spec (a run's identity: ``SweepSpec.spec_hash``)."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _attr_damage(key: str, what: str) -> LayoutDamage:
    return LayoutDamage(f"{_ROOT} attribute {key!r}", what, repairable=key in DERIVED_ATTRS)


def verify_provenance(store: Path, attrs: Mapping[str, Any] | None = None) -> list[LayoutDamage]:
    """The root's identity attributes against the spec hash and the recorded checksums.

    Every store: the stored spec must hash to ``spec_hash``. A store with the provenance record:
    every identity attribute must match its checksum, and the record must cover all of them.
    A declared record that is missing is reported by :func:`missing_records`."""
    store = as_path(store)
    attrs = _root_attrs(store) if attrs is None else attrs
    out: list[LayoutDamage] = []
    spec, want = attrs.get(SPEC_ATTR), attrs.get(SPEC_HASH_ATTR)
    if not isinstance(spec, str):
        out.append(_attr_damage(SPEC_ATTR, "missing or not text (the run's canonical spec)"))
    elif not isinstance(want, str) or spec_text_hash(spec) != want:
        got = spec_text_hash(spec)[:12]
        out.append(
            _attr_damage(
                SPEC_ATTR,
                f"the stored spec hashes to {got}, not to the store's spec_hash "
                f"{str(want)[:12]}: it is not the spec this run was made from",
            )
        )
    try:
        record = recorded_provenance(store)
    except ValueError as err:
        what = f"cannot be read ({_error(err)})"
        return [*out, LayoutDamage(f"{GROUP} attribute {PROVENANCE_ATTR!r}", what)]
    if record is None:
        return out
    uncovered = sorted(set(IDENTITY_ATTRS) - set(record))
    if uncovered:
        what = f"does not cover {', '.join(uncovered)} (the record was changed)"
        out.append(LayoutDamage(f"{GROUP} attribute {PROVENANCE_ATTR!r}", what))
    current = provenance_checksums(attrs)
    for key in IDENTITY_ATTRS:
        if key in record and record[key] != current[key]:
            if key == SPEC_ATTR and out and out[0].path.endswith(f"{SPEC_ATTR!r}"):
                continue  # (already named: it does not give the spec hash)
            what = (
                "missing, though recorded when the store was created"
                if key not in attrs
                else "differs from the one recorded when the store was created"
            )
            out.append(_attr_damage(key, what))
    return out


# ---------------------------------------------------------------- consolidated and completion


def consolidated_problem(store: Path, attrs: Mapping[str, Any]) -> LayoutDamage | None:
    """A complete run without consolidated metadata in its root ``zarr.json`` (readers such as
    ``open_run`` and plain ``xr.open_zarr`` open a complete run with it); None otherwise. (A
    run in progress may lack it for a moment: writing root attributes drops it until the next
    consolidation.)"""
    if attrs.get(STATUS_ATTR) != "complete":
        return None
    try:
        root = json.loads((as_path(store) / _ROOT).read_text())
    except (OSError, ValueError, UnicodeDecodeError) as err:
        return LayoutDamage(_ROOT, f"cannot be read ({_error(err)})")
    if not isinstance(root, dict) or root.get("consolidated_metadata") is None:
        return LayoutDamage(
            _ROOT, "no consolidated metadata (a complete run's readers open it with that copy)"
        )
    return None


def completion_problems(store: Path, attrs: Mapping[str, Any]) -> list[LayoutDamage]:
    """A store whose status is ``complete`` but whose completion record (``complete_St_L``)
    lacks regions: each group named with the ``St_L`` it lacks (a re-run computes them)."""
    if attrs.get(STATUS_ATTR) != "complete":
        return []
    out = []
    for group in (CASCADE_GROUP, IMF_GROUP):
        try:
            labels = np.asarray(
                zarr_io.open_array(as_path(store), f"{group}/{ST_L_DIM}", mode="r")[:],
                dtype=np.float64,
            )
            done = zarr_io.completed(as_path(store), group)
        except Exception as err:  # (its metadata is damaged: the layout check names it)
            log.info("%s: completion of %s not checked: %s", store, group, err)
            continue
        absent = [f"{v:g}" for v in labels if float(v) not in done]
        if absent:
            out.append(
                LayoutDamage(
                    f"{group} attribute {COMPLETE_ATTR!r}",
                    f"St_L {', '.join(absent)} not recorded complete, though the status is "
                    "'complete'",
                )
            )
    return out


# ---------------------------------------------------------------- all of them


@dataclass(frozen=True)
class RecordCheck:
    """What :func:`verify_records` found: every damaged record, in the order checked."""

    damage: tuple[LayoutDamage, ...]
    layout_recorded: bool  # False: no layout record (older, or named missing in ``damage``)
    provenance_recorded: bool  # False: no provenance record (the same)
    #: the records the store's creator declares it writes (empty: created before the
    #: declaration, so a record it lacks is older, not removed)
    declared: frozenset[str] = frozenset()

    @property
    def layout_damage(self) -> list[LayoutDamage]:
        """The damage a template rewrites (layout, consolidated metadata, a missing layout
        record), not that of the root's identity or of the completion record."""
        return [
            d
            for d in self.damage
            if not (_is_root_attr(d) or _is_provenance_record(d) or _is_completion(d))
        ]

    @property
    def provenance_damage(self) -> list[LayoutDamage]:
        """The damage to the root's identity attributes and their record."""
        return [d for d in self.damage if _is_root_attr(d) or _is_provenance_record(d)]


def _is_root_attr(d: LayoutDamage) -> bool:
    return d.path.startswith(f"{_ROOT} attribute ")


def _is_provenance_record(d: LayoutDamage) -> bool:
    return d.path.endswith(f"{PROVENANCE_ATTR!r}")


def _is_completion(d: LayoutDamage) -> bool:
    return d.path.endswith(f"{COMPLETE_ATTR!r}")


def verify_records(store: Path) -> RecordCheck:
    """Every record of the store besides the regions' checksums, read-only: the provenance,
    the records the store declares, the layout, the consolidated metadata and the completion
    record. The one check ``cascade verify`` (both levels), every resume and ``open_run``
    make, so that they agree."""
    store = as_path(store)
    attrs = _root_attrs(store)
    damage = verify_provenance(store, attrs)
    missing = missing_records(store, attrs)
    damage += missing
    layout = verify_layout(store)
    damage += layout or []
    consolidated = consolidated_problem(store, attrs)
    if consolidated is not None and not any(d.path == _ROOT for d in layout or []):
        damage.append(consolidated)
    damage += completion_problems(store, attrs)
    manifest = _manifest_attrs(store) or {}
    return RecordCheck(
        tuple(damage), layout is not None, PROVENANCE_ATTR in manifest, required_records(attrs)
    )


def raise_if_records_damaged(store: Path) -> None:
    """Raise DamagedRunError (one line) naming every damaged record of ``store``."""
    found = verify_records(store)
    if found.damage:
        raise DamagedRunError(
            f"{store}: damaged: "
            + "; ".join(d.describe() for d in found.damage)
            + ". `cascade run` of its spec rewrites what its template and spec determine (or "
            "open with verify=False)"
        )
