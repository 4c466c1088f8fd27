"""Jackknife groups of shards (pipeline.store.shards.sample_group, read_sample_group,
sample_groups): each group's counts are the exact integer sum of its shards, the shards of a group
of one are its own boxes, and groups are built lazily, one at a time."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.model.grid import BinGrid
from pipeline.model.montecarlo import ShardResult, run_shard
from pipeline.store import shards
from pipeline.store.integrity import ShardFileError

GRID = BinGrid(bins=16, log10_min=-3.0, log10_max=3.0)
LEVELS = 5


def shard(index: int) -> ShardResult:
    return run_shard(0.04, LEVELS, 3, 6, GRID, np.random.SeedSequence([index, 0, 7]))


def dense(boxes: list[tuple[int, int, np.ndarray]]) -> np.ndarray:
    """The group's boxes on the full grid: (levels, bins, bins) uint64."""
    out = np.zeros((len(boxes), GRID.bins, GRID.bins), dtype=np.uint64)
    for level, (row0, col0, counts) in enumerate(boxes):
        out[level, row0 : row0 + counts.shape[0], col0 : col0 + counts.shape[1]] += counts
    return out


def test_a_group_of_one_shard_is_that_shards_own_boxes() -> None:
    r = shard(0)
    group = shards.sample_group([r])
    np.testing.assert_array_equal(group.n_samples, r.n_samples)
    boxes = list(group.level_boxes)
    assert len(boxes) == LEVELS
    for lc, (row0, col0, counts) in zip(r.level_counts, boxes, strict=True):
        assert (row0, col0) == (lc.row0, lc.col0)
        assert counts is lc.counts  # no copy of a lone shard's counts


def test_a_larger_group_is_the_integer_sum_of_its_shards() -> None:
    results = [shard(k) for k in range(3)]
    group = shards.sample_group(iter(results))  # an iterator is enough
    np.testing.assert_array_equal(group.n_samples, sum(r.n_samples for r in results))
    by_hand = np.stack([sum(r.dense(N) for r in results) for N in range(1, LEVELS + 1)])
    got = dense(list(group.level_boxes))
    assert got.dtype == np.uint64
    np.testing.assert_array_equal(got, by_hand)


def test_groups_are_read_from_checked_files(tmp_path: Path) -> None:
    results = [shard(k) for k in range(4)]
    paths = []
    for k, r in enumerate(results):
        path = shards.shard_path(tmp_path, f"st000-shard{k:04d}")
        shards.write_shard(path, r, "hash-a", key=(0, k))
        paths.append(path)
    group = shards.read_sample_group(paths[:2], "hash-a")
    expected = shards.sample_group(results[:2])
    np.testing.assert_array_equal(group.n_samples, expected.n_samples)
    np.testing.assert_array_equal(dense(list(group.level_boxes)), dense(list(expected.level_boxes)))
    with pytest.raises(ValueError, match="no shard files in the group"):
        shards.read_sample_group([], "hash-a")
    with pytest.raises(ShardFileError):
        shards.read_sample_group(paths[:1], "hash-of-another-spec")


def test_sample_groups_reads_each_group_only_when_asked() -> None:
    results = {k: shard(k) for k in range(4)}
    read: list[int] = []

    def reader(k: int) -> ShardResult:
        read.append(k)
        return results[k]

    groups = shards.sample_groups([[0, 1], [2], [3]], reader)
    assert read == []  # nothing read before the first group is asked for
    first = next(groups)
    assert read == [0, 1]
    np.testing.assert_array_equal(first.n_samples, results[0].n_samples + results[1].n_samples)
    rest = list(groups)
    assert read == [0, 1, 2, 3] and len(rest) == 2
    np.testing.assert_array_equal(rest[0].n_samples, results[2].n_samples)
