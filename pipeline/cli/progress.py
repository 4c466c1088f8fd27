"""The progress printer of ``cascade run`` and ``cascade paper``: the runner's typed progress
events (:mod:`pipeline.sweep.events`) as human lines on stderr, and a heartbeat so that no step
is silent for more than :data:`HEARTBEAT_S` seconds (issue 38, item 7: a template written on a
loaded machine took 15-17 s without a line)."""

from __future__ import annotations

import sys
import threading
import time
from types import TracebackType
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

#: Longest quiet on stderr while a command works: after this many seconds without a line, the
#: heartbeat says what is still being done (under 10 s, so no step is silent for 10 s).
HEARTBEAT_S = 8.0


class Heartbeat:
    """A line on ``stream`` after every ``every_s`` seconds in which nothing was printed through
    :meth:`print`: ``  ... still ACTIVITY (Ns)``, N the seconds since the activity began. A
    daemon thread; :meth:`close` (or leaving the ``with`` block) stops it."""

    def __init__(self, stream: TextIO, every_s: float, activity: str = "working") -> None:
        self.stream = stream
        self.every_s = every_s
        self._lock = threading.Lock()
        self._printed = time.monotonic()
        self._activity = activity
        self._since = self._printed
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="cascade-heartbeat", daemon=True)
        self._thread.start()

    def begin(self, activity: str) -> None:
        """What is being done from now on (the heartbeat's words and the start of its count)."""
        with self._lock:
            if activity != self._activity:
                self._activity = activity
                self._since = time.monotonic()

    def print(self, text: str) -> None:
        """Print ``text`` as a line (it resets the quiet time)."""
        with self._lock:
            self._write(text)

    def _write(self, text: str) -> None:
        print(text, file=self.stream, flush=True)
        self._printed = time.monotonic()

    def _run(self) -> None:
        while not self._stop.wait(min(1.0, self.every_s / 4)):
            with self._lock:
                now = time.monotonic()
                if now - self._printed >= self.every_s:
                    self._write(f"  ... still {self._activity} ({now - self._since:.0f}s)")

    def close(self) -> None:
        """Stop the heartbeat (again: nothing)."""
        self._stop.set()
        self._thread.join()

    def __enter__(self) -> Heartbeat:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class ProgressPrinter:
    """Human progress on stderr: each phase, then stage, tasks done/total, sample rate and an
    ETA once the current stage's pace is known (throttled to one line per ``interval_s``)."""

    PHASE_DONE: ClassVar[dict[str, str]] = {
        "connect": "cluster ready",
        "template": "template written",
        "compile": "kernels ready",
        "check": "store intact, nothing to compute: checked",
    }

    def __init__(
        self,
        stream: TextIO = sys.stderr,
        interval_s: float = 1.0,
        heartbeat_s: float | None = None,
    ) -> None:
        """``heartbeat_s``: with a number, a :class:`Heartbeat` fills every quiet of that many
        seconds (``cascade run`` and ``cascade paper`` pass :data:`HEARTBEAT_S`); call
        :meth:`close`, or use the printer as a context manager, to stop it."""
        self.stream = stream
        self.interval_s = interval_s
        self._last = 0.0
        self._jobs: WorkerJobs | None = None
        self._heartbeat = Heartbeat(stream, heartbeat_s) if heartbeat_s is not None else None
        self._open_phases: dict[str, str] = {}  # phase -> its detail, while it runs

    def close(self) -> None:
        """Stop the heartbeat (if any)."""
        if self._heartbeat is not None:
            self._heartbeat.close()

    def __enter__(self) -> ProgressPrinter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __call__(self, event: ProgressEvent) -> None:
        if self._heartbeat is not None:
            self._heartbeat.begin(self._activity(event))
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
        if self._heartbeat is not None:
            self._heartbeat.print(text)
        else:
            print(text, file=self.stream, flush=True)

    def _activity(self, event: ProgressEvent) -> str:
        """What the run is doing after ``event``, in the heartbeat's words: the phases still
        open (the workers compile while the client writes the template), else the stage."""
        if isinstance(event, PhaseStarted):
            self._open_phases[event.phase] = event.detail
        elif isinstance(event, PhaseFinished):
            self._open_phases.pop(event.phase, None)
        if self._open_phases:
            return "; ".join(self._open_phases.values())
        if isinstance(event, TasksSubmitted | TaskFinished):
            return "computing"
        if isinstance(event, RunFinished):
            return "recording the results"
        return "preparing the run"
