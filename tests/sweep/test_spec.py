"""Tests of the sweep spec: shipped sweeps, error messages, canonical form and identity hash.

The TOML texts here are written by a small writer of the test's own (not the module's serializer),
and the expected values come from the brief / docs/model.md#monte-carlo, #parameter-grids, not from
the code under test.
"""

from __future__ import annotations

import copy
import itertools
import json
import math
import pickle
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.model.grid import BinGrid
from pipeline.sweep.spec import (
    METHODS,
    REGION_NAMES,
    SpecError,
    SweepSpec,
    load_spec,
    parse_spec,
)

ROOT = Path(__file__).resolve().parents[2]
SWEEP_FILES = sorted((ROOT / "sweeps").glob("*.toml"))
PATH = "sweeps/x.toml"
SWEPT = ("alpha", "F_rho", "A_ratio", "F_beta")  # written out: the test pins the order
ALL_ST_L = (0.16, 0.08, 0.04, 0.02, 0.01, 0.005, 0.0025, 0.0001)
HYPO = settings(
    derandomize=True,
    database=None,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)


# ------------------------------------------------------------------------------------------
# An independent minimal TOML writer: everything as root keys with inline tables.
# ------------------------------------------------------------------------------------------


def _key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def _val(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(_val(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_val(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def to_toml(doc: dict) -> str:
    return "".join(f"{_key(k)} = {_val(v)}\n" for k, v in doc.items())


def dotted(path: tuple) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out


def base_doc() -> dict:
    """A valid spec using every optional feature (variants, restrict, cluster)."""
    return {
        "name": "mutant",
        "description": "base spec for mutation tests",
        "cascade": {
            "method": "montecarlo",
            "St_L": [0.04, 0.01],
            "levels": 20,
            "prune_level": 10,
            "cascades": 400,
            "shards": 8,
            "seed": 1,
            "bins": 400,
            "log10_range": [-10.0, 10.0],
        },
        "nebula": {
            "region": "inner",
            "alpha": [1e-4, 1e-3],
            "F_rho": [0.3, 1, 3],
            "A_ratio": [1, 3, 30],
            "F_beta": [1, 0.1],
            "thresholds": ["nominal", "relaxed", "strict"],
            "rho_m": 3.0,
            "drag_law": "epstein-stokes",
            "threshold_variants": {"strict": [3.0, 3.0]},
            "restrict": [{"when": {"A_ratio": [30]}, "only": {"F_rho": [0.3]}}],
        },
        "cluster": {
            "workers": 2,
            "threads_per_worker": 1,
            "scheduler": "tcp://127.0.0.1:8786",
            "memory_limit": "4GB",
        },
    }


def get(doc: object, path: tuple) -> object:
    for p in path:
        doc = doc[p]
    return doc


def put(doc: dict, path: tuple, value: object) -> None:
    get(doc, path[:-1])[path[-1]] = value


def parse_doc(doc: dict) -> SweepSpec:
    return parse_spec(to_toml(doc), path=PATH)


def expect_error(doc_or_text: dict | str, key: str) -> SpecError:
    text = doc_or_text if isinstance(doc_or_text, str) else to_toml(doc_or_text)
    with pytest.raises(SpecError) as info:
        parse_spec(text, path=PATH)
    err = info.value
    assert err.path == PATH
    assert err.key == key, str(err)
    assert str(err) == f"{PATH}: {key}: {err.reason}"
    assert "\n" not in str(err)
    return err


# ------------------------------------------------------------------------------------------
# Shipped sweeps
# ------------------------------------------------------------------------------------------


def test_all_shipped_sweeps_load_and_round_trip():
    assert len(SWEEP_FILES) >= 7
    names = set()
    for f in SWEEP_FILES:
        spec = load_spec(f)
        assert spec.name == f.stem  # file name and run name agree
        assert spec.source == str(f)
        again = parse_spec(spec.canonical_toml())
        assert again == spec
        assert again.spec_hash == spec.spec_hash
        names.add(spec.name)
    assert {
        "quickstart",
        "paper-inner",
        "paper-outer",
        "paper-table2",
        "paper-table2-np20",
        "paper-table2-deep",
        "paper-table2-small",
    } <= names


def test_quickstart_matches_brief():
    s = load_spec(ROOT / "sweeps/quickstart.toml")
    c, n = s.cascade, s.nebula
    assert (c.method, c.St_L, c.levels, c.prune_level, c.shards, c.bins) == (
        "montecarlo",
        (0.04, 0.01),
        30,
        10,
        8,
        400,
    )
    assert 1_000 <= c.cascades <= 100_000  # tuned so the demo stays well under 2 minutes
    assert c.log10_range == (-10.0, 10.0)
    assert n.region == "inner"
    assert {k: getattr(n, k) for k in SWEPT} == {
        "alpha": (1e-4, 1e-3),
        "F_rho": (1.0, 3.0, 10.0),
        "A_ratio": (1.0, 3.0, 10.0),
        "F_beta": (1.0, 0.1, 0.01),
    }
    assert n.thresholds == ("nominal", "relaxed")
    assert n.combination_count == 2 * 3 * 3 * 3 * 2
    assert n.threshold_variants == (("nominal", 1.0, 1.0), ("relaxed", 1 / 3, 1 / 3))
    assert n.allowed_mask().all() and n.allowed_mask().shape == (2, 3, 3, 3)
    assert c.grid == BinGrid(400, -10.0, 10.0)


@pytest.mark.parametrize(
    ("stem", "region", "F_rho"),
    [("paper-inner", "inner", (0.3, 1, 3, 10)), ("paper-outer", "outer", (0.3, 1, 3, 10, 30))],
)
def test_paper_region_sweeps_match_model_6_2(stem, region, F_rho):
    s = load_spec(ROOT / f"sweeps/{stem}.toml")
    c, n = s.cascade, s.nebula
    assert (c.method, c.levels, c.bins, c.log10_range) == ("exact", 60, 2000, (-10.0, 10.0))
    assert c.St_L == ALL_ST_L
    assert c.prune_level is c.cascades is c.shards is c.seed is None
    assert n.region == region
    assert n.alpha == (1e-4, 3e-4, 1e-3, 3e-3)
    assert n.F_rho == F_rho
    assert n.A_ratio == (1, 3, 10, 30)
    assert n.F_beta == (1, 0.3, 0.1, 0.03, 0.01)
    assert n.thresholds == ("nominal", "relaxed")
    # A/A_o = 30 only with F_rho = 0.3 (brute force over the grid)
    for combo in itertools.product(*(getattr(n, k) for k in SWEPT)):
        c4 = dict(zip(SWEPT, combo, strict=True))
        assert n.allows(c4) == (c4["A_ratio"] != 30 or c4["F_rho"] == 0.3)
    mask = n.allowed_mask()
    assert mask.sum() == 4 * len(F_rho) * 3 * 5 + 4 * 1 * 5


@pytest.mark.parametrize(
    ("stem", "levels", "prune", "cascades", "St_L"),
    [
        ("paper-table2", 30, 10, 256_000_000, ALL_ST_L[:7]),
        ("paper-table2-np20", 30, 20, 160_000, (0.005, 0.0025)),
        ("paper-table2-deep", 60, 20, 50_000, ALL_ST_L),
        ("paper-table2-small", 30, 10, 25_600, ALL_ST_L[:7]),
    ],
)
def test_table2_sweeps_match_model_4(stem, levels, prune, cascades, St_L):
    s = load_spec(ROOT / f"sweeps/{stem}.toml")
    c = s.cascade
    assert (c.method, c.levels, c.prune_level, c.cascades) == (
        "montecarlo",
        levels,
        prune,
        cascades,
    )
    assert c.St_L == St_L
    assert (c.bins, c.log10_range) == (2000, (-10.0, 10.0))
    assert 1 <= c.shards <= c.cascades
    inner = load_spec(ROOT / "sweeps/paper-inner.toml")
    assert s.nebula == inner.nebula  # the paper's inner-region grid


def test_table2_small_is_1e_minus_4_of_table2():
    big = load_spec(ROOT / "sweeps/paper-table2.toml").cascade
    small = load_spec(ROOT / "sweeps/paper-table2-small.toml").cascade
    assert small.cascades * 10_000 == big.cascades
    assert (small.St_L, small.levels, small.prune_level, small.bins) == (
        big.St_L,
        big.levels,
        big.prune_level,
        big.bins,
    )


# ------------------------------------------------------------------------------------------
# Canonical form and hash
# ------------------------------------------------------------------------------------------

QUICK = """
name = "q"
[cascade]
method = "montecarlo"
St_L = [0.04, 0.01]
levels = 20
prune_level = 10
cascades = 400
shards = 8
seed = 1
bins = 400
[nebula]
region = "inner"
alpha = [1e-4, 1e-3]
F_rho = [1, 3, 10]
A_ratio = [1, 3, 10]
F_beta = [1, 0.1, 0.01]
thresholds = ["nominal", "relaxed"]
"""


def test_canonical_toml_is_complete_and_round_trips():
    s = parse_spec(QUICK)
    text = s.canonical_toml()
    assert "description" not in text and "cluster" not in text
    # defaults filled in
    for piece in (
        "log10_range = [-10.0, 10.0]",
        "rho_m = 3.0",
        'drag_law = "epstein-stokes"',
        "restrict = []",
        "F_rho = [1.0, 3.0, 10.0]",
        "relaxed = [0.3333333333333333, 0.3333333333333333]",
    ):
        assert piece in text
    again = parse_spec(text)
    assert again == s and again.canonical_toml() == text
    assert re.fullmatch(r"[0-9a-f]{64}", s.spec_hash)
    assert s.source is None and parse_spec(QUICK, path=PATH).source == PATH


def test_hash_ignores_non_identity_differences():
    ref = parse_spec(QUICK)
    same = """
# a comment
description = "same run, other words"
name = "q"
[nebula]
thresholds = ["nominal", "relaxed"]
F_beta = [1.0, 0.1, 0.01]
A_ratio = [1.0, 3.0, 10.0]
F_rho = [1.0, 3.0, 10.0]
alpha = [0.0001, 0.001]
region = "inner"
rho_m = 3
drag_law = "epstein-stokes"
threshold_variants = { nominal = [1, 1] }
[cascade]
log10_range = [-10, 10]
bins = 400
seed = 1
shards = 8
cascades = 400
prune_level = 10
levels = 20
St_L = [4e-2, 1e-2]
method = "montecarlo"
[cluster]
workers = 7
scheduler = "tcp://10.0.0.1:8786"
"""
    s = parse_spec(same, path=PATH)
    assert s == ref and s.spec_hash == ref.spec_hash
    assert s.description == "same run, other words" and s.cluster.workers == 7
    # defaults written out explicitly
    explicit = QUICK.replace("seed = 1", "seed = 0")
    implicit = explicit.replace("seed = 0\n", "")
    assert parse_spec(explicit).spec_hash == parse_spec(implicit).spec_hash
    no_prune = QUICK.replace("prune_level = 10", "prune_level = 20")
    assert (
        parse_spec(no_prune).spec_hash
        == parse_spec(no_prune.replace("prune_level = 20\n", "")).spec_hash
    )
    one_shard = QUICK.replace("shards = 8", "shards = 1")
    assert (
        parse_spec(one_shard).spec_hash
        == parse_spec(one_shard.replace("shards = 1\n", "")).spec_hash
    )
    # -0.0 and 0.0 are the same number
    zero = QUICK.replace("bins = 400", "bins = 400\nlog10_range = [0, 10]")
    negzero = QUICK.replace("bins = 400", "bins = 400\nlog10_range = [-0.0, 10]")
    assert parse_spec(zero).spec_hash == parse_spec(negzero).spec_hash
    # an unused variant is not part of the identity
    extra = QUICK + "[nebula.threshold_variants]\nunused = [5, 5]\n"
    assert parse_spec(extra).spec_hash == ref.spec_hash
    # the order of restrict rules and of their values carries no meaning
    r1 = "[[nebula.restrict]]\nwhen = { A_ratio = [10, 3] }\nonly = { F_rho = [3, 1] }\n"
    r2 = "[[nebula.restrict]]\nwhen = { alpha = [1e-4] }\nonly = { F_beta = [1] }\n"
    r1b = "[[nebula.restrict]]\nwhen = { A_ratio = [3, 10] }\nonly = { F_rho = [1, 3] }\n"
    assert parse_spec(QUICK + r1 + r2).spec_hash == parse_spec(QUICK + r2 + r1b).spec_hash


def test_hash_changes_with_every_result_changing_value():
    ref = parse_spec(QUICK)
    variants = {
        "name": QUICK.replace('name = "q"', 'name = "q2"'),
        "St_L order": QUICK.replace("St_L = [0.04, 0.01]", "St_L = [0.01, 0.04]"),
        "St_L": QUICK.replace("St_L = [0.04, 0.01]", "St_L = [0.04, 0.02]"),
        "levels": QUICK.replace("levels = 20", "levels = 21"),
        "prune_level": QUICK.replace("prune_level = 10", "prune_level = 9"),
        "cascades": QUICK.replace("cascades = 400", "cascades = 401"),
        "shards": QUICK.replace("shards = 8", "shards = 4"),
        "seed": QUICK.replace("seed = 1", "seed = 2"),
        "bins": QUICK.replace("bins = 400", "bins = 401"),
        "range": QUICK + "",
        "exact": "\n".join(
            ln
            for ln in QUICK.replace("montecarlo", "exact").splitlines()
            if not ln.startswith(("prune_level", "cascades", "shards", "seed"))
        ),
        "region": QUICK.replace('"inner"', '"outer"'),
        "alpha": QUICK.replace("alpha = [1e-4, 1e-3]", "alpha = [1e-4, 2e-3]"),
        "F_rho": QUICK.replace("F_rho = [1, 3, 10]", "F_rho = [1, 3, 11]"),
        "A_ratio order": QUICK.replace("A_ratio = [1, 3, 10]", "A_ratio = [3, 1, 10]"),
        "F_beta": QUICK.replace("F_beta = [1, 0.1, 0.01]", "F_beta = [1, 0.1]"),
        "thresholds": QUICK.replace('["nominal", "relaxed"]', '["nominal"]'),
        "threshold order": QUICK.replace('["nominal", "relaxed"]', '["relaxed", "nominal"]'),
        "rho_m": QUICK + "rho_m = 2.5\n",
        "drag": QUICK + 'drag_law = "estrada2016"\n',
        "restrict": QUICK
        + "[[nebula.restrict]]\nwhen = { A_ratio = [10] }\nonly = { F_rho = [1] }\n",
        "custom variant": QUICK.replace('"relaxed"]', '"strict"]')
        + "[nebula.threshold_variants]\nstrict = [3, 3]\n",
        "custom variant factors": QUICK.replace('"relaxed"]', '"strict"]')
        + "[nebula.threshold_variants]\nstrict = [3, 2.5]\n",
    }
    variants["range"] = QUICK.replace("bins = 400", "bins = 400\nlog10_range = [-10, 9.5]")
    hashes = {k: parse_spec(v).spec_hash for k, v in variants.items()}
    assert ref.spec_hash not in hashes.values()
    assert len(set(hashes.values())) == len(hashes)
    for k, v in variants.items():
        assert parse_spec(v) != ref, k


# ------------------------------------------------------------------------------------------
# One test per error class
# ------------------------------------------------------------------------------------------


def test_toml_syntax_error():
    err = expect_error('name = "q"\n[cascade\nmethod = 1\n', "<toml>")
    assert "line 2" in err.reason


def test_unknown_key():
    doc = base_doc()
    doc["cascade"]["levles"] = 3
    err = expect_error(doc, "cascade.levles")
    assert err.reason.startswith("unknown key 'levles' (allowed: method, St_L, levels,")
    assert "did you mean 'levels'" in err.reason
    doc = base_doc()
    doc["nebula"]["restrict"][0]["when"]["foo"] = [1]
    err = expect_error(doc, "nebula.restrict[0].when.foo")
    assert "allowed: alpha, F_rho, A_ratio, F_beta" in err.reason


def test_missing_required_key():
    doc = base_doc()
    del doc["cascade"]["levels"]
    assert expect_error(doc, "cascade.levels").reason == "required key missing"
    doc = base_doc()
    del doc["nebula"]
    assert expect_error(doc, "nebula").reason == "required key missing"
    doc = base_doc()
    del doc["cascade"]["cascades"]
    assert expect_error(doc, "cascade.cascades").reason.startswith("required key missing")


def test_wrong_type():
    doc = base_doc()
    doc["cascade"]["St_L"] = "0.04"
    err = expect_error(doc, "cascade.St_L")
    assert err.reason.startswith("must be a list of numbers, got str")
    doc = base_doc()
    doc["cascade"]["St_L"] = [0.04, "x"]
    assert "must be a number, got str" in expect_error(doc, "cascade.St_L[1]").reason
    doc = base_doc()
    doc["cascade"]["bins"] = True
    assert "must be an integer, got bool" in expect_error(doc, "cascade.bins").reason
    doc = base_doc()
    doc["nebula"]["F_rho"] = [True, 3]
    assert "got bool" in expect_error(doc, "nebula.F_rho[0]").reason
    doc = base_doc()
    doc["cascade"] = 3
    assert "must be a table, got int" in expect_error(doc, "cascade").reason
    doc = base_doc()
    doc["nebula"]["rho_m"] = {"x": 1}
    assert "must be a number, got table" in expect_error(doc, "nebula.rho_m").reason


@pytest.mark.parametrize("value", [30.5, 30.0])
def test_float_for_integer(value):
    doc = base_doc()
    doc["cascade"]["levels"] = value
    assert expect_error(doc, "cascade.levels").reason.startswith("must be an integer")


def test_integers_accepted_for_floats():
    s = parse_doc(base_doc())
    assert s.nebula.F_rho == (0.3, 1.0, 3.0)
    assert all(type(x) is float for x in s.nebula.F_rho + s.nebula.A_ratio + s.cascade.St_L)
    assert type(s.nebula.rho_m) is float and type(s.cascade.log10_range[0]) is float


@pytest.mark.parametrize(
    ("path", "value", "key", "reason"),
    [
        (("nebula", "alpha"), [1e-4, 0], "nebula.alpha[1]", "must be in (0, 1), got 0.0"),
        (("nebula", "alpha"), [-1e-3], "nebula.alpha[0]", "must be in (0, 1), got -0.001"),
        (("nebula", "alpha"), [1], "nebula.alpha[0]", "must be in (0, 1), got 1.0"),
        (("cascade", "St_L"), [12], "cascade.St_L[0]", "must be in [1e-12, 10]"),
        (("cascade", "St_L"), [0.0], "cascade.St_L[0]", "got 0.0"),
        (("cascade", "St_L"), [1e-300], "cascade.St_L[0]", "must be in [1e-12, 10]"),
        (("cascade", "bins"), 1, "cascade.bins", "must be between 2 and 20000, got 1"),
        (("cascade", "bins"), 20001, "cascade.bins", "must be between 2 and 20000, got 20001"),
        (("cascade", "levels"), 0, "cascade.levels", "must be between 1 and 100, got 0"),
        (("cascade", "levels"), 101, "cascade.levels", "must be between 1 and 100, got 101"),
        (("cascade", "seed"), -1, "cascade.seed", "must be >= 0, got -1"),
        (("nebula", "F_beta"), [0], "nebula.F_beta[0]", "must be > 0, got 0.0"),
        (("nebula", "rho_m"), -3, "nebula.rho_m", "must be > 0, got -3.0"),
        (("nebula", "F_rho"), [], "nebula.F_rho", "must be a non-empty list"),
        (("nebula", "A_ratio"), [1, 3, 3.0], "nebula.A_ratio[2]", "duplicate value 3.0"),
        (("nebula", "F_rho"), [math.nan], "nebula.F_rho[0]", "must be finite, got nan"),
        (("nebula", "F_rho"), [math.inf], "nebula.F_rho[0]", "must be finite, got inf"),
        (("nebula", "region"), "middle", "nebula.region", "must be one of 'inner', 'outer'"),
        (("cascade", "method"), "mc", "cascade.method", "must be one of 'montecarlo', 'exact'"),
        (("nebula", "drag_law"), "x", "nebula.drag_law", "must be one of 'epstein-stokes'"),
        (("name",), "bad name", "name", "must match [A-Za-z0-9][A-Za-z0-9_.-]*"),
        (("name",), "-x", "name", "must match"),
        (("cascade", "log10_range"), [1, 10], "cascade.log10_range", "must contain 0"),
        (("cascade", "log10_range"), [-10, 0], "cascade.log10_range", "must contain 0"),
        (("cascade", "log10_range"), [10, -10], "cascade.log10_range", "must be increasing"),
        (("cascade", "log10_range"), [0], "cascade.log10_range", "two numbers"),
        (("cluster", "workers"), 0, "cluster.workers", "must be >= 1, got 0"),
        (("cluster", "scheduler"), "", "cluster.scheduler", "must be a non-empty string"),
    ],
)
def test_out_of_range_values(path, value, key, reason):
    doc = base_doc()
    put(doc, path, value)
    assert reason in expect_error(doc, key).reason


def test_cross_key_limits():
    doc = base_doc()
    doc["cascade"]["levels"] = 30
    doc["cascade"]["prune_level"] = 40
    err = expect_error(doc, "cascade.prune_level")
    assert str(err) == f"{PATH}: cascade.prune_level: must be <= cascade.levels (30), got 40"
    doc = base_doc()
    doc["cascade"]["shards"] = 401
    assert (
        expect_error(doc, "cascade.shards").reason == "must be <= cascade.cascades (400), got 401"
    )


@pytest.mark.parametrize("key", ["prune_level", "cascades", "shards", "seed"])
def test_montecarlo_only_keys_with_exact(key):
    doc = base_doc()
    doc["cascade"]["method"] = "exact"
    for k in ("prune_level", "cascades", "shards", "seed"):
        if k != key:
            del doc["cascade"][k]
    err = expect_error(doc, f"cascade.{key}")
    assert err.reason.startswith('applies only to method = "montecarlo"')
    for k in ("prune_level", "cascades", "shards", "seed"):
        doc["cascade"].pop(k, None)
    s = parse_doc(doc)
    assert s.cascade.prune_level is s.cascade.cascades is s.cascade.shards is None
    assert "cascades" not in s.canonical_toml() and "seed" not in s.canonical_toml()


def test_threshold_variant_errors():
    doc = base_doc()
    doc["nebula"]["thresholds"] = ["nominal", "lax"]
    err = expect_error(doc, "nebula.thresholds[1]")
    assert "unknown threshold variant 'lax'" in err.reason
    assert "nebula.threshold_variants" in err.reason
    doc = base_doc()
    doc["nebula"]["threshold_variants"]["nominal"] = [2, 2]
    assert "built-in" in expect_error(doc, "nebula.threshold_variants.nominal").reason
    doc = base_doc()
    doc["nebula"]["threshold_variants"]["strict"] = [3, 0]
    assert "must be > 0" in expect_error(doc, "nebula.threshold_variants.strict[1]").reason
    doc = base_doc()
    doc["nebula"]["threshold_variants"]["strict"] = [3]
    assert "two numbers" in expect_error(doc, "nebula.threshold_variants.strict").reason
    doc = base_doc()
    doc["nebula"]["thresholds"] = ["nominal", "nominal"]
    assert "duplicate" in expect_error(doc, "nebula.thresholds[1]").reason
    doc = base_doc()
    doc["nebula"]["threshold_variants"]["a b"] = [1, 2]
    expect_error(doc, 'nebula.threshold_variants."a b"')


def test_selected_variants_resolved_in_order():
    doc = base_doc()
    doc["nebula"]["threshold_variants"] = {"unused": [9, 9], "strict": [3, 2]}
    doc["nebula"]["thresholds"] = ["strict", "nominal"]
    n = parse_doc(doc).nebula
    assert n.threshold_variants == (("strict", 3.0, 2.0), ("nominal", 1.0, 1.0))
    assert n.thresholds == ("strict", "nominal")


def test_restrict_errors():
    doc = base_doc()
    doc["nebula"]["restrict"][0]["when"]["A_ratio"] = [31]
    err = expect_error(doc, "nebula.restrict[0].when.A_ratio[0]")
    assert "value 31.0 is not in nebula.A_ratio" in err.reason
    doc = base_doc()
    doc["nebula"]["restrict"][0]["when"]["alpha"] = [1e-4]
    err = expect_error(doc, "nebula.restrict[0].when")
    assert "must name exactly one parameter" in err.reason
    doc = base_doc()
    doc["nebula"]["restrict"][0]["only"] = {}
    expect_error(doc, "nebula.restrict[0].only")
    doc = base_doc()
    doc["nebula"]["restrict"][0]["only"] = {"A_ratio": [1]}
    assert "different parameter" in expect_error(doc, "nebula.restrict[0].only.A_ratio").reason
    doc = base_doc()
    doc["nebula"]["restrict"].append(copy.deepcopy(doc["nebula"]["restrict"][0]))
    assert "same rule" in expect_error(doc, "nebula.restrict[1]").reason
    doc = base_doc()
    doc["nebula"]["restrict"] = {"when": {"A_ratio": [30]}, "only": {"F_rho": [0.3]}}
    assert "[[nebula.restrict]]" in expect_error(doc, "nebula.restrict").reason
    # two rules that together exclude everything
    doc = base_doc()
    doc["nebula"]["restrict"] = [
        {"when": {"alpha": [1e-4, 1e-3]}, "only": {"F_rho": [1]}},
        {"when": {"alpha": [1e-4, 1e-3]}, "only": {"F_rho": [3]}},
    ]
    assert "exclude every combination" in expect_error(doc, "nebula.restrict").reason


def test_file_errors(tmp_path):
    missing = tmp_path / "nope.toml"
    with pytest.raises(SpecError) as info:
        load_spec(missing)
    assert str(info.value).startswith(f"{missing}: <file>: cannot read file")
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b'name = "\xff"\n')
    with pytest.raises(SpecError) as info:
        load_spec(bad)
    assert str(info.value).startswith(f"{bad}: <toml>: ")
    good = tmp_path / "good.toml"
    good.write_text(to_toml(base_doc()))
    assert load_spec(good).source == str(good)


def test_spec_error_is_value_error_and_pickles():
    err = SpecError("f.toml", "cascade.levels", "required key missing")
    assert isinstance(err, ValueError)
    back = pickle.loads(pickle.dumps(err))
    assert str(back) == "f.toml: cascade.levels: required key missing"
    assert (back.path, back.key, back.reason) == (err.path, err.key, err.reason)


def test_allowed_mask_brute_force():
    doc = base_doc()
    doc["nebula"]["restrict"].append({"when": {"alpha": [1e-3]}, "only": {"F_beta": [0.1]}})
    n = parse_doc(doc).nebula
    mask = n.allowed_mask()
    for idx in itertools.product(*(range(len(getattr(n, k))) for k in SWEPT)):
        c = {k: getattr(n, k)[i] for k, i in zip(SWEPT, idx, strict=True)}
        want = (c["A_ratio"] != 30 or c["F_rho"] == 0.3) and (
            c["alpha"] != 1e-3 or c["F_beta"] == 0.1
        )
        assert mask[idx] == want == n.allows(c)


# ------------------------------------------------------------------------------------------
# Property tests
# ------------------------------------------------------------------------------------------

REQUIRED = [
    ("name",),
    ("cascade",),
    ("cascade", "method"),
    ("cascade", "St_L"),
    ("cascade", "levels"),
    ("cascade", "cascades"),
    ("nebula",),
    ("nebula", "region"),
    ("nebula", "alpha"),
    ("nebula", "F_rho"),
    ("nebula", "A_ratio"),
    ("nebula", "F_beta"),
    ("nebula", "thresholds"),
    ("nebula", "restrict", 0, "when"),
    ("nebula", "restrict", 0, "only"),
]
TABLES = {
    (): {"name", "description", "cascade", "nebula", "cluster"},
    ("cascade",): set(base_doc()["cascade"]),
    ("nebula",): set(base_doc()["nebula"]),
    ("cluster",): set(base_doc()["cluster"]),
    ("nebula", "restrict", 0): {"when", "only"},
    ("nebula", "restrict", 0, "when"): set(SWEPT),
    ("nebula", "restrict", 0, "only"): set(SWEPT),
}
STRING_LEAVES = {("name",), ("description",), ("cluster", "scheduler"), ("cluster", "memory_limit")}
# (path, bad value, substring the error must contain)
CURATED = [
    (("name",), "", "name"),
    (("name",), "a/b", "name"),
    (("name",), 5, "name"),
    (("description",), 5, "description"),
    (("cascade", "method"), "mc", "cascade.method"),
    (("cascade", "method"), "exact", "cascade.method"),
    (("cascade", "St_L"), [], "cascade.St_L"),
    (("cascade", "St_L"), [-0.1], "cascade.St_L"),
    (("cascade", "St_L"), [10.5], "cascade.St_L"),
    (("cascade", "St_L"), [0.04, 0.04], "cascade.St_L"),
    (("cascade", "St_L"), 0.04, "cascade.St_L"),
    (("cascade", "levels"), 0, "cascade.levels"),
    (("cascade", "levels"), 101, "cascade.levels"),
    (("cascade", "levels"), 5, "cascade.levels"),  # now below prune_level
    (("cascade", "levels"), 20.0, "cascade.levels"),
    (("cascade", "prune_level"), 21, "cascade.prune_level"),
    (("cascade", "prune_level"), 0, "cascade.prune_level"),
    (("cascade", "cascades"), 0, "cascade.cascades"),
    (("cascade", "cascades"), 4, "cascade.cascades"),  # now below shards
    (("cascade", "shards"), 401, "cascade.shards"),
    (("cascade", "seed"), -1, "cascade.seed"),
    (("cascade", "bins"), 1, "cascade.bins"),
    (("cascade", "bins"), 20001, "cascade.bins"),
    (("cascade", "log10_range"), [1.0, 10.0], "cascade.log10_range"),
    (("cascade", "log10_range"), [10.0, -10.0], "cascade.log10_range"),
    (("cascade", "log10_range"), [-10.0, 0.0, 10.0], "cascade.log10_range"),
    (("cascade", "log10_range"), [-math.inf, 10.0], "cascade.log10_range"),
    (("nebula", "region"), "middle", "nebula.region"),
    (("nebula", "alpha"), [0], "nebula.alpha"),
    (("nebula", "alpha"), [-1e-3], "nebula.alpha"),
    (("nebula", "alpha"), [1.0], "nebula.alpha"),
    (("nebula", "alpha"), [], "nebula.alpha"),
    (("nebula", "F_rho"), [1, 3], "nebula.F_rho"),  # drops the 0.3 used by restrict
    (("nebula", "F_rho"), [-1], "nebula.F_rho"),
    (("nebula", "A_ratio"), [0], "nebula.A_ratio"),
    (("nebula", "A_ratio"), [1, 3], "nebula.A_ratio"),  # drops the 30 used by restrict
    (("nebula", "F_beta"), [], "nebula.F_beta"),
    (("nebula", "thresholds"), ["nope"], "nebula.thresholds"),
    (("nebula", "thresholds"), [], "nebula.thresholds"),
    (("nebula", "thresholds"), "nominal", "nebula.thresholds"),
    (("nebula", "rho_m"), 0, "nebula.rho_m"),
    (("nebula", "drag_law"), "stokes", "nebula.drag_law"),
    (("nebula", "threshold_variants", "strict"), [0, 1], "nebula.threshold_variants.strict"),
    (("nebula", "threshold_variants", "strict"), [1], "nebula.threshold_variants.strict"),
    (("nebula", "threshold_variants", "nominal"), [2, 2], "nebula.threshold_variants.nominal"),
    (("nebula", "restrict"), {}, "nebula.restrict"),
    (("nebula", "restrict"), [1], "nebula.restrict"),
    (("nebula", "restrict", 0, "when"), {}, "nebula.restrict[0].when"),
    (("nebula", "restrict", 0, "when", "alpha"), [1e-4], "nebula.restrict[0].when"),
    (("nebula", "restrict", 0, "when", "A_ratio"), [31], "nebula.restrict[0].when.A_ratio"),
    (("nebula", "restrict", 0, "when", "A_ratio"), 30, "nebula.restrict[0].when.A_ratio"),
    (("nebula", "restrict", 0, "only"), {"A_ratio": [1]}, "nebula.restrict[0].only"),
    (("nebula", "restrict", 0, "only", "F_rho"), [0.5], "nebula.restrict[0].only.F_rho"),
    (("cluster", "workers"), 0, "cluster.workers"),
    (("cluster", "threads_per_worker"), 1.0, "cluster.threads_per_worker"),
    (("cluster", "scheduler"), "", "cluster.scheduler"),
    (("cluster",), 5, "cluster"),
]
GENERIC = [{"x": 1}, True, False, math.nan, math.inf, -math.inf, "abc", [{"a": 1}]]


def all_paths(doc: object, prefix: tuple = ()) -> list[tuple]:
    out = []
    items = (
        doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else []
    )
    for k, v in items:
        out.append((*prefix, k))
        out += all_paths(v, (*prefix, k))
    return out


PATHS = all_paths(base_doc())


@st.composite
def mutants(draw) -> tuple[dict, str, bool]:
    """(mutated doc, dotted key the error must mention, whether it must be err.key exactly)."""
    doc = base_doc()
    kind = draw(st.sampled_from(["delete", "unknown", "curated", "generic"]))
    if kind == "delete":
        path = draw(st.sampled_from(REQUIRED))
        del get(doc, path[:-1])[path[-1]]
        return doc, dotted(path), True
    if kind == "unknown":
        table = draw(st.sampled_from(sorted(TABLES, key=len)))
        name = draw(
            st.from_regex(r"[a-z][a-z0-9_]{0,8}", fullmatch=True).filter(
                lambda s: s not in TABLES[table]
            )
        )
        value = draw(st.sampled_from([1, "x", [1, 2], {"y": 2}]))
        put(doc, (*table, name), value)
        return doc, dotted((*table, name)), True
    if kind == "curated":
        path, value, key = draw(st.sampled_from(CURATED))
        put(doc, path, copy.deepcopy(value))
        return doc, key, False
    path = draw(st.sampled_from(PATHS))
    old = get(doc, path)
    choices = [
        v
        for v in GENERIC
        if not (isinstance(v, str) and (path in STRING_LEAVES or isinstance(old, str)))
    ]
    put(doc, path, copy.deepcopy(draw(st.sampled_from(choices))))
    # a bad list element is reported as e.g. cascade.St_L[0]: the key names the list
    return doc, dotted(path), False


@settings(HYPO, max_examples=300)
@given(mutants())
def test_mutated_specs_raise_spec_error(case):
    doc, key, exact = case
    text = to_toml(doc)
    with pytest.raises(SpecError) as info:  # any other exception fails the test
        parse_spec(text, path=PATH)
    msg = str(info.value)
    assert msg.startswith(f"{PATH}: ")
    assert key in msg, (key, msg)
    assert "\n" not in msg
    if exact:
        assert info.value.key == key


def test_base_doc_is_valid():
    s = parse_doc(base_doc())
    assert s.name == "mutant" and s.cluster.memory_limit == "4GB"


_pos = st.one_of(st.floats(min_value=1e-6, max_value=1e6), st.integers(1, 10**6))


def _unique(elem: st.SearchStrategy, max_size: int = 4) -> st.SearchStrategy:
    return st.lists(elem, min_size=1, max_size=max_size, unique_by=float)


def _shuffled(draw, d: dict) -> dict:
    keys = draw(st.permutations(list(d)))
    return {k: d[k] for k in keys}


@st.composite
def valid_docs(draw) -> dict:
    method = draw(st.sampled_from(METHODS))
    # the Monte-Carlo kernel supports 63 levels and 2^24 live values per cascade
    levels = draw(st.integers(1, 100 if method == "exact" else 63))
    cascade: dict = {
        "method": method,
        "St_L": draw(_unique(st.one_of(st.floats(1e-6, 10.0), st.integers(1, 10)))),
        "levels": levels,
    }
    if method == "montecarlo":
        cascade["cascades"] = draw(st.integers(1, 10**12))
        if levels > 24 or draw(st.booleans()):
            cascade["prune_level"] = draw(st.integers(1, min(levels, 24)))
        if draw(st.booleans()):
            cascade["shards"] = draw(st.integers(1, min(cascade["cascades"], 10**6)))
        if draw(st.booleans()):
            cascade["seed"] = draw(st.integers(0, 2**63 - 1))
    if draw(st.booleans()):
        cascade["bins"] = draw(st.integers(2, 20000))
    if draw(st.booleans()):
        cascade["log10_range"] = [
            draw(st.one_of(st.floats(-50.0, 0.0), st.integers(-50, 0))),
            draw(st.one_of(st.floats(1e-3, 50.0), st.integers(1, 50))),
        ]
    axes = {"alpha": draw(_unique(st.floats(1e-8, 0.999)))}
    for k in SWEPT[1:]:
        axes[k] = draw(_unique(_pos))
    names = draw(
        st.lists(
            st.from_regex(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,10}", fullmatch=True).filter(
                lambda s: s not in ("nominal", "relaxed")
            ),
            max_size=2,
            unique=True,
        )
    )
    nebula: dict = {"region": draw(st.sampled_from(REGION_NAMES)), **axes}
    nebula["thresholds"] = draw(
        st.lists(st.sampled_from(["nominal", "relaxed", *names]), min_size=1, unique=True)
    )
    if names:
        nebula["threshold_variants"] = {n: [draw(_pos), draw(_pos)] for n in names}
    if draw(st.booleans()):
        nebula["rho_m"] = draw(_pos)
    if draw(st.booleans()):
        nebula["drag_law"] = draw(st.sampled_from(["epstein-stokes", "estrada2016"]))
    rules = []
    for _ in range(draw(st.integers(0, 2))):
        wk, ok = draw(st.permutations(SWEPT))[:2]
        rules.append(
            {
                "when": {wk: draw(_unique(st.sampled_from(axes[wk])))},
                "only": {ok: draw(_unique(st.sampled_from(axes[ok])))},
            }
        )
    if rules:
        nebula["restrict"] = rules
    doc: dict = {
        "name": draw(st.from_regex(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,30}", fullmatch=True)),
        "cascade": _shuffled(draw, cascade),
        "nebula": _shuffled(draw, nebula),
    }
    if draw(st.booleans()):
        doc["description"] = draw(
            st.text(st.characters(blacklist_categories=("Cs", "Cc")), max_size=20)
        )
    if draw(st.booleans()):
        doc["cluster"] = {"workers": draw(st.integers(1, 64)), "memory_limit": "2GB"}
    return _shuffled(draw, doc)


def _rule_sets(doc: dict) -> list[tuple]:
    out = []
    for r in doc["nebula"].get("restrict", []):
        ((wk, wv),) = r["when"].items()
        ((ok, ov),) = r["only"].items()
        out.append((wk, frozenset(map(float, wv)), ok, frozenset(map(float, ov))))
    return out


def _floatify(doc: object) -> object:
    """Same document with every int written as a float where a float is expected."""
    if isinstance(doc, dict):
        return {k: _floatify(v) for k, v in doc.items()}
    if isinstance(doc, list):
        return [float(x) if type(x) is int else _floatify(x) for x in doc]
    return doc


@HYPO
@given(valid_docs())
def test_random_valid_specs_round_trip(doc):
    rules = _rule_sets(doc)
    neb = doc["nebula"]
    survivors = [
        c
        for c in itertools.product(*(neb[k] for k in SWEPT))
        if all(
            float(c[SWEPT.index(wk)]) not in wv or float(c[SWEPT.index(ok)]) in ov
            for wk, wv, ok, ov in rules
        )
    ]
    if len(set(rules)) < len(rules) or not survivors:
        with pytest.raises(SpecError) as info:
            parse_doc(doc)
        assert info.value.key.startswith("nebula.restrict")
        return
    s = parse_doc(doc)
    c, n = s.cascade, s.nebula
    # values as given, defaults filled in (docs/model.md#monte-carlo grid defaults)
    assert c.St_L == tuple(float(x) for x in doc["cascade"]["St_L"])
    assert c.levels == doc["cascade"]["levels"]
    if c.method == "montecarlo":
        assert c.prune_level == doc["cascade"].get("prune_level", c.levels)
        assert c.shards == doc["cascade"].get("shards", 1)
        assert c.seed == doc["cascade"].get("seed", 0)
    assert c.bins == doc["cascade"].get("bins", 2000)
    assert c.log10_range == tuple(float(x) for x in doc["cascade"].get("log10_range", [-10, 10]))
    for k in SWEPT:
        assert getattr(n, k) == tuple(float(x) for x in neb[k])
    assert n.thresholds == tuple(neb["thresholds"])
    assert n.rho_m == float(neb.get("rho_m", 3.0))
    assert int(n.allowed_mask().sum()) == len(survivors)
    # round trip through the canonical form
    text = s.canonical_toml()
    again = parse_spec(text)
    assert again == s
    assert again.spec_hash == s.spec_hash
    assert again.canonical_toml() == text
    # ints written as floats, no description, no cluster: same identity
    stripped = {k: v for k, v in _floatify(doc).items() if k not in ("description", "cluster")}
    assert parse_doc(stripped).spec_hash == s.spec_hash


def test_mask_shape_matches_axes():
    s = load_spec(ROOT / "sweeps/paper-outer.toml")
    assert s.nebula.allowed_mask().shape == tuple(len(getattr(s.nebula, k)) for k in SWEPT)
    assert s.nebula.allowed_mask().dtype == np.bool_


@pytest.mark.parametrize(("path", "value", "key"), CURATED, ids=[dotted(c[0]) for c in CURATED])
def test_every_curated_mutation(path, value, key):
    doc = base_doc()
    put(doc, path, copy.deepcopy(value))
    with pytest.raises(SpecError) as info:
        parse_doc(doc)
    assert str(info.value).startswith(f"{PATH}: ") and key in str(info.value)


def test_every_generic_mutation_of_every_path():
    n = 0
    for path in PATHS:
        old = get(base_doc(), path)
        for value in GENERIC:
            if isinstance(value, str) and (path in STRING_LEAVES or isinstance(old, str)):
                continue
            doc = base_doc()
            put(doc, path, copy.deepcopy(value))
            with pytest.raises(SpecError) as info:
                parse_doc(doc)
            assert str(info.value).startswith(f"{PATH}: ") and dotted(path) in str(info.value)
            n += 1
    assert n > 300


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ("levels = 30", "levels = 64", "cascade.levels"),
        ("prune_level = 10", "prune_level = 25", "cascade.prune_level"),
    ],
)
def test_montecarlo_kernel_limits_are_validated(old: str, new: str, key: str) -> None:
    text = (ROOT / "sweeps/quickstart.toml").read_text().replace(old, new)
    if key == "cascade.prune_level":
        text = text.replace("levels = 30", "levels = 40")
    with pytest.raises(SpecError, match=key.replace(".", r"\.")):
        parse_spec(text, path="q.toml")
