"""Integrity that covers everything a reader gets back (issue 27).

Each test damages a finished or running store the way a hostile user or a failing disk could and
checks that the damage is found (`cascade verify` names it, `open_run` refuses it) or repaired
bit for bit by a re-run, compared with a lone undisturbed run of the same spec.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import zarr

from pipeline.cli import main
from pipeline.store import catalog, integrity, shards, zarr_io
from pipeline.store.run_store import RunStoreError
from pipeline.sweep import runner
from pipeline.sweep.plan import make_plan
from pipeline.sweep.runner import run_sweep
from pipeline.sweep.spec import parse_spec
from tests.e2e.test_reliability import assert_bit_identical, store_arrays, tiny_text


@pytest.fixture(scope="module")
def reference(tmp_path_factory, dask_inproc) -> dict[str, np.ndarray]:
    d = tmp_path_factory.mktemp("reference")
    report = run_sweep(
        parse_spec(tiny_text("rel")), d / "r", catalog_dir=d / "c", client=dask_inproc
    )
    return store_arrays(report.store)


# ---------------------------------------------------------------- shard files read mid-run


def _swap_with_shard0(path: Path) -> None:
    """What the probe did: copy another shard's file over this one (atomically)."""
    tmp = path.with_name("X.tmp")
    shutil.copyfile(path.with_name("st000-shard0000.npz"), tmp)
    tmp.replace(path)


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _flip_last_data_byte(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))


@pytest.mark.parametrize(
    "damage", [_swap_with_shard0, _truncate, _flip_last_data_byte], ids=lambda f: f.__name__
)
def test_shard_damaged_mid_run_is_recomputed_not_summed(
    tmp_path, reference, dask_inproc, monkeypatch, caplog, damage
) -> None:
    """The file is damaged after the run checked the shard files on disk and before the reduce
    step reads it: the reduce must check it again, move it aside and recompute it."""
    spec = parse_spec(tiny_text("rel"))
    plan = make_plan(spec)
    store_dir = tmp_path / "r"
    work = store_dir / "rel.shards"
    from pipeline.sweep.tasks import execute
    from pipeline.sweep.workspace import Workspace

    # an earlier attempt wrote every shard of St_L[0] (so this run only reduces them)
    ws = Workspace("unused", str(work), spec.spec_hash)
    for t in plan.shards_of(0):
        assert execute(t, ws).ran
    victim = work / "st000-shard0001.npz"
    real = shards.finished_shards

    def check_then_damage(*args, **kwargs):
        found = real(*args, **kwargs)
        assert victim.stem in found  # intact when the run looked
        damage(victim)
        return found

    monkeypatch.setattr(runner.shards, "finished_shards", check_then_damage)
    with caplog.at_level("WARNING"):
        report = run_sweep(spec, store_dir, catalog_dir=tmp_path / "c", client=dask_inproc)
    assert report.shards_found_on_disk == len(plan.shards_of(0))
    assert_bit_identical(report.store, reference)
    damage_found, _ = integrity.verify_store(report.store)
    assert damage_found == []


# ---------------------------------------------------------------- a finished run to damage


@pytest.fixture(scope="module")
def finished(tmp_path_factory, dask_inproc, reference) -> Path:
    """A complete run of the tiny spec (bit-identical to ``reference``), copied by each test."""
    d = tmp_path_factory.mktemp("finished")
    report = run_sweep(
        parse_spec(tiny_text("rel")), d / "r", catalog_dir=d / "c", client=dask_inproc
    )
    assert_bit_identical(report.store, reference)
    assert integrity.verify_layout(report.store) == []  # recorded, and unchanged by the run
    return d


@pytest.fixture
def damaged_copy(tmp_path, finished) -> Path:
    """A copy of the finished run's store directory and catalog (``r/rel.zarr``, ``c/``),
    with the catalog entry pointing at the copy."""
    shutil.copytree(finished / "r", tmp_path / "r", symlinks=True)
    shutil.copytree(finished / "c", tmp_path / "c")
    entry = tmp_path / "c" / "rel.toml"
    entry.write_text(entry.read_text().replace(str(finished), str(tmp_path)))
    return tmp_path / "r" / "rel.zarr"


def _write_1d(store: Path, path: str, transform) -> None:
    arr = zarr.open_array(str(store), path=path, mode="r+")
    arr[...] = transform(np.asarray(arr[...]))


def _edit_json(path: Path, edit) -> None:
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


def _swap_alpha_and_F_beta_chunks(store: Path) -> None:
    a, b = store / "imf/alpha/c/0", store / "imf/F_beta/c/0"
    tmp = a.with_name("swap")
    a.replace(tmp)
    b.replace(a)
    tmp.replace(b)


def _reverse_alpha(store: Path) -> None:
    _write_1d(store, "imf/alpha", lambda v: v[::-1])


def _delete_F_rho_chunk(store: Path) -> None:
    (store / "imf/F_rho/c/0").unlink()


def _swap_two_N_labels(store: Path) -> None:
    _write_1d(store, "cascade/N", lambda v: np.concatenate([v[1::-1], v[2:]]))


def _shift_log10_C(store: Path) -> None:
    _write_1d(store, "cascade/log10_C", lambda v: v + 0.05)


def _scale_factor_on_D_peak(store: Path) -> None:
    _edit_json(store / "imf/D_peak_km/zarr.json", lambda d: d["attributes"].update(scale_factor=2))


def _scale_factor_on_D_peak_consolidated(store: Path) -> None:
    _scale_factor_on_D_peak(store)
    zarr_io.consolidate(store)  # so the consolidated copy agrees with the changed one


def _consolidated_fill_value_of_Phibar_peak(store: Path) -> None:
    def edit(root: dict) -> None:
        root["consolidated_metadata"]["metadata"]["imf/Phibar_peak"]["fill_value"] = 0.0

    _edit_json(store / "zarr.json", edit)


def _truncate_I_P_metadata(store: Path) -> None:
    meta = store / "imf/I_P/zarr.json"
    meta.write_bytes(meta.read_bytes()[: meta.stat().st_size // 2])


def _invalid_St_L_metadata(store: Path) -> None:
    (store / "cascade/St_L/zarr.json").write_text('{"shape": [2], "data_type": ')


CORRUPTIONS = {
    "swap alpha and F_beta chunks": (_swap_alpha_and_F_beta_chunks, "imf/alpha"),
    "alpha reversed": (_reverse_alpha, "imf/alpha"),
    "F_rho chunk deleted": (_delete_F_rho_chunk, "imf/F_rho: chunk c/0 missing"),
    "two N labels swapped": (_swap_two_N_labels, "cascade/N"),
    "log10_C shifted": (_shift_log10_C, "cascade/log10_C"),
    "scale_factor added": (_scale_factor_on_D_peak, "imf/D_peak_km"),
    "scale_factor added, consolidated": (_scale_factor_on_D_peak_consolidated, "imf/D_peak_km"),
    "consolidated fill_value": (
        _consolidated_fill_value_of_Phibar_peak,
        "imf/Phibar_peak: consolidated metadata differs",
    ),
    "I_P zarr.json truncated": (_truncate_I_P_metadata, "imf/I_P: metadata zarr.json is not"),
    "cascade St_L zarr.json invalid": (
        _invalid_St_L_metadata,
        "cascade/St_L: metadata zarr.json is not valid JSON",
    ),
}


@pytest.mark.parametrize("corruption", list(CORRUPTIONS))
def test_metadata_and_coordinate_damage_is_named_refused_and_repaired(
    damaged_copy, reference, dask_inproc, capsys, corruption
) -> None:
    damage, needle = CORRUPTIONS[corruption]
    store = damaged_copy
    damage(store)
    # verify names it (exit 1, no traceback)
    assert main(["verify", str(store)]) == 1
    out = capsys.readouterr()
    assert needle in out.out and "Traceback" not in out.err, out
    # open_run refuses it, by path and by catalog name
    with pytest.raises(integrity.DamagedRunError, match=needle.split(":")[0]):
        catalog.open_run(str(store))
    with pytest.raises(integrity.DamagedRunError):
        catalog.open_run("rel", catalog_dir=store.parent.parent / "c")
    # a re-run rewrites it from the template: bit-identical to the undisturbed run
    report = run_sweep(
        parse_spec(tiny_text("rel")),
        store.parent,
        catalog_dir=store.parent.parent / "c",
        client=dask_inproc,
    )
    assert report.cascade_tasks == 0  # nothing recomputed: the regions were intact
    assert_bit_identical(store, reference)
    assert integrity.verify_layout(store) == []
    tree = catalog.open_run(str(store))
    np.testing.assert_array_equal(tree["imf"]["D_peak_km"].values, reference["imf/D_peak_km"])
    np.testing.assert_array_equal(tree["imf"]["Phibar_peak"].values, reference["imf/Phibar_peak"])


def test_an_array_the_run_did_not_create_is_named_and_not_deleted(
    damaged_copy, dask_inproc, capsys
) -> None:
    store = damaged_copy
    extra = zarr.open_array(
        str(store), path="imf/extra", mode="w", shape=(2,), dtype="f8", zarr_format=3
    )
    extra[:] = 1.0
    assert main(["verify", str(store)]) == 1
    assert "imf/extra: an array the run did not create" in capsys.readouterr().out
    with pytest.raises(integrity.DamagedRunError, match="imf/extra"):
        catalog.open_run(str(store))
    # a re-run repairs what it can and says, in one error, what it cannot; the array stays
    _reverse_alpha(store)
    with pytest.raises(RunStoreError, match="cannot repair imf/extra: an array the run did"):
        run_sweep(
            parse_spec(tiny_text("rel")),
            store.parent,
            catalog_dir=store.parent.parent / "c",
            client=dask_inproc,
        )
    left = integrity.verify_layout(store)
    assert [d.path for d in left or []] == ["imf/extra"]  # alpha was rewritten
    np.testing.assert_array_equal(zarr.open_array(str(store), path="imf/extra")[:], 1.0)


def test_a_group_attribute_change_is_named_and_repaired(
    damaged_copy, reference, dask_inproc, capsys
) -> None:
    store = damaged_copy
    _edit_json(store / "imf/zarr.json", lambda d: d["attributes"].update(a_au=99.0))
    assert main(["verify", str(store)]) == 1
    assert "imf: group attributes differ" in capsys.readouterr().out
    run_sweep(
        parse_spec(tiny_text("rel")),
        store.parent,
        catalog_dir=store.parent.parent / "c",
        client=dask_inproc,
    )
    assert integrity.verify_layout(store) == []
    assert zarr_io.completed(store, "imf")  # the completion record was kept
    assert_bit_identical(store, reference)
