"""``cascade sbatch SPEC`` (a batch script that runs ``cascade run`` as a SLURM job) and
``cascade tls-certs DIR`` (certificates for ``tls://``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from pipeline.cli.catalog_option import add_catalog_option
from pipeline.cli.cluster_options import _add_cluster_flags, _cluster_flags
from pipeline.cli.errors import fail

if TYPE_CHECKING:
    from pipeline.cli.subcommands import Subcommands


def add_parsers(sub: Subcommands) -> None:
    """Register ``sbatch`` and ``tls-certs``."""
    s = sub.add_parser(
        "sbatch",
        help="print a batch script that runs `cascade run` as a SLURM job",
        description="Print a batch script that runs `cascade run SPEC --cluster slurm` itself "
        "as a job, for clusters whose login nodes forbid long processes. Submit it with sbatch.",
    )
    s.add_argument("spec", help="sweep spec, a TOML file (docs/spec.md)")
    s.add_argument("--store", default="results", metavar="DIR", help="default: results")
    add_catalog_option(s)
    _add_cluster_flags(s, sbatch=True)
    s.set_defaults(func=cmd_sbatch)

    t = sub.add_parser(
        "tls-certs",
        help="write a CA and scheduler/worker/client certificates for tls://",
        description="Write ca.pem, ca-key.pem and a certificate and key for the scheduler, the "
        "workers and clients into DIRECTORY (keys readable by their owner only); existing "
        "files are never replaced.",
    )
    t.add_argument("directory", help="where to write them (created if missing)")
    t.add_argument(
        "--hostnames", default="localhost,127.0.0.1", help="comma-separated subjectAltNames"
    )
    t.add_argument(
        "--days",
        type=_days_argument,
        default=365,
        help="validity in days, 1 to 36500 (default 365)",
    )
    t.set_defaults(func=cmd_tls_certs)


def cmd_sbatch(args: argparse.Namespace) -> int:
    """Print the batch script of ``args.spec`` with the resolved SLURM settings."""
    from pipeline.sweep.cluster import ClusterError, render_sbatch, resolve_settings
    from pipeline.sweep.cluster_settings import job_directories, passed_on_arguments
    from pipeline.sweep.spec import load_spec

    spec = load_spec(args.spec)
    flags = {**_cluster_flags(args), "backend": "slurm"}
    store_dir = Path(args.store).resolve()
    run_args = ["--store", str(store_dir), "--cluster", "slurm"]
    if args.catalog is not None:
        run_args += ["--catalog", str(Path(args.catalog).resolve())]
    try:
        settings = resolve_settings(flags, spec.cluster, spec_path=spec.source)
        # the run in the job would refuse a store its worker scripts cannot name: refuse now
        job_directories(store_dir, spec.name, settings)
        script = render_sbatch(
            str(Path(args.spec).resolve()),
            settings,
            run_args + passed_on_arguments(flags),
            name=spec.name,
            store_dir=str(store_dir),
            python=sys.executable,
            workdir=str(Path.cwd()),
        )
    except ClusterError as err:
        return fail(str(err))
    print(script, end="")
    return 0


def cmd_tls_certs(args: argparse.Namespace) -> int:
    """Write the certificates; print each one's role and path."""
    from pipeline.sweep.cluster.certificates import CertificateRequestError, write_certificates

    try:
        files = write_certificates(args.directory, args.hostnames.split(","), days=args.days)
    except CertificateRequestError as err:  # checked before any file is written
        return fail(str(err))
    except OSError as err:  # FileExistsError included: nothing is overwritten
        return fail(str(err))
    for role, path in files.items():
        print(f"{role:<14} {path}")
    return 0


def _days_argument(text: str) -> int:
    from pipeline.sweep.cluster.certificates import CertificateRequestError, check_days

    try:
        return check_days(int(text))
    except ValueError as err:  # CertificateRequestError is one
        reason = err.reason if isinstance(err, CertificateRequestError) else None
        raise argparse.ArgumentTypeError(
            reason or f"not a whole number of days: {text!r}"
        ) from None
