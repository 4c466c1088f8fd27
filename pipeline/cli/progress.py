"""The progress printer of ``cascade run`` and ``cascade paper``: the runner's typed progress
events (:mod:`pipeline.sweep.events`) as human lines on stderr."""

from __future__ import annotations

import sys
import time
from typing import TYPE_CHECKING, ClassVar, TextIO

from pipeline.sweep.events import (
    CubeReused,
    DamageFound,
    PhaseFinished,
    PhaseStarted,
    PreviousRunGone,
    RunFinished,
    RunStarted,
    TaskFinished,
    TasksSubmitted,
    WorkerJobs,
)

if TYPE_CHECKING:
    from pipeline.sweep.events import ProgressEvent


class ProgressPrinter:
    """Human progress on stderr: each phase, then stage, tasks done/total, sample rate and an
    ETA once the current stage's pace is known (throttled to one line per ``interval_s``)."""

    PHASE_DONE: ClassVar[dict[str, str]] = {
        "connect": "cluster ready",
        "template": "template written",
        "compile": "kernels ready",
        "check": "store intact, nothing to compute: checked",
    }

    def __init__(self, stream: TextIO = sys.stderr, interval_s: float = 1.0) -> None:
        self.stream = stream
        self.interval_s = interval_s
        self._last = 0.0
        self._jobs: WorkerJobs | None = None

    def __call__(self, event: ProgressEvent) -> None:
        if isinstance(event, PhaseStarted):
            self._print(f"{event.detail} ...")
        elif isinstance(event, PhaseFinished):
            self._print(
                f"{self.PHASE_DONE.get(event.phase, event.phase)} in {event.elapsed_s:.1f}s"
            )
        elif isinstance(event, RunStarted):
            if event.dashboard:
                self._print(f"dashboard: {event.dashboard}")
            self._print(f"store: {event.store}")
        elif isinstance(event, TasksSubmitted):
            t = event.totals
            if event.method == "montecarlo":
                self._print(
                    f"submitted: {t.shard} shards ({event.shards_on_disk} already on disk),"
                    f" {t.cascade} reduce and {t.evaluate} evaluate tasks"
                )
            else:
                self._print(f"submitted: {t.cascade} exact-solver and {t.evaluate} evaluate tasks")
        elif isinstance(event, TaskFinished):
            self._progress(event)
        elif isinstance(event, RunFinished):
            self._print(f"all tasks done in {event.elapsed_s:.1f}s")
        elif isinstance(event, WorkerJobs):
            self._jobs = event
            if event.waiting:
                self._print(
                    f"waiting for a worker: jobs {event.pending} pending, {event.running} running"
                )
        elif isinstance(event, PreviousRunGone):
            self._print(f"previous run: {event.status}; resuming")
        elif isinstance(event, DamageFound):
            for region in event.regions:
                self._print(f"damaged: {region}; recomputing it")
        elif isinstance(event, CubeReused):
            self._print(
                f"cube: {len(event.St_L)} St_L region(s) copied from run {event.source_name!r} "
                f"({event.source}; same cascade settings) instead of solved; --no-reuse solves"
            )

    def _progress(self, event: TaskFinished) -> None:
        now = time.monotonic()
        done, totals = event.done, event.totals
        last = done.covers(totals)
        if not last and now - self._last < self.interval_s and event.stage == "shard":
            return
        self._last = now
        elapsed = max(event.elapsed_s, 1e-9)
        parts = ["[evaluate]" if event.current == "evaluate" else "[cascade]"]
        if totals.shard:
            parts.append(f"shards {done.shard}/{totals.shard}")
        parts.append(f"St_L cubes {done.cascade}/{totals.cascade}")
        parts.append(f"evaluated {done.evaluate}/{totals.evaluate}")
        if event.samples:
            parts.append(f"{event.samples / elapsed:.3g} samples/s")
        if event.eta_s is not None:
            what = {"shard": "shards", "cascade": "cubes", "evaluate": "evaluation"}[event.current]
            parts.append(f"ETA {what} {event.eta_s:.0f}s")
        parts.append(f"elapsed {elapsed:.0f}s")
        if self._jobs is not None:  # SLURM worker jobs pending/running
            parts.append(f"jobs {self._jobs.pending}P/{self._jobs.running}R")
        self._print("  ".join(parts))

    def _print(self, text: str) -> None:
        print(text, file=self.stream, flush=True)
