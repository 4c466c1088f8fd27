"""The cluster backends: a :class:`Session` on an embedded LocalCluster (``local``), on a running
scheduler (``scheduler``) or on SLURM worker jobs started through dask-jobqueue (``slurm``); each
stops everything it started on exit."""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pipeline.sweep.cluster.slurm import slurm_job_kwargs
from pipeline.sweep.cluster.tls import client_security, slurm_security, speaks_tls
from pipeline.sweep.cluster_settings import (
    ClusterError,
    ClusterSettings,
    SchedulerUnreachableError,
    job_directories,
)
from pipeline.sweep.events import Progress, ProgressEvent, WorkerJobs

if TYPE_CHECKING:
    from distributed import Client

log = logging.getLogger(__name__)

JOB_STATUS_INTERVAL_S = 5.0  # squeue is rate-limited on real clusters: ask at most this often


@dataclass
class Session:
    """A connected client and, for SLURM, a way to count its jobs (for the progress lines)."""

    client: Client
    job_ids: Callable[[], list[str]] | None = None
    _job_counts: dict[str, int] | None = None
    _counted_at: float = 0.0

    def job_counts(self) -> dict[str, int] | None:
        """``{"pending": p, "running": r}`` of this run's worker jobs (cached a few seconds)."""
        if self.job_ids is None:
            return None
        now = time.monotonic()
        if self._job_counts is None or now - self._counted_at >= JOB_STATUS_INTERVAL_S:
            self._job_counts = squeue_counts(self.job_ids())
            self._counted_at = now
        return self._job_counts

    def annotate(self, emit: Progress) -> Progress:
        """``emit``, preceded by a :class:`WorkerJobs` event whenever the job counts change
        (SLURM only)."""
        if self.job_ids is None:
            return emit
        last: list[dict[str, int]] = []

        def with_jobs(event: ProgressEvent) -> None:
            counts = self.job_counts()
            if counts is not None and (not last or counts != last[-1]):
                last[:] = [counts]
                emit(WorkerJobs(counts["pending"], counts["running"]))
            emit(event)

        return with_jobs


def squeue_counts(job_ids: Sequence[str]) -> dict[str, int]:
    """Pending and running counts of ``job_ids`` from ``squeue`` (finished jobs are absent)."""
    counts = {"pending": 0, "running": 0}
    if not job_ids:
        return counts
    out = subprocess.run(
        ["squeue", "--noheader", "--format=%i %T", f"--jobs={','.join(job_ids)}"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    for line in out.stdout.splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[0] in job_ids:
            if parts[1] == "PENDING":
                counts["pending"] += 1
            elif parts[1] in ("RUNNING", "CONFIGURING", "COMPLETING"):
                counts["running"] += 1
    return counts


@contextmanager
def connect(
    settings: ClusterSettings,
    store_dir: Path,
    *,
    name: str = "cascade",
    emit: Progress | None = None,
) -> Iterator[Session]:
    """A :class:`Session` on the configured backend; everything it started stops on exit."""
    if settings.backend == "local":
        with local_client(
            settings.workers, settings.threads_per_worker, settings.memory_limit
        ) as client:
            yield Session(client)
    elif settings.backend == "scheduler":
        with scheduler_client(settings) as client:
            yield Session(client)
    else:
        with slurm_session(settings, store_dir, name=name, emit=emit) as session:
            yield session


@contextmanager
def local_client(
    workers: int, threads_per_worker: int, memory_limit: str | None
) -> Iterator[Client]:
    """An embedded LocalCluster on 127.0.0.1 (TLS with temporary certificates when Dask's
    ``distributed.comm.require-encryption`` is set)."""
    import dask
    from distributed import Client, LocalCluster

    kwargs: dict[str, Any] = {} if memory_limit is None else {"memory_limit": memory_limit}
    if dask.config.get("distributed.comm.require-encryption", False):
        kwargs["security"] = True
    # Dask's INFO chatter (nannies starting, comms closing at shutdown) is not progress: the
    # runner reports progress itself. Nor is a worker's "Compute Failed" traceback dump (logged
    # at ERROR): the task's error reaches the client, which reports it in one line. -v on the
    # CLI turns library logging back on.
    kwargs["silence_logs"] = logging.INFO if log.isEnabledFor(logging.INFO) else logging.CRITICAL
    # Nor is the nanny's "Worker process still alive after 4.0 seconds, killing" when a busy
    # machine is slow to end a worker at shutdown: LocalCluster restores the log level before
    # its nannies have closed, so that warning would reach stderr beside the run's own lines.
    nanny_log = logging.getLogger("distributed.nanny")
    nanny_level = nanny_log.level
    if not log.isEnabledFor(logging.INFO):
        nanny_log.setLevel(logging.ERROR)
    try:
        with (
            LocalCluster(
                n_workers=workers,
                threads_per_worker=threads_per_worker,
                processes=True,
                host="127.0.0.1",
                dashboard_address="127.0.0.1:0",
                **kwargs,
            ) as cluster,
            Client(cluster) as client,
        ):
            yield client
    finally:
        nanny_log.setLevel(nanny_level)


@contextmanager
def scheduler_client(settings: ClusterSettings) -> Iterator[Client]:
    """A client of the running scheduler at ``settings.scheduler``."""
    from distributed import Client

    address = str(settings.scheduler)
    if "://" not in address:
        address = f"tcp://{address}"
    security = client_security(settings, address)
    try:
        client = Client(address, security=security, timeout=f"{settings.connect_timeout}s")
    except (OSError, TimeoutError) as err:
        raise _connect_failure(address, err, settings.connect_timeout) from None
    try:
        yield client
    finally:
        client.close()


def _connect_failure(address: str, err: BaseException, timeout_s: float) -> ClusterError:
    """The one-line error for a failed connection: a TLS mismatch is a setting the user fixes
    (:class:`ClusterError`); a scheduler that does not answer within ``timeout_s``
    (``--connect-timeout``) is the environment's (:class:`SchedulerUnreachableError`)."""
    detail = " ".join(str(err).split()) or type(err).__name__
    if address.startswith("tcp://") and speaks_tls(address):
        return ClusterError(
            f"--scheduler {address}: the scheduler speaks TLS; use "
            f"tls://{address.split('://', 1)[1]} with --tls-ca-file, --tls-cert and --tls-key"
        )
    if address.startswith("tls://"):
        return ClusterError(
            f"--scheduler {address}: TLS connection failed (is the certificate signed by the "
            f"scheduler's CA, and the key the certificate's?): {detail}"
        )
    return SchedulerUnreachableError(
        f"--scheduler {address}: cannot connect within {timeout_s:g}s "
        f"(--connect-timeout): {detail}; nothing was created"
    )


@contextmanager
def slurm_session(
    settings: ClusterSettings,
    store_dir: Path,
    *,
    name: str = "cascade",
    emit: Progress | None = None,
) -> Iterator[Session]:
    """Start worker jobs through ``SLURMCluster``; cancel them on exit, Ctrl-C, SIGTERM, error.

    The scheduler listens on ``interface`` when given, else on this host's address; its
    dashboard on 127.0.0.1. TLS is always on (see :func:`slurm_security`).

    A job that cannot be submitted (``sbatch`` refuses it, or is missing) ends the session with
    one line quoting ``sbatch`` (:class:`ClusterError`; a missing ``sbatch``:
    :class:`SchedulerUnreachableError`), as does no job submitted within ``connect_timeout``.
    Directories made for the jobs are removed again when nothing was written into them.
    """
    from dask_jobqueue import SLURMCluster
    from distributed import Client

    log_directory, temp_dir = job_directories(store_dir, name, settings)
    # what this session creates, deepest first: removed again at exit while still empty
    made = _missing_directories(Path(log_directory))
    made_temp_dir = not temp_dir.exists()
    temp_dir.mkdir(mode=0o700, parents=True, exist_ok=True)
    scheduler_options: dict[str, Any] = {"dashboard_address": "127.0.0.1:0"}
    if settings.interface is None:
        scheduler_options["host"] = socket.gethostbyname(socket.gethostname())
    kwargs = slurm_job_kwargs(settings, log_directory)
    quiet = logging.INFO if log.isEnabledFor(logging.INFO) else logging.ERROR
    submissions = _Submissions(settings.connect_timeout)
    with _terminate_raises_keyboard_interrupt() as termination, _submission_tracebacks_silenced():
        termination.on_signal.append(submissions.abort)
        cluster = None
        try:
            cluster = SLURMCluster(
                job_cls=submissions.job_class(),
                job_name=f"cascade-{name}",
                security=slurm_security(settings),
                shared_temp_directory=str(temp_dir),
                scheduler_options=scheduler_options,
                silence_logs=quiet,
                **kwargs,
            )
            log.info("worker job script:\n%s", cluster.job_script())
            with cluster:
                if settings.adapt is not None:
                    # At least one job: the run waits for a worker before it submits any task,
                    # and adaptive scaling would start none for an empty scheduler.
                    lo, hi = settings.adapt
                    cluster.adapt(minimum_jobs=max(lo, 1), maximum_jobs=hi)
                else:
                    cluster.scale(jobs=settings.jobs)

                def job_ids() -> list[str]:
                    return [str(j.job_id) for j in cluster.workers.values() if j.job_id]

                try:
                    with Client(cluster) as client:
                        termination.check()
                        session = Session(client, job_ids=job_ids)
                        _wait_for_first_worker(
                            session,
                            log_directory,
                            emit,
                            submissions,
                            settings.connect_timeout,
                            termination.check,
                        )
                        submissions.starting = False
                        termination.stop_deferring()
                        try:
                            yield session
                        finally:
                            log.info("cancelling worker jobs %s", ", ".join(job_ids()))
                except BaseException:
                    # before the cluster closes: its close waits for submissions under way
                    submissions.abort()
                    raise
        finally:
            # dask-jobqueue keeps the workers' copies of temporary keys as open temporary
            # files on the cluster object; close (and so delete) them before the directory.
            for attr, value in list(vars(cluster).items()) if cluster is not None else ():
                if attr.startswith("_job_") and hasattr(value, "close"):
                    value.close()
            if made_temp_dir:
                _remove_tree(temp_dir)
            _remove_empty(made)


class JobSubmissionError(ClusterError):
    """``sbatch`` refused a worker job (a partition that does not exist, a request no node
    can meet): a setting the user changes, one line."""


class _SubmissionFailedError(RuntimeError):
    """Raised in dask-jobqueue's job start after the failure is recorded: the tracebacks
    Dask's event loop would log for it are dropped (:func:`_submission_tracebacks_silenced`)."""


@dataclass
class _Submissions:
    """What became of the worker jobs' submissions: the first failure's one-line text, and
    whether it was the environment's (``sbatch`` missing or not answering) rather than a
    refusal. ``timeout_s`` bounds each ``sbatch`` call (``--connect-timeout``)."""

    timeout_s: float
    failure: str | None = None
    environment: bool = False
    #: Until a worker connects, a failure ends the run; afterwards (adaptive scaling, a job
    #: replaced) it is logged and the next scaling round tries again.
    starting: bool = True
    _running: set[int] = field(default_factory=set)  # process groups of sbatch calls under way

    def abort(self) -> None:
        """End the submissions under way (the run is ending on an error or a signal): the
        cluster's close waits for them, and a hung ``sbatch`` would hold it for
        ``timeout_s``. A refusal is recorded for any later attempt."""
        self.starting = True  # any later attempt is refused at once (submit)
        self.record("the run is ending", self.environment)
        for group in list(self._running):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(group, signal.SIGKILL)

    def record(self, failure: str, environment: bool) -> _SubmissionFailedError:
        if not self.starting:
            log.warning("a worker job could not be submitted: %s", failure)
        elif self.failure is None:
            self.failure, self.environment = failure, environment
        return _SubmissionFailedError(failure)

    async def submit(self, command: list[str]) -> str:
        """Run the submit command as dask-jobqueue does, but bounded in time: a hung
        ``sbatch`` (a controller that does not answer) is killed after ``timeout_s``."""
        import asyncio

        if self.starting and self.failure is not None:
            # Dask starts a job again whenever the cluster is awaited (Client(cluster) does):
            # after one failure the run is ending, so no second sbatch is tried (or waited for)
            raise _SubmissionFailedError(self.failure)
        try:
            # its own process group: a timeout kills whatever it started too, which would
            # otherwise hold its pipes open (and this wait) after it is gone
            proc = await asyncio.create_subprocess_exec(
                *command,
                stdout=asyncio.subprocess.PIPE,
                stderr=asyncio.subprocess.PIPE,
                start_new_session=True,
            )
        except OSError as err:  # not on the PATH, not executable
            raise self.record(f"cannot run {command[0]}: {err.strerror or err}", True) from None
        self._running.add(proc.pid)
        try:
            out, stderr = await asyncio.wait_for(proc.communicate(), self.timeout_s)
        except TimeoutError:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            await proc.wait()
            raise self.record(
                f"{command[0]} did not answer within {self.timeout_s:g}s (--connect-timeout)",
                True,
            ) from None
        finally:
            self._running.discard(proc.pid)
        if proc.returncode != 0:
            lines = [ln.strip() for ln in stderr.decode(errors="replace").splitlines()]
            said = "; ".join(ln for ln in lines if ln) or f"exit status {proc.returncode}"
            raise self.record(said, False)
        return out.decode(errors="replace")

    def job_class(self) -> Any:
        """The job class for ``SLURMCluster(job_cls=...)`` (typed Any: dask-jobqueue annotates
        that parameter as a job instance, though it takes the class)."""
        import shlex

        from dask_jobqueue.slurm import SLURMJob
        from distributed.core import Status

        submissions = self

        class RecordingSLURMJob(SLURMJob):
            """SLURMJob whose submission is bounded in time and whose failure is recorded
            for the waiting client."""

            async def _submit_job(self, script_filename: str) -> str:
                try:
                    return await submissions.submit(
                        [*shlex.split(self.submit_command), script_filename]
                    )
                except _SubmissionFailedError:
                    # never started: the cluster's close expects every job it made to have
                    # ended (closed or failed), and asserts so
                    self.status = Status.failed
                    raise

        return RecordingSLURMJob


class _DropSubmissionTracebacks(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        return not isinstance(exc, _SubmissionFailedError)


@contextmanager
def _submission_tracebacks_silenced() -> Iterator[None]:
    """Dask's event loop logs a failed job start as tracebacks (tornado's "Exception in
    callback", asyncio's "Task exception was never retrieved"); the run reports the failure
    itself, in one line."""
    f = _DropSubmissionTracebacks()
    loggers = [logging.getLogger(n) for n in ("tornado.application", "asyncio")]
    for logger in loggers:
        logger.addFilter(f)
    try:
        yield
    finally:
        for logger in loggers:
            logger.removeFilter(f)


def _missing_directories(path: Path) -> list[Path]:
    """``path`` and its parents that do not exist yet, deepest first."""
    made = []
    for d in (path, *path.parents):
        if d.exists():
            break
        made.append(d)
    return made


def _remove_empty(directories: Sequence[Path]) -> None:
    """Remove each directory (deepest first) while it is empty: one holding a job's log is
    kept, and so is every directory above it."""
    for d in directories:
        try:
            d.rmdir()
        except OSError:
            break


def _wait_for_first_worker(
    session: Session,
    log_directory: str,
    emit: Progress | None,
    submissions: _Submissions | None = None,
    submit_timeout_s: float | None = None,
    interrupted: Callable[[], None] | None = None,
) -> None:
    """Block until a worker connects (a queue may hold jobs for hours: no timeout once a job is
    submitted), reporting the job counts; fail when a submission failed, when no job was
    submitted within ``submit_timeout_s``, or when every job has ended without a worker;
    ``interrupted`` is called on every round (it raises to stop the wait)."""
    client = session.client
    started = time.monotonic()
    ended_since: float | None = None
    last_report = 0.0
    while not client.scheduler_info(n_workers=-1)["workers"]:
        if interrupted is not None:
            interrupted()  # raises on a signal received meanwhile
        _check_submissions(session, submissions, started, submit_timeout_s)
        counts = session.job_counts() or {"pending": 0, "running": 0}
        now = time.monotonic()
        if emit is not None and now - last_report >= JOB_STATUS_INTERVAL_S:
            emit(WorkerJobs(counts["pending"], counts["running"], waiting=True))
            last_report = now
        if session.job_ids and session.job_ids() and counts["pending"] + counts["running"] == 0:
            ended_since = ended_since or now
            # squeue may lag behind a job that just started; a job that ended stays ended.
            if now - ended_since > 2 * JOB_STATUS_INTERVAL_S:
                raise ClusterError(
                    f"every worker job ended before a worker connected; see the job logs in "
                    f"{log_directory}"
                )
        else:
            ended_since = None
        time.sleep(0.5)


def _check_submissions(
    session: Session,
    submissions: _Submissions | None,
    started: float,
    timeout_s: float | None,
) -> None:
    if submissions is None:
        return
    if submissions.failure is not None:
        what = f"--cluster slurm: a worker job could not be submitted: {submissions.failure}"
        if submissions.environment:
            raise SchedulerUnreachableError(f"{what}; nothing was created")
        raise JobSubmissionError(f"{what}; nothing was created")
    submitted = bool(session.job_ids and session.job_ids())
    if timeout_s is not None and not submitted and time.monotonic() - started > timeout_s:
        raise SchedulerUnreachableError(
            f"--cluster slurm: no worker job was submitted within {timeout_s:g}s "
            "(--connect-timeout); is sbatch answering? nothing was created"
        )


class _Termination:
    """SIGTERM (scancel of a client job, the walltime) unwinds like Ctrl-C, so the worker jobs
    are cancelled; Python's default would exit without running any cleanup.

    While the cluster starts (``deferred``) the signal only calls ``on_signal`` (which ends the
    submissions under way) and is raised at the next :meth:`check`: a KeyboardInterrupt inside
    Dask's own start-up leaves its event loop unable to close the cluster.
    """

    def __init__(self) -> None:
        self.deferred = True
        self.received = False
        self.on_signal: list[Callable[[], None]] = []

    def handler(self, signum: int, frame: object) -> None:
        self.received = True
        if not self.deferred:
            raise KeyboardInterrupt
        for callback in self.on_signal:
            callback()

    def check(self) -> None:
        if self.received:
            raise KeyboardInterrupt

    def stop_deferring(self) -> None:
        self.deferred = False
        self.check()


@contextmanager
def _terminate_raises_keyboard_interrupt() -> Iterator[_Termination]:
    """Install :class:`_Termination`'s SIGTERM handler (the main thread only can)."""
    termination = _Termination()
    if threading.current_thread() is not threading.main_thread():
        yield termination
        return
    previous = signal.signal(signal.SIGTERM, termination.handler)
    try:
        yield termination
    finally:
        signal.signal(signal.SIGTERM, previous)


def _remove_tree(path: Path) -> None:
    for child in sorted(path.rglob("*"), reverse=True):
        if child.is_dir():
            child.rmdir()
        else:
            child.unlink(missing_ok=True)
    path.rmdir()
