"""Issue 33's probe of a store's records, end to end: a spec rewritten to another spec's text is
never a cube-reuse source, a complete run without its consolidated metadata is found, refused
in one line and repaired by a re-run, and a damaged run's error is one CLI line."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.store import catalog, integrity, zarr_io
from pipeline.sweep.reuse import find_cube_source
from pipeline.sweep.runner import run_sweep
from pipeline.sweep.spec import parse_spec
from tests.e2e.test_reliability import assert_bit_identical, store_arrays
from tests.store.test_fast_checks import exact_text

NAME = "src"


@pytest.fixture(scope="module")
def finished(tmp_path_factory, dask_client) -> Path:
    d = tmp_path_factory.mktemp("record-damage")
    run_sweep(parse_spec(exact_text(NAME)), d / "r", catalog_dir=d / "c", client=dask_client)
    return d


@pytest.fixture
def copy(tmp_path, finished) -> Path:
    """A copy of the finished run's directory and catalog, the entry pointing at the copy."""
    shutil.copytree(finished / "r", tmp_path / "r")
    shutil.copytree(finished / "c", tmp_path / "c")
    entry = tmp_path / "c" / f"{NAME}.toml"
    entry.write_text(entry.read_text().replace(str(finished), str(tmp_path)))
    return tmp_path / "r" / f"{NAME}.zarr"


def _with_name(text: str, name: str) -> str:
    return text.replace(f'name = "{NAME}"', f'name = "{name}"')


def test_a_spec_rewritten_to_another_specs_text_is_never_a_cube_source(copy, dask_client) -> None:
    """The probe: the source's spec attribute rewritten to the canonical text of a spec with
    another cube (here 65 bins, not 64); a run of that spec copied the source's cube."""
    catalog_dir = copy.parent.parent / "c"
    same_cube = parse_spec(_with_name(exact_text(NAME), "same-cube").replace("1e-4, ", ""))
    other = parse_spec(_with_name(exact_text(NAME), "other").replace("bins = 64", "bins = 65"))
    assert same_cube.cube_identity == parse_spec(exact_text(NAME)).cube_identity
    assert other.cube_identity != same_cube.cube_identity
    needed = {0.04, 0.01}
    # undamaged, the source gives its cube to a spec with the same cube (the control)
    found = find_cube_source(same_cube, needed, copy.parent / "x.zarr", catalog_dir)
    assert found is not None and found.store == copy.resolve()
    root = zarr_io.open_root(copy, mode="r+")
    root.attrs["spec"] = other.canonical_toml()
    zarr_io.consolidate(copy)
    assert find_cube_source(other, needed, copy.parent / "x.zarr", catalog_dir) is None
    assert find_cube_source(same_cube, needed, copy.parent / "x.zarr", catalog_dir) is None
    # the run of the other spec solves its own cube: nothing copied, none of the source's bytes
    events: list = []
    report = run_sweep(
        other, copy.parent, catalog_dir=catalog_dir, client=dask_client, progress=events.append
    )
    assert not any(type(e).__name__ == "CubeReused" for e in events)
    assert "cube_copied_from" not in zarr_io.open_root(report.store, mode="r").attrs
    assert integrity.verify_records(report.store).damage == ()


def test_missing_consolidated_metadata_end_to_end(copy, dask_client, capsys) -> None:
    reference = store_arrays(copy)
    data = json.loads((copy / "zarr.json").read_text())
    del data["consolidated_metadata"]
    (copy / "zarr.json").write_text(json.dumps(data))
    for flags in ((), ("--quick",)):
        assert main(["verify", *flags, str(copy)]) == 1
        assert "zarr.json: no consolidated metadata" in capsys.readouterr().out
    with pytest.raises(integrity.DamagedRunError, match="no consolidated metadata"):
        catalog.open_run(NAME, catalog_dir=copy.parent.parent / "c")
    run_sweep(
        parse_spec(exact_text(NAME)),
        copy.parent,
        catalog_dir=copy.parent.parent / "c",
        client=dask_client,
    )
    assert json.loads((copy / "zarr.json").read_text()).get("consolidated_metadata")
    assert main(["verify", "--quick", str(copy)]) == 0
    capsys.readouterr()
    tree = catalog.open_run(NAME, catalog_dir=copy.parent.parent / "c")
    np.testing.assert_array_equal(tree["imf"]["D_peak_km"].values, reference["imf/D_peak_km"])
    assert_bit_identical(copy, reference)


def test_a_damaged_run_error_from_a_command_is_one_line_exit_1(copy, capsys, monkeypatch) -> None:
    """A command that opens a damaged run (``open_run``) fails in one line, exit 1, as
    ``cascade verify`` reports damage, never with zarr's own error."""
    from pipeline.cli import verify as verify_command

    data = json.loads((copy / "zarr.json").read_text())
    del data["consolidated_metadata"]
    (copy / "zarr.json").write_text(json.dumps(data))

    def opens_the_run(args) -> int:
        catalog.open_run(args.run)
        return 0

    monkeypatch.setattr(verify_command, "cmd_verify", opens_the_run)
    assert main(["verify", str(copy)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cascade: error: "), err
    assert str(copy) in err[0] and "no consolidated metadata" in err[0]
    assert "ValueError" not in err[0] and "Consolidated metadata requested" not in err[0]
