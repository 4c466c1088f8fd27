"""A run's store: creation, provenance, identity check and status (DESIGN.md store layout).

The root group's attributes hold the canonical spec, its hash, the package version, the git
revision, library versions, the seed, timestamps and the status. A store is only ever reused by
the spec that created it: opening it with another spec raises :class:`RunStoreError` and leaves
it untouched.
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
import subprocess
from importlib import metadata
from pathlib import Path

from pipeline import __version__
from pipeline.store import zarr_io

log = logging.getLogger(__name__)

LIBRARIES = ("numpy", "scipy", "numba", "dask", "distributed", "xarray", "zarr")


class RunStoreError(RuntimeError):
    """A store cannot be used for this run (it belongs to another spec, or is not a run)."""


def utc_now() -> str:
    return _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def package_version() -> str:
    """The installed package's version (``pipeline.__version__``)."""
    return __version__


def git_revision() -> str:
    """The source tree's git revision (``-dirty`` with local changes), or ``unknown``."""
    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=10
        )
        if rev.returncode != 0:
            return "unknown"
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=10,
        )
        return rev.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def library_versions() -> dict[str, str]:
    out = {}
    for lib in LIBRARIES:
        try:
            out[lib] = metadata.version(lib)
        except metadata.PackageNotFoundError:
            out[lib] = "missing"
    return out


def provenance(spec_toml: str, spec_hash: str, name: str, seed: int | None) -> dict:
    """Root attributes of a new run."""
    return {
        "name": name,
        "spec": spec_toml,
        "spec_hash": spec_hash,
        "package_version": package_version(),
        "git_revision": git_revision(),
        "library_versions": json.dumps(library_versions(), sort_keys=True),
        "seed": -1 if seed is None else int(seed),
        "created": utc_now(),
        "finished": "",
        "status": "created",
        "title": f"cascade-model run {name}",
        "references": "Hartlep & Cuzzi 2020, ApJ 892:120",
    }


def read_attrs(store: Path) -> dict:
    """The root attributes of a run store (raises RunStoreError if it is not one)."""
    store = Path(store)
    if not (store / "zarr.json").exists():
        raise RunStoreError(f"{store}: not a zarr store (no zarr.json)")
    attrs = dict(zarr_io.open_root(store, mode="r").attrs)
    if "spec_hash" not in attrs:
        raise RunStoreError(f"{store}: zarr store without a run's spec_hash attribute")
    return attrs


def check_same_spec(store: Path, spec_hash: str) -> dict:
    """Refuse a store created by another spec; return its attributes otherwise."""
    attrs = read_attrs(store)
    if attrs["spec_hash"] != spec_hash:
        raise RunStoreError(
            f"{store} holds run {attrs.get('name', '?')!r} of a different spec "
            f"(hash {attrs['spec_hash'][:12]}, this spec {spec_hash[:12]}); refusing to touch it. "
            "Give the sweep another name or use another --store directory."
        )
    return attrs


def create_root(store: Path, attrs: dict) -> None:
    """Create the root group with the run's provenance (fails if the path exists)."""
    import zarr

    store = Path(store)
    if store.exists():
        raise RunStoreError(f"{store} already exists")
    store.parent.mkdir(parents=True, exist_ok=True)
    root = zarr.open_group(str(store), mode="w-", zarr_format=3)
    root.attrs.update(attrs)


def set_status(store: Path, status: str, finished: bool = False) -> None:
    root = zarr_io.open_root(Path(store), mode="r+")
    update = {"status": status}
    if finished:
        update["finished"] = utc_now()
    root.attrs.update(update)
