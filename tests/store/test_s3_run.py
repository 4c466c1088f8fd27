"""Runs on object storage against the real S3 server the tests start (tests/s3_server.py):
the same sweep to ``s3://bucket/prefix`` and to a local directory gives bit-identical stores,
and no output (the bucket's objects, the catalog, logs) holds the secret key."""

from __future__ import annotations

import numpy as np
import zarr

from pipeline.store import location
from pipeline.sweep.runner import run_sweep
from pipeline.sweep.spec import parse_spec
from tests.conftest import small_spec_text


def _arrays(store) -> dict[str, np.ndarray]:
    """Every data array of both groups, by its path."""
    root = zarr.open_group(location.zarr_store(store, read_only=True), mode="r")
    out = {}
    for group in ("cascade", "imf"):
        for name, arr in root[group].arrays():
            out[f"{group}/{name}"] = arr[...]
    return out


def test_a_run_to_s3_is_bit_identical_to_the_local_run(
    s3_server, s3_bucket, dask_inproc, tmp_path, caplog
) -> None:
    text = small_spec_text(name="s3run")
    local = run_sweep(
        parse_spec(text), tmp_path / "local", catalog_dir=tmp_path / "c1", client=dask_inproc
    )
    url = f"s3://{s3_bucket}/runs"
    remote = run_sweep(parse_spec(text), url, catalog_dir=tmp_path / "c2", client=dask_inproc)
    assert str(remote.store) == f"{url}/s3run.zarr"
    a, b = _arrays(local.store), _arrays(remote.store)
    assert sorted(a) == sorted(b)
    assert {"cascade/counts", "imf/peak_state"} <= set(a)
    assert np.count_nonzero(a["cascade/counts"]) > 0
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    # the shard files are gone once the run is complete, as on local disk
    assert not location.as_path(f"{url}/s3run.shards").exists()
    entry = (tmp_path / "c2").glob("*")
    text_out = "".join(p.read_text() for p in entry if p.is_file())
    assert url in text_out
    secret = s3_server.secret_key
    assert secret not in text_out
    assert secret not in caplog.text
    for obj in location.as_path(f"s3://{s3_bucket}").rglob("*"):
        assert secret.encode() not in obj.read_bytes(), obj


def test_cascade_run_and_verify_on_s3_and_open_run_lazily(
    s3_server, s3_bucket, dask_inproc, tmp_path, capsys, caplog, monkeypatch
) -> None:
    """``cascade run SPEC --store s3://...`` (in this process, its runner given the in-process
    cluster), then ``cascade verify`` and ``open_run`` of the URL; the secret is in no
    output."""
    import functools
    import logging

    from pipeline.sweep import runner

    monkeypatch.setattr(
        runner, "run_sweep", functools.partial(runner.run_sweep, client=dask_inproc)
    )

    import pipeline
    from tests.cli_helpers import in_process

    caplog.set_level(logging.DEBUG, logger="pipeline")
    spec = tmp_path / "s3cli.toml"
    spec.write_text(small_spec_text(name="s3cli"))
    url = f"s3://{s3_bucket}/team/runs"
    catalog = tmp_path / "catalog"
    run = in_process(
        ["run", str(spec), "--store", url, "--catalog", str(catalog)],
        capsys,
    )
    assert run.returncode == 0, run.stderr
    assert f"results: {url}/s3cli.zarr" in run.stdout
    ver = in_process(["verify", f"{url}/s3cli.zarr", "--catalog", str(catalog)], capsys)
    assert ver.returncode == 0, ver.stdout + ver.stderr
    quick = in_process(["verify", "--quick", "s3cli", "--catalog", str(catalog)], capsys)
    assert quick.returncode == 0, quick.stdout + quick.stderr
    tree = pipeline.open_run("s3cli", catalog_dir=catalog)
    try:
        counts = tree["cascade"]["counts"]
        assert counts.chunks is not None  # lazy: dask-backed, nothing read yet
        assert int(counts.isel(St_L=0).sum().compute()) > 0
    finally:
        tree.close()
    # a second run of the complete store: nothing to compute, the check only
    again = in_process(
        ["run", str(spec), "--store", url, "--catalog", str(catalog)],
        capsys,
    )
    assert again.returncode == 0, again.stderr
    listed = in_process(["catalog", "--catalog", str(catalog), "list"], capsys)
    assert listed.returncode == 0 and f"{url}/s3cli.zarr" in listed.stdout, listed
    assert "complete" in listed.stdout
    removed = in_process(["catalog", "--catalog", str(catalog), "rm", "s3cli", "--yes"], capsys)
    assert removed.returncode != 0 and "does not remove yet" in removed.stderr, removed
    assert location.as_path(f"{url}/s3cli.zarr/zarr.json").exists()  # kept, as said
    secret = s3_server.secret_key
    outputs = [run.stdout, run.stderr, ver.stdout, ver.stderr, quick.stdout, quick.stderr]
    outputs += [again.stdout, again.stderr, listed.stdout, removed.stderr, caplog.text]
    outputs += [p.read_text() for p in catalog.rglob("*") if p.is_file()]
    assert all(secret not in text for text in outputs)
    assert any(url in p.read_text() for p in catalog.glob("*.toml"))
    for obj in location.as_path(f"s3://{s3_bucket}").rglob("*"):
        assert secret.encode() not in obj.read_bytes(), obj
