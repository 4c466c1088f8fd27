"""Cascade model of planetesimal formation by turbulent clustering (Hartlep & Cuzzi 2020).

The package is layered (DESIGN.md): ``pipeline.model`` holds the physics as pure functions,
``pipeline.store`` the on-disk formats, ``pipeline.sweep`` the spec, plan and Dask runner, and
``pipeline.cli`` the command line. Importing the package has no side effects.
"""

from __future__ import annotations

from importlib import metadata
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import xarray as xr

try:
    __version__ = metadata.version("cascade-pipeline")
except metadata.PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__", "open_run"]


def open_run(name_or_path: str, catalog_dir: str | None = None, verify: bool = True) -> xr.DataTree:
    """Open a finished (or partial) run lazily as an ``xarray.DataTree``.

    ``name_or_path`` is a run name registered in the catalog or a path to a ``RUN.zarr`` store.
    With ``verify``, the results are checked against their checksums first (a damaged run
    raises, naming the regions).
    """
    from pipeline.store.catalog import open_run as _open_run

    return _open_run(name_or_path, catalog_dir=catalog_dir, verify=verify)
