"""A damaged run is one line in every command that reads it (issue 35, docs/integrity-checks.md).

Each damage of the integrity cases (tests/store: a truncated ``zarr.json``, a deleted chunk, a
changed coordinate, a spec rewritten to another spec's text, a deleted cube plane) is done to a
copy of the session's finished exact run, and each command that reads a run is given it,
in-process: exit status 1, one ``cascade: error:`` line on stderr naming the array (for the
damage ``open_run`` finds, the very line ``open_run`` gives), no traceback, and nothing on stdout
or on disk (no figure, no page: no value of a damaged run is shown).
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.store import catalog, integrity, zarr_io
from tests.conftest import figure_run_text


def _truncate_metadata(store: Path) -> str:
    path = store / "imf" / "I_P" / "zarr.json"
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    return "imf/I_P"


def _delete_imf_chunk(store: Path) -> str:
    chunks = sorted(p for p in (store / "imf" / "D_peak_km" / "c").rglob("*") if p.is_file())
    chunks[0].unlink()
    return "imf"  # named as the region of imf whose D_peak_km is missing


def _change_coordinate(store: Path) -> str:
    arr = zarr_io.open_array(store, "imf/alpha")
    values = np.asarray(arr[:])
    values[0] *= 2.0
    arr[:] = values
    return "imf/alpha"


def _rewrite_spec(store: Path) -> str:
    from pipeline.sweep.spec import parse_spec

    other = parse_spec(figure_run_text("exact").replace("bins = ", "bins = 1", 1))
    root = zarr_io.open_root(store, mode="r+")
    root.attrs["spec"] = other.canonical_toml()
    zarr_io.consolidate(store)
    return "'spec'"


def _delete_cube_planes(store: Path) -> str:
    for path in (store / "cascade" / "probability" / "c").rglob("*"):
        if path.is_file():
            path.unlink()
    return "cascade"


#: damage -> the change (returns what the error line must name)
DAMAGES: dict[str, Callable[[Path], str]] = {
    "truncated zarr.json": _truncate_metadata,
    "deleted imf chunk": _delete_imf_chunk,
    "changed coordinate": _change_coordinate,
    "rewritten spec": _rewrite_spec,
    "deleted cube planes": _delete_cube_planes,
}

#: The damage only the cube's decoded check finds: open_run reads the cube lazily and does not
#: check it (docs/integrity-checks.md); the reader checks each plane before it reads it.
CUBE_ONLY = {"deleted cube planes"}

#: The damage confined to the ``imf`` results, which ``cascade reevaluate`` does not read but
#: replaces whole from the (checked) cube: it repairs it.
IMF_VALUES_ONLY = {"deleted imf chunk"}

#: command -> its arguments (RUN is the damaged store, INTACT an intact copy, OUT an output file)
COMMANDS: dict[str, tuple[str, ...]] = {
    "plot joint-pdf": ("plot", "joint-pdf", "RUN", "-o", "OUT.png"),
    "plot imf": ("plot", "imf", "RUN", "-o", "OUT.png"),
    "plot peaks": ("plot", "peaks", "RUN", "-o", "OUT.png"),
    "plot diameter": ("plot", "diameter", "RUN", "-o", "OUT.png"),
    "report": ("report", "RUN", "-o", "OUT.html"),
    "explore": ("explore", "RUN", "-o", "OUT.html"),
    "compare": ("compare", "RUN", "INTACT"),
    "compare (as B)": ("compare", "INTACT", "RUN"),
    "verify": ("verify", "RUN"),
    "verify --quick": ("verify", "--quick", "RUN"),
    "reevaluate": ("reevaluate", "RUN"),
}

#: Commands that read no cube value: given a damaged cube they show what they read, the
#: results, which are checked intact (``cascade verify`` finds the cube's damage).
READS_NO_CUBE = {"plot imf", "plot peaks", "plot diameter", "compare", "compare (as B)"}


@pytest.fixture(scope="module")
def intact(figure_runs, tmp_path_factory) -> Path:
    """An intact copy of the session's exact run, outside its catalog (never damaged)."""
    root = tmp_path_factory.mktemp("intact")
    return Path(shutil.copytree(figure_runs["exact"], root / "intact.zarr"))


@pytest.mark.parametrize("damage", list(DAMAGES))
@pytest.mark.parametrize("command", list(COMMANDS))
def test_a_damaged_run_is_one_line_in_every_command(
    figure_runs, intact, tmp_path, capsys, monkeypatch, command, damage
) -> None:
    if damage in CUBE_ONLY and command in READS_NO_CUBE:
        pytest.skip(f"{command} reads no cube value")
    monkeypatch.setenv("CASCADE_CATALOG", str(tmp_path / "catalog"))
    store = Path(shutil.copytree(figure_runs["exact"], tmp_path / "run.zarr"))
    named = DAMAGES[damage](store)
    expected = None
    if damage not in CUBE_ONLY:
        with pytest.raises(integrity.DamagedRunError) as opened:
            catalog.open_run(str(store))
        expected = f"cascade: error: {' '.join(str(opened.value).split())}"
    out = tmp_path / "out"
    argv = [
        str(store) if a == "RUN" else str(intact) if a == "INTACT" else a for a in COMMANDS[command]
    ]
    argv = [str(out.with_suffix(a[3:])) if a.startswith("OUT") else a for a in argv]
    before = _files(tmp_path)
    code = main(argv)
    stdout, stderr = capsys.readouterr()
    if command == "reevaluate" and damage in IMF_VALUES_ONLY:
        assert code == 0, stderr
        catalog.open_run(str(store)).close()  # repaired: every check passes
        return
    assert code == 1, (stdout, stderr)
    assert "Traceback" not in stderr
    if command.startswith("verify"):  # the checker's own report: every damaged part named
        assert named in stdout + stderr, (stdout, stderr)
        return
    assert stdout == ""  # no value of the run is printed
    lines = stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("cascade: error: "), stderr
    assert named in lines[0], lines[0]
    if expected is not None and command != "reevaluate":
        assert lines[0] == expected
    assert _files(tmp_path) == before  # no figure, no page written


def _files(directory: Path) -> list[str]:
    """The files in ``directory`` but the stores' lock files (a reader's, left by design)."""
    return sorted(p.name for p in directory.iterdir() if p.suffix != ".lock")


@pytest.mark.parametrize("command", ["plot joint-pdf", "report", "explore", "reevaluate"])
def test_a_deleted_monte_carlo_plane_is_one_line_too(
    figure_runs, tmp_path, capsys, monkeypatch, command
) -> None:
    """The Monte-Carlo cube stores counts: a deleted plane reads as zero counts, which the
    mass identity and the checksum of each plane read refuse."""
    monkeypatch.setenv("CASCADE_CATALOG", str(tmp_path / "catalog"))
    store = Path(shutil.copytree(figure_runs["montecarlo"], tmp_path / "run.zarr"))
    for path in (store / "cascade" / "counts" / "c").rglob("*"):
        if path.is_file():
            path.unlink()
    out = tmp_path / "out"
    argv = [str(store) if a == "RUN" else a for a in COMMANDS[command]]
    argv = [str(out.with_suffix(a[3:])) if a.startswith("OUT") else a for a in argv]
    before = _files(tmp_path)
    code = main(argv)
    stdout, stderr = capsys.readouterr()
    assert code == 1, (stdout, stderr)
    lines = stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("cascade: error: "), stderr
    assert "damaged: cascade St_L" in lines[0] and "Traceback" not in stderr
    assert stdout == "" and _files(tmp_path) == before
