"""Compiling the kernels on every worker while the client prepares the run.

Loading numba's cached kernels into a fresh worker (and importing the modules around them)
takes a second or two, the first time on a machine up to a minute. It is a progress phase of
its own rather than a silent first task, and it starts as soon as the cluster is reached: the
workers compile while the client writes the store template, checks a resumed store and looks
for a cube to reuse, instead of after all of it.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

from pipeline.sweep.events import PhaseFinished, PhaseStarted, Progress
from pipeline.sweep.plan import Plan
from pipeline.sweep.tasks import warm_kernels

if TYPE_CHECKING:
    from distributed import Client, Future


class KernelWarmup:
    """``warm_kernels`` submitted to every worker the cluster has when it is created
    (:meth:`start`); :meth:`wait` gathers it, :meth:`cancel` drops it (nothing to compute)."""

    def __init__(self, client: Client, futures: list[Future[Any]], emit: Progress) -> None:
        self._client = client
        self._futures = futures
        self._emit = emit
        self._t0 = time.perf_counter()

    @classmethod
    def start(cls, client: Client, plan: Plan, emit: Progress) -> KernelWarmup:
        """Submit the compilation to each worker (none on a cluster without workers yet: their
        first task compiles)."""
        workers = list(client.scheduler_info().get("workers", {}))
        if workers:
            emit(
                PhaseStarted(
                    "compile",
                    f"compiling the {plan.method} and evaluation kernels on {len(workers)} "
                    "worker(s) (numba; seconds when cached, up to a minute the first time on a "
                    "machine)",
                )
            )
        futures = [
            client.submit(
                warm_kernels,
                plan.method,
                plan.combinations,
                key=f"warm-{plan.spec.spec_hash[:12]}-{k}",
                workers=[w],
                allow_other_workers=False,
                pure=False,
            )
            for k, w in enumerate(workers)
        ]
        return cls(client, futures, emit)

    def wait(self) -> None:
        """Until every worker has compiled (the phase's end is reported once)."""
        if not self._futures:
            return
        self._client.gather(self._futures)
        self._futures = []
        self._emit(PhaseFinished("compile", time.perf_counter() - self._t0))

    def cancel(self) -> None:
        """Drop a compilation nobody waits for (a run with nothing left to compute, or one that
        failed before computing)."""
        if self._futures:
            self._client.cancel(self._futures)
            self._futures = []
