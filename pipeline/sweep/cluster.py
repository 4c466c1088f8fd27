"""Where a sweep runs: the cluster backends, their settings, TLS, and the shared-storage check.

Backends (docs/README.md#architecture, deployment):

* ``local`` — an embedded ``LocalCluster`` on 127.0.0.1 (the default);
* ``scheduler`` — a running Dask scheduler at a given address (``tcp://`` or ``tls://``);
* ``slurm`` — ``dask_jobqueue.SLURMCluster``: the scheduler runs in this process, each worker is
  one SLURM job; TLS with temporary certificates unless certificates are configured.

Every setting is taken, highest first, from a CLI flag, the spec's ``[cluster]`` table, Dask's
own configuration (``jobqueue.slurm.*``, ``distributed.comm.tls.*``, ``scheduler-address``, read
from ``~/.config/dask/*.yaml`` or ``DASK_*`` variables) and then a default. None of them is part
of the run's identity: they decide where tasks run, never what they compute.

Before any work is submitted every worker must see the store directory: the client writes a
marker file there and each worker reads it back (:func:`check_shared_storage`).
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import secrets
import shlex
import signal
import socket
import ssl
import subprocess
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from distributed.diagnostics.plugin import WorkerPlugin

from pipeline.sweep.events import Progress, ProgressEvent, WorkerJobs

if TYPE_CHECKING:
    from distributed import Client
    from distributed.security import Security

log = logging.getLogger(__name__)

BACKENDS = ("local", "scheduler", "slurm")
DEFAULT_LOCAL_WORKERS = 2  # docs/spec.md#cluster: the embedded default is 2 workers x 1 thread
DEFAULT_JOBS = 2
DEFAULT_CORES = 1
DEFAULT_MEMORY = "4GB"  # above the peak of a 2000^2, N_max 60 shard (docs/benchmarks.md#table)
DEFAULT_CONNECT_TIMEOUT_S = 10.0  # an unreachable --scheduler is one line after this (issue 8)
JOB_STATUS_INTERVAL_S = 5.0  # squeue is rate-limited on real clusters: ask at most this often
_WALLTIME_RE = re.compile(r"(\d+-)?\d{1,3}:\d{2}:\d{2}\Z")


class ClusterError(Exception):
    """A cluster setting or connection problem a user can fix; ``str()`` is one line."""


class SchedulerUnreachableError(ClusterError):
    """The scheduler could not be reached or refused the connection: the environment's
    failure (exit status 1), not a bad setting (exit status 2)."""


# ---------------------------------------------------------------- settings


@dataclass(frozen=True)
class Setting:
    """One setting: its CLI flag, its ``[cluster]`` key, its Dask configuration key, default."""

    name: str
    flag: str | None
    config_key: str | None
    default: Any = None


SETTINGS: tuple[Setting, ...] = (
    Setting("backend", "--cluster", None, "local"),
    Setting("scheduler", "--scheduler", "scheduler-address"),
    Setting("workers", "--workers", None, DEFAULT_LOCAL_WORKERS),
    Setting("threads_per_worker", "--threads-per-worker", None, 1),
    Setting("memory_limit", "--memory-limit", None),
    # Not Dask's distributed.comm.timeouts.connect: its packaged 30 s would always win here.
    Setting("connect_timeout", "--connect-timeout", None, DEFAULT_CONNECT_TIMEOUT_S),
    Setting("jobs", "--jobs", None),
    Setting("adapt", "--adapt", None),
    Setting("queue", "--queue", "jobqueue.slurm.queue"),
    Setting("account", "--account", "jobqueue.slurm.account"),
    Setting("walltime", "--walltime", "jobqueue.slurm.walltime", "00:30:00"),
    Setting("cores", "--cores", "jobqueue.slurm.cores", DEFAULT_CORES),
    Setting("memory", "--memory", "jobqueue.slurm.memory", DEFAULT_MEMORY),
    Setting("interface", "--interface", "jobqueue.slurm.interface"),
    Setting("log_directory", None, "jobqueue.slurm.log-directory"),
    Setting("shared_temp_directory", None, "jobqueue.slurm.shared-temp-directory"),
    Setting("tls_ca_file", "--tls-ca-file", "distributed.comm.tls.ca-file"),
    Setting("tls_cert", "--tls-cert", "distributed.comm.tls.client.cert"),
    Setting("tls_key", "--tls-key", "distributed.comm.tls.client.key"),
)
SETTING_NAMES = tuple(s.name for s in SETTINGS)
SLURM_ONLY = ("jobs", "adapt", "queue", "account", "walltime", "cores", "memory", "interface")


@dataclass(frozen=True)
class ClusterSettings:
    """Resolved cluster settings; ``sources[name]`` says where each value came from."""

    backend: str = "local"
    scheduler: str | None = None
    workers: int = DEFAULT_LOCAL_WORKERS
    threads_per_worker: int = 1
    memory_limit: str | None = None
    connect_timeout: float = DEFAULT_CONNECT_TIMEOUT_S  # seconds to reach --scheduler
    jobs: int | None = None
    adapt: tuple[int, int] | None = None
    queue: str | None = None
    account: str | None = None
    walltime: str = "00:30:00"  # as dask-jobqueue's packaged default
    cores: int = DEFAULT_CORES
    memory: str = DEFAULT_MEMORY
    interface: str | None = None
    log_directory: str | None = None
    shared_temp_directory: str | None = None
    tls_ca_file: str | None = None
    tls_cert: str | None = None
    tls_key: str | None = None
    sources: Mapping[str, str] = field(default_factory=dict, compare=False)

    @property
    def tls_files(self) -> tuple[str, str, str] | None:
        """``(ca, cert, key)`` when all three are set."""
        if self.tls_ca_file and self.tls_cert and self.tls_key:
            return self.tls_ca_file, self.tls_cert, self.tls_key
        return None


def resolve_settings(
    flags: Mapping[str, Any] | None = None,
    table: Any = None,
    *,
    spec_path: str | None = None,
) -> ClusterSettings:
    """Merge flag > ``[cluster]`` table > Dask configuration > default, then validate.

    ``flags`` maps setting names to CLI values (``None`` = not given); ``table`` is the spec's
    ``ClusterSpec`` (attributes named like the settings, ``None`` = not given). Raises
    :class:`ClusterError` naming the flag, spec key or Dask configuration key of a bad value.
    """
    import dask
    import dask_jobqueue  # noqa: F401  (loads its packaged defaults into Dask's configuration)

    flags = flags or {}
    unknown = set(flags) - set(SETTING_NAMES)
    if unknown:
        raise ClusterError(f"unknown cluster settings {sorted(unknown)}")
    where = spec_path or "<spec>"
    values: dict[str, Any] = {}
    sources: dict[str, str] = {}
    for s in SETTINGS:
        flag_value = flags.get(s.name)
        table_value = getattr(table, s.name, None) if table is not None else None
        config_value = dask.config.get(s.config_key, None) if s.config_key else None
        if flag_value is not None:
            values[s.name], sources[s.name] = flag_value, s.flag or s.name
        elif table_value is not None:
            values[s.name], sources[s.name] = table_value, f"{where}: cluster.{s.name}"
        elif config_value is not None:
            values[s.name], sources[s.name] = config_value, f"Dask config {s.config_key}"
        else:
            values[s.name], sources[s.name] = s.default, "default"
    # An address given where the backend is not says which backend is meant.
    if sources["backend"] == "default" and values["scheduler"] is not None:
        values["backend"], sources["backend"] = "scheduler", sources["scheduler"]
    if flags.get("scheduler") is not None and flags.get("backend") is None:
        values["backend"], sources["backend"] = "scheduler", "--scheduler"
    _validate(values, sources, flags)
    return ClusterSettings(**values, sources=sources)


def _validate(values: dict[str, Any], sources: dict[str, str], flags: Mapping[str, Any]) -> None:
    def bad(name: str, reason: str) -> ClusterError:
        return ClusterError(f"{sources[name]}: {reason}")

    backend = values["backend"]
    if backend not in BACKENDS:
        raise bad("backend", f"must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend == "scheduler" and not values["scheduler"]:
        raise bad("backend", "the scheduler backend needs an address (--scheduler tls://HOST:PORT)")
    if backend != "slurm":
        for name in SLURM_ONLY:
            if flags.get(name) is not None:
                raise ClusterError(f"{_flag(name)} applies to --cluster slurm only")
    for name in ("workers", "threads_per_worker", "jobs", "cores"):
        v = values[name]
        if v is None:
            continue
        if isinstance(v, str) and v.strip().isdigit():
            v = values[name] = int(v)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise bad(name, f"must be an integer >= 1, got {v!r}")
    if values["adapt"] is not None:
        values["adapt"] = _parse_adapt(values["adapt"], sources["adapt"])
    if values["jobs"] is not None and values["adapt"] is not None:
        both = {sources["jobs"], sources["adapt"]}
        raise ClusterError(f"give either jobs or adapt, not both ({' and '.join(sorted(both))})")
    if backend == "slurm" and values["jobs"] is None and values["adapt"] is None:
        values["jobs"] = DEFAULT_JOBS
    t = values["connect_timeout"]
    if isinstance(t, bool) or not isinstance(t, int | float) or not t > 0:
        raise bad("connect_timeout", f"must be a number of seconds > 0, got {t!r}")
    values["connect_timeout"] = float(t)
    wt = values["walltime"]
    if not isinstance(wt, str) or not _WALLTIME_RE.match(wt):
        raise bad("walltime", f"must look like HH:MM:SS or D-HH:MM:SS, got {wt!r}")
    for name in ("memory", "memory_limit"):
        if values[name] is not None:
            _check_bytes(values[name], sources[name])
    for name in ("tls_ca_file", "tls_cert", "tls_key"):
        if values[name] is not None:
            values[name] = os.path.expanduser(str(values[name]))


def _flag(name: str) -> str:
    return next(s.flag for s in SETTINGS if s.name == name) or name


def _parse_adapt(value: Any, source: str) -> tuple[int, int]:
    """``"MIN,MAX"`` (flag) or ``[MIN, MAX]`` (TOML) -> ``(MIN, MAX)``, 0 <= MIN <= MAX >= 1."""
    parts = value.split(",") if isinstance(value, str) else value
    try:
        lo, hi = (int(str(p).strip()) for p in parts)
    except (TypeError, ValueError):
        raise ClusterError(f"{source}: must be MIN,MAX (two integers), got {value!r}") from None
    if not 0 <= lo <= hi or hi < 1:
        raise ClusterError(f"{source}: need 0 <= MIN <= MAX and MAX >= 1, got {lo},{hi}")
    return lo, hi


def _check_bytes(value: Any, source: str) -> None:
    from dask.utils import parse_bytes

    try:
        if parse_bytes(value) <= 0:
            raise ValueError
    except (TypeError, ValueError):
        raise ClusterError(f"{source}: not a memory size such as 4GB, got {value!r}") from None


# ---------------------------------------------------------------- TLS


def client_security(settings: ClusterSettings, address: str | None) -> Security | None:
    """The client's :class:`~distributed.security.Security` for ``address``, or ``None``.

    ``tls://`` needs a CA, a certificate and a key; ``distributed.comm.require-encryption``
    refuses a plain address. The files are checked here so that a typo is one line, not a
    handshake traceback.
    """
    import dask
    from distributed.security import Security

    require = bool(dask.config.get("distributed.comm.require-encryption", False))
    scheme = address.split("://", 1)[0] if address and "://" in address else "tcp"
    if scheme != "tls":
        if require:
            raise ClusterError(
                f"{address}: Dask config distributed.comm.require-encryption is set; "
                "use a tls:// address with --tls-ca-file, --tls-cert and --tls-key"
            )
        return None
    files = _tls_files(settings, str(address))
    ca, cert, key = files
    return Security(
        tls_ca_file=ca, tls_client_cert=cert, tls_client_key=key, require_encryption=True
    )


def _tls_files(settings: ClusterSettings, what: str) -> tuple[str, str, str]:
    given = {
        "--tls-ca-file": settings.tls_ca_file,
        "--tls-cert": settings.tls_cert,
        "--tls-key": settings.tls_key,
    }
    missing = [flag for flag, v in given.items() if not v]
    if missing:
        raise ClusterError(
            f"{what}: TLS needs a CA, a certificate and a key; missing {', '.join(missing)} "
            "(or [cluster] tls_ca_file/tls_cert/tls_key, or Dask config distributed.comm.tls.*)"
        )
    for flag, path in given.items():
        if not Path(str(path)).is_file():
            raise ClusterError(f"{settings.sources.get(_name(flag), flag)}: no such file {path}")
    return settings.tls_ca_file, settings.tls_cert, settings.tls_key  # type: ignore[return-value]


def _name(flag: str) -> str:
    return next(s.name for s in SETTINGS if s.flag == flag)


def slurm_security(settings: ClusterSettings) -> Security:
    """TLS for the SLURM backend: the configured certificate for every role, else temporary
    certificates (dask-jobqueue writes the worker's copy to the shared temporary directory)."""
    from distributed.security import Security

    if settings.tls_ca_file or settings.tls_cert or settings.tls_key:
        ca, cert, key = _tls_files(settings, "--cluster slurm")
        return Security(
            tls_ca_file=ca,
            tls_scheduler_cert=cert,
            tls_scheduler_key=key,
            tls_worker_cert=cert,
            tls_worker_key=key,
            tls_client_cert=cert,
            tls_client_key=key,
            require_encryption=True,
        )
    return Security.temporary()


def speaks_tls(address: str, timeout: float = 5.0) -> bool:
    """Whether the server at ``tcp://HOST:PORT`` completes a TLS handshake (certificate not
    verified: this only tells a user which scheme to use)."""
    host, port = _host_port(address)
    ctx = ssl.create_default_context()
    ctx.check_hostname = False
    ctx.verify_mode = ssl.CERT_NONE
    try:
        with (
            socket.create_connection((host, port), timeout=timeout) as raw,
            ctx.wrap_socket(raw, server_hostname=host) as tls,
        ):
            return tls.version() is not None
    except (OSError, ssl.SSLError):
        # A TLS server that wants a client certificate may still reject us after the hello;
        # an SSLError other than a plain-text reply means TLS was spoken.
        return False


def _host_port(address: str) -> tuple[str, int]:
    rest = address.split("://", 1)[-1]
    host, _, port = rest.rpartition(":")
    return host.strip("[]"), int(port)


# ---------------------------------------------------------------- sessions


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


def slurm_job_kwargs(settings: ClusterSettings, log_directory: str) -> dict[str, Any]:
    """Keyword arguments of ``SLURMCluster`` / ``SLURMJob`` for these settings.

    One Dask worker process per job with ``cores`` threads. Workers listen on ``interface``
    when given; their HTTP (health, metrics) server only on 127.0.0.1 of the compute node.
    """
    kwargs: dict[str, Any] = {
        "cores": settings.cores,
        "processes": 1,
        "memory": settings.memory,
        "walltime": settings.walltime,
        "log_directory": log_directory,
        "worker_extra_args": ["--no-dashboard", "--dashboard-address", "127.0.0.1:0"],
    }
    for name in ("queue", "account", "interface"):
        value = getattr(settings, name)
        if value is not None:
            kwargs[name] = value
    return kwargs


def render_worker_job_script(
    settings: ClusterSettings,
    scheduler_address: str,
    log_directory: str,
    job_name: str = "cascade-worker",
    security: Security | None = None,
) -> str:
    """The batch script one worker job runs (a pure render; nothing is submitted)."""
    from dask_jobqueue.slurm import SLURMJob

    kwargs = slurm_job_kwargs(settings, log_directory)
    job = SLURMJob(
        scheduler=scheduler_address,
        name=job_name,
        job_name=job_name,
        security=security,
        protocol="tls://" if security is not None else None,
        **kwargs,
    )
    return job.job_script()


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

    log_directory = settings.log_directory or str(store_dir / f"{name}.jobs")
    temp_dir = Path(settings.shared_temp_directory or store_dir / f".{name}.tls").expanduser()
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


# ---------------------------------------------------------------- shared storage


def _sees_marker(path: str, token: str) -> tuple[str, bool]:
    """On a worker: ``(hostname, whether the marker at path holds token)``."""
    try:
        ok = Path(path).read_text() == token
    except OSError:
        ok = False
    return socket.gethostname(), ok


class StorageCheck(WorkerPlugin):
    """A worker plugin: a worker joining later (a SLURM job starting late, adaptive scaling)
    that does not see the store closes itself before it takes a task."""

    name = "cascade-storage-check"
    idempotent = False

    def __init__(self, marker: str, token: str, store_dir: str) -> None:
        self.marker = marker
        self.token = token
        self.store_dir = store_dir

    def setup(self, worker: Any) -> None:
        import asyncio

        host, ok = _sees_marker(self.marker, self.token)
        if not ok:
            message = f"worker {worker.address} on host {host} cannot see {self.store_dir}"
            worker.log_event("cascade-storage", {"message": message})
            log.error("%s; closing it", message)
            self.closing = asyncio.ensure_future(worker.close(reason="store not visible"))


@contextmanager
def shared_storage(client: Client, store_dir: Path) -> Iterator[None]:
    """Every worker must see ``store_dir``: check those connected now (one-line error naming the
    path and the first blind worker's host) and keep checking those that join later.

    A ``store_dir`` created here is removed again when the check fails, so nothing is left.
    """
    made = []
    for d in (store_dir, *store_dir.parents):
        if d.exists():
            break
        made.append(d)
    store_dir.mkdir(parents=True, exist_ok=True)
    token = secrets.token_hex(16)
    marker = store_dir / f".cascade-storage-check-{token[:12]}"
    marker.write_text(token)
    try:
        seen = client.run(_sees_marker, str(marker), token)
        blind = [(addr, host) for addr, (host, ok) in sorted(seen.items()) if not ok]
        if blind:
            addr, host = blind[0]
            more = f" (and {len(blind) - 1} more)" if len(blind) > 1 else ""
            raise ClusterError(
                f"store directory {store_dir} is not visible from worker {addr} on host {host}"
                f"{more}; the store must be on a filesystem every worker mounts (--store DIR)"
            )
        client.register_plugin(
            StorageCheck(str(marker), token, str(store_dir)), name=StorageCheck.name
        )
    except BaseException:
        marker.unlink(missing_ok=True)
        for d in made:
            try:
                d.rmdir()
            except OSError:
                break
        raise
    try:
        yield
    finally:
        # A worker restarted after this run (by its nanny) must not find a stale check.
        with contextlib.suppress(Exception):
            client.unregister_worker_plugin(StorageCheck.name)
        marker.unlink(missing_ok=True)


# ---------------------------------------------------------------- cascade sbatch


def render_sbatch(
    spec_path: str,
    settings: ClusterSettings,
    run_args: Sequence[str],
    *,
    name: str,
    store_dir: str,
    python: str,
    workdir: str,
) -> str:
    """A batch script that runs ``cascade run`` itself as a job (a pure render).

    The client job asks for one core (it runs the scheduler and records progress) and
    ``settings.memory``, under the same ``queue``/``account``/``walltime`` as its workers.
    ``run_args`` are the ``cascade run`` options to pass on (the spec's ``[cluster]`` table and
    Dask's configuration are read again when the job starts). SLURM sends SIGTERM a minute
    before the walltime, so the client cancels its worker jobs itself.
    """
    from dask.utils import parse_bytes
    from dask_jobqueue.slurm import slurm_format_bytes_ceil

    lines = [
        "#!/usr/bin/env bash",
        f"#SBATCH --job-name=cascade-{name}-client",
        "#SBATCH --ntasks=1",
        "#SBATCH --cpus-per-task=1",
        f"#SBATCH --mem={slurm_format_bytes_ceil(parse_bytes(settings.memory))}",
        f"#SBATCH --time={settings.walltime}",
        f"#SBATCH --chdir={workdir}",
        # The output file is opened before the script runs: put it where it surely exists.
        f"#SBATCH --output={workdir}/cascade-{name}-client-%j.out",
        "#SBATCH --signal=B:TERM@60",
    ]
    if settings.queue:
        lines.append(f"#SBATCH --partition={settings.queue}")
    if settings.account:
        lines.append(f"#SBATCH --account={settings.account}")
    command = [python, "-m", "pipeline.cli", "run", spec_path, *run_args]
    lines += [
        "",
        "# Generated by `cascade sbatch`; submit with: sbatch THIS_FILE",
        "set -euo pipefail",
        f"cd {shlex.quote(workdir)}",
        # exec: SLURM's signals reach the client, which cancels its worker jobs on the way out.
        "exec " + " ".join(shlex.quote(a) for a in command),
        "",
    ]
    return "\n".join(lines)


__all__ = [
    "BACKENDS",
    "SETTINGS",
    "ClusterError",
    "ClusterSettings",
    "Session",
    "connect",
    "render_sbatch",
    "render_worker_job_script",
    "resolve_settings",
    "shared_storage",
    "squeue_counts",
]
