"""TLS: real `dask scheduler` / `dask worker` processes on 127.0.0.1 with `cascade tls-certs`
certificates; a sweep over tls:// is compared bit for bit with the embedded LocalCluster."""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import socket
import ssl
import subprocess
import sys
from pathlib import Path

import dask
import numpy as np
import pytest
import xarray as xr

from pipeline.cli import main
from pipeline.sweep.cluster.certificates import write_certificates
from tests.conftest import cluster_spec_text, small_spec_text
from tests.e2e.test_cluster import free_port, wait_for

ROOT = Path(__file__).resolve().parents[2]
CASCADE = shutil.which("cascade") or str(Path(sys.executable).with_name("cascade"))
DASK = str(Path(sys.executable).with_name("dask"))


def listening_addresses(pids: set[int]) -> list[str]:
    """``HOST:PORT`` of every TCP socket the given processes listen on (from ``ss -ltnp``)."""
    out = subprocess.run(["ss", "-ltnpH"], capture_output=True, text=True, timeout=30).stdout
    found = []
    for line in out.splitlines():
        owners = {int(p) for p in re.findall(r"pid=(\d+)", line)}
        if owners & pids:
            found.append(line.split()[3])
    return found


def compose_commands(path: Path) -> dict[str, list[str]]:
    """The `command:` lists of a compose file (one-line flow sequences, so valid JSON)."""
    out, service = {}, None
    for line in path.read_text().splitlines():
        m = re.match(r"^  (\w+):\s*$", line)
        if m:
            service = m.group(1)
        m = re.match(r"^    command:\s*(\[.*\])\s*$", line)
        if m and service:
            out[service] = json.loads(m.group(1))
    return out


def _set(cmd: list[str], option: str, value: str) -> None:
    cmd[cmd.index(option) + 1] = value


@pytest.fixture(scope="module")
def tls_cluster(tmp_path_factory):
    """The TLS compose stack's scheduler and two workers as processes on 127.0.0.1, with
    `cascade tls-certs` certificates; yields (address, certificate files, processes)."""
    d = tmp_path_factory.mktemp("tls")
    files = write_certificates(d / "certs")
    port = free_port()
    address = f"tls://127.0.0.1:{port}"
    log = open(d / "dask.log", "w")  # noqa: SIM115 (closed below, after the processes)
    cmds = {
        k: [a.replace("/certs/", f"{d / 'certs'}/") for a in v]
        for k, v in compose_commands(ROOT / "docker-compose.tls.yml").items()
    }
    scheduler = [DASK, *cmds["scheduler"][1:]]
    _set(scheduler, "--host", "127.0.0.1")
    _set(scheduler, "--port", str(port))
    _set(scheduler, "--dashboard-address", "127.0.0.1:0")
    scheduler += ["--idle-timeout", "300"]  # stops by itself if the test process dies
    worker = [DASK, *cmds["worker"][1:]]
    worker[worker.index("tls://scheduler:8786")] = address
    worker += ["--host", "127.0.0.1", "--death-timeout", "60"]
    run = cmds["run"][-1]
    assert "--scheduler tls://scheduler:8786" in run
    assert all(f"--{o} {d / 'certs'}/" in run for o in ("tls-ca-file", "tls-cert", "tls-key"))
    procs = [subprocess.Popen(scheduler, stdout=log, stderr=log)]
    try:
        wait_for(lambda: "Scheduler at" in (d / "dask.log").read_text(), 60, "the scheduler")
        procs += [subprocess.Popen(worker, stdout=log, stderr=log) for _ in range(2)]
        wait_for(
            lambda: (d / "dask.log").read_text().count("Registered to") >= 2, 60, "two workers"
        )
        yield address, files, procs
    finally:
        # Nothing here needs a graceful exit (a worker's takes seconds): kill each process
        # tree, the worker processes the nannies started included.
        import psutil

        for p in procs:
            try:
                tree = [*psutil.Process(p.pid).children(recursive=True), psutil.Process(p.pid)]
            except psutil.NoSuchProcess:
                continue
            for q in tree:
                with contextlib.suppress(psutil.NoSuchProcess):
                    q.kill()
            psutil.wait_procs(tree, timeout=20)
        for p in procs:
            p.wait(timeout=20)
        log.close()


def run_cli(args: list[str], env: dict | None = None, timeout: float = 240):
    return subprocess.run(
        [CASCADE, *args],
        env={**os.environ, **(env or {})},
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def cli(args: list[str], capsys, config: dict | None = None) -> tuple[int, str]:
    """``cascade ARGS`` in this process (error paths: no interpreter start-up to wait for)."""
    with dask.config.set(config or {}):
        code = main(args)
    return code, capsys.readouterr().err


def test_processes_listen_on_loopback_only(tls_cluster) -> None:
    import psutil

    _, _, procs = tls_cluster
    pids = {p.pid for p in procs}  # with the worker processes their nannies started
    pids |= {c.pid for p in procs for c in psutil.Process(p.pid).children(recursive=True)}
    addresses = listening_addresses(pids)
    # scheduler: comm + dashboard; each worker: nanny + comm + its HTTP server
    assert len(addresses) == 2 + 2 * 3, addresses
    assert all(a.startswith("127.0.0.1:") for a in addresses), addresses


def test_sweep_over_tls_matches_local_cluster(tmp_path, tls_cluster, cluster_reference) -> None:
    """Address and certificates from the spec's [cluster] table (not part of its identity)."""
    address, files, _ = tls_cluster
    table = (
        f'\n[cluster]\nscheduler = "{address}"\ntls_ca_file = "{files["ca"]}"\n'
        f'tls_cert = "{files["client"]}"\ntls_key = "{files["client_key"]}"\n'
    )
    (tmp_path / "s.toml").write_text(cluster_spec_text("tls") + table)
    store_dir, catalog = str(tmp_path / "remote"), str(tmp_path / "catalog")
    out = run_cli(["run", str(tmp_path / "s.toml"), "--store", store_dir, "--catalog", catalog])
    assert out.returncode == 0, out.stderr
    remote, local = tmp_path / "remote" / "tls.zarr", cluster_reference[3200, 4]
    np.testing.assert_array_equal(
        xr.open_zarr(remote, group="cascade").counts.values,
        xr.open_zarr(local, group="cascade").counts.values,
    )
    a, b = xr.open_zarr(remote, group="imf"), xr.open_zarr(local, group="imf")
    for name in ("I_P", "D_peak_km", "N_peak", "Mdot_ratio"):
        np.testing.assert_array_equal(a[name].values, b[name].values)


def test_client_without_certificates_is_refused(tmp_path, tls_cluster, capsys) -> None:
    address, files, _ = tls_cluster
    host, port = address.removeprefix("tls://").split(":")
    # No client certificate: the scheduler ends the connection (a TLS alert, or a close) as
    # soon as it sees that; had it accepted us, recv would wait for a reply and time out.
    ctx = ssl.create_default_context(cafile=str(files["ca"]))
    ctx.check_hostname = False
    try:
        with (
            socket.create_connection((host, int(port)), timeout=20) as raw,
            ctx.wrap_socket(raw) as conn,
        ):
            conn.sendall(b"\0" * 8)
            assert conn.recv(1) == b""
    except (ssl.SSLError, ConnectionError) as err:
        assert "TIMED OUT" not in str(err).upper()
    other = write_certificates(tmp_path / "other")  # a certificate from another CA
    # Through the CLI: the missing key is named before anything is contacted.
    (tmp_path / "s.toml").write_text(small_spec_text(name="nocert"))
    store = str(tmp_path / "r")
    args = ["run", str(tmp_path / "s.toml"), "--store", store, "--scheduler", address]
    code, err = cli(
        [*args, "--tls-ca-file", str(files["ca"]), "--tls-cert", str(files["client"])],
        capsys,
    )
    assert code == 2
    assert err == (
        f"cascade: error: {address}: TLS needs a CA, a certificate and a key; missing "
        "--tls-key (or [cluster] tls_ca_file/tls_cert/tls_key, or Dask config "
        "distributed.comm.tls.*)\n"
    )
    # Another CA's certificate, from Dask's configuration: refused; one line, nothing written.
    config = {
        "distributed.comm.tls.ca-file": str(files["ca"]),
        "distributed.comm.tls.client.cert": str(other["client"]),
        "distributed.comm.tls.client.key": str(other["client_key"]),
        "distributed.comm.timeouts.connect": "3s",
    }
    code, err = cli(
        ["run", str(tmp_path / "s.toml"), "--store", store, "--scheduler", address], capsys, config
    )
    assert code == 2, err
    err = "\n".join(ln for ln in err.splitlines() if not ln.startswith("  ... still "))  # heartbeat
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"cascade: error: --scheduler {address}: TLS connection failed")
    assert not (tmp_path / "r").exists()


def test_plain_tcp_client_against_tls_scheduler(tmp_path, tls_cluster, capsys) -> None:
    address, _, _ = tls_cluster
    plain = address.replace("tls://", "tcp://")
    (tmp_path / "s.toml").write_text(small_spec_text(name="plain"))
    code, err = cli(
        ["run", str(tmp_path / "s.toml"), "--store", str(tmp_path / "r"), "--scheduler", plain],
        capsys,
        {"distributed.comm.timeouts.connect": "3s"},
    )
    assert code == 2
    assert err == (
        f"cascade: error: --scheduler {plain}: the scheduler speaks TLS; use {address} with "
        "--tls-ca-file, --tls-cert and --tls-key\n"
    )
    assert not (tmp_path / "r").exists()


def test_require_encryption_refuses_a_plain_address(tmp_path, capsys) -> None:
    (tmp_path / "s.toml").write_text(small_spec_text(name="plain"))
    port = free_port()  # nothing listens: the address is refused before any connection
    code, err = cli(
        ["run", str(tmp_path / "s.toml"), "--scheduler", f"tcp://127.0.0.1:{port}"],
        capsys,
        {"distributed.comm.require-encryption": True},
    )
    assert code == 2
    assert err == (
        f"cascade: error: tcp://127.0.0.1:{port}: Dask config "
        "distributed.comm.require-encryption is set; use a tls:// address with --tls-ca-file, "
        "--tls-cert and --tls-key\n"
    )


def test_tls_certs_command_never_overwrites(tmp_path, capsys) -> None:
    code, err = cli(["tls-certs", str(tmp_path / "c")], capsys)
    assert code == 0, err
    files = sorted(p.name for p in (tmp_path / "c").iterdir())
    assert files == sorted(
        ["ca.pem", "ca-key.pem"]
        + [f"{r}{s}" for r in ("scheduler", "worker", "client") for s in (".pem", "-key.pem")]
    )
    assert all(
        (p.stat().st_mode & 0o077) == 0 for p in (tmp_path / "c").glob("*-key.pem")
    )  # keys readable by their owner only
    before = (tmp_path / "c" / "ca.pem").read_bytes()
    code, err = cli(["tls-certs", str(tmp_path / "c")], capsys)
    assert code == 2
    assert err == (
        f"cascade: error: {tmp_path / 'c' / 'ca.pem'} exists; refusing to overwrite certificates\n"
    )
    assert (tmp_path / "c" / "ca.pem").read_bytes() == before


def test_compose_publishes_on_loopback_and_the_image_is_unprivileged() -> None:
    for name in ("docker-compose.yml", "docker-compose.tls.yml"):
        text = (ROOT / name).read_text()
        published = re.findall(r'^\s+- "(.*:\d+:\d+)"\s*$', text, flags=re.M)
        assert all(p.startswith("${CASCADE_PUBLISH:-127.0.0.1}:") for p in published), published
    assert (
        len(re.findall(r"CASCADE_PUBLISH:-127.0.0.1", (ROOT / "docker-compose.yml").read_text()))
        == 2
    )
    users = re.findall(r"^USER (\S+)", (ROOT / "Dockerfile").read_text(), flags=re.M)
    assert users and users[-1] not in ("root", "0")
    # The scheduler mounts no results volume; workers and run do.
    base = (ROOT / "docker-compose.yml").read_text()
    scheduler_block = base.split("\n  scheduler:\n")[1].split("\n  worker:\n")[0]
    assert "volumes" not in scheduler_block


def test_require_encryption_makes_the_local_cluster_use_tls() -> None:
    import psutil

    from pipeline.sweep.cluster import local_client

    with (
        dask.config.set({"distributed.comm.require-encryption": True}),
        local_client(1, 1, None) as client,
    ):
        assert client.scheduler.address.startswith("tls://127.0.0.1:")
        workers = client.scheduler_info()["workers"]
        assert workers and all(a.startswith("tls://127.0.0.1:") for a in workers)
        # Its scheduler, dashboard, nanny, worker and worker HTTP server: all on loopback.
        me = psutil.Process()
        listening = listening_addresses({me.pid} | {c.pid for c in me.children(recursive=True)})
        assert len(listening) >= 5, listening
        assert all(a.startswith("127.0.0.1:") for a in listening), listening
