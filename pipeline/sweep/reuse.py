"""Reuse of an identical exact cube from another registered run (docs/spec.md#cube-reuse).

The exact cube depends only on the cascade settings and the model parameters the engines use
(:attr:`pipeline.sweep.spec.SweepSpec.cube_identity`). Runs that differ in anything else (the
nebula grid, We*, phi_limit, rho_s, phi1_factor: a sensitivity series, say) would solve the same
cube again; instead the runner copies the regions another run has completed, and each copy is
checked plane by plane as a fresh solve is (:func:`pipeline.store.cube.copy_exact_region`).

Monte-Carlo cubes are not reused: their error estimate needs the run's own shard files, which
a finished run no longer has, and producing those is the cost of the cube anyway.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

from pipeline.store import catalog, cube, lock, run_store, zarr_io
from pipeline.sweep.spec import SweepSpec, parse_spec

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CubeSource:
    """A store holding complete regions of the same cube."""

    store: Path
    name: str  # the run's name
    spec_hash: str
    St_L: tuple[float, ...]  # the regions it can give, ascending


def find_cube_source(
    spec: SweepSpec,
    needed: set[float],
    store: Path,
    catalog_dir: str | Path | None = None,
) -> CubeSource | None:
    """The registered store that can give most of the ``needed`` exact cube regions of
    ``spec``, or ``None``. Candidates are every store of every catalog entry, other than
    ``store``, that exists, is not locked by a run in progress, was written by the same engine
    version, and whose recorded spec has ``spec``'s cube identity. Unreadable candidates are
    skipped (logged), never an error: reuse only saves time."""
    if spec.cascade.method != "exact" or not needed:
        return None
    identity = spec.cube_identity
    engine = run_store.engine_version()
    best: CubeSource | None = None
    for entry in catalog.list_entries(catalog_dir):
        for run in entry.runs:
            path = Path(run.store).resolve()
            if path == Path(store).resolve() or not (path / "zarr.json").exists():
                continue
            try:
                attrs = run_store.read_attrs(path)
                other = parse_spec(str(attrs["spec"]))
                versions = run_store.recorded_code_versions(attrs)
                if other.cube_identity != identity or lock.is_held(path):
                    continue
                if any(run_store.engine_version_of(v) != engine for v in versions):
                    continue
                have = needed & set(zarr_io.completed(path, cube.GROUP))
            except Exception as err:  # a broken candidate is only not a candidate
                log.info("not reusing the cube of %s: %s", path, err)
                continue
            if have and (best is None or len(have) > len(best.St_L)):
                best = CubeSource(
                    path, other.name, str(attrs.get("spec_hash", "")), tuple(sorted(have))
                )
    return best
