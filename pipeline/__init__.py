"""Cascade model of planetesimal formation by turbulent clustering (Hartlep & Cuzzi 2020).

The package is layered (docs/README.md#layers): ``pipeline.model`` holds the physics as pure
functions, ``pipeline.store`` the on-disk formats, ``pipeline.sweep`` the spec, plan and Dask
runner, ``pipeline.analysis`` what is computed from finished runs, ``pipeline.figures`` the
figures and pages, and ``pipeline.cli`` the command line; ``pipeline.provenance`` (the version)
is the ground floor. The package root is the Python API above them (``open_run``,
``open_runs``): no module of the package imports it. Importing the package has no side effects.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pipeline.provenance import __version__

if TYPE_CHECKING:
    from collections.abc import Sequence

    import xarray as xr

__all__ = ["__version__", "open_run", "open_runs"]


def open_run(
    name_or_path: str,
    catalog_dir: str | None = None,
    allow_incomplete: bool = False,
    verify: bool = True,
) -> xr.DataTree:
    """Open a run lazily as an ``xarray.DataTree``.

    ``name_or_path`` is a run name registered in the catalog or a path to a ``RUN.zarr`` store
    (a name run into several stores opens its complete run that finished last). An incomplete
    run raises ``IncompleteRunError`` naming what is missing, unless ``allow_incomplete=True``
    (then a ``RuntimeWarning`` says it). With ``verify``, the results are checked against their
    checksums first (a damaged run raises, naming the regions). The ``cascade`` node always
    holds ``probability``, whatever the method (docs/variables.md#probability).
    """
    from pipeline.store.catalog import open_run as _open_run

    return _open_run(
        name_or_path, catalog_dir=catalog_dir, allow_incomplete=allow_incomplete, verify=verify
    )


def open_runs(
    runs: Sequence[str],
    dim: str | None = None,
    *,
    group: str = "imf",
    catalog_dir: str | None = None,
) -> xr.Dataset:
    """Stack complete runs that differ in exactly one model parameter along a new dimension.

    ``open_runs(["inner-We1", "inner-We3", "inner-We10"])`` gives the runs' ``imf`` groups as
    one lazy dataset with a ``We_star`` dimension (``dim`` renames it); runs that differ in
    more than one parameter, or in anything but ``name`` and that parameter, are refused with
    the differing keys named. See :func:`pipeline.analysis.sensitivity.open_runs`.
    """
    from pipeline.analysis.sensitivity import open_runs as _open_runs

    return _open_runs(runs, dim, group=group, catalog_dir=catalog_dir)
