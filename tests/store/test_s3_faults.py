"""Faults of a run on object storage against the real S3 server: wrong credentials, a missing
bucket and the server stopped mid-run are one line each (no traceback, no credential), and the
interrupted run resumes to the same store as an undisturbed local run."""

from __future__ import annotations

import functools
import time

import numpy as np
import pytest
import zarr

from pipeline.store import lease, location
from pipeline.sweep import runner
from pipeline.sweep.events import TaskFinished
from pipeline.sweep.spec import parse_spec
from tests.cli_helpers import in_process
from tests.conftest import small_spec_text


@pytest.fixture
def run_in_process(monkeypatch, dask_inproc):
    """``cascade run`` in this process gives the runner the in-process cluster."""
    monkeypatch.setattr(
        runner, "run_sweep", functools.partial(runner.run_sweep, client=dask_inproc)
    )
    monkeypatch.setenv(location.RETRY_TIMEOUT_ENV, "2")  # (a dead server is said in seconds)


def _one_line(result) -> str:
    lines = result.stderr.strip().splitlines()
    assert result.returncode != 0 and "Traceback" not in result.stderr, result.stderr
    return lines[-1]


def test_wrong_credentials_are_one_line_and_write_nothing(
    s3_server, s3_bucket, run_in_process, tmp_path, capsys, monkeypatch
) -> None:
    spec = tmp_path / "creds.toml"
    spec.write_text(small_spec_text(name="creds"))
    monkeypatch.setenv("AWS_SECRET_ACCESS_KEY", "not-the-secret-at-all")
    url = f"s3://{s3_bucket}/runs"
    result = in_process(
        ["run", str(spec), "--store", url, "--catalog", str(tmp_path / "c")], capsys
    )
    line = _one_line(result)
    assert "refused the request" in line and "AWS_SECRET_ACCESS_KEY" in line
    assert "not-the-secret-at-all" not in result.stderr + result.stdout
    assert s3_server.secret_key not in result.stderr + result.stdout
    monkeypatch.setenv("AWS_SECRET_ACCESS_KEY", s3_server.secret_key)
    assert list(location.as_path(f"s3://{s3_bucket}").rglob("*")) == []
    assert not (tmp_path / "c").exists()


def test_a_missing_bucket_is_one_line(s3_bucket, run_in_process, tmp_path, capsys) -> None:
    spec = tmp_path / "nob.toml"
    spec.write_text(small_spec_text(name="nob"))
    url = f"s3://{s3_bucket}-gone/runs"
    result = in_process(
        ["run", str(spec), "--store", url, "--catalog", str(tmp_path / "c")], capsys
    )
    assert f"the bucket '{s3_bucket}-gone' does not exist" in _one_line(result)


def test_a_malformed_store_url_is_one_line(tmp_path, capsys) -> None:
    spec = tmp_path / "url.toml"
    spec.write_text(small_spec_text(name="url"))
    for bad, says in (
        ("s3://", "no bucket"),
        ("s3://A_B/x", "not a valid bucket"),
        ("gs://b/x", "unsupported"),
    ):
        result = in_process(["run", str(spec), "--store", bad], capsys)
        assert says in _one_line(result), bad


def _arrays(store) -> dict[str, np.ndarray]:
    root = zarr.open_group(location.zarr_store(store, read_only=True), mode="r")
    return {f"{g}/{name}": arr[...] for g in ("cascade", "imf") for name, arr in root[g].arrays()}


def test_the_server_stopped_mid_run_is_one_line_and_the_run_resumes_bit_identical(
    s3_own_server, run_in_process, dask_inproc, tmp_path, capsys, monkeypatch
) -> None:
    server = s3_own_server
    server.make_bucket("outage")
    text = small_spec_text(name="outage", shards=6)
    spec = tmp_path / "outage.toml"
    spec.write_text(text)
    url = "s3://outage/runs"
    argv = ["run", str(spec), "--store", url, "--catalog", str(tmp_path / "c")]
    stopped = {}
    real_execute = runner._execute

    def execute_and_stop_the_server(client, plan, ws, report, emit, *rest):
        def emit_then_stop(event):
            emit(event)
            if isinstance(event, TaskFinished) and not stopped:
                stopped["after"] = event
                server.stop()

        return real_execute(client, plan, ws, report, emit_then_stop, *rest)

    monkeypatch.setattr(runner, "_execute", execute_and_stop_the_server)
    # a short lease: the re-run below is this same process, which cannot tell its earlier
    # self gone (a new process on this host takes a dead one's lease over at once), so it
    # waits the lease out
    monkeypatch.setattr(lease, "TTL_S", 3.0)
    first = in_process(argv, capsys)
    assert stopped, first.stderr
    line = _one_line(first)
    assert f"cannot reach the S3 endpoint {server.endpoint}" in line, first.stderr
    assert "run the same command again to resume" in line
    monkeypatch.setattr(runner, "_execute", real_execute)
    # the re-run is a new `cascade run`: a cluster of its own (the first run's tasks may still
    # be retrying on the shared one, under the same keys)
    from distributed import Client, LocalCluster

    fresh = LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=False,
        dashboard_address="127.0.0.1:0",
        worker_dashboard_address="127.0.0.1:0",  # loopback only, as every test server
    )
    client = Client(fresh)
    monkeypatch.setattr(
        runner, "run_sweep", functools.partial(runner.run_sweep.func, client=client)
    )
    server.restart(bucket="outage")
    store = location.as_path(f"{url}/outage.zarr")
    deadline = time.monotonic() + 30
    while lease.is_held(store) and time.monotonic() < deadline:
        time.sleep(0.5)
    try:
        again = in_process(argv, capsys)
        assert again.returncode == 0, again.stderr
        local = runner.run_sweep.func(
            parse_spec(text), tmp_path / "local", catalog_dir=tmp_path / "c2", client=client
        )
    finally:
        client.close()
        fresh.close()
    a, b = _arrays(local.store), _arrays(store)
    assert sorted(a) == sorted(b)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    assert server.secret_key not in first.stderr + again.stderr + first.stdout + again.stdout
