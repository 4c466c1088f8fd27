"""A run's store: creation, provenance, identity check and status (docs/variables.md#layout).

The root group's attributes hold the canonical spec, its hash, the package version, the git
revision, library versions, the seed, timestamps, the status and ``code_versions``: every code
version (package version, git revision, hash of the ``pipeline`` sources) that wrote to the store.
A store is only ever reused by the spec that created it, and resumed only by a code version it
records (or, when asked, by a new one that is then recorded too): anything else raises
:class:`RunStoreError` and leaves it untouched.
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

# The code's provenance lives on the ground floor (pipeline.provenance): import it from there.
import pipeline.provenance as _provenance
from pipeline.model.parameters import DEFAULT_PARAMETERS, ModelParameters
from pipeline.store import zarr_io
from pipeline.store.location import as_path, zarr_store
from pipeline.store.vocabulary import (
    INTEGRITY_RECORDS_ATTR,
    SPEC_ATTR,
    SPEC_HASH_ATTR,
    ST_L_DIM,
    STATUS_ATTR,
)

log = logging.getLogger(__name__)


class RunStoreError(RuntimeError):
    """A store cannot be used for this run (it belongs to another spec, or is not a run)."""


def utc_now(*, microseconds: bool = False) -> str:
    """The time now in UTC, ISO 8601 (``2026-12-25T08:41:07Z``; with ``microseconds``,
    ``2026-12-25T08:41:07.123456Z``)."""
    form = "%Y-%m-%dT%H:%M:%S.%fZ" if microseconds else "%Y-%m-%dT%H:%M:%SZ"
    return _dt.datetime.now(_dt.UTC).strftime(form)


def describe_code_version(v: dict[str, Any]) -> str:
    return (
        f"{v.get('package_version', '?')} (git {str(v.get('git_revision', '?'))[:19]}, "
        f"sources {str(v.get('source_hash', '?'))[:12]})"
    )


def engine_version_of(v: dict[str, Any]) -> str:
    return f"{v.get('package_version', '?')}+src.{str(v.get('source_hash', '?'))[:16]}"


def recorded_code_versions(attrs: dict[str, Any]) -> list[dict[str, Any]]:
    """The code versions a store records (stores older than the record: the creating one)."""
    if "code_versions" in attrs:
        return list(json.loads(attrs["code_versions"]))
    return [
        {
            "package_version": attrs.get("package_version", "?"),
            "git_revision": attrs.get("git_revision", "?"),
        }
    ]


def _same_version(recorded: dict[str, Any], current: dict[str, Any]) -> bool:
    return all(recorded[k] == current[k] for k in current if k in recorded)


def check_code_version(
    store: Path, attrs: dict[str, Any], allow_mixed: bool
) -> list[dict[str, Any]]:
    """Refuse to resume ``store`` with code it does not record, unless ``allow_mixed``.

    Returns the versions the store records after this call (the current one appended when it
    was new and ``allow_mixed``); nothing is written when refusing.
    """
    versions = recorded_code_versions(attrs)
    current = _provenance.code_version()
    if any(_same_version(v, current) for v in versions):
        return versions
    if not allow_mixed:
        raise RunStoreError(
            f"{store} was written by code version {describe_code_version(versions[-1])}, this is "
            f"{describe_code_version(current)}; refusing to mix results of two code versions "
            "in one run. Run it with the code that started it, use another --store, or pass "
            "--allow-mixed-versions to record both"
        )
    versions.append(dict(current))
    root = zarr_io.open_root(as_path(store), mode="r+")
    root.attrs["code_versions"] = json.dumps(versions, sort_keys=True)
    # (writing a root attribute drops the consolidated copy; a complete run that is found
    # intact is not written again, and its readers need that copy)
    zarr_io.consolidate(as_path(store))
    return versions


def provenance(
    spec_toml: str,
    spec_hash: str,
    name: str,
    seed: int | None,
    *,
    model: ModelParameters = DEFAULT_PARAMETERS,
) -> dict[str, Any]:
    """Root attributes of a new run. ``model_parameters`` is the JSON of every model parameter
    the run used (defaults included), also when the spec has no ``[model]`` table;
    ``integrity_records`` declares the records this code writes with the template (a store
    that lacks one of them is damaged, not older: :mod:`pipeline.store.integrity.records`)."""
    from pipeline.store.integrity.records import declaration

    return {
        "name": name,
        SPEC_ATTR: spec_toml,
        SPEC_HASH_ATTR: spec_hash,
        "package_version": _provenance.package_version(),
        "git_revision": _provenance.git_revision(),
        "code_versions": json.dumps([_provenance.code_version()], sort_keys=True),
        "library_versions": json.dumps(_provenance.library_versions(), sort_keys=True),
        "seed": -1 if seed is None else int(seed),
        "model_parameters": json.dumps(model.as_dict()),
        # to the microsecond: `catalog rm` takes the creation time, with the spec hash, as the
        # proof that a store is the run its entry registered, and two stores of one spec created
        # within a second must not pass for each other
        "created": utc_now(microseconds=True),
        "finished": "",
        STATUS_ATTR: "created",
        "title": f"cascade-model run {name}",
        "references": "Hartlep & Cuzzi 2020, ApJ 892:120",
        INTEGRITY_RECORDS_ATTR: declaration(),
    }


def read_attrs(store: Path) -> dict[str, Any]:
    """The root attributes of a run store (raises RunStoreError if it is not one)."""
    store = as_path(store)
    if not (store / "zarr.json").exists():
        raise RunStoreError(f"{store}: not a zarr store (no zarr.json)")
    try:
        attrs = dict(zarr_io.open_root(store, mode="r").attrs)
    except (ValueError, TypeError, KeyError) as err:  # truncated or invalid JSON, bad fields
        raise RunStoreError(
            f"{store / 'zarr.json'}: the run's metadata cannot be read ({type(err).__name__}: "
            f"{' '.join(str(err).split())[:200]})"
        ) from None
    if SPEC_HASH_ATTR not in attrs:
        raise RunStoreError(f"{store}: zarr store without a run's spec_hash attribute")
    return attrs


def check_same_spec(store: Path, spec_hash: str) -> dict[str, Any]:
    """Refuse a store created by another spec; return its attributes otherwise."""
    attrs = read_attrs(store)
    if attrs[SPEC_HASH_ATTR] != spec_hash:
        raise RunStoreError(
            f"{store} holds run {attrs.get('name', '?')!r} of a different spec "
            f"(hash {attrs['spec_hash'][:12]}, this spec {spec_hash[:12]}); refusing to touch it. "
            "Give the sweep another name or use another --store directory."
        )
    return attrs


def create_root(store: Path, attrs: dict[str, Any]) -> None:
    """Create the root group with the run's provenance (fails if the path exists)."""
    import zarr

    store = as_path(store)
    if store.exists():
        raise RunStoreError(f"{store} already exists")
    store.parent.mkdir(parents=True, exist_ok=True)
    root = zarr.open_group(zarr_store(store), mode="w-", zarr_format=3)
    root.attrs.update(attrs)


CUBE_SOURCES_ATTR = "cube_copied_from"


def record_cube_source(store: Path, source: str, spec_hash: str, St_L: Sequence[float]) -> None:
    """Record in the provenance that the cube regions of ``St_L`` were copied from ``source``
    (a run with the same cube identity, ``spec_hash`` its identity) instead of solved."""
    root = zarr_io.open_root(as_path(store), mode="r+")
    existing = root.attrs.get(CUBE_SOURCES_ATTR)
    sources = list(existing) if isinstance(existing, list) else []
    sources.append(
        {
            "store": str(source),
            "spec_hash": spec_hash,
            ST_L_DIM: [float(s) for s in St_L],
            "at": utc_now(),
        }
    )
    root.attrs[CUBE_SOURCES_ATTR] = sources


def set_status(store: Path, status: str, finished: bool = False) -> None:
    root = zarr_io.open_root(as_path(store), mode="r+")
    update = {STATUS_ATTR: status}
    if finished:
        update["finished"] = utc_now()
    root.attrs.update(update)
    zarr_io.consolidate(as_path(store))  # plain xarray readers see the status as it is
