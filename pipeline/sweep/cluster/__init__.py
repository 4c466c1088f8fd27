"""Where a sweep runs: the cluster backends, TLS, SLURM and the shared-storage check.

Backends (docs/README.md#architecture, deployment):

* ``local`` — an embedded ``LocalCluster`` on 127.0.0.1 (the default);
* ``scheduler`` — a running Dask scheduler at a given address (``tcp://`` or ``tls://``);
* ``slurm`` — ``dask_jobqueue.SLURMCluster``: the scheduler runs in this process, each worker is
  one SLURM job; TLS with temporary certificates unless certificates are configured.

Every setting is taken, highest first, from a CLI flag, the spec's ``[cluster]`` table, Dask's
own configuration and then a default; the settings are declared once, in
:mod:`pipeline.sweep.cluster_settings`. Before any work is submitted every worker must see the
store directory (:func:`~pipeline.sweep.cluster.storage.shared_storage`).

Modules: :mod:`~pipeline.sweep.cluster.backends` (the sessions),
:mod:`~pipeline.sweep.cluster.slurm` (pure renders of job scripts),
:mod:`~pipeline.sweep.cluster.tls` and :mod:`~pipeline.sweep.cluster.certificates`,
:mod:`~pipeline.sweep.cluster.storage`. The names the runner uses are re-exported here.
"""

from __future__ import annotations

from pipeline.sweep.cluster.backends import Session, connect, local_client, squeue_counts
from pipeline.sweep.cluster.slurm import render_sbatch, render_worker_job_script
from pipeline.sweep.cluster.storage import shared_storage
from pipeline.sweep.cluster_settings import (
    BACKENDS,
    DEFAULT_CONNECT_TIMEOUT_S,
    SETTINGS,
    ClusterError,
    ClusterSettings,
    SchedulerUnreachableError,
    resolve_settings,
)

__all__ = [
    "BACKENDS",
    "DEFAULT_CONNECT_TIMEOUT_S",
    "SETTINGS",
    "ClusterError",
    "ClusterSettings",
    "SchedulerUnreachableError",
    "Session",
    "connect",
    "local_client",
    "render_sbatch",
    "render_worker_job_script",
    "resolve_settings",
    "shared_storage",
    "squeue_counts",
]
