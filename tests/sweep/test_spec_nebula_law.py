"""The nebula law's ``[nebula]`` keys and the explicit ``nebula.region`` table (issue 36;
docs/spec.md#nebula-law, #region; docs/model.md#nebula, #mass-budget).

The identity rules: the law's keys and an explicit region enter the canonical form only when
they change something, so every shipped sweep keeps the hash it had before they existed
(:data:`SHIPPED_HASHES`, recorded from main at 88ceaf2 before this work started).
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.model import nebula
from pipeline.sweep.plan import combination_grid
from pipeline.sweep.spec import SpecError, load_spec, parse_spec

ROOT = Path(__file__).resolve().parents[2]

#: ``spec_hash`` of every shipped sweep, computed with the code of main at 88ceaf2 (before the
#: nebula law and explicit regions existed). A change here changes the identity of every store
#: of that sweep: it must never happen silently.
SHIPPED_HASHES = {
    "sweeps/paper-inner.toml": "362ed12935891389d5b0a8309f7f2bf4eb93d3bab7cdde23d0bfe030e61daf26",
    "sweeps/paper-outer.toml": "5030d104622076e26f6be7424d36af6b811332b59acdf816bb0ee1d115d0e275",
    "sweeps/paper-table2-deep.toml": (
        "be8a28457f2c41f2f0f6b8979f5eb89f2de3b1673fd8358386061d63df324a99"
    ),
    "sweeps/paper-table2-np20.toml": (
        "8a7122727a672ad0e0e8a06e9654e647edf94d60bdca84cb9a06341e84d71cd5"
    ),
    "sweeps/paper-table2-small.toml": (
        "b140018ee008de285c14e31a596947ffc06e9ac7fd13749968fbe1a2711e2ea9"
    ),
    "sweeps/paper-table2.toml": "a28e30bc3e22dafef69623b731d42904325feed8cf2c72b3cb755aea1bd17999",
    "sweeps/quickstart.toml": "9b51359b04712492a3b875815e3c17fd9d6b67a7fd59e76ecc2a7dc0d91dbb13",
    # (added with the sweep itself, issue 36: the first radial sweep)
    "sweeps/radial.toml": "9357b7097c9871dadf464ce66f694889b357914797ce2b0cf1d31ff9b4e63239",
    "sweeps/sensitivity/inner-We10.toml": (
        "e8b3d80709fb45c084e9bd79b777ba480a89f9f5149a0bc1e6feb536e066e929"
    ),
    "sweeps/sensitivity/inner-We3.toml": (
        "be59c9e119285f657be23d0afa3b8e59c88b4da5e89e88351eecd59d5c802030"
    ),
    "sweeps/sensitivity/inner-baseline.toml": (
        "c740e12c77e7291c8bb565980fb97486e7da030bfae4666bca9c33d6c195bcf6"
    ),
    "sweeps/sensitivity/inner-gamma0.2.toml": (
        "6088065a6180aeb5cd1a4f12050490b9b06398e7a3a3997fd46fbafbf69b3dcd"
    ),
    "sweeps/sensitivity/inner-gamma0.4.toml": (
        "c43ff74c60836151790e8b4de664efde6625ff57541de2a9af59de641ad85bb9"
    ),
}

HC20_LAW_KEYS = """
sigma_o_g_cm2 = 1700.0
p = 1.5
T_o_K = 300
q = 0.5
M_star_msun = 1
a_o_au = 1.0
"""

INNER_TABLE = """
[nebula.region]
a_au = 3.0
a_in_au = 2.0
a_out_au = 4.0
solids_mass_min_earth = 5
solids_mass_max_earth = 250
M_goal_earth = 2
"""


def _quickstart() -> str:
    return (ROOT / "sweeps" / "quickstart.toml").read_text()


def _with_nebula_lines(text: str, lines: str) -> str:
    """``text`` with ``lines`` added at the top of its ``[nebula]`` table."""
    assert text.count("[nebula]\n") == 1
    return text.replace("[nebula]\n", "[nebula]\n" + lines.strip() + "\n")


def _with_region_table(text: str, table: str) -> str:
    """``text`` with its ``region = "..."`` line replaced by the table ``table`` (appended at
    the end, where a sub-table may go)."""
    lines = [ln for ln in text.splitlines() if not ln.startswith("region =")]
    assert len(lines) == len(text.splitlines()) - 1
    return "\n".join(lines) + "\n" + table


def test_every_shipped_sweep_is_pinned() -> None:
    shipped = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "sweeps").rglob("*.toml"))
    assert shipped == sorted(SHIPPED_HASHES)


@pytest.mark.parametrize("path", sorted(SHIPPED_HASHES))
def test_shipped_sweeps_keep_their_hash(path: str) -> None:
    spec = load_spec(ROOT / path)
    assert spec.spec_hash == SHIPPED_HASHES[path]
    assert spec.nebula.law == nebula.HC20_LAW
    assert spec.nebula.region_values is None
    # the new keys are nowhere in the identity of a sweep that does not set them (a radial
    # sweep's distances are its [nebula.radial] table's, not a region's)
    canonical = spec.canonical_toml().split("[nebula.radial]")[0]
    for key in (*nebula.LAW_KEYS, *nebula.REGION_KEYS):
        assert f"\n{key} =" not in canonical and f" {key} =" not in canonical


def test_restating_the_hc20_law_keeps_the_identity() -> None:
    base = parse_spec(_quickstart())
    restated = parse_spec(_with_nebula_lines(_quickstart(), HC20_LAW_KEYS))
    assert restated.nebula.law == nebula.HC20_LAW
    assert restated.spec_hash == base.spec_hash == SHIPPED_HASHES["sweeps/quickstart.toml"]


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("sigma_o_g_cm2", 2000.0),
        ("p", 1.0),
        ("p", 2.0),
        ("T_o_K", 280.0),
        ("q", 0.6),
        ("M_star_msun", 0.5),
        ("a_o_au", 5.0),
    ],
)
def test_a_law_key_changes_the_identity_and_round_trips(key: str, value: float) -> None:
    base = parse_spec(_quickstart())
    spec = parse_spec(_with_nebula_lines(_quickstart(), f"{key} = {value!r}"))
    assert getattr(spec.nebula.law, key) == value
    assert spec.spec_hash != base.spec_hash
    canonical = spec.canonical_toml()
    # all six keys are recorded once any differs, so the identity names the whole law
    for k in nebula.LAW_KEYS:
        assert f"\n{k} = " in canonical
    again = parse_spec(canonical)
    assert again == spec and again.spec_hash == spec.spec_hash
    # the law reaches the evaluation through the combination grid's region
    assert combination_grid(spec).region.law == spec.nebula.law


def test_the_region_table_equal_to_a_preset_is_the_preset() -> None:
    """Decision (docs/model.md#mass-budget): an explicit region equal to a preset is that
    preset, with its name, its hash and therefore its store."""
    base = parse_spec(_quickstart())
    explicit = parse_spec(_with_region_table(_quickstart(), INNER_TABLE))
    assert base.nebula.region == "inner"
    assert explicit.nebula.region == "inner" and explicit.nebula.region_values is None
    assert explicit.spec_hash == base.spec_hash
    assert combination_grid(explicit).region == nebula.REGIONS["inner"]
    # an inline table says the same
    inline = _with_nebula_lines(
        "\n".join(ln for ln in _quickstart().splitlines() if not ln.startswith("region =")),
        "region = { a_au = 3, a_in_au = 2, a_out_au = 4, solids_mass_min_earth = 5, "
        "solids_mass_max_earth = 250, M_goal_earth = 2 }",
    )
    assert parse_spec(inline).spec_hash == base.spec_hash


def test_outer_preset_as_a_table() -> None:
    text = (ROOT / "sweeps" / "paper-outer.toml").read_text()
    table = INNER_TABLE.replace("a_au = 3.0", "a_au = 25").replace("a_in_au = 2.0", "a_in_au = 16")
    table = table.replace("a_out_au = 4.0", "a_out_au = 30").replace("= 250", "= 2000")
    table = table.replace("min_earth = 5", "min_earth = 10").replace(
        "M_goal_earth = 2", "M_goal_earth = 40"
    )
    spec = parse_spec(_with_region_table(text, table))
    assert spec.nebula.region == "outer"
    assert spec.spec_hash == SHIPPED_HASHES["sweeps/paper-outer.toml"]


def test_a_custom_region_has_its_own_identity_and_round_trips() -> None:
    base = parse_spec(_quickstart())
    table = INNER_TABLE.replace("a_au = 3.0", "a_au = 3.5")
    spec = parse_spec(_with_region_table(_quickstart(), table))
    assert spec.nebula.region == nebula.CUSTOM_REGION_NAME
    assert spec.nebula.region_values == (3.5, 2.0, 4.0, 5.0, 250.0, 2.0)
    assert spec.spec_hash != base.spec_hash
    assert "region = { a_au = 3.5, a_in_au = 2.0, a_out_au = 4.0," in spec.canonical_toml()
    again = parse_spec(spec.canonical_toml())
    assert again == spec and again.spec_hash == spec.spec_hash
    region = combination_grid(spec).region
    assert (region.a_au, region.a1_au, region.a2_au) == (3.5, 2.0, 4.0)
    assert (region.solids_mass_min_earth, region.solids_mass_max_earth) == (5.0, 250.0)
    assert region.M_goal_earth == 2.0 and region.law == nebula.HC20_LAW


def test_a_preset_in_another_law_keeps_its_annulus_and_takes_the_law() -> None:
    spec = parse_spec(_with_nebula_lines(_quickstart(), "M_star_msun = 0.8"))
    region = combination_grid(spec).region
    assert region.name == "inner" and region.law.M_star_msun == 0.8
    assert region.definition() == nebula.REGIONS["inner"].definition()


BAD = [
    # (text edit, key, reason fragment)
    ("law", "sigma_o_g_cm2 = -1700.0", "nebula.sigma_o_g_cm2", "must be > 0"),
    ("law", "p = 0", "nebula.p", "must be > 0"),
    ("law", "q = -0.5", "nebula.q", "must be > 0"),
    ("law", "T_o_K = nan", "nebula.T_o_K", "must be finite"),
    ("law", "M_star_msun = inf", "nebula.M_star_msun", "must be finite"),
    ("law", 'a_o_au = "1"', "nebula.a_o_au", "must be a number"),
    ("law", "a_o_au = 0.0", "nebula.a_o_au", "must be > 0"),
    ("region", ("a_au = 3.0", "a_au = 5.0"), "nebula.region.a_au", "must lie in the annulus"),
    ("region", ("a_au = 3.0", "a_au = 1.0"), "nebula.region.a_au", "must lie in the annulus"),
    ("region", ("a_out_au = 4.0", "a_out_au = 2.0"), "nebula.region.a_out_au", "must be > a_in_au"),
    ("region", ("a_out_au = 4.0", "a_out_au = 1.5"), "nebula.region.a_out_au", "must be > a_in_au"),
    ("region", ("a_in_au = 2.0", "a_in_au = -2.0"), "nebula.region.a_in_au", "must be > 0"),
    ("region", ("a_au = 3.0", "a_au = inf"), "nebula.region.a_au", "must be finite"),
    ("region", ("M_goal_earth = 2", "M_goal_earth = 0"), "nebula.region.M_goal_earth", "> 0"),
    (
        "region",
        ("solids_mass_min_earth = 5", "solids_mass_min_earth = 500"),
        "nebula.region.solids_mass_max_earth",
        "must be >= solids_mass_min_earth",
    ),
    (
        "region",
        ("solids_mass_min_earth = 5", "solids_mass_min_earth = -5"),
        "nebula.region.solids_mass_min_earth",
        "must be >= 0",
    ),
    (
        "region",
        ("M_goal_earth = 2", "M_goal_earth = 2\nname = 'x'"),
        "nebula.region.name",
        "unknown key",
    ),
    ("region", ("a_au = 3.0", "a_uu = 3.0"), "nebula.region.a_uu", "did you mean 'a_au'"),
    ("region", ("M_goal_earth = 2", ""), "nebula.region.M_goal_earth", "required key missing"),
]


@pytest.mark.parametrize(("where", "edit", "key", "reason"), BAD)
def test_bad_input_is_one_line_naming_the_key(
    where: str, edit: str | tuple[str, str], key: str, reason: str
) -> None:
    if where == "law":
        assert isinstance(edit, str)
        text = _with_nebula_lines(_quickstart(), edit)
    else:
        assert isinstance(edit, tuple)
        text = _with_region_table(_quickstart(), INNER_TABLE.replace(*edit))
    with pytest.raises(SpecError) as info:
        parse_spec(text)
    assert info.value.key == key, str(info.value)
    assert reason in info.value.reason
    assert "\n" not in str(info.value)


def test_region_of_the_wrong_type_and_an_unknown_preset() -> None:
    text = _quickstart().replace('region = "inner"', "region = 3.0")
    with pytest.raises(SpecError, match=r"nebula\.region: must be a preset name"):
        parse_spec(text)
    text = _quickstart().replace('region = "inner"', 'region = "10AU"')
    with pytest.raises(SpecError, match=r"must be one of 'inner', 'outer' or a table"):
        parse_spec(text)


def test_cascade_validate_exits_2_naming_the_key(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(_with_region_table(_quickstart(), INNER_TABLE.replace("a_au = 3.0", "a_au = 9")))
    proc = subprocess.run(
        [sys.executable, "-m", "pipeline.cli", "validate", str(bad)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=False,
    )
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "nebula.region.a_au" in lines[0], proc.stderr


def test_p_equal_2_is_accepted_and_its_mass_is_the_logarithm() -> None:
    """docs/model.md#mass-budget: at p = 2 the annulus mass is 2 pi A sigma_o a_o^2 ln(a2/a1)."""
    spec = parse_spec(_with_nebula_lines(_quickstart(), "p = 2"))
    law = spec.nebula.law
    au = 1.496e13
    expected = 2 * math.pi * 0.01 * 1700.0 * au**2 * math.log(4.0 / 2.0)
    got = float(nebula.solids_mass(2 * au, 4 * au, law=law))
    assert math.isclose(got, expected, rel_tol=1e-14)
    # and the limit p -> 2 of the general form approaches it
    near = float(nebula.solids_mass(2 * au, 4 * au, law=nebula.NebulaLaw(p=2.0 + 1e-7)))
    assert math.isclose(near, expected, rel_tol=1e-6)


def test_cascade_validate_shows_the_region_and_the_law(tmp_path: Path) -> None:
    spec = tmp_path / "custom.toml"
    table = INNER_TABLE.replace("a_au = 3.0", "a_au = 3.5")
    spec.write_text(_with_nebula_lines(_with_region_table(_quickstart(), table), "q = 0.6"))
    proc = subprocess.run(
        [sys.executable, "-m", "pipeline.cli", "validate", str(spec)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert "nebula: region custom," in proc.stdout
    assert "evaluated at 3.5 AU, annulus 2-4 AU, 5-250 M_earth of solids" in proc.stdout
    assert "q = 0.6" in proc.stdout and "sigma_o_g_cm2 = 1700.0" in proc.stdout


def test_the_example_of_docs_regions_validates() -> None:
    """docs/regions.md's example spec is what the validator accepts, with the region it says."""
    text = (ROOT / "docs" / "regions.md").read_text()
    start = text.index('    name = "ten-au"')
    end = text.index("    M_goal_earth = 5.0", start)
    block = text[start : text.index("\n", end)]
    spec = parse_spec("\n".join(ln[4:] for ln in block.splitlines()))
    region = spec.nebula.region_model
    assert region.name == nebula.CUSTOM_REGION_NAME
    assert region.definition() == {
        "a_au": 10.0,
        "a_in_au": 8.0,
        "a_out_au": 12.0,
        "solids_mass_min_earth": 1.0,
        "solids_mass_max_earth": 500.0,
        "M_goal_earth": 5.0,
    }


_positive = st.floats(min_value=1e-3, max_value=1e4, allow_nan=False, allow_infinity=False)


@given(values=st.tuples(*([_positive] * 6)), a=st.floats(min_value=0.1, max_value=100.0))
@settings(max_examples=40)
def test_any_law_and_region_round_trip_through_the_canonical_form(
    values: tuple[float, ...], a: float
) -> None:
    law_lines = "\n".join(f"{k} = {v!r}" for k, v in zip(nebula.LAW_KEYS, values, strict=True))
    table = (
        f"[nebula.region]\na_au = {a!r}\na_in_au = {a * 0.5!r}\na_out_au = {a * 1.5!r}\n"
        "solids_mass_min_earth = 0\nsolids_mass_max_earth = 1e6\nM_goal_earth = 1\n"
    )
    spec = parse_spec(_with_nebula_lines(_with_region_table(_quickstart(), table), law_lines))
    assert tuple(spec.nebula.law.as_dict().values()) == values
    again = parse_spec(spec.canonical_toml())
    assert again == spec and again.spec_hash == spec.spec_hash
    assert again.nebula.region_model == spec.nebula.region_model
