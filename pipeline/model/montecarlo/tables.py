"""Quantile tables of ``log10(2 m_small)``, ``log10(2 (1 - m_small))`` per beta
(docs/model.md#multipliers).

Layout and accuracy: "Multipliers by quantile table" in :mod:`pipeline.model.montecarlo`.
"""

from __future__ import annotations

import functools

import numpy as np

from pipeline.model.multipliers import beta_quantile, split_betas
from pipeline.model.parameters import ModelParameters

_SUB = 64  # equal sub-intervals (in u) per octave of u
_BITS = 53  # u = j 2^-54 with j = 2k + 1 odd, 1 <= j < 2^53: bit length of j is 1..53
# pos = r * _SCALE[lb] maps the mantissa r = j - 2^(lb-1) of j to [0, _SUB): exact powers of two
_SCALE = np.array([0.0] + [_SUB / 2.0 ** (lb - 1) for lb in range(1, _BITS + 1)])


def _table_u() -> np.ndarray:
    """Node and mid-node positions ``u[lb, h] = 2^(lb - 55) (1 + h / (2 _SUB))`` [-].

    ``h = 2s`` is the start of sub-interval ``s`` of octave ``lb``, ``h = 2s + 1`` its middle.
    """
    lb = np.arange(_BITS + 1, dtype=np.float64)[:, None]
    h = np.arange(2 * _SUB + 1, dtype=np.float64)[None, :]
    u = np.ldexp(1.0 + h / (2 * _SUB), (lb - 55).astype(np.int64))
    u[0] = u[1]  # row 0 is never read (bit length >= 1); keep it finite
    return u


@functools.lru_cache(maxsize=512)
def _log10_share_table(beta: float) -> np.ndarray:
    """Quadratic-interpolation table ``(54, _SUB, 6)`` of the log10 shares for one ``beta``.

    For octave ``lb`` and sub-interval ``s`` at relative position ``t`` in [0, 1),
    ``log10(2 m_small) = c0 + t (c1 + t c2)`` with ``[c0, c1, c2] = table[lb, s, 0:3]``, and
    ``log10(2 (1 - m_small))`` likewise from ``table[lb, s, 3:6]``. The quadratic passes through
    the exact quantiles (``beta_quantile``, docs/model.md#multipliers) at the start, middle and end
    of the sub-interval. Read-only; cached per beta.
    """
    if not (np.isfinite(beta) and beta > 0.0):
        raise ValueError(f"beta must be positive and finite, got {beta!r}")
    m = np.asarray(beta_quantile(_table_u(), beta), dtype=np.float64)
    m = np.minimum(m, 0.5)  # u <= 1/2 so m <= 1/2; guard against a last-ulp excursion
    small = np.log10(2.0 * m)
    # log1p keeps the larger share accurate when m is tiny
    large = np.log10(2.0) + np.log1p(-m) / np.log(10.0)
    table = np.empty((_BITS + 1, _SUB, 6), dtype=np.float64)
    for k, f in enumerate((small, large)):
        f0, fm, f1 = f[:, 0:-1:2], f[:, 1::2], f[:, 2::2]
        table[..., 3 * k] = f0
        table[..., 3 * k + 1] = 4.0 * fm - 3.0 * f0 - f1
        table[..., 3 * k + 2] = 2.0 * (f0 + f1) - 4.0 * fm
    if not np.all(np.isfinite(table)):
        raise ValueError(f"non-finite multiplier quantiles for beta={beta!r}")
    table.setflags(write=False)
    return table


def _level_tables(St_L: float, levels: int, params: ModelParameters) -> np.ndarray:
    """Per-parent-level tables ``(levels, 2, 54, _SUB, 6)``.

    ``[n, 0]`` is the C table and ``[n, 1]`` the S table of the split of a level-``n`` cell,
    with ``(beta_C, beta_S) = split_betas(St_L, n, params)`` (docs/model.md#parent-scale). The
    tables are cached per beta value, so whatever parameters produced a beta, its table is the same.
    """
    b_c, b_s = split_betas(St_L, np.arange(levels), params)
    b_c = np.broadcast_to(np.asarray(b_c, dtype=np.float64), (levels,))
    b_s = np.broadcast_to(np.asarray(b_s, dtype=np.float64), (levels,))
    tables = np.empty((levels, 2, _BITS + 1, _SUB, 6), dtype=np.float64)
    for k in range(levels):
        tables[k, 0] = _log10_share_table(float(b_c[k]))
        tables[k, 1] = _log10_share_table(float(b_s[k]))
    return tables
