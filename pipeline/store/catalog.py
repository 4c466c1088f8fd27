"""The run catalog: one small TOML file per sweep name, ``CATALOG/<name>.toml``.

An entry names the sweep (``name``, ``spec_hash``, ``method``) and lists every store that sweep
was run into, one ``[[runs]]`` table each (``store`` as an absolute path, ``status``,
``created``, ``finished``, ``package_version``), in the order they were first registered. Running
the spec into another ``--store`` adds a run; it never repoints the entry. Entries written before
this format (one ``store`` with its fields at the top level) are read as a single run and
rewritten in the list form the next time that sweep is registered.

Which directory is the catalog (:func:`catalog_dir`, docs/user-guide.md#catalog-location):
``--catalog DIR`` when given, else ``$CASCADE_CATALOG``, else the nearest ``catalog/`` directory
of this project found walking up from the current directory (:func:`find_project_catalog`),
else ``./catalog`` (created by the first run).
"""

from __future__ import annotations

import difflib
import logging
import os
import re
import tomllib
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pipeline.store import atomic
from pipeline.store.location import as_path

if TYPE_CHECKING:
    import xarray as xr

log = logging.getLogger(__name__)

ENV_VAR = "CASCADE_CATALOG"

#: A run's name in the catalog: what a spec's ``name`` may be (one file name in the catalog
#: directory: no ``/``, no leading ``.``, so no ``..`` and no absolute path).
NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*\Z")
#: As a spec's name (pipeline.sweep.spec.types.NAME_MAX_LENGTH: the store layer does not import
#: the spec's): longer is no run's name, and no file system's file name either.
NAME_MAX_LENGTH = 128


class CatalogError(RuntimeError):
    """A catalog entry is missing, malformed or conflicts with a run."""


class UnknownRunError(CatalogError):
    """No entry of that name in the catalog; the message names the catalog's path once, the
    runs it holds and the closest name (:func:`unknown_run_text`)."""


class IncompleteRunError(CatalogError):
    """A run is not complete (``pipeline.open_run`` without ``allow_incomplete=True``)."""


def _quote(value: object) -> str:
    return '"' + str(value).replace("\\", "\\\\").replace('"', '\\"') + '"'


@dataclass(frozen=True)
class CatalogRun:
    """One store a sweep was run into."""

    store: str
    status: str
    created: str
    finished: str
    package_version: str


RUN_FIELDS = tuple(f.name for f in fields(CatalogRun))
ENTRY_FIELDS = ("name", "spec_hash", "method")


@dataclass(frozen=True)
class CatalogEntry:
    """A sweep's entry: its identity and every store it was run into (registration order)."""

    name: str
    spec_hash: str
    method: str
    runs: tuple[CatalogRun, ...]

    @property
    def latest(self) -> CatalogRun:
        """The run registered last (the entry has at least one)."""
        return self.runs[-1]

    @property
    def store(self) -> str:
        """The store of :attr:`latest` (single-store readers; see :attr:`runs` for all)."""
        return self.latest.store

    @property
    def status(self) -> str:
        return self.latest.status

    def run_in(self, store: str | os.PathLike[str]) -> CatalogRun | None:
        """The run registered for ``store`` (an absolute path), or None."""
        return next((r for r in self.runs if r.store == str(store)), None)

    def with_run(self, run: CatalogRun) -> CatalogEntry:
        """This entry with ``run`` updated in place (same store) or appended (a new store)."""
        runs = list(self.runs)
        for k, r in enumerate(runs):
            if r.store == run.store:
                runs[k] = run
                break
        else:
            runs.append(run)
        return replace(self, runs=tuple(runs))

    def to_toml(self) -> str:
        lines = [f"{ENTRY_HEADER} (written by `cascade run`)"]
        lines += [f"{k} = {_quote(getattr(self, k))}" for k in ENTRY_FIELDS]
        for run in self.runs:
            lines += ["", "[[runs]]"]
            lines += [f"{k} = {_quote(getattr(run, k))}" for k in RUN_FIELDS]
        return "\n".join(lines) + "\n"


#: The first line of every entry :meth:`CatalogEntry.to_toml` writes.
ENTRY_HEADER = "# cascade-pipeline run catalog entry"

#: The ``[project] name`` of this project's ``pyproject.toml``.
PROJECT_NAME = "cascade-pipeline"


def catalog_dir(explicit: str | os.PathLike[str] | None = None) -> Path:
    """The catalog directory: ``explicit`` (``--catalog DIR``), else ``$CASCADE_CATALOG``, else
    the project's catalog found from the current directory upward
    (:func:`find_project_catalog`), else ``catalog`` in the current directory."""
    if explicit is not None:
        return Path(explicit)
    env = os.environ.get(ENV_VAR)
    if env:
        return Path(env)
    try:
        here = Path.cwd()
    except OSError:  # the current directory was removed: only the relative default is left
        return Path("catalog")
    found = find_project_catalog(here)
    return found if found is not None else Path("catalog")


def find_project_catalog(start: Path) -> Path | None:
    """The nearest ``D/catalog`` of ``start`` or one of its parents that belongs to this
    project, or None. It belongs when it is a directory and either holds a catalog entry (a
    ``*.toml`` that :meth:`CatalogEntry.to_toml` wrote, :func:`holds_entries`) or sits beside
    this project's ``pyproject.toml`` (``name = "cascade-pipeline"``, the checkout where
    ``make demo`` runs). An unrelated ``catalog/`` folder is neither and is passed over."""
    for d in (start, *start.parents):
        candidate = d / "catalog"
        if candidate.is_dir() and (holds_entries(candidate) or _is_project_root(d)):
            return candidate
    return None


def holds_entries(directory: Path) -> bool:
    """Whether ``directory`` has a ``*.toml`` beginning with :data:`ENTRY_HEADER` (reads the
    first line of each ``*.toml`` until one does)."""
    try:
        files = sorted(directory.glob("*.toml"))
    except OSError:
        return False
    for p in files:
        try:
            with p.open("rb") as f:
                if f.read(len(ENTRY_HEADER)) == ENTRY_HEADER.encode():
                    return True
        except OSError:
            continue
    return False


def _is_project_root(d: Path) -> bool:
    """Whether ``d/pyproject.toml`` is this project's (its ``[project] name``)."""
    try:
        data = tomllib.loads((d / "pyproject.toml").read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False
    project = data.get("project")
    return isinstance(project, dict) and project.get("name") == PROJECT_NAME


def registered_names(directory: str | os.PathLike[str] | None = None) -> list[str]:
    """The names of the entries in the catalog (their file names; unread), sorted."""
    d = catalog_dir(directory)
    try:
        return sorted(p.stem for p in d.glob("*.toml") if NAME_RE.match(p.stem))
    except OSError:
        return []


def unknown_run_text(name: str, directory: str | os.PathLike[str] | None = None) -> str:
    """``the catalog /abs/catalog (runs: a, b); did you mean 'a'?``: what is said about a run
    name the catalog does not have, with the catalog's absolute path, its runs (at most 12
    named) and the closest one (:func:`difflib.get_close_matches`)."""
    where = catalog_dir(directory).absolute()
    names = registered_names(directory)
    if not names:
        return f"the catalog {where} (it has no runs; `cascade run SWEEP.toml` registers one)"
    shown = ", ".join(names[:12]) + (f", ... ({len(names) - 12} more)" if len(names) > 12 else "")
    text = f"the catalog {where} (runs: {shown})"
    close = difflib.get_close_matches(name, names, n=1)
    if close:
        text += f"; did you mean {close[0]!r}?"
    return text


def check_directory(directory: str | os.PathLike[str] | None = None) -> Path:
    """The catalog directory, refused (:class:`CatalogError`) when that path is not a directory
    (e.g. ``--catalog FILE``), before anything is created."""
    d = catalog_dir(directory)
    if d.exists() and not d.is_dir():
        raise CatalogError(f"{d}: the catalog must be a directory (--catalog DIR), this is a file")
    return d


def check_name(name: str) -> str:
    """``name`` if it can name a run in the catalog (as a spec's ``name``), else CatalogError:
    a name never leaves the catalog directory (``../other/run``, ``/abs``, ``a/b`` refused)."""
    if not isinstance(name, str) or not NAME_RE.match(name):
        shown = repr(name) if len(repr(name)) <= 80 else repr(name)[:77] + "..."
        raise CatalogError(
            f"{shown} is not a run name (letters, digits, '_', '.', '-', starting with a letter "
            "or digit; no '/'); give a catalog name or the path of a .zarr store"
        )
    if len(name) > NAME_MAX_LENGTH:
        raise CatalogError(
            f"{name[:40]!r}... ({len(name)} characters) is not a run name: a run's name is at "
            f"most {NAME_MAX_LENGTH} characters"
        )
    return name


def entry_path(name: str, directory: str | os.PathLike[str] | None = None) -> Path:
    return check_directory(directory) / f"{check_name(name)}.toml"


def _missing(table: dict[str, Any], keys: tuple[str, ...]) -> list[str]:
    return [k for k in keys if k not in table]


def _not_text(table: dict[str, Any], keys: tuple[str, ...], prefix: str) -> list[str]:
    """``"KEY is a TYPE"`` for each of ``keys`` whose value in ``table`` is not a string."""
    return [
        f"{prefix}{k} is {'an' if type(table[k]).__name__[0] in 'aeiou' else 'a'} "
        f"{type(table[k]).__name__} ({table[k]!r:.40})"
        for k in keys
        if not isinstance(table[k], str)
    ]


def parse_entry(text: str, where: str) -> CatalogEntry:
    """An entry from its TOML text: the list form, or an older single-store entry."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise CatalogError(f"{where}: not valid TOML ({err}); fix or remove this entry") from None
    missing = _missing(data, ENTRY_FIELDS)
    if "runs" in data:
        tables = data["runs"]
        if (
            not isinstance(tables, list)
            or not tables
            or not all(isinstance(x, dict) for x in tables)
        ):
            raise CatalogError(
                f"{where}: runs must be a non-empty list of [[runs]] tables; fix or remove this "
                "entry"
            )
    else:  # an entry written before stores were listed: one run, its fields at the top level
        tables = [data]
    for k, table in enumerate(tables):
        missing += [f"runs[{k}].{m}" if "runs" in data else m for m in _missing(table, RUN_FIELDS)]
    if missing:
        raise CatalogError(f"{where}: missing keys {', '.join(missing)}; fix or remove this entry")
    # every field is a string (`cascade run` writes them quoted): `store = 5` or a table
    # is a hand-edited entry, not one to list as valid or to delete files by
    wrong = _not_text(data, ENTRY_FIELDS, "")
    for k, table in enumerate(tables):
        wrong += _not_text(table, RUN_FIELDS, f"runs[{k}]." if "runs" in data else "")
    if wrong:
        raise CatalogError(
            f"{where}: {', '.join(wrong)}: must be quoted strings; fix or remove this entry"
        )
    runs = tuple(CatalogRun(**{f: str(t[f]) for f in RUN_FIELDS}) for t in tables)
    return CatalogEntry(**{f: str(data[f]) for f in ENTRY_FIELDS}, runs=runs)


def read_entry(name: str, directory: str | os.PathLike[str] | None = None) -> CatalogEntry:
    path = entry_path(name, directory)
    if not path.exists():
        raise UnknownRunError(f"no run named {name!r} in {unknown_run_text(name, directory)}")
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise CatalogError(f"{path}: not UTF-8 text; fix or remove this entry") from None
    return parse_entry(text, str(path))


def write_entry(entry: CatalogEntry, directory: str | os.PathLike[str] | None = None) -> Path:
    """Write (atomically replace) the entry of ``entry.name``."""
    path = entry_path(entry.name, directory)
    path.parent.mkdir(parents=True, exist_ok=True)
    # (a full disk leaves the old entry and no temporary file; the error names the entry)
    return atomic.write_atomically(path, entry.to_toml())


def register_run(
    name: str,
    spec_hash: str,
    method: str,
    run: CatalogRun,
    directory: str | os.PathLike[str] | None = None,
) -> CatalogEntry:
    """Record ``run`` in the entry of ``name`` (creating it), keeping every other store listed.

    Refuses (:class:`CatalogError`) an entry registered for another spec: a sweep's name is
    its identity in the catalog.
    """
    path = entry_path(name, directory)
    if path.exists():
        entry = read_entry(name, directory)
        if entry.spec_hash != spec_hash:
            raise CatalogError(
                f"{path}: registered for another spec (hash {entry.spec_hash[:12]}, "
                f"this spec {spec_hash[:12]})"
            )
        entry = entry.with_run(run)
    else:
        entry = CatalogEntry(name, spec_hash, method, (run,))
    write_entry(entry, directory)
    return entry


def check_writable(directory: str | os.PathLike[str] | None = None) -> None:
    """Raise OSError (naming the directory) unless entries can be written into the catalog,
    so that a run fails before it creates anything rather than after."""
    d = check_directory(directory)
    if not d.exists():
        # creates nothing (a run refused later, e.g. by an unreachable cluster, must leave no
        # catalog directory behind): the nearest existing parent must let it be created
        # so the directories are made (an unwritable parent raises what mkdir raises) and
        # removed again, deepest first
        missing = []
        p = d
        while not p.exists() and p != p.parent:
            missing.append(p)
            p = p.parent
        made = []
        try:
            for m in reversed(missing):
                m.mkdir()
                made.append(m)
        finally:
            for m in reversed(made):
                m.rmdir()
        return
    probe = d / f".write-probe-{os.getpid()}"
    probe.write_text("")
    probe.unlink()


def list_entries(directory: str | os.PathLike[str] | None = None) -> list[CatalogEntry]:
    """The readable entries (a broken file is skipped here; :func:`scan_entries` names it)."""
    return scan_entries(directory)[0]


def scan_entries(
    directory: str | os.PathLike[str] | None = None,
) -> tuple[list[CatalogEntry], list[tuple[Path, str]]]:
    """``(readable entries, [(path, why unreadable), ...])`` of the catalog directory."""
    d = check_directory(directory)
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


def _is_store(path: Path) -> bool:
    try:
        return path.is_dir() and (path / "zarr.json").exists()
    except OSError:  # a name too long for a file name: no store, so maybe a catalog name
        return False


def resolve_store(name_or_path: str, directory: str | os.PathLike[str] | None = None) -> Path:
    """A store path from a path to a ``.zarr`` directory or a catalog name.

    For a name with several stores: the complete run that finished last; if none is complete,
    the run registered last (:func:`open_run` then says what is missing).
    """
    p = as_path(name_or_path)
    if _is_store(p):
        return p
    entry = read_entry(name_or_path, directory)
    complete = [r for r in entry.runs if r.status == "complete"]
    if complete:
        chosen = max(complete, key=lambda r: r.finished)
        if len(entry.runs) > 1:
            log.info(
                "run %r: %d stores registered, opening %s", entry.name, len(entry.runs), chosen
            )
        store = as_path(chosen.store)
    else:
        store = as_path(entry.latest.store)
    check_bound(entry, store)
    return store


def check_bound(entry: CatalogEntry, store: Path) -> None:
    """Refuse (:class:`CatalogError`, one line naming both hashes) a registered store path that
    no longer holds the entry's run: replaced by a store of another spec, or by a symbolic
    link (a run registers its store by its real path, so a link was put there afterwards). A
    store that does not exist (yet) passes: its readers say so themselves."""
    from pipeline.store import run_store

    store = as_path(store)
    if not (store.is_symlink() or _is_store(store)):
        return
    try:
        found = str(run_store.read_attrs(store)["spec_hash"])
    except (run_store.RunStoreError, OSError, ValueError) as err:
        raise CatalogError(
            f"catalog entry {entry.name!r} (spec hash {entry.spec_hash[:12]}) points at {store}, "
            f"which is not its run ({err}); refusing to open it"
        ) from None
    if found != entry.spec_hash:
        raise CatalogError(
            f"catalog entry {entry.name!r} (spec hash {entry.spec_hash[:12]}) points at {store}, "
            f"which holds spec hash {found[:12]}: the store was replaced; refusing to open it"
        )
    if store.is_symlink():
        raise CatalogError(
            f"catalog entry {entry.name!r} (spec hash {entry.spec_hash[:12]}) points at {store}, "
            f"now a symbolic link to {os.path.realpath(store)} (spec hash {found[:12]}); a run's "
            "store is registered by its real path, refusing to follow the link"
        )


def open_run(
    name_or_path: str,
    catalog_dir: str | os.PathLike[str] | None = None,
    allow_incomplete: bool = False,
    verify: bool = True,
) -> xr.DataTree:
    """Open a run lazily as an ``xarray.DataTree`` (dask-backed arrays).

    ``name_or_path`` is a catalog name (see :func:`resolve_store` for a name with several
    stores) or a store path. An incomplete run raises :class:`IncompleteRunError` naming what is
    missing; with ``allow_incomplete=True`` it is returned with a ``RuntimeWarning`` saying the
    same (unwritten regions read as fill values, docs/variables.md#unwritten).

    With ``verify`` (default) the store's records are checked first, as ``cascade verify`` and
    a resume check them (the provenance against the spec hash and its checksums, every array's
    metadata, its own and the consolidated copy, the coordinates, the completion record), then
    the completed regions of the ``imf`` group against their checksums (small: the results,
    not the cube; ``cascade verify`` checks everything); a damaged run raises
    :class:`~pipeline.store.integrity.DamagedRunError`, one line naming what differs.

    The ``cascade`` node always has ``probability``: stored by the exact method, derived as
    ``counts / n_samples`` (lazily) for Monte-Carlo (docs/variables.md#probability).

    Results written by another evaluation version than this code's (docs/thresholds.md#versions)
    are opened with a ``RuntimeWarning`` that says so and names ``cascade reevaluate``.

    The store's lock is held shared (:func:`pipeline.store.lock.acquire_shared`) from before the
    checks for as long as the returned tree lives: until ``tree.close()`` or until it is
    garbage-collected. Meanwhile ``cascade catalog rm``, ``cascade reevaluate`` and ``cascade
    run`` of that store are refused, naming this process; while a run is writing the store, it
    is opened without the lock (as a run in progress, ``allow_incomplete=True``).
    """
    from pipeline.store import imf_attrs
    from pipeline.store.reader import RunReader, RunReadError

    store = resolve_store(name_or_path, catalog_dir)
    if not _is_store(store):
        raise CatalogError(
            f"{store}: the run's store does not exist (registered as {name_or_path!r})"
        )
    try:  # the one door into a run: the recovery, the lock, the checks and the opening
        reader = RunReader(store, verify=verify)
    except RunReadError as err:
        raise CatalogError(str(err)) from None
    try:
        missing = reader.missing_parts()
        if missing:
            message = f"{store}: run is incomplete ({'; '.join(missing)})"
            if not allow_incomplete:
                raise IncompleteRunError(message + "; pass allow_incomplete=True to open it anyway")
            warnings.warn(message, RuntimeWarning, stacklevel=3)
        if reader.evaluation_outdated:
            # results of another evaluation version (docs/thresholds.md#versions): said
            warnings.warn(
                imf_attrs.outdated_message(store, reader.evaluation_version),
                RuntimeWarning,
                stacklevel=3,
            )
        tree = reader.datatree()
    except BaseException:
        reader.close()
        raise
    hold_while_alive(tree, reader)
    return tree


def hold_while_alive(tree: xr.DataTree, reader: Any) -> None:
    """Keep ``reader`` (and the store's shared lock it holds) until ``tree`` is closed or
    collected; then close it."""
    import weakref

    weakref.finalize(tree, reader.close)
    # (the closer open_datatree set, if any, still runs first; DataTree has no public getter)
    previous = getattr(tree, "_close", None)

    def close() -> None:
        try:
            if previous is not None:
                previous()
        finally:
            reader.close()

    tree.set_close(close)


# ---------------------------------------------------------------- statuses as they are now


def current_status(run: CatalogRun) -> str:
    """``run``'s recorded status, except that ``running`` without a lock holder is
    ``interrupted (process gone)`` (:func:`pipeline.store.lock.truthful_status`): the catalog
    keeps what the run last wrote, the lock says whether its process still lives."""
    from pipeline.store import lock

    return lock.truthful_status(run.status, as_path(run.store))


def evaluation_note(store: Path) -> str:
    """`` (evaluation vV: reevaluate)`` for a store whose results another evaluation version
    wrote (:data:`pipeline.model.forming.EVALUATION_VERSION`; ``cascade reevaluate`` brings them
    up to date), else ``""``, also for a missing or unreadable store."""
    from pipeline.store import imf_attrs, imf_swap

    try:
        # (a re-evaluation under way or interrupted: its state, not the version, is the news)
        pending = imf_swap.pending_note(store)
        if pending:
            return pending
        version = imf_attrs.store_evaluation_version(store)
    except Exception:  # a listing never fails on one store
        return ""
    if version is None or version == imf_attrs.EVALUATION_VERSION:
        return ""
    return f" (evaluation v{version}: reevaluate)"


def with_current_statuses(entries: Sequence[CatalogEntry]) -> list[CatalogEntry]:
    """``entries`` with each run's status as ``cascade catalog list`` shows it: its
    :func:`current_status` followed by its :func:`evaluation_note`. The entries on disk are
    not changed."""
    return [
        replace(
            e,
            runs=tuple(
                replace(r, status=current_status(r) + evaluation_note(as_path(r.store)))
                for r in e.runs
            ),
        )
        for e in entries
    ]
