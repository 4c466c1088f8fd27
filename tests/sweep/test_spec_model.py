"""The ``[model]`` table of a sweep spec: validation, defaults, identity, shipped sensitivity
sweeps."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from pipeline.analysis.sensitivity import differing_keys
from pipeline.model.parameters import (
    CHOICE_PARAMETERS,
    DEFAULT_PARAMETERS,
    IDENTITY_WHEN_SET,
    PARAMETER_NAMES,
    ModelParameters,
)
from pipeline.sweep.spec import SpecError, load_spec, parse_spec
from tests.conftest import small_spec_text

ROOT = Path(__file__).resolve().parents[2]
CASCADE = str(Path(sys.executable).with_name("cascade"))
SENSITIVITY = sorted((ROOT / "sweeps" / "sensitivity").glob("*.toml"))


def with_model(table: str, name: str = "small") -> str:
    return small_spec_text(name=name) + "\n[model]\n" + table + "\n"


def test_no_model_table_means_default_parameters_and_no_model_in_the_identity() -> None:
    spec = parse_spec(small_spec_text())
    assert spec.model == DEFAULT_PARAMETERS
    assert "[model]" not in spec.canonical_toml()


def test_restating_defaults_keeps_the_identity() -> None:
    """Like ``rho_m = 3.0``: writing a default is the same run as leaving it out."""
    plain = parse_spec(small_spec_text())
    table = "\n".join(f"{k} = {v!r}" for k, v in DEFAULT_PARAMETERS.as_dict().items())
    restated = parse_spec(with_model(table))
    assert restated == plain
    assert restated.spec_hash == plain.spec_hash
    # integers where floats are expected are the same value
    assert parse_spec(with_model("We_star = 1\nrho_s = 2")).spec_hash == plain.spec_hash


@pytest.mark.parametrize("key", PARAMETER_NAMES)
def test_every_model_key_changes_the_identity_and_round_trips(key: str) -> None:
    default = getattr(DEFAULT_PARAMETERS, key)
    if key in CHOICE_PARAMETERS:
        value = CHOICE_PARAMETERS[key][1]  # the other choice
        spec = parse_spec(with_model(f'{key} = "{value}"'))
    else:
        value = default * 0.8 if key != "gamma" else 0.45
        spec = parse_spec(with_model(f"{key} = {value!r}"))
    plain = parse_spec(small_spec_text())
    assert getattr(spec.model, key) == value
    assert spec.spec_hash != plain.spec_hash
    assert spec != plain
    canonical = spec.canonical_toml()
    # the canonical form records every parameter of a non-default run, defaults included,
    # except the later keys, which appear only when set (older tables keep their hash)
    defaults = {k: v for k, v in DEFAULT_PARAMETERS.as_dict().items() if k not in IDENTITY_WHEN_SET}
    assert tomllib.loads(canonical)["model"] == {**defaults, key: value}
    again = parse_spec(canonical)
    assert again == spec and again.spec_hash == spec.spec_hash
    assert differing_keys([spec.canonical_toml(), plain.canonical_toml()]) == [f"model.{key}"]


def test_model_table_order_and_comments_do_not_matter() -> None:
    a = parse_spec(with_model("We_star = 3.0\ngamma = 0.4"))
    b = parse_spec(with_model("# comment\ngamma = 0.4   # Gamma\nWe_star = 3"))
    assert a.spec_hash == b.spec_hash


@pytest.mark.parametrize(
    ("table", "key", "words"),
    [
        ("We = 3", "model.We", "unknown key 'We'"),
        ("we_star = 3", "model.we_star", "did you mean 'We_star'"),
        ("gamma = 1.5", "model.gamma", "[0, 1]"),
        ("gamma = true", "model.gamma", "must be a number"),
        ("gamma = nan", "model.gamma", "finite"),
        ('rho_s = "2"', "model.rho_s", "must be a number"),
        ("We_star = 0", "model.We_star", "> 0"),
        ("phi_limit = -1", "model.phi_limit", "> 0"),
        ("ell_2 = 0.7", "model.ell_2", "ell_1"),
        ("ell_1 = 2.0", "model.ell_1", "(0, 1]"),
        ("beta_2 = [3]", "model.beta_2", "must be a number"),
    ],
)
def test_bad_model_values_name_the_key(table: str, key: str, words: str) -> None:
    with pytest.raises(SpecError) as info:
        parse_spec(with_model(table), path="sweeps/x.toml")
    assert info.value.key == key
    assert words in info.value.reason
    assert str(info.value).startswith(f"sweeps/x.toml: {key}: ")


def test_model_must_be_a_table() -> None:
    with pytest.raises(SpecError) as info:
        parse_spec("model = 3\n" + small_spec_text())
    assert info.value.key == "model"


def test_cli_reports_a_bad_model_value_in_one_line(tmp_path: Path) -> None:
    spec = tmp_path / "bad.toml"
    spec.write_text(with_model("We_star = -1", name="bad"))
    out = subprocess.run(
        [CASCADE, "validate", str(spec)], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "model.We_star" in lines[0] and str(spec) in lines[0]
    assert "Traceback" not in out.stderr


# ---------------------------------------------------------------- shipped sensitivity sweeps


def test_sensitivity_sweeps_are_the_paper_inner_grid_with_one_model_value_changed() -> None:
    paper = load_spec(ROOT / "sweeps" / "paper-inner.toml")
    specs = {p.stem: load_spec(p) for p in SENSITIVITY}
    assert set(specs) == {
        "inner-baseline",
        "inner-We3",
        "inner-We10",
        "inner-gamma0.2",
        "inner-gamma0.4",
    }
    for stem, spec in specs.items():
        assert spec.name == stem
        assert spec.cascade.method == "exact"
        assert dataclasses.replace(spec, name=paper.name, model=paper.model) == paper
    # the baseline restates defaults: the same run as paper-inner but for its name
    base = specs["inner-baseline"]
    assert base.model == DEFAULT_PARAMETERS
    assert dataclasses.replace(base, name="paper-inner").spec_hash == paper.spec_hash
    we = [specs[n] for n in ("inner-baseline", "inner-We3", "inner-We10")]
    assert [s.model.We_star for s in we] == [1.0, 3.0, 10.0]
    assert differing_keys([s.canonical_toml() for s in we]) == ["model.We_star"]
    gammas = [specs[n] for n in ("inner-gamma0.2", "inner-baseline", "inner-gamma0.4")]
    assert [s.model.gamma for s in gammas] == [0.2, 0.3, 0.4]
    assert differing_keys([s.canonical_toml() for s in gammas]) == ["model.gamma"]
    two = [specs["inner-We3"].canonical_toml(), specs["inner-gamma0.2"].canonical_toml()]
    assert differing_keys(two) == [
        "model.We_star",
        "model.gamma",
    ]
    assert ModelParameters(We_star=10.0) == specs["inner-We10"].model


@pytest.mark.parametrize(
    ("line", "message"),
    [
        (
            'threshold_location = "at_1AU"',
            "model.threshold_location: must be one of 'local', 'reference'",
        ),
        ("peak_rule = 1", "model.peak_rule: must be a string"),
        ("rate_band_min = 1e3", "model.rate_band_max: must be > rate_band_min"),
    ],
)
def test_bad_choice_and_band_values_name_the_key(line: str, message: str) -> None:
    with pytest.raises(SpecError, match=message.replace("(", r"\(")):
        parse_spec(with_model(line))
