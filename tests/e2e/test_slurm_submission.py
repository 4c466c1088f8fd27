"""`cascade run --cluster slurm` when a worker job cannot be submitted (issue 33, item 8), against
the real one-node SLURM of tests/slurm_cluster.py: a partition that does not exist, `sbatch`
missing from the PATH, an `sbatch` that never answers, and SIGTERM while it hangs. Each ends with
one line, nothing of the run is left (not even `results/NAME.jobs`), and the same store then runs
to completion. Hostile cluster values are refused before any job.

These start the real console script: the process boundary (its exit status, SIGTERM, the PATH it
finds `sbatch` on) is what is tested."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from tests.conftest import cluster_spec_text
from tests.e2e.test_slurm import CASCADE, JOB_FLAGS, SLURM_RUN, assert_same_run, run_cli

RUN = ["run", "s.toml", "--store", "results", "--catalog", "catalog"]


def _error_line(stderr: str) -> str:
    assert "Traceback" not in stderr, stderr
    errors = [line for line in stderr.splitlines() if line.startswith("cascade: error:")]
    assert len(errors) == 1, stderr
    # the progress lines before it are the run's own; no library logging is printed
    assert all(
        line.startswith(("starting the Slurm cluster", "waiting for a worker", "cascade: error:"))
        for line in stderr.splitlines()
    ), stderr
    return errors[0]


def _nothing_left(tmp_path: Path) -> None:
    assert not (tmp_path / "results").exists(), sorted((tmp_path / "results").rglob("*"))
    assert not (tmp_path / "catalog").exists()


def _fake_sbatch(directory: Path) -> Path:
    """An ``sbatch`` that never answers (a controller that does not respond), on a PATH of its
    own ahead of the real one."""
    directory.mkdir()
    fake = directory / "sbatch"
    fake.write_text("#!/bin/sh\nexec sleep 600\n")
    fake.chmod(0o755)
    return directory


def _sleepers(directory: Path) -> list[int]:
    """PIDs of the fake sbatch's ``sleep`` still running (there must be none)."""
    import psutil

    out = []
    for p in psutil.process_iter(["cmdline", "environ"]):
        try:
            if p.info["cmdline"] == ["sleep", "600"] and str(directory) in (
                (p.info["environ"] or {}).get("PATH", "")
            ):
                out.append(p.pid)
        except psutil.Error:
            continue
    return out


def test_a_partition_that_does_not_exist(tmp_path, slurm, cluster_reference) -> None:
    (tmp_path / "s.toml").write_text(cluster_spec_text("nopart"))
    args = [*RUN, *SLURM_RUN, "1"]
    t0 = time.monotonic()
    out = run_cli([*args, "--queue", "nosuch"], slurm.env, tmp_path, timeout=180)
    assert out.returncode == 2, out.stderr + slurm.log_tail()
    line = _error_line(out.stderr)
    assert line.startswith(
        "cascade: error: --cluster slurm: a worker job could not be submitted: sbatch: error: "
        "invalid partition specified: nosuch"
    ), line
    assert line.endswith("; nothing was created"), line
    print(f"refused in {time.monotonic() - t0:.1f} s")
    _nothing_left(tmp_path)
    assert not slurm.queue()
    # the store is where it was: the same command with the real partition runs it
    out = run_cli([*args, "--queue", "debug"], slurm.env, tmp_path, timeout=240)
    assert out.returncode == 0, out.stderr + slurm.log_tail()
    assert_same_run(tmp_path / "results" / "nopart.zarr", cluster_reference[3200, 4])
    slurm.wait_until_empty(30)


def test_sbatch_missing_from_the_path(tmp_path, slurm) -> None:
    (tmp_path / "s.toml").write_text(cluster_spec_text("nosbatch"))
    empty = tmp_path / "bin"
    empty.mkdir()
    env = {**slurm.env, "PATH": str(empty)}
    out = run_cli(
        [*RUN, *JOB_FLAGS, "--cluster", "slurm", "--adapt", "0,2"],
        env,
        tmp_path,
        timeout=180,
    )
    assert out.returncode == 1, out.stderr  # the environment's failure
    assert _error_line(out.stderr) == (
        "cascade: error: --cluster slurm: a worker job could not be submitted: cannot run "
        "sbatch: No such file or directory; nothing was created"
    )
    _nothing_left(tmp_path)


def test_an_sbatch_that_never_answers_ends_after_the_connect_timeout(tmp_path, slurm) -> None:
    (tmp_path / "s.toml").write_text(cluster_spec_text("hung"))
    fake = _fake_sbatch(tmp_path / "fakebin")
    env = {**slurm.env, "PATH": f"{fake}:{slurm.env['PATH']}"}
    t0 = time.monotonic()
    out = run_cli(
        [*RUN, *SLURM_RUN, "2", "--connect-timeout", "3"],
        env,
        tmp_path,
        timeout=180,
    )
    wall = time.monotonic() - t0
    assert out.returncode == 1, out.stderr
    assert _error_line(out.stderr) == (
        "cascade: error: --cluster slurm: a worker job could not be submitted: sbatch did not "
        "answer within 3s (--connect-timeout); nothing was created"
    )
    assert wall < 150, wall  # the 600 s sbatch was not waited for
    _nothing_left(tmp_path)
    assert not _sleepers(fake)  # the hung sbatch and what it started were killed


def test_sigterm_while_sbatch_hangs_cleans_up(tmp_path, slurm) -> None:
    (tmp_path / "s.toml").write_text(cluster_spec_text("term"))
    fake = _fake_sbatch(tmp_path / "fakebin")
    env = {**slurm.env, "PATH": f"{fake}:{slurm.env['PATH']}"}
    args = [*RUN, *SLURM_RUN, "1"]
    proc = subprocess.Popen(
        [CASCADE, *args, "--connect-timeout", "600"],
        env=env,
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        jobs_dir = tmp_path / "results" / "term.jobs"
        deadline = time.monotonic() + 120
        while not (jobs_dir.exists() and _sleepers(fake)):  # sbatch is under way
            assert time.monotonic() < deadline, "sbatch was never started"
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.2)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=120)
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr, stderr
    assert stderr.splitlines()[-1] == "cascade: interrupted; run the same command again to resume"
    assert took < 60, took  # not the 600 s connect timeout
    _nothing_left(tmp_path)
    assert not _sleepers(fake)


@pytest.mark.parametrize(
    ("flag", "value"),
    [
        ("--queue", "debug\ntouch pwned"),
        ("--account", "a;touch pwned"),
        ("--queue", "$(touch pwned)"),
        ("--interface", "`touch pwned`"),
    ],
)
def test_hostile_values_are_refused_before_any_job(flag, value, tmp_path, slurm) -> None:
    (tmp_path / "s.toml").write_text(cluster_spec_text("hostile"))
    out = run_cli(
        [*RUN, *SLURM_RUN, "1", flag, value],
        slurm.env,
        tmp_path,
        timeout=120,
    )
    assert out.returncode == 2, out.stderr
    assert _error_line(out.stderr).startswith(f"cascade: error: {flag}: "), out.stderr
    _nothing_left(tmp_path)
    assert not slurm.queue()
    assert not (tmp_path / "pwned").exists()
    assert not os.path.exists("pwned")


@pytest.fixture(autouse=True)
def _no_job_left(request):
    yield
    slurm = request.getfixturevalue("slurm")
    assert not slurm.queue(), f"jobs left in squeue: {slurm.queue()}"
