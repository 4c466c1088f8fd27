"""One door into a finished run: no module of the package opens a run's store with xarray or zarr
except the reader (``pipeline.store.reader.RunReader``), which checks the run before anything
in it is read (docs/integrity-checks.md).

The scan is of the syntax tree: every call of ``open_zarr``, ``open_group``, ``open_datatree``,
``open_dataset``, ``open_mfdataset``, ``open_consolidated`` or ``zarr.open`` (whatever it is
called on) in ``pipeline/``. The modules that may make one, and why, are :data:`ALLOWED`.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "pipeline"

#: What opens a store: xarray's and zarr's openers.
OPENERS = frozenset(
    {
        "open_zarr",
        "open_group",
        "open_datatree",
        "open_dataset",
        "open_mfdataset",
        "open_consolidated",
    }
)

#: module (path under pipeline/) -> why it may open a store itself.
ALLOWED = {
    # the door: every reader of a finished run (open_run, open_runs, the summaries, compare,
    # plot, report, explore, paper) goes through RunReader
    "store/reader.py": "the one door into a finished run",
    # creates a new store (mode "w-"): a run under construction, not a finished one
    "store/run_store.py": "the writer's template of a new store",
    # the zarr helpers the writers (template, regions, re-evaluation, resume) and the integrity
    # checks use; a reader of results never calls them to read values
    "store/zarr_io.py": "the writers' and the checks' low-level zarr access",
    # the layout check reads the consolidated copy to compare it with every array's metadata:
    # it is one of the checks the door applies, and must see the store as it is
    "store/integrity/layout.py": "the layout check (compares the consolidated copy)",
    # records the stored-bytes fingerprints (mode "r+"): a writer, during a resume or a run
    "store/integrity/fingerprints.py": "writes the stored-bytes fingerprints",
}


def _opener_calls(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        func = node.func
        name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
        on_zarr = (
            isinstance(func, ast.Attribute)
            and func.attr == "open"
            and isinstance(func.value, ast.Name)
            and func.value.id == "zarr"
        )
        if name in OPENERS or on_zarr:
            found.append((node.lineno, "zarr.open" if on_zarr else name))
    return found


def test_no_module_but_the_reader_opens_a_run_store() -> None:
    stray = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).as_posix()
        if rel in ALLOWED:
            continue
        stray += [f"pipeline/{rel}:{line}: {name}(...)" for line, name in _opener_calls(path)]
    assert not stray, (
        "a run's store opened outside pipeline/store/reader.py (go through RunReader, which "
        "checks the run first; or, for a writer or a check, add the module to ALLOWED with "
        "the reason):\n" + "\n".join(stray)
    )


def test_every_allowed_module_still_opens_a_store() -> None:
    """An entry of ALLOWED that no longer opens anything is removed, so the list stays true."""
    unused = [rel for rel in ALLOWED if not _opener_calls(PACKAGE / rel)]
    assert not unused, f"ALLOWED lists modules that open no store: {unused}"


def test_the_scan_finds_an_opener(tmp_path) -> None:
    """The scan sees each way of calling an opener (a test that cannot fail is no test)."""
    probe = tmp_path / "probe.py"
    probe.write_text(
        "import xarray as xr, zarr\n"
        "from xarray import open_zarr\n"
        "xr.open_zarr('a')\n"
        "open_zarr('b')\n"
        "zarr.open('c')\n"
        "zarr.open_group('d')\n"
        "xr.open_datatree('e')\n"
    )
    assert [name for _, name in _opener_calls(probe)] == [
        "open_zarr",
        "open_zarr",
        "zarr.open",
        "open_group",
        "open_datatree",
    ]


#: The layers above the store that read runs: they reach a run through the reader only.
READING_LAYERS = ("figures", "analysis")
#: What would let them read a store around the door.
LOW_LEVEL = ("zarr", "pipeline.store.zarr_io")


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
            out |= {f"{node.module}.{alias.name}" for alias in node.names}
    return out


def test_the_figures_and_the_analysis_import_no_low_level_store_access() -> None:
    stray = []
    for layer in READING_LAYERS:
        for path in sorted((PACKAGE / layer).rglob("*.py")):
            found = {m for m in _imports(path) for low in LOW_LEVEL if m == low}
            stray += [f"pipeline/{path.relative_to(PACKAGE).as_posix()}: {m}" for m in found]
    assert not stray, "read the run through pipeline.store.reader.RunReader:\n" + "\n".join(stray)
