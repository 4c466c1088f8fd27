"""`cascade run --cluster slurm` and `cascade sbatch` against a real one-node SLURM.

Every run is compared bit for bit with the same spec run on the embedded LocalCluster. The
SLURM node (tests/slurm_cluster.py) has 2 CPUs and 3000 MB: two 1-core, 900 MB worker jobs.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from tests.conftest import cluster_spec_text
from tests.e2e.test_tls import listening_addresses

CASCADE = shutil.which("cascade") or str(Path(sys.executable).with_name("cascade"))

# Worker jobs fit the test node; workers and scheduler on the loopback interface.
JOB_FLAGS = ["--cores", "1", "--memory", "900MB", "--interface", "lo", "--walltime", "00:10:00"]
SLURM_RUN = ["--cluster", "slurm", *JOB_FLAGS, "--jobs"]  # + the number of jobs


def cube(store: Path) -> np.ndarray:
    return xr.open_zarr(store, group="cascade").counts.values


def imf(store: Path) -> dict[str, np.ndarray]:
    ds = xr.open_zarr(store, group="imf")
    return {k: ds[k].values for k in ("I_P", "D_peak_km", "N_peak", "Mdot_ratio")}


def assert_same_run(store: Path, reference: Path) -> None:
    np.testing.assert_array_equal(cube(store), cube(reference))
    got, want = imf(store), imf(reference)
    for k in want:
        np.testing.assert_array_equal(got[k], want[k])
    assert xr.open_zarr(store).attrs["status"] == "complete"


def worker_job_pids(slurm) -> set[int]:
    """PIDs of the Dask worker processes (nannies and their workers) of this SLURM's jobs."""
    import psutil

    pids = set()
    for p in psutil.process_iter(["cmdline"]):
        try:
            if "distributed.cli.dask_worker" not in " ".join(p.info["cmdline"] or []):
                continue
            if p.environ().get("SLURM_CONF") != str(slurm.conf):
                continue
            pids |= {p.pid} | {c.pid for c in p.children(recursive=True)}
        except psutil.Error:
            continue
    return pids


def run_cli(args: list[str], env: dict, cwd: Path, timeout: float = 240):
    return subprocess.run(
        [CASCADE, *args], env=env, cwd=cwd, capture_output=True, text=True, timeout=timeout
    )


def test_slurm_run_matches_local_cluster(tmp_path, slurm, cluster_reference) -> None:
    text = cluster_spec_text("slurm2")
    (tmp_path / "s.toml").write_text(text)
    t0 = time.perf_counter()
    out = run_cli(
        ["run", "s.toml", "--store", "results", "--catalog", "catalog", *SLURM_RUN, "2"],
        slurm.env,
        tmp_path,
    )
    wall = time.perf_counter() - t0
    assert out.returncode == 0, out.stderr + slurm.log_tail()
    assert "jobs " in out.stderr  # the progress lines count pending/running jobs
    store = tmp_path / "results" / "slurm2.zarr"
    assert_same_run(store, cluster_reference[3200, 4])
    # Both jobs ran a worker: their logs name the TLS scheduler they connected to.
    logs = sorted((tmp_path / "results" / "slurm2.jobs").glob("*.err"))
    assert len(logs) == 2, logs
    assert all("tls://127.0.0.1:" in p.read_text() for p in logs)
    slurm.wait_until_empty(30)
    assert not (tmp_path / "results" / ".slurm2.tls").exists()  # temporary keys removed
    print(f"slurm --jobs 2 run: {wall:.1f} s wall")


def test_scancel_of_a_worker_job_mid_run(tmp_path, slurm, cluster_reference) -> None:
    text = cluster_spec_text("scancel", 12000, 16)
    (tmp_path / "s.toml").write_text(text)
    args = ["run", "s.toml", "--store", "results", "--catalog", "catalog", *SLURM_RUN, "2"]
    proc = subprocess.Popen(
        [CASCADE, *args],
        env=slurm.env,
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    work = tmp_path / "results" / "scancel.shards"
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and len(list(work.glob("*.npz"))) < 2:
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.05)
        jobs = [j for j, name, state in slurm.queue() if name == "cascade-scancel"]
        assert len(jobs) == 2, slurm.queue()
        # Scheduler and dashboard (in the client), and each job's nanny, worker and worker
        # HTTP server: all on 127.0.0.1, as told (--interface lo).
        listening = listening_addresses({proc.pid} | worker_job_pids(slurm))
        assert len(listening) == 2 + 2 * 3, listening
        assert all(a.startswith("127.0.0.1:") for a in listening), listening
        assert slurm.run("scancel", jobs[0]).returncode == 0
        done_at_cancel = len(list(work.glob("*.npz")))
        _, stderr = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.terminate()
            proc.wait(timeout=60)
    assert proc.returncode == 0, stderr + slurm.log_tail()
    assert done_at_cancel < 32, "the run finished before a job could be cancelled"
    assert_same_run(tmp_path / "results" / "scancel.zarr", cluster_reference[12000, 16])
    slurm.wait_until_empty(30)


def test_sbatch_script_runs_to_completion(tmp_path, slurm, cluster_reference) -> None:
    text = cluster_spec_text("batch")
    (tmp_path / "s.toml").write_text(text)
    # One client job and (adaptive, at most) one worker job fill the node's 2 CPUs.
    out = run_cli(
        [
            "sbatch",
            "s.toml",
            "--store",
            "results",
            "--catalog",
            "catalog",
            *JOB_FLAGS,
            "--adapt",
            "0,1",
        ],
        slurm.env,
        tmp_path,
    )
    assert out.returncode == 0, out.stderr
    script = tmp_path / "batch.sh"
    script.write_text(out.stdout)
    submitted = slurm.run("sbatch", "--parsable", str(script))
    assert submitted.returncode == 0, submitted.stderr
    job = submitted.stdout.strip().split(";")[0]
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline and any(j == job for j, _, _ in slurm.queue()):
        time.sleep(0.25)
    log = (tmp_path / f"cascade-batch-client-{job}.out").read_text()
    assert "run 'batch' complete" in log, log + slurm.log_tail()
    assert_same_run(tmp_path / "results" / "batch.zarr", cluster_reference[3200, 4])
    slurm.wait_until_empty(30)


def test_store_a_worker_cannot_see(tmp_path, slurm) -> None:
    """The worker job runs in its own mount namespace with an empty tmpfs over the directory
    that holds the store: the path exists there, but it is another filesystem."""
    site = tmp_path / "site"
    site.mkdir()
    (tmp_path / "s.toml").write_text(cluster_spec_text("blind"))
    hide = (
        f"unshare --mount --propagation private sh -c "
        f"'mount -t tmpfs tmpfs {site} && exec {sys.executable} \"$@\"' hide-store"
    )
    env = {
        **slurm.env,
        "DASK_JOBQUEUE__SLURM__PYTHON": hide,
        "DASK_JOBQUEUE__SLURM__LOG_DIRECTORY": str(tmp_path / "logs"),
        "DASK_JOBQUEUE__SLURM__SHARED_TEMP_DIRECTORY": str(tmp_path / "tls"),
    }
    out = run_cli(
        [
            "run",
            "s.toml",
            "--store",
            str(site / "results"),
            "--catalog",
            "catalog",
            *SLURM_RUN,
            "1",
        ],
        env,
        tmp_path,
    )
    assert out.returncode == 2, out.stderr + slurm.log_tail()
    error = [line for line in out.stderr.splitlines() if line.startswith("cascade: error:")]
    assert len(error) == 1, out.stderr
    assert f"store directory {site / 'results'} is not visible" in error[0]
    assert f"on host {os.uname().nodename}" in error[0]
    assert "Traceback" not in out.stderr
    assert not (site / "results").exists()  # nothing written: not even the directory
    assert not (tmp_path / "catalog").exists()
    slurm.wait_until_empty(30)


def test_slurm_settings_refused_before_any_job(tmp_path, slurm, capsys) -> None:
    from pipeline.cli import main

    (tmp_path / "s.toml").write_text(cluster_spec_text("bad"))
    args = ["run", str(tmp_path / "s.toml"), "--store", str(tmp_path / "r"), "--cluster", "slurm"]
    assert main([*args, "--adapt", "3,1"]) == 2
    assert capsys.readouterr().err == (
        "cascade: error: --adapt: need 0 <= MIN <= MAX and MAX >= 1, got 3,1\n"
    )
    assert not slurm.queue()
    assert not (tmp_path / "r").exists()


@pytest.fixture(autouse=True)
def _no_job_left(request):
    yield
    if "slurm" in request.fixturenames:
        slurm = request.getfixturevalue("slurm")
        assert not slurm.queue(), f"jobs left in squeue: {slurm.queue()}"
