"""The records a store carries besides its regions' checksums (issue 33: items 2, 3, 7, 11, 12).

Each test damages a copy of one finished exact run as the probe did and checks that
``cascade verify`` (both levels), ``open_run``/``open_runs`` and a resume agree: all find it or
none does; a re-run repairs what the spec and the template determine, bit for bit.
"""

from __future__ import annotations

import errno
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from pipeline.analysis.sensitivity import open_runs
from pipeline.cli import main
from pipeline.store import catalog, integrity, zarr_io
from pipeline.store.run_store import RunStoreError
from pipeline.store.verification import verify_run_store
from pipeline.sweep import cluster
from pipeline.sweep.runner import run_sweep
from pipeline.sweep.spec import parse_spec
from tests.e2e.test_reliability import assert_bit_identical, store_arrays
from tests.store.test_fast_checks import exact_text
from tests.store_helpers import as_older_store, drop_manifest_attr

NAME = "rec"


@pytest.fixture(scope="module")
def finished(tmp_path_factory, dask_client) -> Path:
    """A complete exact run (``r/rec.zarr``, catalog ``c/``), copied by each test."""
    d = tmp_path_factory.mktemp("records")
    run_sweep(parse_spec(exact_text(NAME)), d / "r", catalog_dir=d / "c", client=dask_client)
    return d


@pytest.fixture(scope="module")
def reference(finished) -> dict[str, np.ndarray]:
    return store_arrays(finished / "r" / f"{NAME}.zarr")


@pytest.fixture
def store(tmp_path, finished) -> Path:
    """A copy of the finished run, its catalog entry pointing at the copy."""
    shutil.copytree(finished / "r", tmp_path / "r")
    shutil.copytree(finished / "c", tmp_path / "c")
    entry = tmp_path / "c" / f"{NAME}.toml"
    entry.write_text(entry.read_text().replace(str(finished), str(tmp_path)))
    return tmp_path / "r" / f"{NAME}.zarr"


def _rerun(store: Path, client=None, events: list | None = None):
    return run_sweep(
        parse_spec(exact_text(NAME)),
        store.parent,
        catalog_dir=store.parent.parent / "c",
        client=client,
        progress=None if events is None else events.append,
    )


def _no_cluster(monkeypatch) -> None:
    """A re-run that must not compute: any attempt to start a cluster fails the test."""

    def refuse(*args, **kwargs):
        raise AssertionError("a cluster was started")

    monkeypatch.setattr(cluster, "connect", refuse)


def _verify(capsys, store: Path, *flags: str) -> tuple[int, str]:
    status = main(["verify", *flags, str(store)])
    return status, capsys.readouterr().out


def _set_root_attr(store: Path, key: str, value) -> None:
    root = zarr_io.open_root(store, mode="r+")
    root.attrs[key] = value
    zarr_io.consolidate(store)


def _edit_json(path: Path, edit) -> None:
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


# ---------------------------------------------------------------- the provenance (item 2)


def test_a_new_store_declares_its_records_and_binds_its_provenance(finished) -> None:
    store = finished / "r" / f"{NAME}.zarr"
    found = integrity.verify_records(store)
    assert found.damage == () and found.layout_recorded and found.provenance_recorded
    assert found.declared == frozenset(integrity.WRITTEN_RECORDS)
    record = integrity.recorded_provenance(store)
    assert record is not None and set(record) == set(integrity.IDENTITY_ATTRS)
    attrs = dict(zarr_io.open_root(store, mode="r").attrs)
    assert integrity.spec_text_hash(attrs["spec"]) == attrs["spec_hash"]


def test_a_spec_rewritten_to_another_specs_text_is_found_and_refused(store, capsys) -> None:
    other = parse_spec(exact_text(NAME).replace("bins = 64", "bins = 65"))
    _set_root_attr(store, "spec", other.canonical_toml())
    for flags in ((), ("--quick",)):
        status, out = _verify(capsys, store, *flags)
        assert status == 1, out
        assert "damaged: zarr.json attribute 'spec': the stored spec hashes to" in out
        assert other.spec_hash[:12] in out
    with pytest.raises(integrity.DamagedRunError, match="attribute 'spec'") as from_open_run:
        catalog.open_run(str(store))
    # open_runs enters through the same door: the same line
    with pytest.raises(integrity.DamagedRunError) as from_open_runs:
        open_runs([str(store), str(store)])
    assert str(from_open_runs.value) == str(from_open_run.value)


def test_a_rewritten_spec_is_repaired_by_a_rerun(store, reference, dask_client) -> None:
    spec = parse_spec(exact_text(NAME))
    _set_root_attr(store, "spec", spec.canonical_toml().replace("bins = 64", "bins = 65"))
    events: list = []
    report = _rerun(store, dask_client, events)
    assert report.cascade_tasks == 0 and report.evaluate_tasks == 0
    assert any(type(e).__name__ == "DamageFound" for e in events)
    assert zarr_io.open_root(store, mode="r").attrs["spec"] == spec.canonical_toml()
    assert integrity.verify_records(store).damage == ()
    assert_bit_identical(store, reference)


@pytest.mark.parametrize(
    ("key", "value", "repairable"),
    [
        ("name", "someone-else", True),
        ("model_parameters", json.dumps({"We_star": 99.0}), True),
        ("git_revision", "0" * 40, False),
        ("created", "2020-01-01T00:00:00Z", False),
    ],
)
def test_an_edited_identity_attribute_is_named(
    store, dask_client, capsys, key, value, repairable
) -> None:
    _set_root_attr(store, key, value)
    status, out = _verify(capsys, store)
    assert status == 1
    assert f"damaged: zarr.json attribute {key!r}: differs from the one recorded" in out
    with pytest.raises(integrity.DamagedRunError, match=f"attribute {key!r}"):
        catalog.open_run(str(store))
    if repairable:  # determined by the spec: rewritten from it
        report = _rerun(store, dask_client)
        assert report.cascade_tasks == 0
        assert integrity.verify_records(store).damage == ()
    else:  # only the store's creation could say: refused, one error naming it, nothing written
        assert "except what it cannot restore" in out
        before = (store / "zarr.json").read_bytes()
        with pytest.raises(RunStoreError, match=f"attribute {key!r}.*cannot restore"):
            _rerun(store, dask_client)
        assert (store / "zarr.json").read_bytes() == before


# ---------------------------------------------------------------- declared records (item 3)


def test_a_removed_layout_record_is_damage_not_age(store, reference, dask_client, capsys) -> None:
    """The probe: layout_checksums removed from integrity/zarr.json and its consolidated copy,
    and imf/alpha reversed."""
    drop_manifest_attr(store, integrity.LAYOUT_ATTR)
    alpha = zarr_io.open_array(store, "imf/alpha")
    alpha[...] = np.asarray(alpha[...])[::-1]
    for flags in ((), ("--quick",)):
        status, out = _verify(capsys, store, *flags)
        assert status == 1, out
        assert "written by an older version" not in out
        assert "integrity attribute 'layout_checksums': missing, though the code" in out
    with pytest.raises(integrity.DamagedRunError, match="layout_checksums"):
        catalog.open_run(str(store))
    # a re-run checks the store against its template's record, rewrites alpha, records it again
    report = _rerun(store, dask_client)
    assert report.cascade_tasks == 0 and report.evaluate_tasks == 0
    assert integrity.verify_records(store).damage == ()
    assert_bit_identical(store, reference)


def test_a_removed_provenance_record_is_damage_and_not_restored(store, dask_client) -> None:
    drop_manifest_attr(store, integrity.PROVENANCE_ATTR)
    found = verify_run_store(store)
    assert not found.intact
    assert [d.path for d in found.layout_damage] == ["integrity attribute 'provenance_checksums'"]
    with pytest.raises(RunStoreError, match=r"provenance_checksums.*cannot restore"):
        _rerun(store, dask_client)


def test_an_older_store_without_the_records_still_opens_and_says_older(store, capsys) -> None:
    as_older_store(store, layout=True)
    status, out = _verify(capsys, store)
    assert status == 0, out
    assert "no metadata checksums (written by an older version)" in out
    catalog.open_run(str(store))  # no damage to report
    # the stored spec is still bound to its hash: that needs no record
    _set_root_attr(store, "spec", exact_text("other"))
    assert main(["verify", "--quick", str(store)]) == 1
    assert "attribute 'spec': the stored spec hashes to" in capsys.readouterr().out


def test_an_older_store_without_the_provenance_record_says_so(store, capsys) -> None:
    as_older_store(store)
    status, out = _verify(capsys, store, "--quick")
    assert status == 0, out
    assert "no provenance checksums (written by an older version)" in out
    assert integrity.verify_records(store).declared == frozenset()


# ---------------------------------------------------------------- consolidated metadata (item 7)


def _drop_consolidated(store: Path) -> None:
    _edit_json(store / "zarr.json", lambda d: d.pop("consolidated_metadata"))


@pytest.mark.parametrize("older", [False, True], ids=["new", "older"])
def test_missing_consolidated_metadata_is_found_refused_in_one_line_and_repaired(
    store, reference, dask_client, capsys, older
) -> None:
    if older:
        as_older_store(store)
    _drop_consolidated(store)
    for flags in ((), ("--quick",)):
        status, out = _verify(capsys, store, *flags)
        assert status == 1, out
        assert "damaged: zarr.json: no consolidated metadata" in out
    with pytest.raises(integrity.DamagedRunError, match="no consolidated metadata") as err:
        catalog.open_run(str(store))
    assert "\n" not in str(err.value)
    tree = catalog.open_run(str(store), verify=False)  # read from each array's own metadata
    np.testing.assert_array_equal(tree["imf"]["D_peak_km"].values, reference["imf/D_peak_km"])
    tree.close()  # a reader's shared lock keeps any writer, this repair included, off the store
    report = _rerun(store, dask_client)
    assert report.cascade_tasks == 0 and report.evaluate_tasks == 0
    assert main(["verify", str(store)]) == 0
    tree = catalog.open_run(str(store))
    np.testing.assert_array_equal(tree["imf"]["D_peak_km"].values, reference["imf/D_peak_km"])


# ---------------------------------------------------------------- verify and run agree (item 11)


def _flip_chunk(store: Path, array: str) -> None:
    """Flip a bit of the value stored for St_L[0] (decoded, changed, written back raw)."""
    arr = zarr_io.open_array(store, array)
    row = np.asarray(arr[0])
    row.reshape(-1)[0] ^= np.uint64(1)
    arr[0] = row


def _flip_file_byte(store: Path, array: str) -> None:
    """Flip a byte of the first chunk file of ``array`` (it may no longer decode)."""
    path = sorted(p for p in (store / array / "c").rglob("*") if p.is_file())[0]
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x10
    path.write_bytes(bytes(data))


def _drop_a_completed_region(store: Path) -> None:
    group = zarr_io.open_root(store, mode="r+")["cascade"]
    done = list(group.attrs[zarr_io.COMPLETE_ATTR])
    group.attrs[zarr_io.COMPLETE_ATTR] = done[1:]
    zarr_io.consolidate(store)


def _change_a_layout_checksum(store: Path) -> None:
    group = zarr_io.open_root(store, mode="r+")["integrity"]
    record = json.loads(group.attrs[integrity.LAYOUT_ATTR])
    record["values"]["imf/alpha"] = "0" * 16
    group.attrs[integrity.LAYOUT_ATTR] = json.dumps(record, sort_keys=True)
    zarr_io.consolidate(store)


def _change_a_provenance_checksum(store: Path) -> None:
    group = zarr_io.open_root(store, mode="r+")["integrity"]
    record = json.loads(group.attrs[integrity.PROVENANCE_ATTR])
    record["name"] = "0" * 32
    group.attrs[integrity.PROVENANCE_ATTR] = json.dumps(record, sort_keys=True)
    zarr_io.consolidate(store)


# record -> (its damage, the outcome: "intact" for verify, --quick and a re-run alike, or
# "repairs": all three find it and the re-run repairs it, or "refuses": found, not restorable)
RECORDS = {
    "cascade_checksum value": (lambda s: _flip_chunk(s, "integrity/cascade_checksum"), "repairs"),
    "cascade_checksum byte": (
        lambda s: _flip_file_byte(s, "integrity/cascade_checksum"),
        "repairs",
    ),
    "imf_checksum value": (lambda s: _flip_chunk(s, "integrity/imf_checksum"), "repairs"),
    # a fingerprint only saves decoding: the decoded check finds the data intact
    "cascade_stored_bytes value": (
        lambda s: _flip_chunk(s, "integrity/cascade_stored_bytes"),
        "intact",
    ),
    "cascade_level_stored_bytes byte": (
        lambda s: _flip_file_byte(s, "integrity/cascade_level_stored_bytes"),
        "intact",
    ),
    "complete_St_L region dropped": (_drop_a_completed_region, "repairs"),
    "layout_checksums entry changed": (_change_a_layout_checksum, "repairs"),
    # which of the two changed, the attribute or its checksum, nothing can tell: refused
    "provenance_checksums entry changed": (_change_a_provenance_checksum, "refuses"),
}


@pytest.mark.parametrize("record", list(RECORDS))
def test_verify_verify_quick_and_run_agree_on_every_record(
    store, reference, dask_client, capsys, record
) -> None:
    damage, outcome = RECORDS[record]
    damage(store)
    full, quick = verify_run_store(store), verify_run_store(store, quick=True)
    assert full.intact == quick.intact == (outcome == "intact"), (full, quick)
    assert main(["verify", str(store)]) == main(["verify", "--quick", str(store)])
    capsys.readouterr()
    events: list = []
    if outcome == "refuses":
        with pytest.raises(RunStoreError, match="cannot restore"):
            _rerun(store, dask_client, events)
        return
    _rerun(store, dask_client, events)
    found = [e for e in events if type(e).__name__ == "DamageFound"]
    assert bool(found) == (outcome != "intact"), found
    assert verify_run_store(store).intact and verify_run_store(store, quick=True).intact
    assert_bit_identical(store, reference)


# ---------------------------------------------------------------- an unreadable chunk (item 12)


def test_an_unreadable_chunk_file_is_named_with_its_region_not_a_write_hint(
    store, capsys, monkeypatch
) -> None:
    arr = zarr_io.open_array(store, "cascade/probability", mode="r")
    victim = store / "cascade/probability" / arr.metadata.encode_chunk_key((1, 3, 0, 0))
    assert victim.exists()
    victim.chmod(0)
    real = Path.read_bytes

    def read_bytes(self: Path) -> bytes:  # (root reads a mode-000 file: refuse as others are)
        if self == victim:
            raise PermissionError(errno.EACCES, "Permission denied", str(self))
        return real(self)

    monkeypatch.setattr(Path, "read_bytes", read_bytes)
    levels = np.asarray(zarr_io.open_array(store, "cascade/N", mode="r")[:])
    St_L = float(np.asarray(zarr_io.open_array(store, "cascade/St_L", mode="r")[1]))
    where = f"cascade/probability St_L[1] = {St_L:g}, N = {int(levels[3])}"
    _no_cluster(monkeypatch)
    spec_file = store.parent.parent / f"{NAME}.toml"
    spec_file.write_text(exact_text(NAME))
    catalog_dir = str(store.parent.parent / "c")
    for argv in (
        ["verify", str(store)],
        ["verify", "--quick", str(store)],
        ["run", str(spec_file), "--store", str(store.parent), "--catalog", catalog_dir],
    ):
        assert main(argv) == 1, argv
        err = capsys.readouterr().err
        lines = [ln for ln in err.splitlines() if ln.startswith("cascade")]
        assert len(lines) == 1 and "Traceback" not in err, err
        line = lines[0]
        assert str(victim) in line and where in line, line
        assert "cannot be read (permission denied)" in line, line
        assert "writable" not in line and "make it readable" in line, line
    victim.chmod(0o644)
