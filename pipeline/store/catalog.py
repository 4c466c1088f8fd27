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
        raise CatalogError(f"{path}: not valid TOML ({err}); fix or remove this entry") from None
    except UnicodeDecodeError:
        raise CatalogError(f"{path}: not UTF-8 text; fix or remove this entry") from None
    missing = [f for f in FIELDS if f not in data]
    if missing:
        raise CatalogError(f"{path}: missing keys {', '.join(missing)}; fix or remove this entry")
    return CatalogEntry(**{f: str(data[f]) for f in FIELDS})


def write_entry(entry: CatalogEntry, directory: str | os.PathLike | None = None) -> Path:
    """Write (atomically replace) the entry of ``entry.name``."""
    path = entry_path(entry.name, directory)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        tmp.write_text(entry.to_toml())
        os.replace(tmp, path)
    except BaseException:  # a full disk: leave the old entry, not a temporary file
        tmp.unlink(missing_ok=True)
        raise
    return path


def check_writable(directory: str | os.PathLike | None = None) -> None:
    """Raise OSError (naming the directory) unless entries can be written into the catalog,
    so that a run fails before it creates anything rather than after."""
    d = catalog_dir(directory)
    d.mkdir(parents=True, exist_ok=True)
    probe = d / f".write-probe-{os.getpid()}"
    probe.write_text("")
    probe.unlink()


def list_entries(directory: str | os.PathLike | None = None) -> list[CatalogEntry]:
    """The readable entries (a broken file is skipped here; :func:`scan_entries` names it)."""
    return scan_entries(directory)[0]


def scan_entries(
    directory: str | os.PathLike | None = None,
) -> tuple[list[CatalogEntry], list[tuple[Path, str]]]:
    """``(readable entries, [(path, why unreadable), ...])`` of the catalog directory."""
    d = catalog_dir(directory)
    if not d.is_dir():
        return [], []
    out, broken = [], []
    for p in sorted(d.glob("*.toml")):
        try:
            out.append(read_entry(p.stem, d))
        except CatalogError as err:
            broken.append((p, str(err).removeprefix(f"{p}: ")))
        except (OSError, UnicodeDecodeError) as err:
            broken.append((p, f"cannot read: {err}"))
    return out, broken


def resolve_store(name_or_path: str, directory: str | os.PathLike | None = None) -> Path:
    """A store path from a path to a ``.zarr`` directory or a catalog name."""
    p = Path(name_or_path)
    if p.is_dir() and (p / "zarr.json").exists():
        return p
    return Path(read_entry(name_or_path, directory).store)


def open_run(
    name_or_path: str, catalog_dir: str | os.PathLike | None = None, verify: bool = True
) -> xr.DataTree:
    """Open a run lazily as an ``xarray.DataTree`` (dask-backed arrays).

    With ``verify`` (default) the completed regions of the ``imf`` group are first checked
    against their checksums (small: the results, not the cube; ``cascade verify`` checks
    everything), and a damaged run raises :class:`~pipeline.store.integrity.DamagedRunError`
    naming the regions.
    """
    import xarray as xr

    from pipeline.store import integrity

    store = resolve_store(name_or_path, catalog_dir)
    if verify:
        integrity.raise_if_imf_damaged(store)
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
