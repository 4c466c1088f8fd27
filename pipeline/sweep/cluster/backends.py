"""The cluster backends: a :class:`Session` on an embedded LocalCluster (``local``), on a running
scheduler (``scheduler``) or on SLURM worker jobs started through dask-jobqueue (``slurm``); each
stops everything it started on exit."""

from __future__ import annotations

import logging
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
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
    """
    from dask_jobqueue import SLURMCluster
    from distributed import Client

    log_directory, temp_dir = job_directories(store_dir, name, settings)
    made_temp_dir = not temp_dir.exists()
    temp_dir.mkdir(mode=0o700, parents=True, exist_ok=True)
    scheduler_options: dict[str, Any] = {"dashboard_address": "127.0.0.1:0"}
    if settings.interface is None:
        scheduler_options["host"] = socket.gethostbyname(socket.gethostname())
    kwargs = slurm_job_kwargs(settings, log_directory)
    quiet = logging.INFO if log.isEnabledFor(logging.INFO) else logging.ERROR
    with _terminate_raises_keyboard_interrupt():
        cluster = None
        try:
            cluster = SLURMCluster(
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

                with Client(cluster) as client:
                    session = Session(client, job_ids=job_ids)
                    _wait_for_first_worker(session, log_directory, emit)
                    try:
                        yield session
                    finally:
                        log.info("cancelling worker jobs %s", ", ".join(job_ids()))
        finally:
            # dask-jobqueue keeps the workers' copies of temporary keys as open temporary
            # files on the cluster object; close (and so delete) them before the directory.
            for attr, value in list(vars(cluster).items()) if cluster is not None else ():
                if attr.startswith("_job_") and hasattr(value, "close"):
                    value.close()
            if made_temp_dir:
                _remove_tree(temp_dir)


def _wait_for_first_worker(session: Session, log_directory: str, emit: Progress | None) -> None:
    """Block until a worker connects (a queue may hold jobs for hours: no timeout), reporting
    the job counts; fail when every job has ended without a worker connecting."""
    client = session.client
    ended_since: float | None = None
    last_report = 0.0
    while not client.scheduler_info(n_workers=-1)["workers"]:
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


@contextmanager
def _terminate_raises_keyboard_interrupt() -> Iterator[None]:
    """SIGTERM (scancel of a client job, the walltime) unwinds like Ctrl-C, so the worker jobs
    are cancelled; Python's default would exit without running any cleanup."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _remove_tree(path: Path) -> None:
    for child in sorted(path.rglob("*"), reverse=True):
        if child.is_dir():
            child.rmdir()
        else:
            child.unlink(missing_ok=True)
    path.rmdir()
