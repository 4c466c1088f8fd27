"""The cluster options of ``cascade run``, ``validate`` and ``sbatch``: the flags and the
resource check against the spec's limits, both derived from the one cluster-settings schema
(:mod:`pipeline.sweep.cluster_settings`: each setting's flag, type, validator and default)."""

from __future__ import annotations

import argparse
from collections.abc import Collection
from typing import TYPE_CHECKING, Any

from pipeline.cli.errors import UsageError

if TYPE_CHECKING:
    from pipeline.sweep.cluster_settings import ClusterSettings
    from pipeline.sweep.spec import SweepSpec


def _check_resources(spec: SweepSpec, args: argparse.Namespace | None) -> ClusterSettings:
    """The run's cluster settings (the one resolution: flag > spec > Dask config > default,
    :mod:`pipeline.sweep.cluster_settings`) with the spec's limits checked against them."""
    from pipeline.sweep.cluster_settings import (
        ClusterError,
        resolve_settings,
        settings_from_arguments,
    )
    from pipeline.sweep.limits import check_limits

    flags = settings_from_arguments(args)
    try:
        settings = resolve_settings(flags, spec.cluster, spec_path=spec.source)
    except ClusterError as err:
        raise UsageError(str(err)) from None
    check_limits(spec, settings)
    return settings


def _add_cluster_flags(
    p: argparse.ArgumentParser, sbatch: bool = False, names: Collection[str] | None = None
) -> None:
    from pipeline.sweep.cluster_settings import add_cluster_arguments

    add_cluster_arguments(p, sbatch=sbatch, names=names)


def _cluster_flags(args: argparse.Namespace) -> dict[str, Any]:
    from pipeline.sweep.cluster_settings import settings_from_arguments

    return settings_from_arguments(args)
