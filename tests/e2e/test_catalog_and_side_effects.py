"""No side effects before success is possible, a catalog that keeps every store, and an
``open_run`` that never hands out an incomplete run silently (issue 8, item 4)."""

from __future__ import annotations

import socket
import subprocess
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

import pipeline
from pipeline.cli import EXIT_ENVIRONMENT
from pipeline.store import catalog
from pipeline.sweep.plan import make_plan
from pipeline.sweep.spec import parse_spec
from pipeline.sweep.workspace import prepare_store, store_paths
from tests.cli.test_cli import CASCADE
from tests.conftest import small_spec_text


def listing(root: Path) -> dict[str, bytes]:
    """Every file under ``root`` with its bytes (directories by name): a byte-for-byte state."""
    return {
        str(p.relative_to(root)): (p.read_bytes() if p.is_file() else b"<dir>")
        for p in sorted(root.rglob("*"))
    }


def closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]  # closed again on exit: nothing listens there


def run_of(store: str, status: str, finished: str = "") -> catalog.CatalogRun:
    return catalog.CatalogRun(store, status, "2026-12-12T17:00:00Z", finished, "0.1.0")


def registered_template(tmp_path: Path, name: str) -> tuple[Path, Path]:
    """A spec file, and its store template registered in ``tmp_path/catalog`` (no compute)."""
    text = small_spec_text(name=name, levels=4, prune=2, cascades=4, shards=2)
    spec_file = tmp_path / f"{name}.toml"
    spec_file.write_text(text)
    spec = parse_spec(text)
    store = store_paths(spec, tmp_path / "results")[0].resolve()
    prepare_store(make_plan(spec), store, tmp_path / "catalog")
    catalog.register_run(
        spec.name,
        spec.spec_hash,
        "montecarlo",
        run_of(str(store), "interrupted"),
        tmp_path / "catalog",
    )
    return spec_file, store


def test_unreachable_scheduler_is_one_line_and_touches_nothing(tmp_path: Path) -> None:
    spec_file, _ = registered_template(tmp_path, "unreach")
    before = listing(tmp_path)
    address = f"tcp://127.0.0.1:{closed_port()}"
    for store_dir in ("results", "elsewhere"):  # the existing store, and a new directory
        t0 = time.perf_counter()
        out = subprocess.run(
            [
                CASCADE,
                "run",
                str(spec_file),
                "--store",
                str(tmp_path / store_dir),
                "--catalog",
                str(tmp_path / "catalog"),
                "--scheduler",
                address,
                "--connect-timeout",
                "2",
            ],
            capture_output=True,
            text=True,
            timeout=120,
            cwd=tmp_path,
        )
        took = time.perf_counter() - t0
        assert out.returncode == EXIT_ENVIRONMENT, out  # the environment's failure, one line
        # (without the heartbeat a busy machine prints while Dask loads: progress, not output)
        lines = [
            ln for ln in out.stderr.strip().splitlines() if not ln.lstrip().startswith("... still ")
        ]
        # the phase line announcing the attempt, then the error as one line
        assert len(lines) == 2 and lines[0].startswith("connecting to the Dask scheduler at")
        assert lines[1].startswith("cascade: error: --scheduler "), out.stderr
        assert address in lines[1] and "within 2s" in lines[1] and "Traceback" not in out.stderr
        assert took < 30, took  # the 2 s timeout plus interpreter start-up, not Dask's 30 s
        assert listing(tmp_path) == before  # catalog entry, store and directories untouched
    assert not (tmp_path / "elsewhere").exists()


def test_catalog_keeps_every_store_and_reads_old_entries(tmp_path: Path) -> None:
    d = tmp_path / "catalog"
    first = catalog.register_run("s", "h" * 64, "exact", run_of("/a/s.zarr", "running"), d)
    assert [r.store for r in first.runs] == ["/a/s.zarr"]
    catalog.register_run("s", "h" * 64, "exact", run_of("/b/s.zarr", "running"), d)
    # the first store's status is updated in place; the second store stays listed
    entry = catalog.register_run("s", "h" * 64, "exact", run_of("/a/s.zarr", "complete", "x"), d)
    assert [(r.store, r.status) for r in entry.runs] == [
        ("/a/s.zarr", "complete"),
        ("/b/s.zarr", "running"),
    ]
    assert catalog.read_entry("s", d) == entry
    with pytest.raises(catalog.CatalogError, match="another spec"):
        catalog.register_run("s", "g" * 64, "exact", run_of("/c/s.zarr", "running"), d)
    # an entry of the single-pointer format is one run, and gains the second store in list form
    (d / "old.toml").write_text(
        'name = "old"\nstore = "/o/old.zarr"\nspec_hash = "hh"\nstatus = "complete"\n'
        'created = "c"\nfinished = "f"\npackage_version = "0.1.0"\nmethod = "montecarlo"\n'
    )
    old = catalog.read_entry("old", d)
    assert old.store == "/o/old.zarr" and old.status == "complete" and len(old.runs) == 1
    both = catalog.register_run("old", "hh", "montecarlo", run_of("/n/old.zarr", "running"), d)
    assert [r.store for r in both.runs] == ["/o/old.zarr", "/n/old.zarr"]
    assert "[[runs]]" in (d / "old.toml").read_text()


def test_catalog_list_shows_every_store(tmp_path: Path, capsys) -> None:
    from pipeline.cli import main

    d = tmp_path / "catalog"
    catalog.register_run("s", "h" * 64, "exact", run_of("/a/s.zarr", "complete", "x"), d)
    catalog.register_run("s", "h" * 64, "exact", run_of("/b/s.zarr", "interrupted"), d)
    assert main(["catalog", "--catalog", str(d), "list"]) == 0
    rows = [ln.split() for ln in capsys.readouterr().out.splitlines()[1:]]
    assert [(r[0], r[1], r[-1]) for r in rows] == [
        ("s", "complete", "/a/s.zarr"),
        ("s", "interrupted", "/b/s.zarr"),
    ]


def test_open_run_refuses_an_incomplete_run_unless_allowed(tmp_path: Path) -> None:
    _, store = registered_template(tmp_path, "partial")
    for target in ("partial", str(store)):
        with pytest.raises(catalog.IncompleteRunError) as err:
            pipeline.open_run(target, catalog_dir=str(tmp_path / "catalog"))
        message = str(err.value)
        assert "status is 'created'" in message and "allow_incomplete=True" in message
        assert "cascade: St_L 0.01, 0.04 not written" in message
        assert "imf: St_L 0.01, 0.04 not written" in message
    with pytest.warns(RuntimeWarning, match="run is incomplete"):
        tree = pipeline.open_run(str(store), allow_incomplete=True)
    assert "probability" in tree["cascade"].ds.data_vars
    assert bool(np.isnan(tree["cascade"].ds.probability).all())  # nothing written: NaN, not 0


def test_open_run_by_name_prefers_the_complete_store(tmp_path: Path, dask_client) -> None:
    from pipeline.sweep.runner import run_sweep

    _, partial = registered_template(tmp_path, "two")
    spec = parse_spec(small_spec_text(name="two", levels=4, prune=2, cascades=4, shards=2))
    report = run_sweep(
        spec, tmp_path / "done", catalog_dir=tmp_path / "catalog", client=dask_client
    )
    entry = catalog.read_entry("two", tmp_path / "catalog")
    assert [r.store for r in entry.runs] == [str(partial), str(report.store)]
    assert [r.status for r in entry.runs] == ["interrupted", "complete"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a complete run opens without a warning
        tree = pipeline.open_run("two", catalog_dir=str(tmp_path / "catalog"))
    assert tree.attrs["status"] == "complete"
    cube = tree["cascade"].ds
    np.testing.assert_array_equal(
        cube.probability.values, cube.counts.values / cube.n_samples.values[..., None, None]
    )


def test_connect_timeout_is_a_cluster_setting() -> None:
    from pipeline.sweep import cluster

    assert cluster.resolve_settings({}).connect_timeout == cluster.DEFAULT_CONNECT_TIMEOUT_S
    assert cluster.resolve_settings({"connect_timeout": 2.5}).connect_timeout == 2.5
    with pytest.raises(cluster.ClusterError, match="--connect-timeout: must be a number"):
        cluster.resolve_settings({"connect_timeout": 0})
