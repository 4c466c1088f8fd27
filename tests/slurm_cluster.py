"""A real one-node SLURM cluster on 127.0.0.1 for the tests: munged, slurmctld and slurmd.

Everything (munge key and socket, slurm.conf, state, spool, logs) lives in one temporary
directory; nothing under /etc is touched. The daemons run in the foreground as children of the
test process and are stopped by PID. Needs root (slurmd starts jobs as their owner), Debian's
``slurm-wlm`` and ``munge`` packages (``.ci/run`` installs them).
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

NODE_CPUS = 2
NODE_MEMORY_MB = 3000  # two 1 GB worker jobs, or a client job and a worker job, fit
BINARIES = ("munged", "mungekey", "slurmctld", "slurmd", "sinfo", "sbatch", "squeue", "scancel")

SLURM_CONF = """\
ClusterName=cascadetest
SlurmctldHost=localhost(127.0.0.1)
SlurmctldPort={ctld_port}
SlurmdPort={slurmd_port}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket={munge_socket}
# Bind to 127.0.0.1 (what localhost resolves to), not to every interface.
CommunicationParameters=NoCtldInAddrAny,NoInAddrAny
StateSaveLocation={root}/state
SlurmdSpoolDir={root}/spool
SlurmctldPidFile={root}/slurmctld.pid
SlurmdPidFile={root}/slurmd.pid
SlurmctldLogFile={root}/log/slurmctld.log
SlurmdLogFile={root}/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SwitchType=switch/none
MpiDefault=none
ReturnToService=2
SchedulerType=sched/builtin
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
JobCompType=jobcomp/none
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
InactiveLimit=0
KillWait=5
MinJobAge=5
NodeName=localhost NodeAddr=127.0.0.1 CPUs={cpus} RealMemory={memory} State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
"""


def missing_binaries() -> list[str]:
    return [b for b in BINARIES if shutil.which(b) is None]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class SlurmCluster:
    """A running one-node cluster; ``env`` points SLURM's commands at it."""

    root: Path
    conf: Path
    env: dict[str, str]
    procs: list[subprocess.Popen] = field(default_factory=list)
    startup_s: float = 0.0

    def run(self, *args: str, timeout: float = 60) -> subprocess.CompletedProcess:
        return subprocess.run(
            list(args), env=self.env, capture_output=True, text=True, timeout=timeout
        )

    def queue(self) -> list[tuple[str, str, str]]:
        """``(job id, name, state)`` of every job SLURM still knows as queued or running."""
        out = self.run("squeue", "--noheader", "--format=%i|%j|%T")
        rows = [tuple(line.split("|")) for line in out.stdout.splitlines() if line.strip()]
        return [r for r in rows if len(r) == 3]  # type: ignore[misc]

    def wait_until_empty(self, timeout: float = 60) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if not self.queue():
                return
            time.sleep(0.25)
        raise AssertionError(f"jobs still queued after {timeout}s: {self.queue()}")

    def stop(self) -> None:
        """Cancel every job, then stop the daemons (slurmd, slurmctld, munged) by PID."""
        if self.procs and all(p.poll() is None for p in self.procs):
            self.run("scancel", "--full", "--user=root", timeout=30)
        for p in reversed(self.procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in reversed(self.procs):
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=15)
        self.procs.clear()

    def log_tail(self, lines: int = 30) -> str:
        out = []
        for f in sorted((self.root / "log").glob("*")):
            text = f.read_text(errors="replace").splitlines()[-lines:]
            out.append(f"--- {f.name}\n" + "\n".join(text))
        return "\n".join(out)


def start_slurm(timeout: float = 60) -> SlurmCluster:
    """Start munged, slurmctld and slurmd and wait until ``sinfo`` shows the node idle."""
    t0 = time.perf_counter()
    # munged insists that its socket directory and every parent is world-executable, which
    # pytest's 0700 temporary directories are not: use a directory of our own under /tmp.
    root = Path(tempfile.mkdtemp(prefix="cascade-slurm-"))
    root.chmod(0o755)
    for d in ("munge", "state", "spool", "log", "socket"):
        (root / d).mkdir()
    (root / "munge").chmod(0o700)
    key = root / "munge" / "munge.key"
    subprocess.run(["mungekey", "--create", f"--keyfile={key}"], check=True, timeout=30)
    munge_socket = root / "socket" / "munge.sock"
    conf = root / "slurm.conf"
    conf.write_text(
        SLURM_CONF.format(
            root=root,
            munge_socket=munge_socket,
            ctld_port=_free_port(),
            slurmd_port=_free_port(),
            cpus=NODE_CPUS,
            memory=NODE_MEMORY_MB,
        )
    )
    env = {**os.environ, "SLURM_CONF": str(conf)}
    cluster = SlurmCluster(root, conf, env)
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "env": env}
    try:
        cluster.procs.append(
            subprocess.Popen(
                [
                    "munged",
                    "--foreground",
                    f"--key-file={key}",
                    f"--socket={munge_socket}",
                    f"--pid-file={root / 'munge' / 'munged.pid'}",
                    f"--log-file={root / 'log' / 'munged.log'}",
                    f"--seed-file={root / 'munge' / 'munged.seed'}",
                ],
                **quiet,
            )
        )
        _wait(lambda: munge_socket.exists(), timeout, "the munge socket", cluster)
        cluster.procs.append(subprocess.Popen(["slurmctld", "-D", "-f", str(conf)], **quiet))
        _wait(lambda: cluster.run("sinfo").returncode == 0, timeout, "slurmctld", cluster)
        cluster.procs.append(
            subprocess.Popen(["slurmd", "-D", "-N", "localhost", "-f", str(conf)], **quiet)
        )
        _wait(
            lambda: cluster.run("sinfo", "--noheader", "--format=%T").stdout.strip() == "idle",
            timeout,
            "the node to be idle",
            cluster,
        )
    except BaseException:
        cluster.stop()
        shutil.rmtree(root, ignore_errors=True)
        raise
    cluster.startup_s = time.perf_counter() - t0
    return cluster


def _wait(predicate, timeout: float, what: str, cluster: SlurmCluster) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        dead = [p.args[0] for p in cluster.procs if p.poll() is not None]
        if dead:
            raise RuntimeError(f"{dead[0]} exited while waiting for {what}\n{cluster.log_tail()}")
        if predicate():
            return
        time.sleep(0.1)
    raise RuntimeError(f"timed out after {timeout}s waiting for {what}\n{cluster.log_tail()}")
