"""The compose deployment's secrets (issue 27): every service mounts only its own certificate and
key plus the CA's certificate, never the CA's key; the TLS variant's dashboard is HTTPS."""

from __future__ import annotations

import contextlib
import os
import re
import ssl
import subprocess
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from pipeline.sweep.cluster.certificates import ROLES, write_certificates
from tests.e2e.test_cluster import free_port, wait_for
from tests.e2e.test_tls import DASK, ROOT, compose_commands

SERVICE_ROLE = {"scheduler": "scheduler", "worker": "worker", "run": "client"}


def compose_blocks(path: Path) -> dict[str, str]:
    """The text of each service's block of a compose file."""
    text = path.read_text().split("\nservices:\n", 1)[1]
    text = re.split(r"\n(?=\S)", text, maxsplit=1)[0]  # up to the next top-level key
    parts = re.split(r"^  (\w+):\s*$", text, flags=re.M)
    return dict(zip(parts[1::2], parts[2::2], strict=True))


def mounts(block: str) -> list[str]:
    return (
        re.findall(r"^\s+- (\S+)\s*$", block.split("volumes:", 1)[1], flags=re.M)
        if ("volumes:" in block)
        else []
    )


@pytest.mark.parametrize("name", ["docker-compose.yml", "docker-compose.tls.yml"])
def test_no_service_mounts_the_ca_key_or_the_whole_certificate_directory(name: str) -> None:
    text = (ROOT / name).read_text()
    blocks = compose_blocks(ROOT / name)
    assert set(blocks) == set(SERVICE_ROLE)
    for service, block in blocks.items():
        for m in mounts(block):
            source = m.split(":")[0]
            assert "ca-key" not in source, (service, m)
            assert source.rstrip("/") not in ("./certs", "certs"), (service, m)
    assert not re.search(r"^\s+- \./certs:", text, flags=re.M)


def test_each_tls_service_mounts_its_own_pair_and_the_ca_certificate() -> None:
    blocks = compose_blocks(ROOT / "docker-compose.tls.yml")
    commands = compose_commands(ROOT / "docker-compose.tls.yml")
    for service, role in SERVICE_ROLE.items():
        cert_mounts = sorted(m for m in mounts(blocks[service]) if m.startswith("./certs/"))
        want = sorted(
            f"./certs/{f}:/certs/{f}:ro" for f in ("ca.pem", f"{role}.pem", f"{role}-key.pem")
        )
        assert cert_mounts == want, service
        # and its command uses exactly those files (no other role's)
        used = set(re.findall(r"/certs/([\w.-]+)", " ".join(commands[service])))
        assert used == {"ca.pem", f"{role}.pem", f"{role}-key.pem"}, service
        others = {r for r in ROLES if r != role}
        assert not any(f"/certs/{o}" in blocks[service] for o in others), service


def test_the_tls_variant_serves_the_dashboard_over_https(tmp_path: Path) -> None:
    """The scheduler of docker-compose.tls.yml, as a real process with its environment: its
    dashboard answers HTTPS (certificate from the CA) and refuses plain HTTP."""
    files = write_certificates(tmp_path / "certs")
    block = compose_blocks(ROOT / "docker-compose.tls.yml")["scheduler"]
    env = dict(os.environ)
    for key, value in re.findall(r"^\s+(DASK_\w+):\s*(\S+)\s*$", block, flags=re.M):
        env[key] = value.replace("/certs/", f"{tmp_path / 'certs'}/")
    assert {"DASK_DISTRIBUTED__SCHEDULER__DASHBOARD__TLS__CERT"} <= set(env)
    cmd = [DASK, *compose_commands(ROOT / "docker-compose.tls.yml")["scheduler"][1:]]
    cmd = [a.replace("/certs/", f"{tmp_path / 'certs'}/") for a in cmd]
    port, dash = free_port(), free_port()
    cmd[cmd.index("--host") + 1] = "127.0.0.1"
    cmd[cmd.index("--port") + 1] = str(port)
    cmd[cmd.index("--dashboard-address") + 1] = f"127.0.0.1:{dash}"
    log = tmp_path / "scheduler.log"
    with open(log, "w") as out:
        proc = subprocess.Popen([*cmd, "--idle-timeout", "120"], stdout=out, stderr=out, env=env)
    try:
        wait_for(lambda: "dashboard at" in log.read_text(), 60, "the scheduler")
        assert f"https://127.0.0.1:{dash}" in log.read_text()
        context = ssl.create_default_context(cafile=str(files["ca"]))
        url = f"https://127.0.0.1:{dash}/health"
        got = ""

        def answers() -> bool:
            nonlocal got
            with contextlib.suppress(OSError):
                got = urllib.request.urlopen(url, context=context, timeout=5).read().decode()
            return got == "ok"

        wait_for(answers, 30, "the HTTPS dashboard")
        with pytest.raises((urllib.error.URLError, ConnectionError, OSError)):
            urllib.request.urlopen(f"http://127.0.0.1:{dash}/health", timeout=5).read()
    finally:
        proc.kill()
        proc.wait(timeout=30)
