"""Failure and deployment paths: a killed client, a killed worker, real scheduler/worker processes.

Each run is compared bit for bit with the same sweep computed eagerly in this process.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from pipeline.sweep.runner import dask_client as embedded_client
from pipeline.sweep.runner import run_sweep
from pipeline.sweep.spec import parse_spec
from pipeline.sweep.workspace import store_paths
from tests.conftest import small_spec_text
from tests.e2e.test_run import eager_counts

ROOT = Path(__file__).resolve().parents[2]
CASCADE = shutil.which("cascade") or str(Path(sys.executable).with_name("cascade"))
DASK = str(Path(sys.executable).with_name("dask"))

# One St_L, many shards of ~0.1-0.5 s each, so a run can be interrupted part-way.
SLOW_SPEC = """
name = "{name}"
[cascade]
method = "montecarlo"
St_L = [0.04]
levels = 16
prune_level = 10
cascades = 9600
shards = 24
seed = 3
bins = 64
log10_range = [-6.0, 6.0]
[nebula]
region = "inner"
alpha = [1e-3]
F_rho = [1, 10]
A_ratio = [1]
F_beta = [1]
thresholds = ["nominal"]
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(predicate, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout}s waiting for {what}")


def cube_counts(store: Path) -> np.ndarray:
    return xr.open_zarr(store, group="cascade").counts.values


@pytest.fixture(scope="module")
def slow_spec_eager():
    spec = parse_spec(SLOW_SPEC.format(name="slow"))
    return spec, eager_counts(spec)[0]


def test_client_killed_mid_run_then_resumed(tmp_path, slow_spec_eager) -> None:
    spec, expected = slow_spec_eager
    spec_file = tmp_path / "slow.toml"
    spec_file.write_text(SLOW_SPEC.format(name="slow"))
    store, work = store_paths(spec, tmp_path / "results")
    args = [
        CASCADE,
        "run",
        str(spec_file),
        "--store",
        str(tmp_path / "results"),
        "--catalog",
        str(tmp_path / "catalog"),
    ]
    proc = subprocess.Popen(
        args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    try:
        wait_for(
            lambda: work.exists() and len(list(work.glob("*.npz"))) >= 3,
            120,
            "three finished shards",
        )
    finally:
        # SIGKILL the client and its embedded cluster: nothing gets to clean up.
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finished_before = len(list(work.glob("*.npz")))
    assert finished_before < 24, "the run finished before it could be interrupted"
    out = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    m = re.search(r"shards: (\d+) computed, (\d+) reused", out.stdout)
    assert m, out.stdout
    computed, reused = int(m.group(1)), int(m.group(2))
    assert reused >= finished_before - 1  # a file may land between our count and the kill
    assert computed + reused == 24
    np.testing.assert_array_equal(cube_counts(store)[0], expected[0])


def test_worker_killed_mid_run(tmp_path, slow_spec_eager) -> None:
    spec, expected = slow_spec_eager
    _, work = store_paths(spec, tmp_path / "results")
    box: dict = {}
    with embedded_client(None, workers=2, threads_per_worker=1, memory_limit=None) as client:
        pids = list(client.run(os.getpid).values())

        def target() -> None:
            try:
                box["report"] = run_sweep(
                    spec, tmp_path / "results", catalog_dir=tmp_path / "catalog", client=client
                )
            except BaseException as err:  # surfaced below
                box["error"] = err

        t = threading.Thread(target=target)
        t.start()
        wait_for(
            lambda: work.exists() and len(list(work.glob("*.npz"))) >= 2, 120, "two finished shards"
        )
        os.kill(pids[0], signal.SIGKILL)
        t.join(timeout=300)
        assert not t.is_alive()
    assert "error" not in box, box.get("error")
    np.testing.assert_array_equal(cube_counts(box["report"].store), expected)


def compose_commands() -> dict[str, list[str]]:
    """The `command:` lists of docker-compose.yml (flow sequences, so valid JSON)."""
    out = {}
    service = None
    for line in (ROOT / "docker-compose.yml").read_text().splitlines():
        m = re.match(r"^  (\w+):\s*$", line)
        if m:
            service = m.group(1)
        m = re.match(r"^    command:\s*(\[.*\])\s*$", line)
        if m and service:
            out[service] = json.loads(m.group(1))
    return out


def test_real_scheduler_and_workers_match_local_cluster(tmp_path, dask_client) -> None:
    cmds = compose_commands()
    assert cmds["scheduler"][:2] == ["dask", "scheduler"]
    assert cmds["worker"][:2] == ["dask", "worker"]
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    sched_cmd = [DASK, *cmds["scheduler"][1:]]
    sched_cmd[sched_cmd.index("--host") + 1] = "127.0.0.1"
    sched_cmd[sched_cmd.index("--port") + 1] = str(port)
    sched_cmd[sched_cmd.index("--dashboard-address") + 1] = "127.0.0.1:0"
    sched_cmd += ["--idle-timeout", "300"]  # stops by itself if the test dies
    worker_cmd = [DASK, *cmds["worker"][1:]]
    worker_cmd[worker_cmd.index("tcp://scheduler:8786")] = address
    worker_cmd += ["--host", "127.0.0.1", "--death-timeout", "60", "--no-dashboard"]
    procs = [subprocess.Popen(sched_cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        time.sleep(1.0)
        procs += [
            subprocess.Popen(worker_cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            for _ in range(2)
        ]
        spec_text = small_spec_text(name="remote")
        spec_file = tmp_path / "remote.toml"
        spec_file.write_text(spec_text)
        out = subprocess.run(
            [
                CASCADE,
                "run",
                str(spec_file),
                "--store",
                str(tmp_path / "remote"),
                "--catalog",
                str(tmp_path / "catalog"),
                "--scheduler",
                address,
            ],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert out.returncode == 0, out.stderr
        local = run_sweep(
            parse_spec(spec_text),
            tmp_path / "local",
            catalog_dir=tmp_path / "catalog-local",
            client=dask_client,
        )
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
    remote_store = tmp_path / "remote" / "remote.zarr"
    np.testing.assert_array_equal(cube_counts(remote_store), cube_counts(local.store))
    a = xr.open_zarr(remote_store, group="imf")
    b = xr.open_zarr(local.store, group="imf")
    for name in ("I_P", "D_peak_km", "N_peak", "Mdot_ratio"):
        np.testing.assert_array_equal(a[name].values, b[name].values)


def test_the_in_process_cluster_writes_what_the_worker_processes_write(
    figure_runs, dask_client, tmp_path
) -> None:
    """``figure_runs`` (and the other fast-tier runs) use the in-process cluster of
    tests/conftest.py; the same specs on the session's worker processes write bit-identical
    data arrays (the tasks are the same functions, the results deterministic)."""
    from tests.conftest import figure_run_text
    from tests.e2e.test_reliability import assert_bit_identical, store_arrays

    for method, store in figure_runs.items():
        spec = parse_spec(figure_run_text(method))
        report = run_sweep(spec, tmp_path, catalog_dir=tmp_path / "catalog", client=dask_client)
        assert report.store != store
        assert report.cascade_tasks > 0 and report.evaluate_tasks > 0  # computed, not copied
        assert_bit_identical(report.store, store_arrays(store))
