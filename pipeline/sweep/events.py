"""Typed progress events of a run, for the CLI's progress lines (or any other listener)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace


@dataclass(frozen=True)
class StageCounts:
    """Tasks per progress stage: Monte-Carlo shards, St_L cubes, St_L evaluations."""

    shard: int = 0
    cascade: int = 0
    evaluate: int = 0

    def plus_one(self, stage: str) -> StageCounts:
        return replace(self, **{stage: getattr(self, stage) + 1})

    def covers(self, other: StageCounts) -> bool:
        """Every stage at least as far as in ``other``."""
        return (
            self.shard >= other.shard
            and self.cascade >= other.cascade
            and self.evaluate >= other.evaluate
        )


@dataclass(frozen=True)
class RunStarted:
    store: str
    dashboard: str | None


@dataclass(frozen=True)
class TasksSubmitted:
    totals: StageCounts  # tasks submitted per stage (finished work excluded)
    shards_on_disk: int  # shard files reused from an earlier attempt


@dataclass(frozen=True)
class TaskFinished:
    stage: str
    St_L: float
    done: StageCounts
    totals: StageCounts
    elapsed_s: float
    samples: int  # Monte-Carlo samples generated so far in this run


@dataclass(frozen=True)
class RunFinished:
    elapsed_s: float


@dataclass(frozen=True)
class WorkerJobs:
    """The run's SLURM worker jobs (``pipeline.sweep.cluster``): pending and running, from
    ``squeue``; ``waiting`` while no worker has connected yet."""

    pending: int
    running: int
    waiting: bool = False


@dataclass(frozen=True)
class PreviousRunGone:
    """The store said ``running`` but its lock was free: that run's process is gone."""

    status: str  # how it is reported: "interrupted (process gone)"


@dataclass(frozen=True)
class DamageFound:
    """Damaged regions of the store found on resume; this run recomputes them."""

    regions: tuple[str, ...]  # one description per damaged region (integrity.Damage)


ProgressEvent = (
    RunStarted
    | TasksSubmitted
    | TaskFinished
    | RunFinished
    | WorkerJobs
    | PreviousRunGone
    | DamageFound
)
Progress = Callable[[ProgressEvent], None]
