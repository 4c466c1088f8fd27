"""Run one seeded Monte-Carlo shard (docs/model.md#monte-carlo; HC20 §2.2, Table 2)."""

from __future__ import annotations

import numpy as np

from pipeline.model.grid import BinGrid
from pipeline.model.montecarlo.kernels import _occupied_box, _run_cascades, gamma_threshold
from pipeline.model.montecarlo.limits import MAX_LEVELS, MAX_LIVE_LEVEL
from pipeline.model.montecarlo.results import LevelCounts, ShardResult, _empty_level, _grow_box
from pipeline.model.montecarlo.tables import _level_tables
from pipeline.model.parameters import DEFAULT_PARAMETERS, ModelParameters

_MAX_LIVE_LEVEL = MAX_LIVE_LEVEL
_FLUSH_LIMIT = 2**40  # values per level between flushes: carries stay < 2^32
_GROUP_LIVE_VALUES = 2**14  # live values of a group of cascades run level by level together


def expected_samples_per_level(levels: int, prune_level: int, cascades: int) -> np.ndarray:
    """Values binned at each level ``N = 1 .. levels``: ``cascades 2^min(N, N_p + 1)``, uint64.

    docs/model.md#monte-carlo with this module's pruning decision (complete levels up to ``N_p``,
    then ``2^(N_p + 1)`` values per level).
    """
    _check_sizes(levels, prune_level, cascades)
    N = np.arange(1, levels + 1)
    per_cascade = np.left_shift(np.uint64(1), np.minimum(N, prune_level + 1).astype(np.uint64))
    return per_cascade * np.uint64(cascades)


def _check_sizes(levels: int, prune_level: int, cascades: int) -> None:
    for name, v, least in (("levels", levels, 1), ("prune_level", prune_level, 0),
                           ("cascades", cascades, 0)):  # fmt: skip
        if int(v) != v or v < least:
            raise ValueError(f"{name} must be an integer >= {least}, got {v!r}")
    if levels > MAX_LEVELS:
        raise ValueError(f"levels must be <= {MAX_LEVELS}, got {levels}")


def run_shard(
    St_L: float,
    levels: int,
    prune_level: int,
    cascades: int,
    grid: BinGrid,
    seed: np.random.SeedSequence,
    *,
    params: ModelParameters = DEFAULT_PARAMETERS,
    _batch_cascades: int | None = None,
    _flush_values: int | None = None,
) -> ShardResult:
    """Run one seeded Monte-Carlo shard of ``cascades`` cascades (docs/model.md#monte-carlo,
    HC20 §2.2).

    Parameters: ``St_L`` large-eddy Stokes number [-]; ``levels`` = ``N_max``; ``prune_level`` =
    ``N_p`` (``>= levels``: no pruning); ``grid`` the log10 C by log10 S bins [decades];
    ``seed`` the shard's ``SeedSequence`` (the sweep layer uses
    ``SeedSequence(spec_seed, spawn_key=(st_index, shard_index))``); ``params`` the model
    parameters (Gamma and the multiplier widths and scales, docs/model.md#multipliers).
    ``_batch_cascades`` (internal) sets how many cascades one kernel call runs; it never changes
    the result; ``_flush_values`` (internal, for tests) is the most values a level may receive
    between two flushes of its accumulator into the uint64 box (default ``2^40``, which keeps
    every uint32 carry below ``2^32``). The kernel runs single-threaded (Dask parallelises
    across shards).
    """
    _check_sizes(levels, prune_level, cascades)
    if not (np.isfinite(St_L) and St_L > 0.0):
        raise ValueError(f"St_L must be positive and finite, got {St_L!r}")
    if not isinstance(seed, np.random.SeedSequence):
        raise TypeError(f"seed must be a numpy SeedSequence, got {type(seed).__name__}")
    if not isinstance(grid, BinGrid):
        raise TypeError(f"grid must be a BinGrid, got {type(grid).__name__}")
    live_level = min(prune_level, levels)
    if live_level > _MAX_LIVE_LEVEL:
        raise ValueError(
            f"min(prune_level, levels) = {live_level} needs 2^{live_level} live values per "
            f"cascade; at most 2^{_MAX_LIVE_LEVEL} are supported"
        )
    per_cascade = expected_samples_per_level(levels, prune_level, 1).astype(np.int64)
    flush_limit = _FLUSH_LIMIT if _flush_values is None else int(_flush_values)
    # a batch must never add more values to a level than may go in between two flushes
    max_batch = flush_limit // int(per_cascade.max())
    if max_batch < 1:
        raise ValueError(f"_flush_values={flush_limit} is below one cascade's level size")
    if _batch_cascades is None:
        batch = max(1, min(max_batch, 2**30 // int(per_cascade.sum())))
    else:
        batch = int(_batch_cascades)
        if batch < 1 or batch > max_batch:
            raise ValueError(f"_batch_cascades must be in 1..{max_batch}, got {batch}")

    bins = grid.bins
    if not isinstance(params, ModelParameters):
        raise TypeError(f"params must be ModelParameters, got {type(params).__name__}")
    tables = _level_tables(float(St_L), levels, params)
    gamma_thr = gamma_threshold(params.gamma)
    key = seed.generate_state(4, dtype=np.uint64)
    # cascades advance level by level in groups of ~2^14 live values (see _run_cascades)
    group = max(1, min(batch, _GROUP_LIVE_VALUES >> live_level))
    live_x = np.zeros((group, 1 << live_level), dtype=np.float64)
    live_y = np.zeros((group, 1 << live_level), dtype=np.float64)
    # np.zeros maps zero pages lazily: only the bins a level actually hits become resident
    acc = np.zeros((levels, bins, bins), dtype=np.uint8)
    carry = np.zeros((levels, bins, bins), dtype=np.uint32)
    n_gen = np.zeros(levels, dtype=np.int64)
    under = np.zeros((levels, 2), dtype=np.int64)
    over = np.zeros((levels, 2), dtype=np.int64)
    off = np.zeros(levels, dtype=np.int64)
    carry_box = np.empty((levels, 4), dtype=np.int64)
    carry_box[:, 0::2] = bins
    carry_box[:, 1::2] = -1
    added = np.zeros(levels, dtype=np.int64)  # values put in each level since its last flush
    boxes: list[tuple[int, int, np.ndarray] | None] = [None] * levels

    def flush(lev: int, final: bool = False) -> None:
        r0, r1, c0, c1 = (int(v) for v in _occupied_box(acc[lev]))
        q0, q1, p0, p1 = (int(v) for v in carry_box[lev])
        r0, r1, c0, c1 = min(r0, q0), max(r1, q1), min(c0, p0), max(c1, p1)
        if r1 >= 0:
            grown = _grow_box(boxes[lev], r0, r1, c0, c1)
            boxes[lev] = grown
            orow, ocol, box = grown
            # in row chunks, so that no temporary of the box's full size is needed
            for a in range(r0, r1 + 1, 256):
                z = min(a + 256, r1 + 1)
                low = acc[lev, a:z, c0 : c1 + 1]
                high = carry[lev, a:z, c0 : c1 + 1]
                dst = box[a - orow : z - orow, c0 - ocol : c1 + 1 - ocol]
                dst += low
                dst += high.astype(np.uint64) << np.uint64(8)
                if not final:  # (zeroing would make every page of the box resident)
                    low[...] = 0
                    high[...] = 0
        carry_box[lev, 0::2] = bins
        carry_box[lev, 1::2] = -1
        added[lev] = 0

    for b0 in range(0, cascades, batch):
        b1 = min(cascades, b0 + batch)
        incoming = (b1 - b0) * per_cascade
        for full in np.flatnonzero(added + incoming > flush_limit):
            flush(int(full))
        _run_cascades(
            key, b0, b1, levels, prune_level, tables, gamma_thr,
            float(grid.log10_min), float(grid.width), bins,
            live_x, live_y, acc, carry, n_gen, under, over, off, carry_box,
        )  # fmt: skip
        added += incoming
    level_counts = []
    for lev in range(levels):
        flush(lev, final=True)
        b = boxes[lev]
        level_counts.append(_empty_level() if b is None else LevelCounts(b[0], b[1], b[2]))
        boxes[lev] = None
    return ShardResult(
        St_L=float(St_L),
        levels=int(levels),
        prune_level=int(prune_level),
        cascades=int(cascades),
        grid=grid,
        level_counts=tuple(level_counts),
        n_samples=n_gen.astype(np.uint64),
        underflow=under.astype(np.uint64),
        overflow=over.astype(np.uint64),
        off_grid=off.astype(np.uint64),
    )
