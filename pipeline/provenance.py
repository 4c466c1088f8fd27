"""Provenance of this process's code: package version, git revision, source hash, libraries.

The ground floor of the package (docs/README.md#layers): it imports nothing from ``pipeline``, so
every layer may import it, and the package root takes its ``__version__`` from here (nothing
imports the package root for the version). A run records these facts in its root attributes
(:func:`pipeline.store.run_store.provenance`); shard files carry :func:`engine_version`.
"""

from __future__ import annotations

import functools
import hashlib
import subprocess
from importlib import metadata
from pathlib import Path

#: The installed distribution's name (pyproject.toml).
DISTRIBUTION = "cascade-pipeline"
#: Libraries whose versions every run records (``library_versions`` root attribute).
LIBRARIES = ("numpy", "scipy", "numba", "dask", "distributed", "xarray", "zarr")

#: The ``pipeline`` package's source directory (what :func:`source_hash` hashes).
PACKAGE_DIR = Path(__file__).resolve().parent

try:
    __version__ = metadata.version(DISTRIBUTION)
except metadata.PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"


def package_version() -> str:
    """The installed package's version (``pipeline.__version__``)."""
    return __version__


def git_revision() -> str:
    """The source tree's git revision (``-dirty`` with local changes), or ``unknown``."""
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=PACKAGE_DIR,
            capture_output=True,
            text=True,
            timeout=10,
        )
        if rev.returncode != 0:
            return "unknown"
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=PACKAGE_DIR,
            capture_output=True,
            text=True,
            timeout=10,
        )
        return rev.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def source_hash(package_dir: Path | None = None) -> str:
    """sha256 over the ``pipeline`` package's Python sources (relative paths and contents).

    Detects a modified source tree whatever git says (an uncommitted edit, an installed copy).
    """
    root = Path(package_dir) if package_dir is not None else PACKAGE_DIR
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode() + b"\0")
        h.update(path.read_bytes() + b"\0")
    return h.hexdigest()


@functools.cache
def code_version() -> dict[str, str]:
    """This process's code version: package version, git revision and source hash (cached)."""
    return {
        "package_version": package_version(),
        "git_revision": git_revision(),
        "source_hash": source_hash(),
    }


@functools.cache
def engine_version() -> str:
    """The identity shard files carry: package version and source hash of the code that ran."""
    return f"{package_version()}+src.{source_hash()[:16]}"


def library_versions() -> dict[str, str]:
    """The installed version of each of :data:`LIBRARIES` (``missing`` when not installed)."""
    out = {}
    for lib in LIBRARIES:
        try:
            out[lib] = metadata.version(lib)
        except metadata.PackageNotFoundError:
            out[lib] = "missing"
    return out
