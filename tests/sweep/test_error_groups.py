"""``cascade.error_groups`` (spec, identity) and the shard -> group rule (plan)."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from pipeline.sweep.plan import error_group, make_plan
from pipeline.sweep.spec import SpecError, default_error_groups, load_spec, parse_spec
from tests.conftest import small_spec_text


def with_groups(text: str, line: str) -> str:
    return text.replace("shards = 4", f"shards = 4\n{line}")


def test_default_is_min_of_shards_and_eight() -> None:
    assert [default_error_groups(s) for s in (1, 2, 8, 9, 64)] == [1, 2, 8, 8, 8]
    assert parse_spec(small_spec_text(shards=4)).cascade.error_groups == 4
    assert parse_spec(small_spec_text(shards=1)).cascade.error_groups == 1
    assert make_plan(parse_spec(small_spec_text(shards=1))).error_groups == 0  # no estimate


def test_stating_the_default_keeps_the_identity_and_other_values_change_it() -> None:
    base = parse_spec(small_spec_text())
    same = parse_spec(with_groups(small_spec_text(), "error_groups = 4"))
    other = parse_spec(with_groups(small_spec_text(), "error_groups = 2"))
    assert same.spec_hash == base.spec_hash and "error_groups" not in base.canonical_toml()
    assert other.spec_hash != base.spec_hash
    assert parse_spec(other.canonical_toml()) == other
    assert parse_spec(other.canonical_toml()).cascade.error_groups == 2


def test_shipped_sweeps_do_not_write_the_key() -> None:
    # so their canonical form, hence their identity, is what it was before the key existed
    qs = load_spec("sweeps/quickstart.toml")
    assert qs.cascade.error_groups == 8
    assert "error_groups" not in qs.canonical_toml()


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        ("error_groups = 5", "must be <= cascade.shards (4)"),
        ("error_groups = 0", "must be >= 1"),
        ('error_groups = "8"', "must be an integer"),
    ],
)
def test_bad_error_groups_name_the_key(line: str, reason: str) -> None:
    with pytest.raises(SpecError) as err:
        parse_spec(with_groups(small_spec_text(), line))
    assert err.value.key == "cascade.error_groups" and reason in err.value.reason


def test_error_groups_is_montecarlo_only() -> None:
    text = """
name = "x"
[cascade]
method = "exact"
St_L = [0.04]
levels = 4
error_groups = 2
[nebula]
region = "inner"
alpha = [1e-3]
F_rho = [1]
A_ratio = [1]
F_beta = [1]
thresholds = ["nominal"]
"""
    with pytest.raises(SpecError, match="applies only to method"):
        parse_spec(text)


@given(shards=st.integers(1, 40), groups=st.integers(1, 40))
def test_groups_partition_the_shards_evenly(shards: int, groups: int) -> None:
    if groups > shards:
        return
    members = [[j for j in range(shards) if error_group(j, groups) == g] for g in range(groups)]
    assert sorted(j for m in members for j in m) == list(range(shards))
    sizes = [len(m) for m in members]
    assert min(sizes) >= 1 and max(sizes) - min(sizes) <= 1


def test_plan_groups_follow_the_rule() -> None:
    plan = make_plan(
        parse_spec(small_spec_text(shards=4).replace("shards = 4", "shards = 4\nerror_groups = 2"))
    )
    assert plan.error_groups == 2
    for i in range(len(plan.St_L)):
        groups = plan.error_groups_of(i)
        assert [[t.key.shard_index for t in g] for g in groups] == [[0, 2], [1, 3]]
        assert all(t.key.st_index == i for g in groups for t in g)
