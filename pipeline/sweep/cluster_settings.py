"""The cluster settings, declared once: each setting's ``[cluster]`` key, CLI flag, Dask
configuration key, type, default, validator (from :mod:`pipeline.sweep.cluster_values`) and the
backends it applies to.

Everything else derives from :data:`SETTINGS`: the spec's ``[cluster]`` table and its type checks
(:mod:`pipeline.sweep.spec.validation`), the ``cascade run`` and ``cascade sbatch`` flags with
their ``choices=`` (:func:`add_cluster_arguments`, :func:`settings_from_arguments`), the one
resolution flag > spec > Dask configuration > default (:func:`resolve_settings`) and, from the
resolved :class:`ClusterSettings`, the SLURM job options (:mod:`pipeline.sweep.cluster.slurm`)
and the memory a worker gets (:mod:`pipeline.sweep.task_memory`).

Dask's configuration is read from ``~/.config/dask/*.yaml`` or ``DASK_*`` variables
(``jobqueue.slurm.*``, ``distributed.comm.tls.*``, ``scheduler-address``). None of the settings
is part of a run's identity: they decide where tasks run, never what they compute.

This module sits beside the :mod:`pipeline.sweep.cluster` package rather than in it so that
reading a spec's ``[cluster]`` table does not import the backends (and ``distributed``); Dask
itself is imported only when settings are resolved.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pipeline.sweep.cluster_values import (
    SettingValueError,
    account,
    adapt_bounds,
    file_path,
    interface,
    memory_limit,
    memory_size,
    one_line,
    partitions,
    positive_int_argument,
    positive_integer,
    positive_seconds_argument,
    scheduler_address,
    script_path,
    seconds,
    walltime,
)

__all__ = [
    "BACKENDS",
    "SETTINGS",
    "ClusterError",
    "ClusterSettings",
    "SchedulerUnreachableError",
    "Setting",
    "SettingValueError",
    "add_cluster_arguments",
    "passed_on_arguments",
    "resolve_settings",
    "settings_from_arguments",
]

BACKENDS = ("local", "scheduler", "slurm")
"""Where workers come from: an embedded LocalCluster, a running scheduler, SLURM jobs."""
DEFAULT_BACKEND = "local"
DEFAULT_LOCAL_WORKERS = 2  # docs/spec.md#cluster: the embedded default is 2 workers x 1 thread
DEFAULT_THREADS_PER_WORKER = 1
DEFAULT_CONNECT_TIMEOUT_S = 10.0  # an unreachable --scheduler is one line after this (issue 8)
DEFAULT_JOBS = 2  # SLURM worker jobs when neither jobs nor adapt is given
DEFAULT_WALLTIME = "00:30:00"  # as dask-jobqueue's packaged default
DEFAULT_CORES = 1
DEFAULT_MEMORY = "4GB"  # above the peak of a 2000^2, N_max 60 shard (docs/benchmarks.md#table)


class ClusterError(Exception):
    """A cluster setting or connection problem a user can fix; ``str()`` is one line."""


class SchedulerUnreachableError(ClusterError):
    """The scheduler could not be reached or refused the connection: the environment's
    failure (exit status 1), not a bad setting (exit status 2)."""


# ---------------------------------------------------------------- the schema


def backend_name(value: Any) -> str:
    if value not in BACKENDS:
        raise SettingValueError(f"must be one of {', '.join(BACKENDS)}, got {value!r}")
    return str(value)


SpecType = Literal["integer", "backend", "adapt", "string"]
"""How the spec's ``[cluster]`` table types a value: an integer >= 1, one of :data:`BACKENDS`,
``[MIN, MAX]`` or a non-empty string (the validators check the rest when settings resolve)."""


@dataclass(frozen=True)
class Setting:
    """One cluster setting, written once.

    ``name`` is its ``ClusterSettings`` attribute and, when ``in_spec``, its ``[cluster]`` key;
    ``flag`` its CLI flag (``None``: none), ``config_key`` its Dask configuration key;
    ``spec_type`` how the ``[cluster]`` table types it, ``check`` the validator applied to the
    resolved value whatever its source; ``backends`` where it is used; ``help`` the flag's help
    (``{default}`` is replaced by the default), ``argument_type`` and ``metavar`` its parsing.
    """

    name: str
    flag: str | None
    config_key: str | None
    default: Any
    backends: tuple[str, ...]
    check: Callable[[Any], Any]
    spec_type: SpecType | None = "string"
    help: str = ""
    argument_type: Callable[[str], Any] = str
    metavar: str | None = None

    @property
    def in_spec(self) -> bool:
        """Whether the spec's ``[cluster]`` table may set it."""
        return self.spec_type is not None

    @property
    def slurm_only(self) -> bool:
        return self.backends == ("slurm",)


_LOCAL = ("local",)
_SLURM = ("slurm",)

# In the order of the [cluster] table's keys (its "unknown key" message lists them so), which
# is also the order of the flags in `cascade run --help`.
SETTINGS: tuple[Setting, ...] = (
    Setting(
        "backend",
        "--cluster",
        None,
        DEFAULT_BACKEND,
        BACKENDS,
        backend_name,
        "backend",
        "where workers come from: local (default; scheduler when --scheduler is "
        "given) or slurm (worker jobs; docs/user-guide.md#slurm)",
    ),
    Setting(
        "workers",
        "--workers",
        None,
        DEFAULT_LOCAL_WORKERS,
        _LOCAL,
        positive_integer,
        "integer",
        "worker processes of the embedded LocalCluster (default: the spec's [cluster] "
        "workers, else {default})",
        positive_int_argument,
    ),
    Setting(
        "threads_per_worker",
        "--threads-per-worker",
        None,
        DEFAULT_THREADS_PER_WORKER,
        _LOCAL,
        positive_integer,
        "integer",
        "threads per LocalCluster worker (default: the spec's [cluster] value, else {default})",
        positive_int_argument,
    ),
    Setting(
        "jobs",
        "--jobs",
        None,
        None,  # DEFAULT_JOBS when neither jobs nor adapt is given (resolve_settings)
        _SLURM,
        positive_integer,
        "integer",
        f"slurm: number of worker jobs (default {DEFAULT_JOBS})",
        int,
    ),
    Setting(
        "cores",
        "--cores",
        "jobqueue.slurm.cores",
        DEFAULT_CORES,
        _SLURM,
        positive_integer,
        "integer",
        "slurm: cores (worker threads) per job (default {default})",
        int,
    ),
    Setting(
        "adapt",
        "--adapt",
        None,
        None,
        _SLURM,
        adapt_bounds,
        "adapt",
        "slurm: MIN,MAX worker jobs, scaled with the work left",
    ),
    Setting(
        "scheduler",
        "--scheduler",
        "scheduler-address",
        None,
        ("scheduler",),
        scheduler_address,
        "string",
        "address of a running Dask scheduler, tcp://HOST:8786 or tls://HOST:8786 (with "
        "--tls-*); no LocalCluster is started (the store directory must be visible to every "
        "worker)",
        metavar="ADDRESS",
    ),
    # Not Dask's distributed.comm.timeouts.connect: its packaged 30 s would always win here.
    Setting(
        "connect_timeout",
        "--connect-timeout",
        None,
        DEFAULT_CONNECT_TIMEOUT_S,
        ("scheduler", "slurm"),
        seconds,
        None,
        "how long to wait for --scheduler, or with --cluster slurm for the first worker job "
        "to be submitted, before giving up with a one-line error; nothing is created before "
        "(default: {default:g})",
        positive_seconds_argument,
        "SECONDS",
    ),
    # Also the limit the spec's memory check assumes of a running scheduler's workers.
    Setting(
        "memory_limit",
        "--memory-limit",
        None,
        None,
        ("local", "scheduler"),
        memory_limit,
        "string",
        "memory limit per worker, parsed by Dask, e.g. 4GB or auto (default: Dask's)",
    ),
    Setting(
        "queue",
        "--queue",
        "jobqueue.slurm.queue",
        None,
        _SLURM,
        partitions,
        help="slurm: partition, or a comma-separated list (letters, digits, _ . -)",
    ),
    Setting(
        "account",
        "--account",
        "jobqueue.slurm.account",
        None,
        _SLURM,
        account,
        help="slurm: account to charge (letters, digits, _ . -)",
    ),
    Setting(
        "walltime",
        "--walltime",
        "jobqueue.slurm.walltime",
        DEFAULT_WALLTIME,
        _SLURM,
        walltime,
        help="slurm: HH:MM:SS per job (default {default})",
    ),
    Setting(
        "memory",
        "--memory",
        "jobqueue.slurm.memory",
        DEFAULT_MEMORY,
        _SLURM,
        memory_size,
        help="slurm: memory per job (default {default})",
    ),
    Setting(
        "interface",
        "--interface",
        "jobqueue.slurm.interface",
        None,
        _SLURM,
        interface,
        help="slurm: network interface, e.g. ib0",
    ),
    # Both paths are written into every worker's job script (docs/security.md#job-scripts).
    Setting("log_directory", None, "jobqueue.slurm.log-directory", None, _SLURM, script_path),
    Setting(
        "shared_temp_directory",
        None,
        "jobqueue.slurm.shared-temp-directory",
        None,
        _SLURM,
        script_path,
    ),
    Setting(
        "tls_ca_file",
        "--tls-ca-file",
        "distributed.comm.tls.ca-file",
        None,
        ("scheduler", "slurm"),
        file_path,
        help="CA certificate (PEM) for tls:// (docs/user-guide.md)",
    ),
    Setting(
        "tls_cert",
        "--tls-cert",
        "distributed.comm.tls.client.cert",
        None,
        ("scheduler", "slurm"),
        file_path,
        help="client certificate (PEM) for tls://",
    ),
    Setting(
        "tls_key",
        "--tls-key",
        "distributed.comm.tls.client.key",
        None,
        ("scheduler", "slurm"),
        file_path,
        help="client key (PEM) for tls://",
    ),
)
SETTING_NAMES = tuple(s.name for s in SETTINGS)
SPEC_KEYS = tuple(s.name for s in SETTINGS if s.in_spec)
"""The keys of the spec's ``[cluster]`` table."""
SLURM_ONLY = tuple(s.name for s in SETTINGS if s.slurm_only)
_BY_NAME = {s.name: s for s in SETTINGS}


def setting(name: str) -> Setting:
    """The :class:`Setting` called ``name``."""
    return _BY_NAME[name]


@dataclass(frozen=True)
class ClusterSettings:
    """Resolved cluster settings (:func:`resolve_settings`); ``sources[name]`` says where each
    value came from: a flag, ``"PATH: cluster.NAME"``, ``"Dask config KEY"`` or ``"default"``.
    The defaults are the schema's (:data:`SETTINGS`)."""

    backend: str
    scheduler: str | None
    workers: int
    threads_per_worker: int
    memory_limit: str | None
    connect_timeout: float  # seconds to reach --scheduler
    jobs: int | None
    adapt: tuple[int, int] | None
    queue: str | None
    account: str | None
    walltime: str
    cores: int
    memory: str
    interface: str | None
    log_directory: str | None
    shared_temp_directory: str | None
    tls_ca_file: str | None
    tls_cert: str | None
    tls_key: str | None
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

    flags = flags or {}
    unknown = set(flags) - set(SETTING_NAMES)
    if unknown:
        raise ClusterError(f"unknown cluster settings {sorted(unknown)}")
    if (flags.get("backend") or getattr(table, "backend", None)) == "slurm":
        import dask_jobqueue  # noqa: F401  (loads its packaged defaults into Dask's configuration)
    where = spec_path or "<spec>"
    values: dict[str, Any] = {}
    sources: dict[str, str] = {}
    for s in SETTINGS:
        flag_value = flags.get(s.name)
        table_value = getattr(table, s.name, None) if table is not None and s.in_spec else None
        config_value = dask.config.get(s.config_key, None) if s.config_key else None
        if flag_value is not None:
            values[s.name], sources[s.name] = flag_value, s.flag or s.name
        elif table_value is not None:
            values[s.name], sources[s.name] = table_value, f"{where}: cluster.{s.name}"
        elif config_value is not None:
            values[s.name], sources[s.name] = config_value, f"Dask config {s.config_key}"
        else:
            values[s.name], sources[s.name] = s.default, "default"
    # Dask's own scheduler-address may omit the scheme (tcp://, Dask's default, as the scheduler
    # backend has always read it); a flag or the spec's table must name it.
    if sources["scheduler"].startswith("Dask config") and "://" not in str(values["scheduler"]):
        values["scheduler"] = f"tcp://{values['scheduler']}"
    # An address given where the backend is not says which backend is meant.
    if sources["backend"] == "default" and values["scheduler"] is not None:
        values["backend"], sources["backend"] = "scheduler", sources["scheduler"]
    if flags.get("scheduler") is not None and flags.get("backend") is None:
        values["backend"], sources["backend"] = "scheduler", "--scheduler"
    _validate(values, sources, flags)
    return ClusterSettings(**values, sources=sources)


def _validate(values: dict[str, Any], sources: dict[str, str], flags: Mapping[str, Any]) -> None:
    # The backend first: it decides which of the other flags may be given at all.
    for s in sorted(SETTINGS, key=lambda s: s.name != "backend"):
        if values[s.name] is None:
            continue
        try:
            values[s.name] = s.check(values[s.name])
        except SettingValueError as err:
            raise ClusterError(f"{sources[s.name]}: {err.reason}") from None
        if s.name == "backend":
            _check_backend(values, sources, flags)
    if values["jobs"] is not None and values["adapt"] is not None:
        both = {sources["jobs"], sources["adapt"]}
        raise ClusterError(f"give either jobs or adapt, not both ({' and '.join(sorted(both))})")
    if values["backend"] == "slurm" and values["jobs"] is None and values["adapt"] is None:
        values["jobs"] = DEFAULT_JOBS
    if values["backend"] == "slurm":
        _check_job_script_values(values, sources)


#: The settings whose values a SLURM job script contains (checked again by the renders, which
#: may be given settings made without :func:`resolve_settings`).
JOB_SCRIPT_SETTINGS = (
    "queue", "account", "walltime", "memory", "interface", "log_directory",
    "shared_temp_directory",
)  # fmt: skip


def check_job_script_settings(settings: ClusterSettings) -> None:
    """Raise :class:`ClusterError` naming the source of a value a job script must not hold."""
    for name in JOB_SCRIPT_SETTINGS:
        value = getattr(settings, name)
        if value is not None:
            try:
                setting(name).check(value)
            except SettingValueError as err:
                # a default is never refused: such a value was set by the caller, not resolved
                source = settings.sources.get(name, "default")
                raise ClusterError(
                    f"{name if source == 'default' else source}: {err.reason}"
                ) from None


def job_directories(store_dir: Path, name: str, settings: ClusterSettings) -> tuple[str, Path]:
    """The worker jobs' log directory and the shared temporary directory of a SLURM run into
    ``store_dir``: the settings' when given, else ``STORE_DIR/NAME.jobs`` and
    ``STORE_DIR/.NAME.tls``. Both are written into every job script, so a store path outside
    the allow-list is refused here, naming ``--store``."""
    log_directory = settings.log_directory or str(store_dir / f"{name}.jobs")
    temp_dir = Path(settings.shared_temp_directory or store_dir / f".{name}.tls").expanduser()
    if settings.log_directory is None or settings.shared_temp_directory is None:
        try:
            script_path(str(store_dir))
        except SettingValueError as err:
            raise ClusterError(
                f"--store {str(store_dir)!r}: {err.reason} (the worker jobs' log and "
                "temporary directories are inside it; or set log_directory and "
                "shared_temp_directory)"
            ) from None
    return log_directory, temp_dir


#: Dask's own ``jobqueue.slurm.*`` keys that dask-jobqueue writes into a job script as they are:
#: script text by design (``local-directory: $TMPDIR`` relies on the shell), so they are not
#: held to an allow-list, but each value (each list item) must be one line.
SCRIPT_TEXT_CONFIG_KEYS = (
    "job-extra-directives",
    "job-directives-skip",
    "job-script-prologue",
    "worker-extra-args",
    "python",
    "shebang",
    "local-directory",
    "worker-command",
)


def _check_job_script_values(values: dict[str, Any], sources: dict[str, str]) -> None:
    """With SLURM the TLS files are named on each worker's command line (unquoted, by
    dask-jobqueue): the same allow-list as the other paths of a job script. Dask's script-text
    keys must each be one line."""
    import dask

    for name in ("tls_ca_file", "tls_cert", "tls_key"):
        if values[name] is not None:
            try:
                script_path(values[name])
            except SettingValueError as err:
                raise ClusterError(f"{sources[name]}: {err.reason}") from None
    for key in SCRIPT_TEXT_CONFIG_KEYS:
        value = dask.config.get(f"jobqueue.slurm.{key}", None)
        items = value if isinstance(value, list | tuple) else [] if value is None else [value]
        for i, item in enumerate(items):
            where = f"Dask config jobqueue.slurm.{key}" + (
                f"[{i}]" if isinstance(value, list | tuple) else ""
            )
            try:
                one_line(str(item))
            except SettingValueError as err:
                raise ClusterError(f"{where}: {err.reason}") from None


def _check_backend(
    values: dict[str, Any], sources: dict[str, str], flags: Mapping[str, Any]
) -> None:
    backend = values["backend"]
    if backend == "scheduler" and not values["scheduler"]:
        raise ClusterError(
            f"{sources['backend']}: the scheduler backend needs an address "
            "(--scheduler tls://HOST:PORT)"
        )
    if backend != "slurm":
        for name in SLURM_ONLY:
            if flags.get(name) is not None:
                raise ClusterError(f"{setting(name).flag or name} applies to --cluster slurm only")


# ---------------------------------------------------------------- the command line


#: The flags of the embedded cluster and of a running scheduler, which ``cascade run --help``
#: lists before its ``--catalog`` (the others follow it, from ``--cluster`` on).
LOCAL_FLAG_SETTINGS = (
    "workers", "threads_per_worker", "memory_limit", "scheduler", "connect_timeout",
)  # fmt: skip
#: The order of the flags in ``--help`` (the order the command line has always listed them in;
#: the spec keys keep the schema's order).
FLAG_ORDER = (
    *LOCAL_FLAG_SETTINGS,
    "backend", "jobs", "adapt", "queue", "account", "walltime", "cores", "memory", "interface",
    "tls_ca_file", "tls_cert", "tls_key",
)  # fmt: skip


def add_cluster_arguments(
    parser: argparse.ArgumentParser,
    sbatch: bool = False,
    names: Collection[str] | None = None,
) -> None:
    """Add a flag for every setting that has one (in :data:`FLAG_ORDER`); ``sbatch``: only those
    a SLURM client job passes on to ``cascade run`` (no ``--cluster``: ``cascade sbatch`` is
    SLURM's); ``names``: only these settings' flags."""
    chosen = [s for s in _flagged(sbatch) if names is None or s.name in names]
    for s in sorted(chosen, key=lambda s: FLAG_ORDER.index(s.name)):
        assert s.flag is not None
        parser.add_argument(
            s.flag,
            dest=s.name,
            type=s.argument_type,
            choices=BACKENDS if s.name == "backend" else None,
            default=None,
            metavar=s.metavar,
            help=s.help.format(default=s.default),
        )


def _flagged(sbatch: bool) -> tuple[Setting, ...]:
    return tuple(
        s
        for s in SETTINGS
        if s.flag is not None and (not sbatch or ("slurm" in s.backends and s.name != "backend"))
    )


def settings_from_arguments(args: argparse.Namespace | None) -> dict[str, Any]:
    """The parsed flags as :func:`resolve_settings` takes them (``None``: not given)."""
    return {s.name: getattr(args, s.name, None) for s in SETTINGS if s.flag is not None}


def passed_on_arguments(flags: Mapping[str, Any]) -> list[str]:
    """The ``cascade run`` options that repeat the ``cascade sbatch`` flags given in ``flags``
    (file paths made absolute: the job may start in another directory)."""
    out: list[str] = []
    for s in _flagged(sbatch=True):
        value = flags.get(s.name)
        if value is not None:
            assert s.flag is not None
            out += [s.flag, str(Path(value).resolve() if s.check is file_path else value)]
    return out
