"""Store exact probability planes as float32 with only the precision the tail sums need
(docs/variables.md#probability-precision).

Everything the model computes from an exact plane ``P[i, j]`` (``i`` = log10 C bin, ``j`` =
log10 S bin) is built from *column tail sums*: inside one S column the planetesimal-forming
region is a suffix of rows ``i >= t`` (docs/model.md#imf), so ``I_P`` is a sum of
``U[t, j] = sum_{i >= t} P[i, j]`` over columns and ``Phibar`` the same with the weight ``C_i``.
:func:`quantize_plane` therefore guarantees, for every column ``j`` and every row ``t``::

    |sum_{i >= t} (Q[i, j] - P[i, j])|  <=  SUFFIX_TOLERANCE * sum_{i >= t} P[i, j]

where ``Q`` is the stored float32 plane and ``P`` the float64 solver plane. By Abel summation the
same bound then holds for the sums weighted by any non-negative weight that does not decrease
with ``i`` (``C_i``, ``C_i^2``, ...), and for any region made of one suffix per column (the sum of
per-column bounds), so the region integrals, their ratio ``Phibar``, the column totals and
``E[C]`` all keep a relative error below ``SUFFIX_TOLERANCE`` (ratios below twice it).

Two things make the plane cheaper to store within that bound:

* **Low-C runs are stored as 0.** In each column the longest run of rows from the bottom
  (lowest C) whose sum is at most ``(1 - ROUNDING_SHARE) * SUFFIX_TOLERANCE`` of the column mass
  above it is set to 0; zarr does not even write chunks that end up all zero. No tail sum of
  the rows above such a run is touched, and a tail sum that includes part of it is dominated by
  the mass above it.
* **The other values keep fewer mantissa bits, with error feedback.** Walking down each column
  from the top (the high-C tail), each value is truncated to as few mantissa bits as the
  remaining budget ``ROUNDING_SHARE * SUFFIX_TOLERANCE * U[i, j]`` allows (but at least
  ``CELL_BITS``, so every stored value is within ``2^-CELL_BITS`` of the solver's, relative), and
  rounded down or up, whichever keeps the running error of the tail sum closer to 0. The low
  mantissa bits that are then zero compress to nothing; the error of a tail sum stays bounded
  because the rounding direction is chosen against the error accumulated above.

With ``SUFFIX_TOLERANCE = 2.5e-7`` the region integral ``I_P`` moves by at most 2.5e-7, ``Phibar``
by 5e-7 and products such as the formation rate (``I_P * Phibar``) by 2.5e-7 relative, all inside
the 1e-6 the store promises. ``benchmarks/store_precision.py`` measures the store size and the
``imf`` change against float64.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
import numpy.typing as npt

__all__ = [
    "CELL_BITS",
    "ROUNDING_SHARE",
    "SUFFIX_TOLERANCE",
    "quantize_plane",
    "worst_suffix_error",
]

#: bound on every column tail sum's relative change (see the module docstring) [-]
SUFFIX_TOLERANCE = 2.5e-7
#: share of that bound given to rounding; the rest goes to the zeroed low-C runs [-]
ROUNDING_SHARE = 0.5
#: mantissa bits every non-zero stored value keeps at least (float32 has 23) [bits]
CELL_BITS = 16

# The error feedback needs the float32 rounding step of every value (at most 2^-23 of it) to
# fit the rounding budget, also for a value that is a whole tail sum by itself.
assert ROUNDING_SHARE * SUFFIX_TOLERANCE >= 2.0**-23


@numba.njit(cache=True)
def _quantize(  # pragma: no cover - compiled
    p: npt.NDArray[np.floating[Any]], tolerance: float, share: float, cell_bits: int,
    out: npt.NDArray[np.float32],
) -> bool:  # fmt: skip
    n0, n1 = p.shape
    bits = out.view(np.uint32)
    max_drop = 23 - cell_bits
    zero_share = (1.0 - share) * tolerance
    total = np.zeros(n1)
    bad = False
    for i in range(n0):
        row = p[i]
        for j in range(n1):
            x = row[j]
            # negative, NaN or inf; flagged, not returned on, so that the loop vectorises
            bad |= (not x >= 0.0) | (x == np.inf)
            total[j] += x
    if bad:
        return False
    # The zeroed low-C run of each column: rows [0, run[j]).
    run = np.zeros(n1, dtype=np.int64)
    below = np.zeros(n1)  # sum of the zeroed run
    is_open = np.ones(n1, dtype=np.bool_)
    n_open = n1
    for j in range(n1):
        if total[j] == 0.0:  # an empty column is all run (what the loop below would find)
            run[j] = n0
            is_open[j] = False
            n_open -= 1
    for i in range(n0):
        if n_open == 0:
            break
        row = p[i]
        n_open = 0
        # branch-free over the row so that it vectorises; a closed column keeps its values
        for j in range(n1):
            x = row[j]
            b = below[j]
            above = total[j] - b - x  # the column mass above row i
            stays = is_open[j] & (b + x <= zero_share * above)
            below[j] = b + x if stays else b
            run[j] = i + 1 if stays else run[j]
            is_open[j] = stays
            n_open += stays
    # Error-feedback rounding from the top of each column down to its zeroed run.
    tail = np.zeros(n1)  # U[i, j], the column mass from row i up
    err = np.zeros(n1)  # sum of (stored - solver) over those rows
    for i in range(n0 - 1, -1, -1):
        row = p[i]
        orow = out[i]
        brow = bits[i]
        for j in range(n1):
            x = row[j]
            if x == 0.0 or i < run[j]:
                continue
            tail[j] += x
            budget = share * tolerance * tail[j]
            orow[j] = np.float32(x)
            b0 = brow[j]
            if (b0 >> np.uint32(23)) & np.uint32(0xFF) == 0:  # subnormal: keep the nearest
                err[j] += np.float64(orow[j]) - x
                continue
            # From the coarsest allowed step down: the two step multiples around the solver
            # value, the one that keeps the tail error nearer 0, until it fits the budget. At
            # step 1 (float32's own rounding step, <= 2^-23 x <= budget) one always fits.
            for drop in range(max_drop, -1, -1):
                step = np.uint32(1) << np.uint32(drop)
                lo = b0 & ~(step - np.uint32(1))
                brow[j] = lo
                e_lo = np.float64(orow[j]) - x
                if e_lo > 0.0:  # the bracket is [lo - step, lo]
                    hi, e_hi = lo, e_lo
                    lo = lo - step
                    brow[j] = lo
                    e_lo = np.float64(orow[j]) - x
                else:  # [lo, lo + step]
                    hi = lo + step
                    brow[j] = hi
                    e_hi = np.float64(orow[j]) - x
                if abs(err[j] + e_lo) <= abs(err[j] + e_hi):
                    pick, e = lo, e_lo
                else:
                    pick, e = hi, e_hi
                if abs(err[j] + e) <= budget:
                    break
            brow[j] = pick
            err[j] += e
    return True


def quantize_plane(
    probability: np.ndarray,
    *,
    tolerance: float = SUFFIX_TOLERANCE,
    share: float = ROUNDING_SHARE,
    cell_bits: int = CELL_BITS,
) -> np.ndarray:
    """The float32 plane stored for a float64 ``(C bins, S bins)`` probability plane.

    Guarantees the tail-sum bound of the module docstring with ``tolerance``, and that every
    non-zero stored value is within ``2^-cell_bits`` of the solver's, relative; deterministic
    (the same input gives the same bytes). Values must be finite and non-negative. A value
    below float32's smallest normal number (1.2e-38) is stored as its nearest float32 and is
    outside the bound; the exact solver's planes have none (it prunes below 1e-30).
    """
    p = np.ascontiguousarray(probability, dtype=np.float64)
    if p.ndim != 2:
        raise ValueError(f"expected a 2-d probability plane, got shape {p.shape}")
    if not 0 <= cell_bits <= 23:
        raise ValueError(f"cell_bits must be in [0, 23], got {cell_bits}")
    if share * tolerance < 2.0**-23:
        raise ValueError("share * tolerance must be at least 2^-23 (the float32 rounding step)")
    out = np.zeros(p.shape, dtype=np.float32)
    if not _quantize(p, float(tolerance), float(share), int(cell_bits), out):
        raise ValueError("probability plane must be finite and non-negative")
    return out


@numba.njit(cache=True)
def _worst_suffix(  # pragma: no cover - compiled
    p: npt.NDArray[np.floating[Any]], q: npt.NDArray[np.floating[Any]]
) -> float:
    n0, n1 = p.shape
    tail = np.zeros(n1)
    err = np.zeros(n1)
    worst = 0.0
    for i in range(n0 - 1, -1, -1):
        for j in range(n1):
            x = p[i, j]
            tail[j] += x
            err[j] += np.float64(q[i, j]) - x
            if tail[j] > 0.0:
                r = abs(err[j]) / tail[j]
                if r > worst:
                    worst = r
            elif err[j] != 0.0:
                worst = np.inf
    return worst


def worst_suffix_error(probability: np.ndarray, stored: np.ndarray) -> float:
    """``max over columns j and rows t of |sum_{i>=t} (stored - probability)| / sum_{i>=t}
    probability``: the quantity :func:`quantize_plane` bounds (inf if a zero tail got mass)."""
    p = np.ascontiguousarray(probability, dtype=np.float64)
    q = np.ascontiguousarray(stored)
    if p.shape != q.shape:
        raise ValueError(f"shapes differ: {p.shape} and {q.shape}")
    return float(_worst_suffix(p, q))
