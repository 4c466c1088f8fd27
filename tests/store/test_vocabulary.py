"""The store's vocabulary (pipeline.store.vocabulary): the names a run is spelled with, once."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from pipeline.figures import names
from pipeline.model import combinations
from pipeline.store import cube, imf_attrs, lock, reader, results, vocabulary, zarr_io
from pipeline.sweep.spec import parse_spec
from pipeline.sweep.workspace import store_paths
from tests.conftest import small_spec_text

ROOT = Path(__file__).resolve().parents[2]


def test_the_combination_dimensions_are_the_models() -> None:
    assert vocabulary.COMBINATION_DIMS is combinations.COMBINATION_DIMS
    assert reader.COMBINATION_DIMS is combinations.COMBINATION_DIMS
    assert (vocabulary.ST_L_DIM, *combinations.COMBINATION_DIMS) == vocabulary.SELECTOR_DIMS
    assert combinations.THRESHOLD_AXIS.name == vocabulary.THRESHOLD_DIM


def test_the_writers_use_the_vocabulary() -> None:
    assert cube.GROUP == vocabulary.CASCADE_GROUP
    assert results.GROUP == imf_attrs.GROUP == vocabulary.IMF_GROUP
    assert cube.AXES == (vocabulary.LOG10_C_DIM, vocabulary.LOG10_S_DIM)
    assert zarr_io.COMPLETE_ATTR == vocabulary.COMPLETE_ATTR
    assert imf_attrs.MODEL_ATTR_PREFIX == results.MODEL_ATTR_PREFIX == "model_"
    assert zarr_io.st_l_coordinate([0.1, 0.01])[0] == vocabulary.ST_L_DIM
    assert zarr_io.level_coordinate([1, 2])[0] == vocabulary.LEVEL_DIM


def test_the_light_selector_names_equal_the_vocabulary() -> None:
    """figures/names.py spells them out to keep `cascade --help` free of numpy."""
    assert names.SELECTORS["imf"] == vocabulary.SELECTOR_DIMS
    assert set(vocabulary.SELECTOR_DIMS) <= set(names.OPTIONS)


def test_names_does_not_load_numpy() -> None:
    code = "import sys, pipeline.figures.names; assert 'numpy' not in sys.modules"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr


def test_files_beside_a_store(tmp_path: Path) -> None:
    store = vocabulary.store_path(tmp_path, "run-1")
    assert store == tmp_path / "run-1.zarr"
    assert vocabulary.run_name_of(store) == "run-1"
    assert vocabulary.shard_dir(store) == tmp_path / "run-1.shards"
    assert vocabulary.lock_path(store) == tmp_path / "run-1.lock"
    assert vocabulary.creating_path(store) == tmp_path / ".run-1.zarr.creating"
    # a store not named *.zarr keeps its whole name
    assert vocabulary.shard_dir(tmp_path / "odd") == tmp_path / "odd.shards"
    assert lock.lock_path(store) == vocabulary.lock_path(store)


def test_the_workspace_names_stores_through_the_vocabulary(tmp_path: Path) -> None:
    spec = parse_spec(small_spec_text(name="named"))
    store, work = store_paths(spec, tmp_path)
    assert store == vocabulary.store_path(tmp_path, "named")
    assert work == vocabulary.shard_dir(store)


def test_stored_spec_reads_the_canonical_toml() -> None:
    spec = parse_spec(small_spec_text(name="stored"))
    attrs = {vocabulary.SPEC_ATTR: spec.canonical_toml()}
    assert vocabulary.stored_spec_text(attrs) == spec.canonical_toml()
    assert vocabulary.stored_spec(attrs) == tomllib.loads(spec.canonical_toml())
    assert vocabulary.stored_spec(attrs)["name"] == "stored"
    with pytest.raises(KeyError):
        vocabulary.stored_spec({})
    with pytest.raises(tomllib.TOMLDecodeError):
        vocabulary.stored_spec({vocabulary.SPEC_ATTR: "name = "})
