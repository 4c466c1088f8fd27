"""The bounded job submission of the SLURM backend without a cluster (issue 33, item 8): what a
refused, missing or hung submit command records, that a hung one and what it started are killed,
and that after start-up a failure is logged for the next scaling round instead of ending the run.
The real-SLURM cases are in tests/e2e/test_slurm_submission.py."""

from __future__ import annotations

import asyncio
import logging
import time
from pathlib import Path

import pytest

from pipeline.sweep.cluster.backends import _SubmissionFailedError, _Submissions


def script(tmp_path: Path, name: str, body: str) -> str:
    path = tmp_path / name
    path.write_text("#!/bin/sh\n" + body + "\n")
    path.chmod(0o755)
    return str(path)


def test_a_refusal_records_the_commands_stderr_as_one_line(tmp_path) -> None:
    refuse = script(
        tmp_path, "sbatch", 'echo "sbatch: error: bad partition" >&2\necho x >&2\nexit 1'
    )
    submissions = _Submissions(10.0)
    with pytest.raises(_SubmissionFailedError):
        asyncio.run(submissions.submit([refuse, "job.sh"]))
    assert submissions.failure == "sbatch: error: bad partition; x"
    assert submissions.environment is False
    # during start-up a second attempt is refused at once, without running the command again
    marker = tmp_path / "ran"
    again = script(tmp_path, "again", f"touch {marker}")
    with pytest.raises(_SubmissionFailedError):
        asyncio.run(submissions.submit([again]))
    assert not marker.exists()


def test_a_missing_command_is_the_environments_failure(tmp_path) -> None:
    submissions = _Submissions(10.0)
    with pytest.raises(_SubmissionFailedError):
        asyncio.run(submissions.submit([str(tmp_path / "no-sbatch"), "job.sh"]))
    assert submissions.failure == f"cannot run {tmp_path / 'no-sbatch'}: No such file or directory"
    assert submissions.environment is True


def test_a_hung_command_and_its_children_are_killed_after_the_timeout(tmp_path) -> None:
    pid_file = tmp_path / "child.pid"
    hung = script(tmp_path, "sbatch", f"sleep 600 &\necho $! > {pid_file}\nwait")
    submissions = _Submissions(1.0)
    t0 = time.monotonic()
    with pytest.raises(_SubmissionFailedError):
        asyncio.run(submissions.submit([hung, "job.sh"]))
    assert time.monotonic() - t0 < 30
    assert submissions.failure == f"{hung} did not answer within 1s (--connect-timeout)"
    assert submissions.environment is True
    child = int(pid_file.read_text())
    deadline = time.monotonic() + 10
    while Path(f"/proc/{child}").exists() and time.monotonic() < deadline:
        time.sleep(0.1)  # (a zombie until its parent, already killed, is reaped by init)
    stat = Path(f"/proc/{child}/stat")
    assert not stat.exists() or stat.read_text().split()[2] == "Z", "the child still runs"


def test_after_start_up_a_failure_is_logged_and_the_next_round_tries_again(
    tmp_path, caplog
) -> None:
    refuse = script(tmp_path, "sbatch", 'echo "sbatch: error: busy" >&2\nexit 1')
    accept = script(tmp_path, "ok", "echo 'Submitted batch job 42'")
    submissions = _Submissions(10.0, starting=False)
    with caplog.at_level(logging.WARNING), pytest.raises(_SubmissionFailedError):
        asyncio.run(submissions.submit([refuse]))
    assert submissions.failure is None  # nothing ends the run
    assert "a worker job could not be submitted: sbatch: error: busy" in caplog.text
    assert asyncio.run(submissions.submit([accept])) == "Submitted batch job 42\n"
