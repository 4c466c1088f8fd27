"""Results of Monte-Carlo shards and their exact integer sum (docs/model.md#monte-carlo)."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from pipeline.model.grid import BinGrid


@dataclass(frozen=True, eq=False)
class LevelCounts:
    """Counts of one level in a crop box of the full ``(bins, bins)`` grid
    (docs/model.md#monte-carlo).

    ``counts[a, b]`` is the number of values in bin ``(row0 + a, col0 + b)`` of
    ``(log10 C, log10 S)``; the box may be ``(0, 0)`` when nothing fell inside the grid.
    """

    row0: int
    col0: int
    counts: np.ndarray  # uint64 (n_rows, n_cols)

    @property
    def total(self) -> int:
        """Number of values counted in the box [-]."""
        return int(self.counts.sum(dtype=np.uint64))


def _empty_level() -> LevelCounts:
    return LevelCounts(0, 0, np.zeros((0, 0), dtype=np.uint64))


@dataclass(frozen=True, eq=False)
class ShardResult:
    """Binned counts of one shard (``cascades`` cascades at one ``St_L``),
    docs/model.md#monte-carlo.

    ``level_counts[N - 1]`` holds level ``N`` (``N = 1 .. levels``); ``n_samples[N - 1]`` is the
    number of values generated at level ``N`` (in or out of the grid); ``underflow``/``overflow``
    ``[N - 1, axis]`` count values below/above the grid on axis 0 (log10 C) and 1 (log10 S).
    ``counts / n_samples`` estimates ``P(C, S, l_N)`` per bin. ``off_grid[N - 1]`` counts the
    values off the grid on either axis, so ``counts.sum() + off_grid == n_samples`` per level
    (``None`` for results from before it was counted). (``eq=False``: holds arrays.)
    """

    St_L: float
    levels: int
    prune_level: int
    cascades: int
    grid: BinGrid
    level_counts: tuple[LevelCounts, ...]
    n_samples: np.ndarray  # uint64 (levels,)
    underflow: np.ndarray  # uint64 (levels, 2)
    overflow: np.ndarray  # uint64 (levels, 2)
    off_grid: np.ndarray | None = None  # uint64 (levels,)

    def _level(self, N: int) -> LevelCounts:
        if not 1 <= N <= self.levels:
            raise ValueError(f"level N must be in 1..{self.levels}, got {N}")
        return self.level_counts[N - 1]

    def dense(self, N: int) -> np.ndarray:
        """Counts of level ``N`` on the full ``(bins, bins)`` grid, uint64."""
        out = np.zeros((self.grid.bins, self.grid.bins), dtype=np.uint64)
        self.add_into(N, out)
        return out

    def add_into(self, N: int, out: np.ndarray) -> None:
        """Add the counts of level ``N`` into ``out`` (uint64 ``(bins, bins)``) in place."""
        if out.shape != (self.grid.bins, self.grid.bins) or out.dtype != np.uint64:
            raise ValueError(
                f"out must be uint64 of shape {(self.grid.bins,) * 2}, got {out.dtype} {out.shape}"
            )
        lc = self._level(N)
        r, c = lc.counts.shape
        out[lc.row0 : lc.row0 + r, lc.col0 : lc.col0 + c] += lc.counts

    @property
    def nbytes(self) -> int:
        """Bytes held by the arrays of this result."""
        return int(
            sum(lc.counts.nbytes for lc in self.level_counts)
            + self.n_samples.nbytes
            + self.underflow.nbytes
            + self.overflow.nbytes
        )


def _grow_box(
    old: tuple[int, int, np.ndarray] | None, r0: int, r1: int, c0: int, c1: int
) -> tuple[int, int, np.ndarray]:
    """A uint64 box covering ``old`` and rows ``r0..r1``, columns ``c0..c1`` (inclusive)."""
    if old is not None:
        orow, ocol, oc = old
        if orow <= r0 and ocol <= c0 and orow + oc.shape[0] > r1 and ocol + oc.shape[1] > c1:
            return old
        nr0, nc0 = min(orow, r0), min(ocol, c0)
        nr1, nc1 = max(orow + oc.shape[0] - 1, r1), max(ocol + oc.shape[1] - 1, c1)
        box = np.zeros((nr1 - nr0 + 1, nc1 - nc0 + 1), dtype=np.uint64)
        box[orow - nr0 : orow - nr0 + oc.shape[0], ocol - nc0 : ocol - nc0 + oc.shape[1]] = oc
        return nr0, nc0, box
    return r0, c0, np.zeros((r1 - r0 + 1, c1 - c0 + 1), dtype=np.uint64)


class ShardSum:
    """Exact, incremental integer sum of shards of one ``St_L`` (docs/model.md#monte-carlo).

    ``add`` one :class:`ShardResult` at a time (so a reduce holds one shard and the sum, never
    all shards); each level's box grows to the union of the boxes added. Integer sums make the
    total the same whatever order the shards are added in.
    """

    def __init__(self) -> None:
        self._first: ShardResult | None = None
        self._count = 0
        self._cascades = 0
        self._boxes: list[tuple[int, int, np.ndarray] | None] = []
        self._n_samples = np.zeros(0, dtype=np.uint64)
        self._underflow = np.zeros((0, 2), dtype=np.uint64)
        self._overflow = np.zeros((0, 2), dtype=np.uint64)
        self._off_grid: np.ndarray | None = np.zeros(0, dtype=np.uint64)

    def add(self, result: ShardResult) -> None:
        """Add one shard; ``ValueError`` if it is not of the same ``St_L``, levels, grid."""
        first = self._first
        if first is None:
            self._first = first = result
            self._boxes = [None] * result.levels
            self._n_samples = np.zeros(result.levels, dtype=np.uint64)
            self._underflow = np.zeros((result.levels, 2), dtype=np.uint64)
            self._overflow = np.zeros((result.levels, 2), dtype=np.uint64)
            self._off_grid = np.zeros(result.levels, dtype=np.uint64)
        for name in ("St_L", "levels", "prune_level", "grid"):
            if getattr(result, name) != getattr(first, name):
                raise ValueError(
                    f"shard {self._count} has {name}={getattr(result, name)!r}, shard 0 has "
                    f"{getattr(first, name)!r}"
                )
        for k, lc in enumerate(result.level_counts):
            nr, nc = lc.counts.shape
            if nr == 0 or nc == 0:
                continue
            box = _grow_box(self._boxes[k], lc.row0, lc.row0 + nr - 1, lc.col0, lc.col0 + nc - 1)
            r0, c0, acc = box
            acc[lc.row0 - r0 : lc.row0 - r0 + nr, lc.col0 - c0 : lc.col0 - c0 + nc] += lc.counts
            self._boxes[k] = box
        self._n_samples += result.n_samples
        self._underflow += result.underflow
        self._overflow += result.overflow
        if self._off_grid is not None and result.off_grid is not None:
            self._off_grid = self._off_grid + result.off_grid
        else:  # a shard from before off_grid was counted: the sum cannot know it either
            self._off_grid = None
        self._cascades += int(result.cascades)
        self._count += 1

    def result(self) -> ShardResult:
        """The sum so far as one :class:`ShardResult` (its boxes are this sum's own arrays)."""
        first = self._first
        if first is None:
            raise ValueError("ShardSum.result() needs at least one added shard")
        return ShardResult(
            St_L=first.St_L,
            levels=first.levels,
            prune_level=first.prune_level,
            cascades=self._cascades,
            grid=first.grid,
            level_counts=tuple(
                _empty_level() if b is None else LevelCounts(b[0], b[1], b[2]) for b in self._boxes
            ),
            n_samples=self._n_samples.copy(),
            underflow=self._underflow.copy(),
            overflow=self._overflow.copy(),
            off_grid=None if self._off_grid is None else self._off_grid.copy(),
        )


def sum_shards(results: Iterable[ShardResult]) -> ShardResult:
    """Exact integer sum of shards of one ``St_L`` (consumed one at a time: pass a generator to
    hold only one shard and the sum in memory)."""
    total = ShardSum()
    for r in results:
        total.add(r)
    return total.result()
