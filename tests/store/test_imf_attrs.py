"""What an ``imf`` group's attributes say (pipeline.store.imf_attrs): its evaluation version, its
model parameters with the defaults of older versions, and the one-line outdated message
(docs/thresholds.md#versions)."""

from __future__ import annotations

from pathlib import Path

from pipeline.model.forming import EVALUATION_VERSION
from pipeline.model.parameters import DEFAULT_PARAMETERS
from pipeline.store import imf_attrs, zarr_io


def test_evaluation_version_is_recorded_or_one_for_older_groups() -> None:
    assert imf_attrs.evaluation_version_of({}) == 1
    assert imf_attrs.evaluation_version_of({imf_attrs.EVALUATION_VERSION_ATTR: 2}) == 2
    assert imf_attrs.evaluation_version_of({imf_attrs.EVALUATION_VERSION_ATTR: "3"}) == 3


def test_store_evaluation_version_reads_the_imf_group(tmp_path: Path) -> None:
    store = tmp_path / "run.zarr"
    root = zarr_io.open_root(store, mode="w")
    assert imf_attrs.store_evaluation_version(store) is None  # no imf group yet
    root.create_group("imf").attrs[imf_attrs.EVALUATION_VERSION_ATTR] = EVALUATION_VERSION
    assert imf_attrs.store_evaluation_version(store) == EVALUATION_VERSION


def test_model_parameters_of_the_current_version_are_the_recorded_ones() -> None:
    attrs = {
        imf_attrs.EVALUATION_VERSION_ATTR: EVALUATION_VERSION,
        f"{imf_attrs.MODEL_ATTR_PREFIX}gamma": "0.4",  # numbers come back as floats
        f"{imf_attrs.MODEL_ATTR_PREFIX}threshold_location": "reference",  # choices as given
    }
    params = imf_attrs.model_parameters_of(attrs)
    assert params.gamma == 0.4
    assert params.threshold_location == "reference"
    assert params.peak_rule == DEFAULT_PARAMETERS.peak_rule  # not recorded: the default


def test_model_parameters_of_version_one_take_that_versions_rules() -> None:
    params = imf_attrs.model_parameters_of({"phi_limit": 0.5})  # version 1: no record
    assert params.threshold_location == "reference"
    assert params.peak_rule == "levels"
    assert params.phi_limit == 0.5  # the pre-[model] attribute name
    recorded = imf_attrs.model_parameters_of(
        {f"{imf_attrs.MODEL_ATTR_PREFIX}threshold_location": "local"}
    )
    assert recorded.threshold_location == "local"  # a recorded value wins over the old rule


def test_outdated_message_names_both_versions_and_the_command(tmp_path: Path) -> None:
    store = tmp_path / "old.zarr"
    line = imf_attrs.outdated_message(store, 1)
    assert "\n" not in line
    assert line.startswith(f"{store}: results of evaluation version 1, this code evaluates with ")
    assert f"version {EVALUATION_VERSION} (docs/thresholds.md#versions)" in line
    assert line.endswith(f"`cascade reevaluate {store}` (no solving)")
