"""The fast integrity checks (pipeline.store.integrity.verify_run, stored-bytes fingerprints)
and the resume of a complete run without a cluster (docs/integrity-checks.md).

Every damage is checked against the reference check :func:`integrity.verify_store` (zarr's own
reads, one inner chunk at a time): the fast check must find the same damaged planes.
"""

from __future__ import annotations

import hashlib
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import zarr

from pipeline import cli
from pipeline.store import cube, integrity, shard_write, zarr_io
from pipeline.sweep import cluster
from pipeline.sweep.runner import run_sweep
from pipeline.sweep.spec import parse_spec
from tests.conftest import small_spec_text
from tests.store_helpers import as_older_store

TINY_MC = {"levels": 6, "prune": 4, "cascades": 8, "shards": 2}


def exact_text(name: str) -> str:
    lines = [
        ln
        for ln in small_spec_text(name=name, levels=8).splitlines()
        if not ln.startswith(("prune_level", "cascades", "shards", "seed"))
    ]
    return "\n".join(lines).replace('"montecarlo"', '"exact"') + "\n"


def tree_hash(path: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(q for q in path.rglob("*") if q.is_file()):
        h.update(str(p.relative_to(path)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def finished(tmp_path_factory, dask_inproc) -> dict[str, tuple[Path, Path]]:
    """A finished exact and a finished Monte-Carlo run: ``method -> (store, catalog)``."""
    d = tmp_path_factory.mktemp("finished")
    out = {}
    for method, text in (
        ("exact", exact_text("fx")),
        ("montecarlo", small_spec_text(name="fm", **TINY_MC)),
    ):
        report = run_sweep(parse_spec(text), d / "r", catalog_dir=d / "c", client=dask_inproc)
        out[method] = (report.store, d / "c")
    return out


def copy_of(finished, method: str, tmp_path: Path) -> Path:
    store, _ = finished[method]
    target = tmp_path / store.name
    shutil.copytree(store, target)
    return target


def plane_file(store: Path, st_index: int, k: int) -> Path:
    name = "cascade/probability" if (store / "cascade/probability").exists() else "cascade/counts"
    arr = zarr_io.open_array(store, name, mode="r")
    return store / name / arr.metadata.encode_chunk_key((st_index, k, 0, 0))


def written_planes(store: Path) -> list[tuple[int, int]]:
    """(St_L index, N index) of every plane that has a file."""
    n_st = zarr_io.open_array(store, "cascade/St_L", mode="r").shape[0]
    n_lev = zarr_io.open_array(store, "cascade/N", mode="r").shape[0]
    return [(i, k) for i in range(n_st) for k in range(n_lev) if plane_file(store, i, k).exists()]


def damaged_planes(damage: list[integrity.Damage]) -> set[tuple[str, int, int | None]]:
    return {(d.group, d.st_index, d.N) for d in damage}


# ---------------------------------------------------------------- decoding without zarr


@pytest.mark.parametrize(
    ("bins", "dtype"), [(64, np.float32), (300, np.float32), (300, np.uint64), (500, np.float32)]
)
def test_decode_plane_gives_what_zarr_reads(tmp_path, bins, dtype) -> None:
    """Planes with empty inner chunks, a -0.0-only chunk and (bins 300) a shard hanging over
    the plane decode to exactly zarr's values; only written chunks are reported written."""
    enc = cube.plane_encoding(bins, dtype)
    arr = zarr.create_array(
        str(tmp_path / "a.zarr"),
        shape=(1, 3, bins, bins),
        dtype=dtype,
        chunks=enc["chunks"],
        shards=enc["shards"],
        compressors=enc["compressors"],
        fill_value=0,
    )
    layout = integrity.plane_layout(arr)
    assert layout is not None and layout.bins == (bins, bins)
    rng = np.random.default_rng(bins)
    planes = [np.zeros((bins, bins), dtype=dtype) for _ in range(3)]
    planes[0][bins // 3 : bins // 2, 5:9] = rng.random((bins // 2 - bins // 3, 4)) * 100
    planes[1][:] = rng.random((bins, bins)) * 100
    if dtype == np.float32:
        planes[2][-1, -1] = -0.0  # written by zarr (its bits are not the fill's), sums to 0
    for k, p in enumerate(planes):
        shard_write.write_plane(arr, (0, k), p)
    for k in range(len(planes)):
        path = tmp_path / "a.zarr" / arr.metadata.encode_chunk_key((0, k, 0, 0))
        raw = path.read_bytes() if path.exists() else None
        got, written = integrity.decode_plane(raw, layout)
        want = np.asarray(arr[0, k])
        np.testing.assert_array_equal(got, want)
        assert got.dtype == want.dtype and got.shape == want.shape
        assert np.array_equal(np.signbit(got), np.signbit(want))
        # the checksum from the written parts equals the one of the whole plane
        nonzero = any(bool(w.any()) for w in written)
        assert integrity.decode._checksum_of_plane(got, nonzero, []) == integrity.plane_checksum(
            want
        )
        # what was not reported written is the fill value: clearing the written parts (views
        # of the plane) leaves no bit set
        for w in written:
            assert np.shares_memory(w, got)
            w[...] = 0
        assert not got.view(f"u{got.itemsize}").any()
        ni, nj = layout.counts
        assert len(written) == [1, ni * nj, 1 if dtype == np.float32 else 0][k]


def test_decode_plane_refuses_damaged_bytes(tmp_path) -> None:
    enc = cube.plane_encoding(300, np.float32)
    arr = zarr.create_array(
        str(tmp_path / "a.zarr"),
        shape=(1, 1, 300, 300),
        dtype=np.float32,
        chunks=enc["chunks"],
        shards=enc["shards"],
        compressors=enc["compressors"],
        fill_value=0,
    )
    shard_write.write_plane(arr, (0, 0), np.random.default_rng(0).random((300, 300)))
    layout = integrity.plane_layout(arr)
    assert layout is not None
    raw = (tmp_path / "a.zarr" / arr.metadata.encode_chunk_key((0, 0, 0, 0))).read_bytes()
    for bad in (raw[: len(raw) // 2], raw[:-1], raw[:10], raw[:-20] + bytes(20)):
        with pytest.raises(integrity.ShardDecodeError):
            integrity.decode_plane(bad, layout)
    flipped = bytearray(raw)
    flipped[5] ^= 0x01  # the first chunk's blosc header: its decoded size
    with pytest.raises(integrity.ShardDecodeError, match="blosc header"):
        integrity.decode_plane(bytes(flipped), layout)


# ---------------------------------------------------------------- damage: fast == reference


def _delete(path: Path) -> None:
    path.unlink()


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _bit_flip(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0x10  # inside the compressed values
    path.write_bytes(bytes(data))


DAMAGE: dict[str, Callable[[Path], None]] = {
    "delete": _delete,
    "truncate": _truncate,
    "bit_flip": _bit_flip,
}


@pytest.mark.parametrize("method", ["exact", "montecarlo"])
@pytest.mark.parametrize("how", sorted(DAMAGE))
def test_fast_checks_find_what_the_reference_finds(finished, tmp_path, method, how) -> None:
    store = copy_of(finished, method, tmp_path)
    planes = written_planes(store)
    victim = planes[len(planes) // 2]
    DAMAGE[how](plane_file(store, *victim))
    reference, _ = integrity.verify_store(store)
    full = integrity.verify_run(store)
    quick = integrity.verify_run(store, quick=True)
    levels = zarr_io.open_array(store, "cascade/N", mode="r")[:]
    expect = {("cascade", victim[0], int(levels[victim[1]]))}
    assert damaged_planes(reference) == expect
    assert damaged_planes(full.damage) == expect
    assert damaged_planes(quick.damage) == expect
    # the quick check decoded only the changed region
    assert quick.decoded == [victim[0]]
    assert sorted(quick.by_fingerprint) == sorted(set(range(2)) - {victim[0]})
    what = " ".join(d.what for d in full.damage)
    if how == "delete":
        assert "is missing (reads as fill values)" in what
    elif how == "truncate":
        assert "cannot be decoded" in what
    if how == "delete":  # the same words as the reference's
        assert [d.describe() for d in full.damage] == [d.describe() for d in reference]


@pytest.mark.parametrize("method", ["exact", "montecarlo"])
def test_swapped_planes_and_changed_level_values_are_found(finished, tmp_path, method) -> None:
    store = copy_of(finished, method, tmp_path)
    a, b = plane_file(store, 1, 2), plane_file(store, 1, 3)
    data_a, data_b = a.read_bytes(), b.read_bytes()
    a.write_bytes(data_b)
    b.write_bytes(data_a)
    name = "off_grid_probability" if method == "exact" else "n_samples"
    arr = zarr_io.open_array(store, f"cascade/{name}")
    values = np.asarray(arr[0])
    values[4] = values[4] + (1e-3 if method == "exact" else 1)
    arr[0] = values
    reference, _ = integrity.verify_store(store)
    levels = [int(v) for v in zarr_io.open_array(store, "cascade/N", mode="r")[:]]
    expect = {("cascade", 1, levels[2]), ("cascade", 1, levels[3]), ("cascade", 0, levels[4])}
    assert damaged_planes(reference) == expect
    for check in (integrity.verify_run(store), integrity.verify_run(store, quick=True)):
        assert damaged_planes(check.damage) == expect
        assert [d.describe() for d in check.damage] == [d.describe() for d in reference]


def test_damaged_imf_chunk_is_found_by_the_quick_check(finished, tmp_path) -> None:
    store = copy_of(finished, "exact", tmp_path)
    var = store / "imf/D_peak_km"
    victim = sorted(p for p in var.rglob("*") if p.is_file() and p.name != "zarr.json")[0]
    victim.unlink()
    quick = integrity.verify_run(store, quick=True)
    assert {d.group for d in quick.damage} == {"imf"}
    assert quick.decoded == []  # the cube's bytes are unchanged


def test_an_intact_run_is_checked_by_its_bytes_alone(finished) -> None:
    store, _ = finished["exact"]
    before = tree_hash(store)
    quick = integrity.verify_run(store, quick=True)
    assert quick.damage == [] and quick.decoded == [] and quick.by_fingerprint == [0, 1]
    on_disk = sum(p.stat().st_size for p in (store / "cascade/probability").rglob("c/*/*/0/0"))
    level_files = [
        p
        for name in ("off_grid_probability", "stored_mass")
        for p in (store / "cascade" / name).rglob("c/*/*")
        if p.is_file()
    ]
    # (and each region's chunk of the manifest's plane checksums, fingerprinted with them)
    level_files += [p for p in (store / "integrity/cascade_checksum").rglob("c/*/*") if p.is_file()]
    on_disk += sum(p.stat().st_size for p in level_files)
    assert quick.stored_bytes_read == on_disk and quick.decoded_bytes == 0
    full = integrity.verify_run(store, threads=1)
    assert full.damage == [] and full.decoded == [0, 1] and full.decoded_bytes > 0
    # the fingerprints seen while decoding are the ones the writer recorded
    for i, (planes, level) in full.fingerprints.items():
        np.testing.assert_array_equal(
            planes, zarr_io.open_array(store, f"integrity/{integrity.STORED_BYTES}", "r")[i]
        )
        assert level == zarr_io.open_array(store, f"integrity/{integrity.LEVEL_STORED_BYTES}")[i]
    assert tree_hash(store) == before  # verify_run writes nothing


# ---------------------------------------------------------------- resume of a complete run


def _no_cluster(monkeypatch) -> None:
    def refuse(*args, **kwargs):
        raise AssertionError("a complete run was resumed with a cluster")

    monkeypatch.setattr(cluster, "connect", refuse)


def test_resume_of_a_complete_run_starts_no_cluster_and_writes_nothing(
    finished, tmp_path, monkeypatch
) -> None:
    _, catalog_dir = finished["exact"]
    copy = copy_of(finished, "exact", tmp_path)
    catalog_copy = tmp_path / "catalog"
    shutil.copytree(catalog_dir, catalog_copy)
    spec = parse_spec(exact_text("fx"))
    # the copy is a store of its own: registered once, then nothing changes
    _no_cluster(monkeypatch)
    events: list = []
    run_sweep(spec, tmp_path, catalog_dir=catalog_copy, progress=events.append)
    before_store = tree_hash(copy)
    before_catalog = (catalog_copy / "fx.toml").read_text()
    report = run_sweep(spec, tmp_path, catalog_dir=catalog_copy, progress=events.append)
    assert report.cascade_tasks == 0 and report.evaluate_tasks == 0
    assert tree_hash(copy) == before_store
    assert (catalog_copy / "fx.toml").read_text() == before_catalog
    assert str(copy.resolve()) in before_catalog
    assert any(getattr(e, "phase", "") == "check" for e in events)


def test_resume_fingerprints_a_store_written_before_them(finished, tmp_path, monkeypatch) -> None:
    store, _ = finished["exact"]
    copy = copy_of(finished, "exact", tmp_path)
    for name in (integrity.STORED_BYTES, integrity.LEVEL_STORED_BYTES):
        shutil.rmtree(copy / "integrity" / name)
    # a store that old predates the layout checksums too (which record the fingerprint arrays),
    # the provenance checksums and the declaration of its records
    as_older_store(copy, layout=True)
    assert not integrity.has_fingerprints(copy) and integrity.recorded_layout(copy) is None
    first = integrity.verify_run(copy, quick=True)
    assert first.decoded == [0, 1] and first.by_fingerprint == [] and first.damage == []
    _no_cluster(monkeypatch)
    run_sweep(parse_spec(exact_text("fx")), tmp_path, catalog_dir=tmp_path / "c")
    assert integrity.has_fingerprints(copy)
    again = integrity.verify_run(copy, quick=True)
    assert again.decoded == [] and again.by_fingerprint == [0, 1]
    # the recorded fingerprints are those of the files (the writer would have recorded them)
    for i in (0, 1):
        planes, level = integrity.stored_fingerprints(store, i)
        np.testing.assert_array_equal(
            planes, zarr_io.open_array(copy, f"integrity/{integrity.STORED_BYTES}", "r")[i]
        )
        assert level == zarr_io.open_array(copy, f"integrity/{integrity.LEVEL_STORED_BYTES}")[i]


def test_resume_of_a_damaged_complete_run_repairs_exactly_the_damage(
    finished, tmp_path, dask_inproc
) -> None:
    store, _ = finished["exact"]
    copy = copy_of(finished, "exact", tmp_path)
    reference = {
        p.relative_to(store): p.read_bytes()
        for p in (store / "cascade/probability").rglob("c/*/*/0/0")
    }
    _bit_flip(plane_file(copy, 1, 5))
    events: list = []
    report = run_sweep(
        parse_spec(exact_text("fx")),
        tmp_path,
        catalog_dir=tmp_path / "c",
        client=dask_inproc,
        progress=events.append,
    )
    assert report.cascade_tasks == 1 and report.evaluate_tasks == 1
    assert any(type(e).__name__ == "DamageFound" for e in events)
    for rel, data in reference.items():
        assert (copy / rel).read_bytes() == data, rel
    assert integrity.verify_run(copy, quick=True).by_fingerprint == [0, 1]


def test_verify_quick_cli(finished, tmp_path, capsys) -> None:
    copy = copy_of(finished, "montecarlo", tmp_path)
    assert cli.main(["verify", "--quick", str(copy)]) == 0
    out = capsys.readouterr().out
    assert "quick: 2 cascade region(s) checked by their stored bytes, 0 by decoding" in out
    _truncate(plane_file(copy, 0, 3))
    assert cli.main(["verify", "--quick", str(copy)]) == 1
    out = capsys.readouterr().out
    assert "1 by decoding" in out and "damaged: cascade St_L[0]" in out and "N = 4" in out
    assert cli.main(["verify", str(copy)]) == 1
    assert "damaged: cascade St_L[0]" in capsys.readouterr().out


def test_a_changed_fingerprint_costs_decoding_not_a_recomputation(
    finished, tmp_path, monkeypatch
) -> None:
    """A fingerprint that does not match intact data (here: the fingerprint itself changed)
    sends the region to the decoded check, which finds it intact; the resume then records the
    files' fingerprints again and computes nothing."""
    copy = copy_of(finished, "exact", tmp_path)
    arr = zarr_io.open_array(copy, f"integrity/{integrity.STORED_BYTES}")
    row = np.asarray(arr[1])
    row[0] ^= np.uint64(1)
    arr[1] = row
    quick = integrity.verify_run(copy, quick=True)
    assert quick.damage == [] and quick.decoded == [1] and quick.by_fingerprint == [0]
    _no_cluster(monkeypatch)
    report = run_sweep(parse_spec(exact_text("fx")), tmp_path, catalog_dir=tmp_path / "c")
    assert report.cascade_tasks == 0
    assert integrity.verify_run(copy, quick=True).by_fingerprint == [0, 1]
