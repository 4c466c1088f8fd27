"""TLS: real `dask scheduler` / `dask worker` processes on 127.0.0.1 with `cascade tls-certs`
certificates; a sweep over tls:// is compared bit for bit with the embedded LocalCluster."""

from __future__ import annotations

import os
import re
import shutil
import socket
import ssl
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from pipeline.sweep.certificates import write_certificates
from pipeline.sweep.runner import run_sweep
from pipeline.sweep.spec import parse_spec
from tests.conftest import small_spec_text
from tests.test_cluster import free_port, wait_for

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


@pytest.fixture(scope="module")
def tls_cluster(tmp_path_factory):
    """A TLS-only scheduler and two workers; yields (address, certificate files, pids)."""
    d = tmp_path_factory.mktemp("tls")
    files = write_certificates(d / "certs")
    port = free_port()
    address = f"tls://127.0.0.1:{port}"
    log = open(d / "dask.log", "w")  # noqa: SIM115 (closed below, after the processes)
    scheduler = [
        DASK,
        "scheduler",
        "--protocol",
        "tls",
        "--host",
        "127.0.0.1",
        "--port",
        str(port),
        "--dashboard-address",
        "127.0.0.1:0",
        "--tls-ca-file",
        str(files["ca"]),
        "--tls-cert",
        str(files["scheduler"]),
        "--tls-key",
        str(files["scheduler_key"]),
        "--idle-timeout",
        "300",  # stops by itself if the test process dies
    ]
    worker = [
        DASK,
        "worker",
        address,
        "--host",
        "127.0.0.1",
        "--no-dashboard",
        "--dashboard-address",
        "127.0.0.1:0",
        "--nthreads",
        "1",
        "--death-timeout",
        "60",
        "--tls-ca-file",
        str(files["ca"]),
        "--tls-cert",
        str(files["worker"]),
        "--tls-key",
        str(files["worker_key"]),
    ]
    procs = [subprocess.Popen(scheduler, stdout=log, stderr=log)]
    try:
        wait_for(lambda: "Scheduler at" in (d / "dask.log").read_text(), 60, "the scheduler")
        procs += [subprocess.Popen(worker, stdout=log, stderr=log) for _ in range(2)]
        wait_for(
            lambda: (d / "dask.log").read_text().count("Registered to") >= 2, 60, "two workers"
        )
        yield address, files, procs
    finally:
        # Workers first, while their scheduler still answers: they then close at once.
        for p in procs[1:]:
            p.terminate()
        for p in procs[1:]:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=20)
        procs[0].terminate()
        for p in procs[:1]:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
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


def test_processes_listen_on_loopback_only(tls_cluster) -> None:
    import psutil

    _, _, procs = tls_cluster
    pids = {p.pid for p in procs}  # with the worker processes their nannies started
    pids |= {c.pid for p in procs for c in psutil.Process(p.pid).children(recursive=True)}
    addresses = listening_addresses(pids)
    # scheduler: comm + dashboard; each worker: nanny + comm + its HTTP server
    assert len(addresses) == 2 + 2 * 3, addresses
    assert all(a.startswith("127.0.0.1:") for a in addresses), addresses


def test_sweep_over_tls_matches_local_cluster(tmp_path, tls_cluster, dask_client) -> None:
    """Address and certificates from the spec's [cluster] table (not part of its identity)."""
    address, files, _ = tls_cluster
    text = small_spec_text(name="tls")
    table = (
        f'\n[cluster]\nscheduler = "{address}"\ntls_ca_file = "{files["ca"]}"\n'
        f'tls_cert = "{files["client"]}"\ntls_key = "{files["client_key"]}"\n'
    )
    (tmp_path / "s.toml").write_text(text + table)
    store_dir, catalog = str(tmp_path / "remote"), str(tmp_path / "catalog")
    out = run_cli(["run", str(tmp_path / "s.toml"), "--store", store_dir, "--catalog", catalog])
    assert out.returncode == 0, out.stderr
    local = run_sweep(
        parse_spec(text), tmp_path / "local", catalog_dir=tmp_path / "c2", client=dask_client
    )
    remote = tmp_path / "remote" / "tls.zarr"
    np.testing.assert_array_equal(
        xr.open_zarr(remote, group="cascade").counts.values,
        xr.open_zarr(local.store, group="cascade").counts.values,
    )
    a, b = xr.open_zarr(remote, group="imf"), xr.open_zarr(local.store, group="imf")
    for name in ("I_P", "D_peak_km", "N_peak", "Mdot_ratio"):
        np.testing.assert_array_equal(a[name].values, b[name].values)


def test_client_without_certificates_is_refused(tmp_path, tls_cluster) -> None:
    address, files, _ = tls_cluster
    host, port = address.removeprefix("tls://").split(":")
    # No client certificate: the handshake completes, then the scheduler's alert ends it.
    ctx = ssl.create_default_context(cafile=str(files["ca"]))
    ctx.check_hostname = False
    with (
        socket.create_connection((host, int(port)), timeout=10) as raw,
        ctx.wrap_socket(raw) as conn,
        pytest.raises(ssl.SSLError, match="CERTIFICATE_REQUIRED"),
    ):
        conn.sendall(b"\0" * 8)
        conn.recv(1)
    other = write_certificates(tmp_path / "other")  # a certificate from another CA
    # Through the CLI: the missing key is named before anything is contacted.
    (tmp_path / "s.toml").write_text(small_spec_text(name="nocert"))
    out = run_cli(
        [
            "run",
            str(tmp_path / "s.toml"),
            "--store",
            str(tmp_path / "r"),
            "--scheduler",
            address,
            "--tls-ca-file",
            str(files["ca"]),
            "--tls-cert",
            str(files["client"]),
        ]
    )
    assert out.returncode == 2
    assert out.stderr.strip() == (
        f"cascade: error: {address}: TLS needs a CA, a certificate and a key; missing "
        "--tls-key (or [cluster] tls_ca_file/tls_cert/tls_key, or Dask config "
        "distributed.comm.tls.*)"
    )
    # Another CA's certificate, from Dask's configuration: refused; one line, nothing written.
    env = {
        "DASK_DISTRIBUTED__COMM__TLS__CA_FILE": str(files["ca"]),
        "DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT": str(other["client"]),
        "DASK_DISTRIBUTED__COMM__TLS__CLIENT__KEY": str(other["client_key"]),
        "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "3s",
    }
    out = run_cli(
        ["run", str(tmp_path / "s.toml"), "--store", str(tmp_path / "r"), "--scheduler", address],
        env,
    )
    assert out.returncode == 2, out.stderr
    assert len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert out.stderr.startswith(f"cascade: error: --scheduler {address}: TLS connection failed")
    assert not (tmp_path / "r").exists()


def test_plain_tcp_client_against_tls_scheduler(tmp_path, tls_cluster) -> None:
    address, _, _ = tls_cluster
    plain = address.replace("tls://", "tcp://")
    (tmp_path / "s.toml").write_text(small_spec_text(name="plain"))
    out = run_cli(
        ["run", str(tmp_path / "s.toml"), "--store", str(tmp_path / "r"), "--scheduler", plain],
        {"DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "3s"},
    )
    assert out.returncode == 2
    assert out.stderr.strip() == (
        f"cascade: error: --scheduler {plain}: the scheduler speaks TLS; use {address} with "
        "--tls-ca-file, --tls-cert and --tls-key"
    )
    assert not (tmp_path / "r").exists()


def test_require_encryption_refuses_a_plain_address(tmp_path) -> None:
    (tmp_path / "s.toml").write_text(small_spec_text(name="plain"))
    port = free_port()  # nothing listens: the address is refused before any connection
    out = run_cli(
        ["run", str(tmp_path / "s.toml"), "--scheduler", f"tcp://127.0.0.1:{port}"],
        {"DASK_DISTRIBUTED__COMM__REQUIRE_ENCRYPTION": "True"},
    )
    assert out.returncode == 2
    assert out.stderr.strip() == (
        f"cascade: error: tcp://127.0.0.1:{port}: Dask config "
        "distributed.comm.require-encryption is set; use a tls:// address with --tls-ca-file, "
        "--tls-cert and --tls-key"
    )


def test_tls_certs_command_never_overwrites(tmp_path) -> None:
    out = run_cli(["tls-certs", str(tmp_path / "c")])
    assert out.returncode == 0, out.stderr
    files = sorted(p.name for p in (tmp_path / "c").iterdir())
    assert files == sorted(
        ["ca.pem", "ca-key.pem"]
        + [f"{r}{s}" for r in ("scheduler", "worker", "client") for s in (".pem", "-key.pem")]
    )
    assert all(
        (p.stat().st_mode & 0o077) == 0 for p in (tmp_path / "c").glob("*-key.pem")
    )  # keys readable by their owner only
    before = (tmp_path / "c" / "ca.pem").read_bytes()
    again = run_cli(["tls-certs", str(tmp_path / "c")])
    assert again.returncode == 2
    assert again.stderr.strip() == (
        f"cascade: error: {tmp_path / 'c' / 'ca.pem'} exists; refusing to overwrite certificates"
    )
    assert (tmp_path / "c" / "ca.pem").read_bytes() == before
