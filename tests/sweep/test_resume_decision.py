"""The runner's resume decisions (pipeline.sweep.resume_decision), with no store and no cluster."""

from __future__ import annotations

import pytest

from pipeline.store.integrity import Damage
from pipeline.sweep.resume_decision import (
    Reopen,
    StoreRecord,
    complete_run_is_intact,
    looks_complete,
    previous_run_gone,
    regions_to_reopen,
)

WANTED = (0.04, 0.01)
BOTH = frozenset(WANTED)


def record(**changes) -> StoreRecord:
    fields = {
        "exists": True,
        "status": "complete",
        "complete": {"cascade": BOTH, "imf": BOTH},
        "work_dir_exists": False,
    }
    fields.update(changes)
    return StoreRecord(**fields)


def test_a_finished_store_of_the_plan_looks_complete() -> None:
    assert looks_complete(WANTED, record())
    # a store may hold more St_L than this plan asks for (their regions are not this run's)
    assert looks_complete((0.04,), record())


@pytest.mark.parametrize(
    ("why", "changes"),
    [
        ("no store", {"exists": False}),
        ("interrupted", {"status": "interrupted"}),
        ("running", {"status": "running"}),
        ("status unreadable", {"status": None}),
        ("shard files left", {"work_dir_exists": True}),
        ("a cube region missing", {"complete": {"cascade": frozenset({0.04}), "imf": BOTH}}),
        ("an imf region missing", {"complete": {"cascade": BOTH, "imf": frozenset({0.01})}}),
        ("a group without a record", {"complete": {"cascade": BOTH}}),
    ],
)
def test_anything_short_of_finished_takes_the_full_resume(why, changes) -> None:
    assert not looks_complete(WANTED, record(**changes)), why


def test_a_complete_run_is_left_alone_only_when_nothing_is_damaged() -> None:
    damage = [Damage("imf", 0, 0.01, None, "checksum differs")]
    assert complete_run_is_intact(False, [])
    assert not complete_run_is_intact(True, [])
    assert not complete_run_is_intact(False, damage)


def test_running_found_under_the_lock_means_its_writer_is_gone() -> None:
    assert previous_run_gone("running")
    for status in ("complete", "interrupted", "created", ""):
        assert not previous_run_gone(status)


def test_a_damaged_cube_region_reopens_its_imf_region_too() -> None:
    damage = [
        Damage("cascade", 1, 0.01, 7, "chunk is missing"),
        Damage("cascade", 1, 0.01, 8, "cannot be decoded"),  # the same region twice
        Damage("imf", 0, 0.04, None, "checksum differs"),
    ]
    reopen = regions_to_reopen(damage)
    assert reopen == Reopen(cascade=frozenset({0.01}), imf=frozenset({0.01, 0.04}))
    assert reopen


def test_no_damage_reopens_nothing() -> None:
    reopen = regions_to_reopen([])
    assert reopen == Reopen(frozenset(), frozenset()) and not reopen
