"""Test helpers around the exact solver (pipeline.model.exact): all levels in memory."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline.model.exact import exact_levels
from pipeline.model.grid import BinGrid
from pipeline.model.parameters import DEFAULT_PARAMETERS, ModelParameters


@dataclass(frozen=True, eq=False)
class ExactResult:
    """Exact one-point distribution for levels ``N = 1..levels`` (docs/model.md#exact-solver).

    ``probability`` (levels, bins, bins) float64; ``lost`` (levels, 2, 2) probability off the grid
    [level, axis (C, S), (under, over)]; ``off_grid`` (levels,) probability off the grid on either
    axis; ``truncated`` (levels,) cumulative probability removed (pruning below ``PRUNE_TOL``,
    FFT round-off where a tail goes by FFT); ``mean`` (levels, 2) ``(E[C], E[S])`` over the
    extended lattice. Index 0 is level 1. ``params`` are the model parameters it was computed
    with.
    """

    St_L: float
    grid: BinGrid
    params: ModelParameters
    probability: np.ndarray
    lost: np.ndarray
    off_grid: np.ndarray
    truncated: np.ndarray
    mean: np.ndarray

    @property
    def levels(self) -> int:
        """Number of levels stored."""
        return int(self.probability.shape[0])


def exact_level_probabilities(
    St_L: float, levels: int, grid: BinGrid, **options: Any
) -> Iterator[tuple[int, np.ndarray]]:
    """``(N, P_N)`` for ``N = 1..levels`` (per-bin probability on ``grid``)."""
    for lev in exact_levels(St_L, levels, grid, **options):
        yield lev.N, lev.probability


def exact_distribution(St_L: float, levels: int, grid: BinGrid, **options: Any) -> ExactResult:
    """All levels of :func:`exact_levels` (same keyword options) in memory."""
    n = int(levels)
    prob = np.empty((n, grid.bins, grid.bins))
    lost = np.empty((n, 2, 2))
    off = np.empty(n)
    trunc = np.empty(n)
    mean = np.empty((n, 2))
    for lev in exact_levels(St_L, levels, grid, **options):
        k = lev.N - 1
        prob[k] = lev.probability
        lost[k] = lev.lost
        off[k] = lev.off_grid
        trunc[k] = lev.truncated
        mean[k] = lev.mean
    params = options.get("params", DEFAULT_PARAMETERS)
    return ExactResult(float(St_L), grid, params, prob, lost, off, trunc, mean)
