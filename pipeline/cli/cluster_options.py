"""The cluster options of ``cascade run``, ``validate`` and ``sbatch``: the flags, their
validators, and the resource check against the spec's limits.

Kept in one module: together they are the command line's whole knowledge of cluster settings.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

from pipeline.cli.errors import UsageError

if TYPE_CHECKING:
    from pipeline.sweep.spec import SweepSpec

SCHEDULER_SCHEMES = ("tcp", "tls")
"""URL schemes ``--scheduler`` accepts (``tls://`` for every non-local scheduler,
docs/README.md#architecture)."""


def check_scheduler_address(address: str, source: str = "--scheduler") -> str:
    """``address`` if it is a ``scheme://host:port`` URL of a supported scheme (UsageError)."""
    scheme, sep, rest = address.partition("://")
    if not sep or not rest:
        raise UsageError(
            f"{source}: {address!r} is not a scheduler address; expected e.g. tcp://HOST:8786"
        )
    if scheme not in SCHEDULER_SCHEMES:
        raise UsageError(
            f"{source}: unsupported scheme {scheme + '://'!r} in {address!r}; use "
            + " or ".join(f"{s}://" for s in SCHEDULER_SCHEMES)
        )
    return address


def parse_memory_limit(text: str, source: str = "--memory-limit") -> int | None:
    """Bytes of a per-worker memory limit (``"auto"``: None, the cluster default), parsed by
    Dask's own parser so that what is accepted here is what Dask accepts."""
    from dask.utils import parse_bytes

    if text.strip().lower() == "auto":
        return None
    try:
        n = parse_bytes(text)
    except (ValueError, TypeError):
        raise UsageError(
            f"{source}: cannot read {text!r} as a memory size (e.g. 4GB, 3.5GiB, auto)"
        ) from None
    if n <= 0:
        raise UsageError(f"{source}: must be a positive size, got {text!r}")
    return int(n)


def _check_resources(spec: SweepSpec, args: argparse.Namespace | None) -> dict[str, Any]:
    """Check the cluster settings (flags over the spec's [cluster]) and the spec's limits
    against them; return the settings for the runner."""
    from pipeline.sweep.limits import check_limits

    cl = spec.cluster
    where = f"{spec.source}: cluster"

    def pick(name: str) -> tuple[Any, str]:  # argparse's values are untyped
        flag = getattr(args, name, None) if args is not None else None
        if flag is not None:
            return flag, "--" + name.replace("_", "-")
        return getattr(cl, name), f"{where}.{name}"

    workers, _ = pick("workers")
    threads, _ = pick("threads_per_worker")
    scheduler, scheduler_source = pick("scheduler")
    memory, memory_source = pick("memory_limit")
    if scheduler is not None:
        check_scheduler_address(scheduler, scheduler_source)
    limit = parse_memory_limit(memory, memory_source) if memory is not None else None
    check_limits(
        spec,
        workers=workers or 2,
        threads_per_worker=threads or 1,
        memory_limit_bytes=limit,
        limit_source=memory_source if limit is not None else "the embedded cluster's default",
        # a running scheduler's workers have their own limits, unknown before connecting
        check_memory=scheduler is None or limit is not None,
    )
    return {
        "workers": workers,
        "threads_per_worker": threads,
        "scheduler": scheduler,
        "memory_limit": memory,
    }


# (setting name, flag, type, help) of pipeline.sweep.cluster.SETTINGS, besides `run`'s
# --workers, --threads-per-worker, --memory-limit and --scheduler.
_CLUSTER_FLAGS: tuple[tuple[str, str, type, str], ...] = (
    ("jobs", "--jobs", int, "slurm: number of worker jobs (default 2)"),
    ("adapt", "--adapt", str, "slurm: MIN,MAX worker jobs, scaled with the work left"),
    ("queue", "--queue", str, "slurm: partition"),
    ("account", "--account", str, "slurm: account to charge"),
    ("walltime", "--walltime", str, "slurm: HH:MM:SS per job (default 00:30:00)"),
    ("cores", "--cores", int, "slurm: cores (worker threads) per job (default 1)"),
    ("memory", "--memory", str, "slurm: memory per job (default 4GB)"),
    ("interface", "--interface", str, "slurm: network interface, e.g. ib0"),
    ("tls_ca_file", "--tls-ca-file", str, "CA certificate (PEM) for tls:// (docs/user-guide.md)"),
    ("tls_cert", "--tls-cert", str, "client certificate (PEM) for tls://"),
    ("tls_key", "--tls-key", str, "client key (PEM) for tls://"),
)
_LOCAL_FLAGS = ("workers", "threads_per_worker", "memory_limit", "scheduler", "connect_timeout")


def _add_cluster_flags(p: argparse.ArgumentParser, sbatch: bool = False) -> None:
    if not sbatch:
        p.add_argument(
            "--cluster",
            dest="backend",
            choices=("local", "scheduler", "slurm"),
            default=None,
            help="where workers come from: local (default; scheduler when --scheduler is "
            "given) or slurm (worker jobs; docs/user-guide.md#slurm)",
        )
    for name, flag, kind, text in _CLUSTER_FLAGS:
        p.add_argument(flag, dest=name, type=kind, default=None, help=text)


def _cluster_flags(args: argparse.Namespace) -> dict[str, Any]:
    names = ("backend", *_LOCAL_FLAGS, *(name for name, *_ in _CLUSTER_FLAGS))
    return {name: getattr(args, name, None) for name in names}
