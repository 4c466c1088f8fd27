"""pipeline.store.verification: every check `cascade verify` reports, in one read-only call."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from pipeline.store import imf_attrs, run_store, zarr_io
from pipeline.store.verification import verify_run_store
from pipeline.sweep.runner import run_sweep
from pipeline.sweep.spec import parse_spec
from tests.conftest import small_spec_text


@pytest.fixture(scope="module")
def finished(tmp_path_factory, dask_inproc) -> Path:
    d = tmp_path_factory.mktemp("verification")
    spec = parse_spec(small_spec_text(name="ver", levels=6, prune=4, cascades=8, shards=2))
    return run_sweep(spec, d / "r", catalog_dir=d / "c", client=dask_inproc).store


def _copy(finished: Path, tmp_path: Path) -> Path:
    store = tmp_path / finished.name
    shutil.copytree(finished, store)
    return store


def test_an_intact_run(finished: Path) -> None:
    for quick in (False, True):
        found = verify_run_store(finished, quick=quick)
        assert found.intact and found.quick == quick
        assert found.status == "complete" and found.layout_recorded and found.has_manifest
        assert found.region_damage == [] and found.layout_damage == ()
        assert found.damaged_shard_files == () and found.outdated_evaluation is None
        assert found.regions is not None and bool(found.regions.done["cascade"].all())


def test_a_damaged_plane_is_named_and_the_store_untouched(finished: Path, tmp_path: Path) -> None:
    store = _copy(finished, tmp_path)
    counts = zarr_io.open_array(store, "cascade/counts", mode="r")
    shard = store / "cascade" / "counts" / counts.metadata.encode_chunk_key((1, 2, 0, 0))
    raw = bytearray(shard.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    shard.write_bytes(bytes(raw))
    before = sorted((p.name, p.stat().st_mtime_ns) for p in store.rglob("*"))
    found = verify_run_store(store)
    assert not found.intact
    assert {(d.group, d.st_index) for d in found.region_damage} == {("cascade", 1)}
    assert sorted((p.name, p.stat().st_mtime_ns) for p in store.rglob("*")) == before


def test_a_dead_runs_status_and_an_outdated_evaluation_are_reported(
    finished: Path, tmp_path: Path
) -> None:
    store = _copy(finished, tmp_path)
    run_store.set_status(store, "running")  # as a killed run leaves it: no lock holder
    root = zarr_io.open_root(store, mode="r+")
    root["imf"].attrs[imf_attrs.EVALUATION_VERSION_ATTR] = imf_attrs.EVALUATION_VERSION - 1
    zarr_io.consolidate(store)
    found = verify_run_store(store)
    assert found.status == "interrupted (process gone)"
    assert found.outdated_evaluation is not None and "reevaluate" in found.outdated_evaluation


def test_metadata_the_region_checks_need_stops_them_and_is_named(
    finished: Path, tmp_path: Path
) -> None:
    store = _copy(finished, tmp_path)
    (store / "cascade" / "St_L" / "zarr.json").write_text("{ not json")
    found = verify_run_store(store)
    assert found.regions is None and found.regions_error and not found.intact
    assert any("St_L" in d.describe() for d in found.layout_damage)
