"""Plain-numpy Monte-Carlo shard: an independent implementation (benchmarks, distribution tests)."""

from __future__ import annotations

import numpy as np

from pipeline.model.grid import BinGrid
from pipeline.model.montecarlo.results import LevelCounts, ShardResult
from pipeline.model.montecarlo.sampler import _check_sizes, expected_samples_per_level
from pipeline.model.multipliers import split_betas
from pipeline.model.parameters import DEFAULT_PARAMETERS, ModelParameters


def reference_shard_numpy(
    St_L: float,
    levels: int,
    prune_level: int,
    cascades: int,
    grid: BinGrid,
    rng: np.random.Generator,
    *,
    batch_values: int = 2**21,
    params: ModelParameters = DEFAULT_PARAMETERS,
) -> ShardResult:
    """Same model and pruning as :func:`run_shard`, written in plain numpy (not bit-identical).

    ``rng.beta`` multipliers, the Gamma rule by ``rng.random() < params.gamma``, binning by
    ``BinGrid.index`` and ``np.bincount`` on flat bin indices. An independent implementation to
    check the kernel against, and the baseline of ``benchmarks/cascade_mc.py``.
    """
    _check_sizes(levels, prune_level, cascades)
    bins = grid.bins
    b_c, b_s = split_betas(St_L, np.arange(levels), params)
    b_c = np.broadcast_to(b_c, (levels,))
    b_s = np.broadcast_to(b_s, (levels,))
    per_cascade = expected_samples_per_level(levels, prune_level, 1)
    batch = max(1, batch_values // int(per_cascade.max()))
    flat_acc = [np.zeros(bins * bins, dtype=np.uint64) for _ in range(levels)]
    n_gen = np.zeros(levels, dtype=np.uint64)
    under = np.zeros((levels, 2), dtype=np.uint64)
    over = np.zeros((levels, 2), dtype=np.uint64)
    off = np.zeros(levels, dtype=np.uint64)
    log2 = np.log10(2.0)
    for b0 in range(0, cascades, batch):
        nb = min(cascades, b0 + batch) - b0
        x = np.zeros(nb)
        y = np.zeros(nb)
        for n in range(levels):
            size = x.size
            m_c = rng.beta(b_c[n], b_c[n], size)
            m_s = rng.beta(b_s[n], b_s[n], size)
            corr = rng.random(size) < params.gamma
            # child 1 gets the C share m_c; it has the larger C share when m_c > 1/2
            m_s_big = np.maximum(m_s, 1.0 - m_s)
            s1 = np.where((m_c > 0.5) == corr, m_s_big, 1.0 - m_s_big)
            x1 = x + log2 + np.log10(m_c)
            x2 = x + log2 + np.log10(1.0 - m_c)
            y1 = y + log2 + np.log10(s1)
            y2 = y + log2 + np.log10(1.0 - s1)
            xs = np.concatenate([x1, x2])
            ys = np.concatenate([y1, y2])
            i = grid.index(xs)
            j = grid.index(ys)
            n_gen[n] += np.uint64(xs.size)
            under[n, 0] += np.uint64(np.count_nonzero(i < 0))
            under[n, 1] += np.uint64(np.count_nonzero(j < 0))
            over[n, 0] += np.uint64(np.count_nonzero(i >= bins))
            over[n, 1] += np.uint64(np.count_nonzero(j >= bins))
            ok = (i >= 0) & (i < bins) & (j >= 0) & (j < bins)
            off[n] += np.uint64(ok.size - np.count_nonzero(ok))
            flat = i[ok] * bins + j[ok]
            if flat.size:
                f0 = int(flat.min())  # bincount over the occupied span only
                bc = np.bincount(flat - f0)
                flat_acc[n][f0 : f0 + bc.size] += bc.astype(np.uint64)
            if n < prune_level:
                x, y = xs, ys
            else:
                keep = rng.random(size) < 0.5
                x = np.where(keep, x1, x2)
                y = np.where(keep, y1, y2)
    level_counts = tuple(LevelCounts(0, 0, a.reshape(bins, bins)) for a in flat_acc)
    return ShardResult(
        St_L=float(St_L), levels=int(levels), prune_level=int(prune_level),
        cascades=int(cascades), grid=grid, level_counts=level_counts,
        n_samples=n_gen, underflow=under, overflow=over, off_grid=off,
    )  # fmt: skip
