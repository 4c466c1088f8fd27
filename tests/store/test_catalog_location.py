"""Where the catalog is found without ``--catalog`` (docs/user-guide.md#catalog-location):
``$CASCADE_CATALOG``, else the nearest ``catalog/`` of this project walking up from the current
directory, else ``./catalog``; and what a run name the catalog does not have is told."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.store import catalog
from pipeline.store.reader import RunReadError, open_reader
from tests.cli_helpers import in_process


def _register(directory: Path, name: str) -> None:
    run = catalog.CatalogRun(
        store=str(directory.parent / "results" / f"{name}.zarr"),
        status="complete",
        created="2026-12-25T00:00:00Z",
        finished="2026-12-25T00:00:10Z",
        package_version="0.1.0",
    )
    catalog.write_entry(catalog.CatalogEntry(name, "ab" * 32, "montecarlo", (run,)), directory)


def _project(root: Path) -> Path:
    """A checkout of this project at ``root``: its pyproject and an empty catalog/."""
    root.mkdir(parents=True, exist_ok=True)
    (root / "pyproject.toml").write_text('[project]\nname = "cascade-pipeline"\n')
    (root / "catalog").mkdir()
    (root / "catalog" / "README.md").write_text("# Run catalog\n")
    return root / "catalog"


@pytest.fixture
def no_env(monkeypatch: pytest.MonkeyPatch) -> pytest.MonkeyPatch:
    monkeypatch.delenv(catalog.ENV_VAR, raising=False)
    return monkeypatch


def test_the_project_catalog_is_found_from_a_subdirectory(tmp_path, no_env):
    cat = _project(tmp_path / "checkout")
    (tmp_path / "checkout" / "docs" / "deep").mkdir(parents=True)
    no_env.chdir(tmp_path / "checkout" / "docs" / "deep")
    assert catalog.catalog_dir() == cat


def test_a_catalog_with_entries_is_found_outside_a_checkout(tmp_path, no_env):
    cat = tmp_path / "work" / "catalog"
    _register(cat, "quickstart")
    (tmp_path / "work" / "sub").mkdir()
    no_env.chdir(tmp_path / "work" / "sub")
    assert catalog.catalog_dir() == cat


def test_an_unrelated_catalog_folder_is_passed_over(tmp_path, no_env):
    cat = _project(tmp_path / "checkout")
    # a library's catalog/ of product sheets, beside another project's pyproject
    other = tmp_path / "checkout" / "vendor" / "shop"
    (other / "catalog").mkdir(parents=True)
    (other / "catalog" / "items.toml").write_text('title = "not a run"\n')
    (other / "pyproject.toml").write_text('[project]\nname = "shop"\n')
    no_env.chdir(other)
    assert catalog.catalog_dir() == cat
    # with no project above either, the default is ./catalog, not the unrelated folder's
    lone = tmp_path / "elsewhere"
    (lone / "catalog").mkdir(parents=True)
    (lone / "catalog" / "notes.toml").write_text("x = 1\n")
    no_env.chdir(lone)
    assert catalog.catalog_dir() == Path("catalog")
    assert catalog.find_project_catalog(lone) is None


def test_the_environment_variable_comes_first(tmp_path, no_env):
    _project(tmp_path / "checkout")
    no_env.chdir(tmp_path / "checkout")
    no_env.setenv(catalog.ENV_VAR, str(tmp_path / "mine"))
    assert catalog.catalog_dir() == tmp_path / "mine"
    assert catalog.catalog_dir(tmp_path / "given") == tmp_path / "given"


def test_catalog_list_from_a_parent_directory_sees_the_runs(tmp_path, no_env, capsys):
    cat = _project(tmp_path / "checkout")
    _register(cat, "quickstart")
    (tmp_path / "checkout" / "results").mkdir()
    no_env.chdir(tmp_path / "checkout" / "results")
    out = in_process(["catalog", "list"], capsys)
    assert out.returncode == 0, out.stderr
    assert "quickstart" in out.stdout and "no runs" not in out.stdout


def test_a_misspelt_run_name_names_the_catalog_once_the_runs_and_the_closest(
    tmp_path, no_env, capsys
):
    cat = _project(tmp_path / "checkout")
    for name in ("quickstart", "paper-inner"):
        _register(cat, name)
    no_env.chdir(tmp_path / "checkout")
    for argv in (["report", "quickstrat"], ["catalog", "show", "quickstrat"],
                 ["verify", "quickstrat"]):
        out = in_process(argv, capsys)
        assert out.returncode == 2, (argv, out)
        line = out.stderr.strip()
        assert line.count("\n") == 0, line
        assert line.count(str(cat)) == 1, line
        assert "catalog catalog" not in line
        assert "runs: paper-inner, quickstart" in line
        assert line.endswith("did you mean 'quickstart'?"), line


def test_a_store_path_that_is_not_there_is_matched_by_its_stem(tmp_path, no_env):
    cat = tmp_path / "catalog"
    _register(cat, "quickstart")
    with pytest.raises(RunReadError) as err:
        open_reader("results/quickstrat.zarr", catalog_dir=cat)
    assert "did you mean 'quickstart'?" in str(err.value)
    # an empty catalog says so, and how a run gets into it
    with pytest.raises(RunReadError, match=r"it has no runs; `cascade run SWEEP.toml`"):
        open_reader("quickstart", catalog_dir=tmp_path / "empty")
