"""The run catalog: one small TOML file per registered run, ``CATALOG/<name>.toml``.

Fields: ``name``, ``store`` (absolute path), ``spec_hash``, ``status``, ``created``, ``finished``,
``package_version``, ``method``. The default catalog directory is ``$CASCADE_CATALOG`` or
``./catalog``.
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import xarray as xr

ENV_VAR = "CASCADE_CATALOG"
FIELDS = (
    "name",
    "store",
    "spec_hash",
    "status",
    "created",
    "finished",
    "package_version",
    "method",
)


class CatalogError(RuntimeError):
    """A catalog entry is missing, malformed or conflicts with a run."""


@dataclass(frozen=True)
class CatalogEntry:
    name: str
    store: str
    spec_hash: str
    status: str
    created: str
    finished: str
    package_version: str
    method: str

    def to_toml(self) -> str:
        lines = ["# cascade-pipeline run catalog entry (written by `cascade run`)"]
        for key, value in asdict(self).items():
            escaped = str(value).replace("\\", "\\\\").replace('"', '\\"')
            lines.append(f'{key} = "{escaped}"')
        return "\n".join(lines) + "\n"


def catalog_dir(explicit: str | os.PathLike | None = None) -> Path:
    if explicit is not None:
        return Path(explicit)
    return Path(os.environ.get(ENV_VAR, "catalog"))


def entry_path(name: str, directory: str | os.PathLike | None = None) -> Path:
    return catalog_dir(directory) / f"{name}.toml"


def read_entry(name: str, directory: str | os.PathLike | None = None) -> CatalogEntry:
    path = entry_path(name, directory)
    if not path.exists():
        raise CatalogError(f"{path}: no run named {name!r} in the catalog")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise CatalogError(f"{path}: not valid TOML: {err}") from None
    missing = [f for f in FIELDS if f not in data]
    if missing:
        raise CatalogError(f"{path}: missing keys {', '.join(missing)}")
    return CatalogEntry(**{f: str(data[f]) for f in FIELDS})


def write_entry(entry: CatalogEntry, directory: str | os.PathLike | None = None) -> Path:
    """Write (atomically replace) the entry of ``entry.name``."""
    path = entry_path(entry.name, directory)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(entry.to_toml())
    os.replace(tmp, path)
    return path


def list_entries(directory: str | os.PathLike | None = None) -> list[CatalogEntry]:
    d = catalog_dir(directory)
    if not d.is_dir():
        return []
    out = []
    for p in sorted(d.glob("*.toml")):
        try:
            out.append(read_entry(p.stem, d))
        except CatalogError:
            continue  # a foreign or broken file is skipped by `list`, reported by `show`
    return out


def resolve_store(name_or_path: str, directory: str | os.PathLike | None = None) -> Path:
    """A store path from a path to a ``.zarr`` directory or a catalog name."""
    p = Path(name_or_path)
    if p.is_dir() and (p / "zarr.json").exists():
        return p
    return Path(read_entry(name_or_path, directory).store)


def open_run(name_or_path: str, catalog_dir: str | os.PathLike | None = None) -> xr.DataTree:
    """Open a run lazily as an ``xarray.DataTree`` (dask-backed arrays)."""
    import xarray as xr

    store = resolve_store(name_or_path, catalog_dir)
    return xr.open_datatree(str(store), engine="zarr", chunks={})


# ---------------------------------------------------------------- removal


@dataclass(frozen=True)
class RemovalPlan:
    """What ``cascade catalog rm NAME`` would delete (paths that exist), and their size."""

    entry: CatalogEntry
    entry_file: Path
    paths: tuple[Path, ...]  # store, shard directory, leftover template; only existing ones
    nbytes: int


def _tree_bytes(path: Path) -> int:
    if path.is_file():
        return path.stat().st_size
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def plan_removal(name: str, directory: str | os.PathLike | None = None) -> RemovalPlan:
    """Check that run ``name`` may be removed and list what would go.

    Refused (:class:`CatalogError`, nothing touched) when the run is in progress (its catalog
    entry or its store's status is ``running``), or when the entry's store path holds something
    other than this run (not a run store, or a store of another spec): removal deletes only what
    provably belongs to the run. The shard directory is the store's sibling ``<name>.shards``
    (``pipeline.sweep.runner.store_paths``).
    """
    from pipeline.store import run_store

    entry = read_entry(name, directory)
    store = Path(entry.store)
    status = entry.status
    if store.exists():
        try:
            attrs = run_store.check_same_spec(store, entry.spec_hash)
        except run_store.RunStoreError as err:
            raise CatalogError(f"catalog entry {name!r} points at {store}: {err}") from None
        status = str(attrs.get("status", status))
    if "running" in (status, entry.status):
        raise CatalogError(
            f"run {name!r} is in progress (status 'running' in its catalog entry or store "
            f"{store}); wait for it to finish or stop it first. A run stopped without cleaning "
            "up (killed) is finished by running it again, which also ends this status."
        )
    base = store.name[: -len(".zarr")] if store.name.endswith(".zarr") else store.name
    candidates = (
        store,
        store.with_name(f"{base}.shards"),
        store.with_name(f".{store.name}.creating"),
    )
    paths = tuple(p for p in candidates if p.exists())
    nbytes = sum(_tree_bytes(p) for p in paths)
    return RemovalPlan(entry, entry_path(name, directory), paths, nbytes)


def remove_run(plan: RemovalPlan) -> None:
    """Delete a run's shard files, store and finally its catalog entry (see :func:`plan_removal`).

    The entry goes last, so an interrupted removal can simply be repeated.
    """
    import shutil

    for path in reversed(plan.paths):  # leftover template and shards first, the store last
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink()
    plan.entry_file.unlink(missing_ok=True)
