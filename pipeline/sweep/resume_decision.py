"""How a run treats the store it is given: the runner's resume decisions as pure functions of
what the store records and what the checks found (docs/integrity-checks.md).

The runner (:mod:`pipeline.sweep.runner`) reads the store and runs the checks; this module only
decides, so each rule is tested without a store or a cluster
(``tests/sweep/test_resume_decision.py``):

- a store that records every region of the plan complete, with no work directory left, is a
  *complete* run: it is checked and, when intact, left as it is (:func:`looks_complete`,
  :func:`complete_run_is_intact`);
- a status ``running`` found while this run holds the lock means its writer is gone
  (:func:`previous_run_gone`);
- a damaged region is computed again, and so is the ``imf`` region evaluated from a damaged
  cascade region (:func:`regions_to_reopen`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol

from pipeline.store.vocabulary import CASCADE_GROUP, IMF_GROUP

__all__ = [
    "DamagedRegion",
    "Reopen",
    "StoreRecord",
    "complete_run_is_intact",
    "looks_complete",
    "previous_run_gone",
    "regions_to_reopen",
]


@dataclass(frozen=True)
class StoreRecord:
    """What a store records, as the runner read it before deciding."""

    exists: bool  # the store's root zarr.json is there
    status: str | None  # the root attribute ``status`` (None: unreadable or absent)
    complete: Mapping[str, frozenset[float]] = field(default_factory=dict)  # group -> St_L
    work_dir_exists: bool = False  # the Monte-Carlo shard directory of an unfinished run


def looks_complete(wanted_St_L: Iterable[float], record: StoreRecord) -> bool:
    """Whether ``record`` is a finished run of the plan whose ``St_L`` are ``wanted_St_L``:
    status ``complete``, every region of both groups recorded complete, and no work directory
    (whose shard files a finished run has summed and deleted)."""
    if not record.exists or record.work_dir_exists or record.status != "complete":
        return False
    wanted = {float(s) for s in wanted_St_L}
    return all(
        wanted <= {float(s) for s in record.complete.get(g, frozenset())}
        for g in (CASCADE_GROUP, IMF_GROUP)
    )


def complete_run_is_intact(records_damaged: bool, region_damage: Sequence[object]) -> bool:
    """Whether a complete run is left as it is: neither its records nor any region damaged
    (otherwise the full resume reports the damage and repairs it)."""
    return not records_damaged and not region_damage


def previous_run_gone(previous_status: str) -> bool:
    """Whether the status a store held when this run took its lock says that its writer is
    gone: ``running``, written by a run that no longer holds the lock."""
    return previous_status == "running"


class DamagedRegion(Protocol):
    """What :func:`regions_to_reopen` reads of a damage record
    (:class:`pipeline.store.integrity.Damage`)."""

    @property
    def group(self) -> str: ...

    @property
    def St_L(self) -> float: ...


@dataclass(frozen=True)
class Reopen:
    """The ``St_L`` whose completion is cleared, per group, so that exactly they are computed
    again."""

    cascade: frozenset[float]
    imf: frozenset[float]

    def __bool__(self) -> bool:
        return bool(self.cascade or self.imf)


def regions_to_reopen(damage: Iterable[DamagedRegion]) -> Reopen:
    """The regions a resume computes again for ``damage`` (records with ``group`` and
    ``St_L``, :class:`pipeline.store.integrity.Damage`): each damaged region, and the ``imf``
    region of every damaged cascade region, which is evaluated from it."""
    cascade: set[float] = set()
    imf: set[float] = set()
    for d in damage:
        imf.add(float(d.St_L))
        if d.group == CASCADE_GROUP:
            cascade.add(float(d.St_L))
    return Reopen(frozenset(cascade), frozenset(imf))
