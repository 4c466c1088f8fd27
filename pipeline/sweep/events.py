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
class PhaseStarted:
    """A phase before the tasks that may take more than a second (connecting to the cluster,
    writing the store template, compiling kernels on the workers)."""

    phase: str  # "connect", "template", "compile", "check" (a complete run's resume check)
    detail: str  # what is being done, for a human


@dataclass(frozen=True)
class PhaseFinished:
    phase: str
    elapsed_s: float


@dataclass(frozen=True)
class RunStarted:
    store: str
    dashboard: str | None


@dataclass(frozen=True)
class TasksSubmitted:
    method: str  # "montecarlo" or "exact": which stages exist
    totals: StageCounts  # tasks submitted per stage (finished work excluded)
    shards_on_disk: int  # shard files reused from an earlier attempt (Monte-Carlo)


@dataclass(frozen=True)
class TaskFinished:
    stage: str
    St_L: float
    done: StageCounts
    totals: StageCounts
    elapsed_s: float  # since the tasks were submitted
    samples: int  # Monte-Carlo samples generated so far in this run
    current: str  # the earliest stage with tasks still to finish (the last one when all done)
    eta_s: float | None  # remaining time of ``current``, None until it can be estimated


def current_stage(done: StageCounts, totals: StageCounts) -> str:
    """The earliest stage with unfinished tasks (``evaluate`` once everything is done)."""
    for stage in ("shard", "cascade"):
        if getattr(done, stage) < getattr(totals, stage):
            return stage
    return "evaluate"


def stage_eta(first_done_s: float | None, now_s: float, done: int, total: int) -> float | None:
    """Remaining time of a stage from its own pace, or None when it cannot be estimated yet.

    The pace is measured from the stage's first finished task to now over the tasks finished
    since, so it needs two finished tasks of the stage; time spent before the stage began (other
    stages, compilation) never enters it. None as well when nothing is left.
    """
    if first_done_s is None or done < 2 or done >= total or now_s <= first_done_s:
        return None
    return (now_s - first_done_s) / (done - 1) * (total - done)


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


@dataclass(frozen=True)
class CubeReused:
    """Exact cube regions copied from another run with the same cube instead of solved."""

    source: str  # that run's store
    source_name: str  # that run's name
    St_L: tuple[float, ...]  # the regions copied


ProgressEvent = (
    PhaseStarted
    | PhaseFinished
    | RunStarted
    | TasksSubmitted
    | TaskFinished
    | RunFinished
    | WorkerJobs
    | PreviousRunGone
    | DamageFound
    | CubeReused
)
Progress = Callable[[ProgressEvent], None]
