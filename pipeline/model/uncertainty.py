"""Monte-Carlo standard errors: delete-one-group jackknife over groups of shards.

docs/model.md#monte-carlo. The shards of one ``St_L`` are independent replicates of the same
cascade (their random streams are independent, docs/model.md#monte-carlo), so sampling noise can be
measured from the spread between them. Shard ``j`` belongs to group ``j mod G`` (the rule lives in
the plan); the ``G`` groups are summed separately and every ``imf`` quantity is recomputed ``G``
times, each time leaving one group out. The jackknife standard error of a quantity ``theta`` is

    SE(theta) = sqrt( (G - 1) / G * sum_g (theta_(-g) - mean_g theta_(-g))^2 ).

What makes this cheap: ``I_P(N)`` and ``sum_R Phi P`` are *linear* in the counts, so one pass per
group over its own crop boxes gives the per-group region sums (samples inside ``R_N`` and the sum
of ``C`` over them), and every leave-one-out replicate follows by subtraction from the total,
without ever building a dense grid per group:

    I_P_(-g)(N)    = (T(N) - T_g(N)) / (n(N) - n_g(N))
    Phibar_(-g)(N) = <Phi> (M(N) - M_g(N)) / (T(N) - T_g(N))

with ``T_g`` the group's samples inside ``R_N``, ``M_g`` the sum of ``C_i`` over them and ``n_g``
the samples the group generated at level ``N`` (in or out of the grid). Quantities defined by the
peak (``D_peak``, ``N_peak``, ``Mdot_pa``) are not linear: each replicate finds its own peak from
its own ``I_P_(-g)``/``Phibar_(-g)`` (:mod:`pipeline.model.evaluation` does that with the same
code as for the full sample), so a peak that jumps between levels from one replicate to the next
shows up as a large error. A jump that no leave-one-out replicate makes (two levels of almost
the same ``I_P``) is not covered: the jackknife does not capture the variability of an arg-max,
so the peak errors are a lower bound there (``cascade compare`` checks the levels separately).

Region membership is decided with exactly the float expressions of
:mod:`pipeline.model.imf` (a bin belongs to ``R_N`` when its centre does), so the group sums add
up to the counts behind ``I_P`` bin for bin.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from pipeline.model.grid import BinGrid
from pipeline.model.region_integrals import (
    _log10_thresholds,
    _region_sums_in_box,
    _suffix_sums,
)

__all__ = [
    "GroupRegionSums",
    "LevelThresholds",
    "SampleGroup",
    "group_region_sums",
    "jackknife_stderr",
    "leave_one_out",
    "region_sample_sums",
]


class SampleGroup(NamedTuple):
    """The summed Monte-Carlo counts of one group of shards of one ``St_L``.

    ``n_samples`` (levels,) samples generated per level (in or out of the grid, as the cube's
    ``n_samples``); ``level_boxes[N - 1]`` is ``(row0, col0, counts)``: the counts of level ``N``
    in a crop box of the ``(bins, bins)`` grid starting at bin ``(row0, col0)`` (``counts`` of any
    unsigned integer dtype, possibly of shape ``(0, 0)``). May be an iterator, consumed once.
    """

    n_samples: np.ndarray
    level_boxes: Iterable[tuple[int, int, np.ndarray]]


class LevelThresholds(NamedTuple):
    """The four threshold inputs of one level, per combination
    (:meth:`region_integrals.LevelRegionIntegrator.integrate`): ``<Phi>``, ``Phi_1/S``, ``Phi_2``
    and ``S_min`` [-], broadcastable to ``(K,)``."""

    mean_phi: np.ndarray
    phi1_over_S: np.ndarray
    phi2: np.ndarray
    s_min: np.ndarray


@dataclass(frozen=True)
class GroupRegionSums:
    """Per-group region sums of one ``St_L`` over levels and combinations.

    ``samples[g, k, l]``: samples of group ``g`` inside the region of combination ``k`` at level
    index ``l`` (integer-valued float64, exact below 2^53); ``c_weighted[g, k, l]``: the sum of
    ``C_i`` (bin centre) over those samples; ``n_samples[g, l]``: samples the group generated at
    that level.
    """

    samples: np.ndarray
    c_weighted: np.ndarray
    n_samples: np.ndarray

    @property
    def groups(self) -> int:
        return int(self.samples.shape[0])


# --------------------------------------------------------------------------------------------
# Region sums of counts in a crop box
# --------------------------------------------------------------------------------------------


def region_sample_sums(
    row0: int,
    col0: int,
    counts: np.ndarray,
    grid: BinGrid,
    mean_phi: ArrayLike,
    phi1_over_S: ArrayLike,
    phi2: ArrayLike,
    s_min: ArrayLike,
) -> tuple[np.ndarray, np.ndarray]:
    """Samples inside ``R_N`` and the sum of ``C`` over them, per combination (docs/model.md#imf).

    ``counts`` (unsigned integers) covers bins ``row0 .. row0 + nr - 1`` (log10 C) by
    ``col0 .. col0 + nc - 1`` (log10 S) of ``grid``; the threshold inputs are those of
    :meth:`pipeline.model.region_integrals.LevelRegionIntegrator.integrate` and broadcast together.
    Returns two float64 arrays of the broadcast shape: the count (integer-valued, exact below
    2^53) and ``sum C_i`` over the counted samples (``C_i`` at the bin centre).
    """
    counts = np.asarray(counts)
    if counts.ndim != 2:
        raise ValueError(f"counts must be 2-D, got shape {counts.shape}")
    if counts.dtype.kind not in "ui":
        raise ValueError(f"counts must be integers, got {counts.dtype}")
    nr, nc = counts.shape
    if row0 < 0 or col0 < 0 or row0 + nr > grid.bins or col0 + nc > grid.bins:
        raise ValueError(f"box at ({row0}, {col0}) of shape {counts.shape} leaves the grid")
    shape, lm, l1, l2, ls = _log10_thresholds(mean_phi, phi1_over_S, phi2, s_min)
    if nr == 0 or nc == 0:
        return np.zeros(shape), np.zeros(shape)
    c = np.ascontiguousarray(grid.centers)
    j_start = np.searchsorted(c, ls, side="left").astype(np.int64)
    suffix = np.empty((nr + 1, nc, 2))
    _suffix_sums(np.ascontiguousarray(counts), np.power(10.0, c[row0 : row0 + nr]), suffix)
    total, moment = _region_sums_in_box(suffix, int(row0), int(col0), c, c, lm, l1, l2, j_start)
    return total.reshape(shape), moment.reshape(shape)


def group_region_sums(
    groups: Iterable[SampleGroup],
    grid: BinGrid,
    level_thresholds: Sequence[LevelThresholds],
) -> GroupRegionSums:
    """Region sums of every group at every level for ``K`` combinations.

    ``level_thresholds[l]`` holds the thresholds of level index ``l`` (the levels evaluated, in
    order, each of shape ``(K,)``); every group must provide that many levels. Groups are
    consumed one at a time, so only one group's counts need to be in memory.
    """
    n_lev = len(level_thresholds)
    if n_lev == 0:
        raise ValueError("no levels")
    shape = np.broadcast_shapes(*(np.shape(x) for x in level_thresholds[0]))
    if len(shape) != 1:
        raise ValueError(f"thresholds must be 1-D over combinations, got shape {shape}")
    K = int(shape[0])
    samples: list[np.ndarray] = []
    moments: list[np.ndarray] = []
    n_samples: list[np.ndarray] = []
    for g, group in enumerate(groups):
        n, t, m = _one_group_sums(g, group, grid, level_thresholds, K)
        samples.append(t)
        moments.append(m)
        n_samples.append(n)
        # drop this group's counts before the next one is read: one group in memory at a time
        del group
    if not samples:
        raise ValueError("no groups")
    return GroupRegionSums(np.stack(samples), np.stack(moments), np.stack(n_samples))


def _one_group_sums(
    g: int,
    group: SampleGroup,
    grid: BinGrid,
    level_thresholds: Sequence[LevelThresholds],
    K: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(n_samples, samples, c_weighted)`` of one group (its own function, so no reference to
    the group's counts outlives it)."""
    n_lev = len(level_thresholds)
    n = np.asarray(group.n_samples, dtype=np.float64)
    if n.shape != (n_lev,):
        raise ValueError(f"group {g}: n_samples has shape {n.shape}, expected ({n_lev},)")
    t = np.zeros((K, n_lev))
    m = np.zeros((K, n_lev))
    seen = 0
    for lvl, (row0, col0, counts) in enumerate(group.level_boxes):
        if lvl >= n_lev:
            raise ValueError(f"group {g}: more than {n_lev} levels")
        th = level_thresholds[lvl]
        tk, mk = region_sample_sums(
            int(row0), int(col0), counts, grid, th.mean_phi, th.phi1_over_S, th.phi2, th.s_min
        )
        t[:, lvl] = np.broadcast_to(tk, (K,))
        m[:, lvl] = np.broadcast_to(mk, (K,))
        seen += 1
    if seen != n_lev:
        raise ValueError(f"group {g}: {seen} levels, expected {n_lev}")
    return n, t, m


# --------------------------------------------------------------------------------------------
# Jackknife
# --------------------------------------------------------------------------------------------


def leave_one_out(sums: GroupRegionSums, mean_phi: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Leave-one-group-out ``(I_P_(-g), Phibar_(-g))``, each ``(G, K, L)`` [-].

    ``mean_phi`` (K,) is ``<Phi>`` of each combination. ``Phibar_(-g)`` is NaN where the
    remaining groups put no sample inside the region (as ``Phibar`` itself is NaN where
    ``I_P = 0``).
    """
    if sums.groups < 2:
        raise ValueError(f"the jackknife needs at least 2 groups, got {sums.groups}")
    T = sums.samples.sum(axis=0)
    M = sums.c_weighted.sum(axis=0)
    n = sums.n_samples.sum(axis=0)
    T_loo = T[None] - sums.samples
    M_loo = M[None] - sums.c_weighted
    n_loo = (n[None] - sums.n_samples)[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        I_P = np.where(n_loo > 0, T_loo / n_loo, np.nan)
        ratio = np.where(T_loo > 0, M_loo / T_loo, np.nan)
    phibar = np.asarray(mean_phi, dtype=np.float64)[None, :, None] * ratio
    return I_P, phibar


def jackknife_stderr(replicates: ArrayLike) -> np.ndarray:
    """Delete-one-group jackknife standard error over the leading axis of ``replicates``.

    ``sqrt((G - 1) / G * sum_g (theta_g - mean theta)^2)``; NaN wherever any replicate is NaN (the
    quantity is undefined in some replicate, e.g. no peak once a group is left out).
    """
    r = np.asarray(replicates, dtype=np.float64)
    G = r.shape[0]
    if G < 2:
        raise ValueError(f"the jackknife needs at least 2 replicates, got {G}")
    mean = r.mean(axis=0)
    return np.sqrt((G - 1) / G * ((r - mean[None]) ** 2).sum(axis=0))
