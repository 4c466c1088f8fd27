"""Seeded Monte-Carlo cascade shard kernel (docs/model.md#monte-carlo; HC20 §2.2, Table 2).

A *shard* runs ``cascades`` independent cascades of ``levels`` (= ``N_max``) splits for one
``St_L`` and bins every value generated at every level ``N >= 1`` on the 2-D grid of
``log10 C`` by ``log10 S`` (:class:`pipeline.model.grid.BinGrid`). Counts are integers, so shards
combine exactly and in any order (:class:`ShardSum`).

Semantics
---------
* A cascade starts at ``(C, S) = (1, 1)`` at level 0. The split of a level-``N`` cell draws
  ``m_C ~ Beta(beta_C, beta_C)`` and ``m_S ~ Beta(beta_S, beta_S)`` independently with
  ``(beta_C, beta_S) = split_betas(St_L, N)`` (docs/model.md#parent-scale, parent-scale convention).
  The children get ``C 2 m_C`` and ``C 2 (1 - m_C)``; with probability ``Gamma`` (the shard's
  ``ModelParameters``, like the multiplier widths: ``run_shard(..., params=...)``) the
  child with the larger C share also gets the larger S share, otherwise the smaller
  (docs/model.md#anticorrelation).
* Everything is done in ``log10``: a child's ``log10 C`` is its parent's plus ``log10(2 m)``.
* Binning uses the arithmetic of :meth:`BinGrid.index`, ``floor((x - log10_min) / width)``;
  values outside the grid are counted per level and per axis in ``underflow``/``overflow``
  (axis 0 = C, axis 1 = S; a value may be out on both axes) and are not put in the 2-D counts.
  They still propagate: only the binning is cropped, never the cascade.

**Decision (pruning, docs/model.md#monte-carlo)**: levels ``N <= N_p`` are complete (``2^N`` values
at level ``N``). Each split from level ``N_p`` on generates two children; both are binned, then
exactly one of them, chosen with probability 1/2 independently of the values, is followed. So a
cascade bins ``2^N`` values at level ``N <= N_p`` and ``2^(N_p + 1)`` at every level ``N > N_p``,
and the live values stay ``2^N_p``. A random half chosen independently of the values is unbiased for
one-point statistics. ``prune_level >= levels`` means no pruning. (``N_max = 30, N_p = 10`` gives
~4.3e4 samples per cascade, ~1.1e13 for HC20's 256e6 cascades, as in docs/model.md#monte-carlo.)

Random numbers
--------------
Each cascade has its own xoshiro256** stream, seeded by splitmix64 from the four 64-bit words
``seed.generate_state(4, uint64)`` and the cascade's index in the shard. The result is therefore
bit-identical whatever the internal batch size, and depends only on the ``SeedSequence`` (the
sweep layer derives it from the spec seed and the shard key). Per split three 64-bit words are
drawn: word 1 gives the C multiplier (top 52 bits) and the pruning choice (lowest bit), word 2 the
S multiplier, word 3 the correlation choice (``word3 < round(Gamma 2^64)``).

Multipliers by quantile table
-----------------------------
``m`` and ``1 - m`` are drawn together: the smaller share is ``m_small = F^-1(u)`` with
``u = (k + 1/2) 2^-53`` uniform on ``(0, 1/2)`` (``k`` the top 52 bits of a word), the larger is
``1 - m_small``; which child gets which is immaterial (both are binned; the followed one is
chosen independently). For each beta a table holds ``log10(2 m_small)`` and
``log10(2 (1 - m_small))`` built from exact quantiles (``beta_quantile``). The table is organised
by octaves of ``u`` (``u`` in ``[2^-(q+1), 2^-q)``, read off the bit length of ``2k + 1``) with
``_SUB`` equal sub-intervals each, on which a quadratic in ``u`` through the exact values at the
start, middle and end is evaluated. The octaves reach down to the smallest ``u`` the generator
can produce (``2^-54``), so the extreme tail is tabulated, never extrapolated. In the deep
octaves ``ln m ~ ln(u)/beta``, and quadratic interpolation over an octave's sub-interval errs by
``~2/(125 _SUB^3 beta)`` in ``ln m``: measured at most 1e-8 decades (1e-6 of a 0.01-decade bin)
for beta from 2.8 to 1e6, and the two shares add up to 1 within ~1e-8.
Tests compare against scipy for ``beta`` from 2.8 to 1e6 and run Kolmogorov–Smirnov tests.

Memory
------
Each level accumulates into a ``uint8`` plane with a ``uint32`` carry plane (count =
``256 carry + low``; a wrapping ``uint8`` bin adds one carry). The small plane keeps the hot
working set of a deep level in cache (measured ~1.5x faster than one ``uint32`` plane at 2000 x
2000 bins); ``np.zeros`` maps pages lazily, so only the bins a level hits, and the carries of the
rare bins hit more than 255 times, become resident. Each level's bounding box of hit bins is
found by a scan after the run. The accumulators are flushed into ``uint64`` crop boxes at the
end (and before a carry could overflow, after ``2^40`` values in a level), so a
:class:`ShardResult` stores one box per level rather than dense planes.

Modules: ``limits`` (what the kernel supports; numba-free, so validating a spec does not compile
anything), ``tables`` (quantile tables), ``kernels`` (the numba hot loop and its random-number
helpers), ``sampler`` (:func:`run_shard`), ``results`` (:class:`ShardResult`, :class:`ShardSum`)
and ``reference`` (a plain-numpy implementation to check the kernel against).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from pipeline.model.montecarlo.limits import MAX_LEVELS, MAX_LIVE_LEVEL
from pipeline.model.montecarlo.results import LevelCounts, ShardResult, ShardSum, sum_shards

if TYPE_CHECKING:
    from pipeline.model.montecarlo.sampler import expected_samples_per_level, run_shard

__all__ = [
    "MAX_LEVELS",
    "MAX_LIVE_LEVEL",
    "LevelCounts",
    "ShardResult",
    "ShardSum",
    "expected_samples_per_level",
    "run_shard",
    "sum_shards",
]

# The sampler imports numba; loading it lazily keeps ``import pipeline.model.montecarlo`` (and
# the spec, which reads the limits) free of it until a shard is actually run.
_LAZY = ("run_shard", "expected_samples_per_level")


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from pipeline.model.montecarlo import sampler

        return getattr(sampler, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
