"""Worker start-up through SLURM vs. an embedded LocalCluster; prints one JSON object.

Starts the tests' one-node SLURM cluster (tests/slurm_cluster.py: needs root, slurm-wlm and
munge), then, REPEATS times each and alternating: the time from creating the cluster object to
2 connected workers for (a) ``LocalCluster`` with 2 worker processes (the baseline) and (b)
``cascade``'s SLURM backend with ``--jobs 2`` (``SLURMCluster``, TLS with temporary
certificates, one 1-core 900 MB job per worker). The ratio b/a is what to compare across
machines; both absolute times depend on the machine's load.

    .venv/bin/python benchmarks/slurm_startup.py [REPEATS]
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(repeats: int) -> dict:
    from distributed import Client, LocalCluster

    from pipeline.sweep.cluster import resolve_settings
    from pipeline.sweep.cluster.backends import slurm_session
    from tests.slurm_cluster import start_slurm

    slurm = start_slurm()
    os.environ["SLURM_CONF"] = str(slurm.conf)
    local_s, slurm_s = [], []
    work = Path(tempfile.mkdtemp(prefix="cascade-bench-"))
    try:
        settings = resolve_settings(
            {"backend": "slurm", "jobs": 2, "cores": 1, "memory": "900MB", "interface": "lo"}
        )
        for _ in range(repeats):
            t0 = time.perf_counter()
            with (
                LocalCluster(
                    n_workers=2,
                    threads_per_worker=1,
                    host="127.0.0.1",
                    dashboard_address="127.0.0.1:0",
                ) as cluster,
                Client(cluster) as client,
            ):
                client.wait_for_workers(2)
                local_s.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            with slurm_session(settings, work, name="bench") as session:
                session.client.wait_for_workers(2)
                slurm_s.append(time.perf_counter() - t0)
            slurm.wait_until_empty(60)
    finally:
        slurm.stop()
        shutil.rmtree(slurm.root, ignore_errors=True)
        shutil.rmtree(work, ignore_errors=True)
    return {
        "benchmark": "slurm_startup",
        "repeats": repeats,
        "local_cluster_2_workers_s": [round(x, 2) for x in local_s],
        "slurm_2_jobs_s": [round(x, 2) for x in slurm_s],
        "local_median_s": round(statistics.median(local_s), 2),
        "slurm_median_s": round(statistics.median(slurm_s), 2),
        "slurm_over_local": round(statistics.median(slurm_s) / statistics.median(local_s), 2),
        "load_average_1min": round(os.getloadavg()[0], 1),
        "cpus": os.cpu_count(),
    }


if __name__ == "__main__":
    print(json.dumps(main(int(sys.argv[1]) if len(sys.argv) > 1 else 3)))
