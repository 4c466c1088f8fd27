"""Test helpers that run single steps of the Monte-Carlo kernel (pipeline.model.montecarlo).

They compose the kernel's own jitted pieces (seeding, xoshiro256**, table lookup, the Gamma rule)
so tests can check the multiplier law and the correlation rule on the exact code path.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from pipeline.model.montecarlo.kernels import (
    _next,
    _pair_children,
    _seed_cascade,
    _table_point,
    gamma_threshold,
)
from pipeline.model.montecarlo.tables import _BITS, _SUB, _log10_share_table
from pipeline.model.multipliers import split_betas
from pipeline.model.parameters import DEFAULT_PARAMETERS, ModelParameters


@njit(cache=True)
def draw_split_increments(key, n, tables, gamma_thr):
    """``n`` splits by the kernel's steps : ``(n, 4)`` log10 increments.

    Columns: dC_kept, dS_kept, dC_other, dS_other, for the parent level 0 of ``tables``.
    Split ``k`` is the first split of the stream of cascade index ``k``.
    """
    out = np.empty((n, 4), dtype=np.float64)
    tc = tables[0, 0]
    ts = tables[0, 1]
    for k in range(n):
        s0, s1, s2, s3 = _seed_cascade(key, k)
        w1, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
        w2, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
        w3, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
        lb, s, t = _table_point(w1)
        c_small = tc[lb, s, 0] + t * (tc[lb, s, 1] + t * tc[lb, s, 2])
        c_large = tc[lb, s, 3] + t * (tc[lb, s, 4] + t * tc[lb, s, 5])
        lb, s, t = _table_point(w2)
        s_small = ts[lb, s, 0] + t * (ts[lb, s, 1] + t * ts[lb, s, 2])
        s_large = ts[lb, s, 3] + t * (ts[lb, s, 4] + t * ts[lb, s, 5])
        a, b, c, d = _pair_children(w1, w3, gamma_thr, c_small, c_large, s_small, s_large)
        out[k, 0] = a
        out[k, 1] = b
        out[k, 2] = c
        out[k, 3] = d
    return out


@njit(cache=True)
def lookup_words(table, words):
    """Table sampler applied to given uint64 words : ``(n, 2)`` small/large."""
    out = np.empty((words.size, 2), dtype=np.float64)
    for k in range(words.size):
        lb, s, t = _table_point(words[k])
        out[k, 0] = table[lb, s, 0] + t * (table[lb, s, 1] + t * table[lb, s, 2])
        out[k, 1] = table[lb, s, 3] + t * (table[lb, s, 4] + t * table[lb, s, 5])
    return out


def uniform_of_words(words: np.ndarray) -> np.ndarray:
    """The uniform ``u = (k + 1/2) 2^-53`` in (0, 1/2) that the kernel reads from each word."""
    k = (np.asarray(words, dtype=np.uint64) >> np.uint64(12)).astype(np.float64)
    return (k + 0.5) * 2.0**-53


def sample_log10_shares(beta: float, words: np.ndarray) -> np.ndarray:
    """``(n, 2)`` of ``log10(2 m_small), log10(2 (1 - m_small))`` the kernel draws from words."""
    table = _log10_share_table(float(beta))
    return lookup_words(table, np.ascontiguousarray(words, dtype=np.uint64))


def draw_splits(
    St_L: float,
    N: int,
    n: int,
    seed: np.random.SeedSequence,
    params: ModelParameters = DEFAULT_PARAMETERS,
) -> np.ndarray:
    """``n`` independent splits of a level-``N`` cell through the kernel's code path.

    Returns ``(n, 4)`` log10 increments (``log10(2 m)``): C and S of the followed child, then
    C and S of the other child.
    """
    b_c, b_s = split_betas(St_L, N, params)
    tables = np.empty((1, 2, _BITS + 1, _SUB, 6), dtype=np.float64)
    tables[0, 0] = _log10_share_table(float(b_c))
    tables[0, 1] = _log10_share_table(float(b_s))
    key = seed.generate_state(4, dtype=np.uint64)
    return draw_split_increments(key, int(n), tables, gamma_threshold(params.gamma))
