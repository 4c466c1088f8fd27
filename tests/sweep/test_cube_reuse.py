"""Reuse of an identical exact cube from another registered run (pipeline.sweep.reuse)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from pipeline import provenance
from pipeline.store import lock as store_lock
from pipeline.store import run_store, zarr_io
from pipeline.sweep.events import CubeReused
from pipeline.sweep.plan import CopyCubeTask, EvaluateTask, ExactTask, make_plan, reuse_cube_regions
from pipeline.sweep.reuse import find_cube_source
from pipeline.sweep.runner import run_sweep
from pipeline.sweep.spec import parse_spec
from tests.conftest import small_spec_text
from tests.golden import store_digest


def exact_text(name: str, model: str = "", levels: int = 8) -> str:
    lines = [
        ln
        for ln in small_spec_text(name=name, levels=levels).splitlines()
        if not ln.startswith(("prune_level", "cascades", "shards", "seed"))
    ]
    text = "\n".join(lines).replace('"montecarlo"', '"exact"') + "\n"
    return text + (f"[model]\n{model}\n" if model else "")


def tree_hash(path: Path) -> str:
    """Digest of every file's name and bytes under ``path`` (to show a store is untouched)."""
    h = hashlib.sha256()
    for p in sorted(q for q in path.rglob("*") if q.is_file()):
        h.update(str(p.relative_to(path)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def test_cube_identity_ignores_what_only_the_evaluation_uses() -> None:
    base = parse_spec(exact_text("a"))
    same = [
        exact_text("other-name"),
        exact_text("a", "We_star = 3.0"),
        exact_text("a", "phi_limit = 30.0\nrho_s = 1.0\nphi1_factor = 0.5"),
        exact_text("a").replace("F_rho = [1, 10]", "F_rho = [3]"),
    ]
    for text in same:
        other = parse_spec(text)
        assert other.spec_hash != base.spec_hash
        assert other.cube_identity == base.cube_identity, text
    different = [
        exact_text("a", "gamma = 0.4"),
        exact_text("a", "beta_2 = 0.9"),
        exact_text("a", levels=9),
        exact_text("a").replace("bins = 64", "bins = 65"),
        exact_text("a").replace("St_L = [0.04, 0.01]", "St_L = [0.04]"),
        small_spec_text(name="a", levels=8),  # Monte-Carlo
    ]
    for text in different:
        assert parse_spec(text).cube_identity != base.cube_identity, text


def test_reuse_plan_replaces_only_the_named_solves() -> None:
    plan = make_plan(parse_spec(exact_text("a")))
    out = reuse_cube_regions(plan, "/elsewhere.zarr", {0.01})
    copies = [t for t in out.tasks if isinstance(t, CopyCubeTask)]
    assert [(t.St_L, t.source) for t in copies] == [(0.01, "/elsewhere.zarr")]
    assert copies[0].fallback in plan.tasks  # the solve it replaces, kept as the fallback
    assert [t.St_L for t in out.tasks if isinstance(t, ExactTask)] == [0.04]
    deps = {t.St_L: t.deps for t in out.tasks if isinstance(t, EvaluateTask)}
    assert deps == {0.04: ("exact-st000",), 0.01: ("copy-st001",)}


@pytest.fixture(scope="module")
def runs(tmp_path_factory, dask_inproc) -> dict:
    """A We* = 1 run, then a We* = 3 run registered in the same catalog (reuses the cube), and
    the We* = 3 run again in its own catalog (solves the cube)."""
    d = tmp_path_factory.mktemp("reuse")
    out: dict = {"dir": d}
    base = parse_spec(exact_text("base"))
    out["base"] = run_sweep(base, d / "results", catalog_dir=d / "catalog", client=dask_inproc)
    out["base_hash"] = tree_hash(out["base"].store)
    events: list = []
    we3 = parse_spec(exact_text("we3", "We_star = 3.0"))
    out["we3"] = run_sweep(
        we3, d / "results", catalog_dir=d / "catalog", client=dask_inproc, progress=events.append
    )
    out["we3_events"] = events
    out["we3_solved"] = run_sweep(
        we3, d / "solved", catalog_dir=d / "catalog-solved", client=dask_inproc
    )
    return out


def test_a_run_with_the_same_cube_copies_it_and_gets_identical_results(runs) -> None:
    base, we3, solved = runs["base"], runs["we3"], runs["we3_solved"]
    reused = [e for e in runs["we3_events"] if isinstance(e, CubeReused)]
    assert len(reused) == 1 and set(reused[0].St_L) == {0.04, 0.01}
    assert reused[0].source == str(base.store)
    sources = run_store.read_attrs(we3.store)[run_store.CUBE_SOURCES_ATTR]
    assert sources[0]["store"] == str(base.store) and sources[0]["spec_hash"] == base.spec_hash
    assert run_store.CUBE_SOURCES_ATTR not in run_store.read_attrs(solved.store)
    # the copied cube and everything evaluated from it equal a run that solved its own cube
    got, expected, source = (store_digest(r.store) for r in (we3, solved, base))
    assert got == expected
    assert got["cascade"] == source["cascade"]
    assert got["imf"] != source["imf"]  # We* changes the results, not the cube
    # the source store is only read
    assert tree_hash(base.store) == runs["base_hash"]


def test_copied_cube_passes_verify_and_has_its_checksums(runs) -> None:
    from pipeline.store import integrity

    damage, _ = integrity.verify_store(runs["we3"].store)
    assert damage == []


def test_damaged_source_falls_back_to_solving(runs, dask_inproc) -> None:
    d = runs["dir"]
    base = runs["base"].store
    # a copy of the base run with one plane's bytes flipped, registered in a catalog of its own
    import shutil

    broken = d / "broken" / base.name
    shutil.copytree(base, broken)
    prob = zarr_io.open_array(broken, "cascade/probability", mode="r")
    key = prob.metadata.encode_chunk_key((0, 3, 0, 0))
    shard = broken / "cascade" / "probability" / key
    raw = bytearray(shard.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    shard.write_bytes(bytes(raw))
    from pipeline.store import catalog

    catalog.register_run(
        "base",
        runs["base"].spec_hash,
        "exact",
        catalog.CatalogRun(str(broken), "complete", "", "", provenance.package_version()),
        d / "catalog-broken",
    )
    events: list = []
    report = run_sweep(
        parse_spec(exact_text("we3", "We_star = 3.0")),
        d / "from-broken",
        catalog_dir=d / "catalog-broken",
        client=dask_inproc,
        progress=events.append,
    )
    assert any(isinstance(e, CubeReused) for e in events)  # it tried
    assert store_digest(report.store) == store_digest(runs["we3_solved"].store)


def test_no_source_when_locked_monte_carlo_or_disabled(runs, dask_inproc) -> None:
    d = runs["dir"]
    base = runs["base"]
    we3 = parse_spec(exact_text("we3b", "We_star = 3.0"))
    # runs in progress on both stores with this cube in the catalog
    with store_lock.acquire(base.store), store_lock.acquire(runs["we3"].store):
        assert find_cube_source(we3, {0.04}, d / "x.zarr", d / "catalog") is None
    assert find_cube_source(we3, {0.04}, d / "x.zarr", d / "catalog") is not None
    mc = parse_spec(small_spec_text(name="mc"))
    assert find_cube_source(mc, {0.04}, d / "x.zarr", d / "catalog") is None
    events: list = []
    run_sweep(
        we3,
        d / "results",
        catalog_dir=d / "catalog",
        client=dask_inproc,
        progress=events.append,
        reuse_cube=False,
    )
    assert not any(isinstance(e, CubeReused) for e in events)


def test_copy_checks_planes_against_the_source_manifest(runs, tmp_path) -> None:
    """A source plane that still decodes but no longer matches its recorded checksum is refused
    (the mass identity alone would miss a small change)."""
    import shutil

    from pipeline.store import cube_copy, integrity

    base = runs["base"].store
    src = tmp_path / "src.zarr"
    shutil.copytree(base, src)
    arr = zarr_io.open_array(src, "cascade/probability")
    plane = np.asarray(arr[1, 2])
    i, j = np.unravel_index(int(np.argmax(plane)), plane.shape)
    plane[i, j] = np.nextafter(plane[i, j], np.float32(1))  # one ulp: mass still within tolerance
    arr[1, 2] = plane
    dst = tmp_path / "dst.zarr"
    shutil.copytree(runs["we3_solved"].store, dst)
    with pytest.raises(integrity.IntegrityError, match="checksum differs"):
        St_L = float(zarr_io.open_array(src, "cascade/St_L", "r")[1])
        cube_copy.copy_exact_region(src, dst, St_L)


def test_copy_reencodes_where_the_stores_encode_differently(runs, tmp_path) -> None:
    """A source written with another encoding (here: zstd level 1, no shuffle) is decoded and
    re-encoded in the target's encoding, with the same values and checksums."""
    import shutil

    import zarr
    from zarr.codecs import ZstdCodec

    from pipeline.store import cube_copy, integrity

    base = runs["base"].store
    src = tmp_path / "src.zarr"
    shutil.copytree(base, src)
    old = zarr_io.open_array(src, "cascade/probability", mode="r")
    values = np.asarray(old[:])
    attrs = dict(old.attrs)
    shutil.rmtree(src / "cascade" / "probability")
    new = zarr.create_array(
        str(src),
        name="cascade/probability",
        shape=old.shape,
        dtype=old.dtype,
        chunks=old.chunks,
        compressors=(ZstdCodec(level=1),),
        fill_value=0,
        dimension_names=old.metadata.dimension_names,
    )
    new[:] = values
    new.attrs.update(attrs)
    dst = tmp_path / "dst.zarr"
    shutil.copytree(runs["we3_solved"].store, dst)
    before = np.asarray(zarr_io.open_array(dst, "cascade/probability", mode="r")[:])
    St_L = float(zarr_io.open_array(src, "cascade/St_L", "r")[0])
    zarr_io.open_array(dst, "cascade/probability")[0] = np.zeros_like(before[0])
    cube_copy.copy_exact_region(src, dst, St_L)
    got = zarr_io.open_array(dst, "cascade/probability", mode="r")
    assert got.metadata.to_dict() != new.metadata.to_dict()  # the target kept its encoding
    np.testing.assert_array_equal(np.asarray(got[:]), before)
    assert integrity.verify_cascade_region(dst, 0) == []


def _copy_into_fresh_target(runs, tmp_path: Path, src: Path) -> tuple[Path, float]:
    """A copy of the solved We* = 3 store with its St_L[1] plane files removed, and that St_L."""
    import shutil

    dst = tmp_path / "dst.zarr"
    shutil.copytree(runs["we3_solved"].store, dst)
    St_L = float(zarr_io.open_array(src, "cascade/St_L", "r")[1])
    return dst, St_L


def test_copy_trusts_planes_whose_bytes_have_the_sources_fingerprints(
    runs, tmp_path, monkeypatch
) -> None:
    """Bytes identical to those the source's writer recorded (fingerprint) are not summed or
    hashed again: the source's masses and checksums are taken, and equal a fresh solve's."""
    import shutil

    from pipeline.store import cube_copy, integrity

    src = tmp_path / "src.zarr"
    shutil.copytree(runs["base"].store, src)
    dst, St_L = _copy_into_fresh_target(runs, tmp_path, src)
    expected = {
        name: np.asarray(zarr_io.open_array(dst, name, "r")[1]).copy()
        for name in (
            "cascade/stored_mass",
            f"{integrity.GROUP}/{integrity.CASCADE_CHECKSUM}",
            f"{integrity.GROUP}/{integrity.STORED_BYTES}",
        )
    }

    def not_called(*_args: object) -> None:
        raise AssertionError("a plane with the recorded fingerprint was checksummed again")

    monkeypatch.setattr(integrity, "plane_checksum", not_called)
    cube_copy.copy_exact_region(src, dst, St_L)
    for name, values in expected.items():
        np.testing.assert_array_equal(np.asarray(zarr_io.open_array(dst, name, "r")[1]), values)
    monkeypatch.undo()
    assert integrity.verify_cascade_region(dst, 1) == []


def test_copy_decodes_when_the_sources_masses_are_not_as_recorded(runs, tmp_path) -> None:
    """A source whose per-level masses were changed after they were fingerprinted: its record
    is not trusted, every plane is decoded and summed, and the copy holds the true masses."""
    import shutil

    from pipeline.store import cube_copy, integrity

    src = tmp_path / "src.zarr"
    shutil.copytree(runs["base"].store, src)
    masses = zarr_io.open_array(src, "cascade/stored_mass")
    true = np.asarray(masses[1]).copy()
    masses[1] = true * (1.0 + 1e-12)  # still within the mass identity: only the record lies
    dst, St_L = _copy_into_fresh_target(runs, tmp_path, src)
    cube_copy.copy_exact_region(src, dst, St_L)
    copied = np.asarray(zarr_io.open_array(dst, "cascade/stored_mass")[1])
    np.testing.assert_array_equal(copied, true)
    assert integrity.verify_cascade_region(dst, 1) == []


def test_copy_without_source_fingerprints_checks_every_plane(runs, tmp_path, monkeypatch) -> None:
    """A source written before the fingerprints (no arrays): every plane is checksummed."""
    import shutil

    from pipeline.store import cube_copy, integrity

    src = tmp_path / "src.zarr"
    shutil.copytree(runs["base"].store, src)
    for name in (integrity.STORED_BYTES, integrity.LEVEL_STORED_BYTES):
        shutil.rmtree(src / integrity.GROUP / name)
    dst, St_L = _copy_into_fresh_target(runs, tmp_path, src)
    calls: list[int] = []
    checksum = integrity.plane_checksum

    def counted(*args: object) -> object:
        calls.append(1)
        return checksum(*args)  # type: ignore[arg-type]

    monkeypatch.setattr(integrity, "plane_checksum", counted)
    cube_copy.copy_exact_region(src, dst, St_L)
    assert len(calls) == zarr_io.open_array(src, "cascade/probability", "r").shape[1]
