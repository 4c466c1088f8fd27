"""The runs behind ``cascade paper`` (docs/paper.md): the two shipped paper sweeps, each reused
from the catalog when a complete run of exactly that spec is registered there, else run now.

Drawing the figures and checking the claims is :mod:`pipeline.figures.paper`'s job; this module
only makes sure both runs exist.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from pipeline.store.reader import RunReader
    from pipeline.sweep.events import Progress
    from pipeline.sweep.spec import SweepSpec

PAPER_SWEEPS: tuple[tuple[str, str], ...] = (
    ("inner", "paper-inner.toml"),
    ("outer", "paper-outer.toml"),
)
"""``(role, spec file)`` of each paper sweep, in the order they are checked and run."""


class MissingPaperSweepError(FileNotFoundError):
    """A paper sweep's spec file is not in the sweeps directory (``file``: its name)."""

    def __init__(self, directory: Path, file: str) -> None:
        super().__init__(f"{directory}: no {file} there")
        self.directory = directory
        self.file = file


def load_paper_specs(sweeps: str | os.PathLike[str]) -> dict[str, SweepSpec]:
    """Every paper sweep's validated spec by role (``inner``, ``outer``) from the directory
    ``sweeps``, all of them read before anything runs.

    Raises :class:`MissingPaperSweepError` for the first spec file that is missing, and
    :class:`pipeline.sweep.spec.SpecError` for one that is invalid, in :data:`PAPER_SWEEPS`'
    order.
    """
    from pipeline.sweep.spec import load_spec

    directory = Path(sweeps)
    specs = {}
    for role, file in PAPER_SWEEPS:
        if not (directory / file).is_file():
            raise MissingPaperSweepError(directory, file)
        specs[role] = load_spec(directory / file)
    return specs


def reusable_run(spec: SweepSpec, catalog_dir: str | Path | None) -> RunReader | None:
    """A complete run of exactly ``spec`` (same name, same spec hash) registered in the catalog,
    or ``None`` when there is none (no entry, an unfinished or missing store, another spec)."""
    from pipeline.store.reader import RunReadError, open_reader

    try:
        reader = open_reader(spec.name, catalog_dir)
    except RunReadError:
        return None
    return reader if reader.provenance()["spec_hash"] == spec.spec_hash else None


@dataclass(frozen=True)
class PaperRun:
    """One paper sweep's run: its reader, where it is, and whether it was computed now."""

    reader: RunReader
    store: Path
    computed_s: float | None  # wall seconds of the run computed now; None: reused

    @property
    def reused(self) -> bool:
        return self.computed_s is None


def run_or_reuse(
    spec: SweepSpec,
    store_dir: str | os.PathLike[str],
    *,
    catalog_dir: str | Path | None = None,
    progress: Progress | None = None,
    before_running: Callable[[SweepSpec], None] | None = None,
) -> PaperRun:
    """The run of ``spec``: :func:`reusable_run` if the catalog has one, else a run into
    ``store_dir/<name>.zarr`` (registered in the catalog) with
    :func:`pipeline.sweep.runner.run_sweep` with its default cluster settings, which reports
    to ``progress``. ``before_running(spec)`` is called just before a run starts, never when one is
    reused."""
    reader = reusable_run(spec, catalog_dir)
    if reader is not None:
        return PaperRun(reader=reader, store=reader.store, computed_s=None)
    from pipeline.store.reader import open_reader
    from pipeline.sweep.runner import run_sweep

    if before_running is not None:
        before_running(spec)
    report = run_sweep(spec, Path(store_dir), catalog_dir=catalog_dir, progress=progress)
    return PaperRun(reader=open_reader(report.store), store=report.store, computed_s=report.wall_s)
