"""Exact one-point distribution of the cascade by iterated convolution (docs/model.md#exact-solver,
HC20 §2.2).

A uniformly chosen cell at level ``N`` is reached by ``N`` independent splits, so
``(ln C, ln S)`` at level ``N`` is a sum of ``N`` independent 2-D increments and ``P_N`` is
``P_{N-1}`` convolved with the increment density of the split ``N-1 -> N``
(docs/model.md#exact-solver):

    K(x, y) = 2 Gamma     f_C(x) g_S(y)   if sign(x) == sign(y)
            = 2 (1-Gamma) f_C(x) g_S(y)   otherwise,

with ``f_C``, ``g_S`` the densities of ``ln(2m)``, ``m ~ Beta(beta, beta)`` and
``(beta_C, beta_S) = split_betas(St_L, N - 1, params)`` (docs/model.md#parent-scale); Gamma and the
widths are the run's model parameters (``exact_levels(..., params=...)``). Writing ``f = f+ + f-``
(the parts on ``x > 0`` and ``x < 0``, mass 1/2 each) the kernel is a sum of four separable terms,
so

    B1 = 2 Gamma f+ *_C P + 2 (1-Gamma) f- *_C P
    B2 = 2 (1-Gamma) f+ *_C P + 2 Gamma f- *_C P
    P_N = g+ *_S B1 + g- *_S B2

costs four 1-D convolutions per level. ``f+`` (support ``(0, ln 2]``) is always short and done
directly; ``f-`` has a long exponential lower tail (``m^beta`` near ``m = 0``) when ``beta`` is
small. Of a lattice kernel longer than ``fft_min_taps`` taps, the ``fft_min_taps`` next to 0 are
done directly and the far tail by recursion: a sampled tail is ``exp(rate x) (1 - e^x/2)^(beta-1)``
tap for tap, a sum of geometric sequences in the tap index (binomial series), and each sequence
is one pass ``z_i = p_i + r z_{i+1}`` over every line (:func:`lattice.tail_series`,
``convolution._series_rows_into``). Tails without that closed form (cloud in cell) or whose
series does not converge go by FFT.

Discretisation (**Decision**, documented here and in docs/model.md#exact-solver because HC20 leaves
it open)
------------------------------------------------------------------------------
* The distribution lives on the lattice of bin *centres* of :class:`BinGrid` (spacing
  ``h = width ln 10`` in ``ln C``), extended beyond the grid by a margin so that probability that
  leaves the grid keeps cascading and can come back, like Monte-Carlo values
  (docs/model.md#monte-carlo). ``P_N[i, j]`` is the probability represented by the centre of bin
  ``(i, j)``.
* Every part (``f+``, ``f-``, ``g+``, ``g-``) has mass exactly 1/2 and each increment has
  ``E[e^x] = 1`` exactly, so the total probability and the means of ``C`` and ``S`` (bins at their
  centres) stay 1 at every level, also when a kernel is far narrower than a bin
  (``beta_C ~ 1e5``). A bin-integrated kernel would err by ``O(h^2)`` per level in the means.
  Two lattice kernels do this (:func:`increment_kernels`):

  - *sampled* (used when ``std(ln 2m) >= SAMPLE_MIN_SIGMA h``): the density at the lattice
    points (trapezoidal rule; spectrally accurate for the smooth density, so the variance of
    ``ln C`` is not widened), normalised and tilted by a tiny ``e^(theta x)`` to make the mass and
    ``E[e^x]`` exact, then split at ``x = 0`` into the two parts of mass 1/2. The parts' own
    ``E[e^x]`` are then right to ``O(h^2)`` only.
  - *cloud in cell* (narrower kernels): an increment ``x`` between lattice points ``a < b`` goes
    to ``b`` with weight ``(e^x - e^a)/(e^b - e^a)`` and to ``a`` with the rest, integrated in
    closed form (``E[2m; m in J] = P_{Beta(beta+1, beta)}(J)``), so every part keeps its mass and
    ``E[e^x]`` exactly (and ``E[C S]``, which depends on ``Gamma``, too). It widens ``ln C`` by up
    to ``h^2/4`` per split, which is why it is only used where the kernel is below a bin anyway.

  Measured against Monte-Carlo (tests/model/test_cross_validation.py), cloud in cell everywhere at
  0.01-decade bins was already detectable at level 10 with ~1e7 samples; the sampled kernels
  are not.
* Level 0 is ``(C, S) = (1, 1)``, which with the default grid lies on a bin *edge*. The first split
  maps this delta onto bin centres with kernels built on a lattice offset by the fractional
  position of the origin (half a bin by default): sampled kernels then have every part strictly on
  its side of ``C = 1`` and ``S = 1``; cloud in cell moves increments within half a bin of 0 across
  it. All later splits are centre to centre.
* Kernel tails with probability below :data:`KERNEL_TAIL_TOL` are not represented (below the
  resolution of float64 sums of order 1). Cells below :data:`PRUNE_TOL` are set to zero (which
  keeps the working array cropped and avoids subnormal arithmetic), FFT outputs (where a tail
  goes by FFT) below their round-off level are set to zero; all removed probability is
  accumulated in ``truncated``.
* Probability that reaches the hard limit of the extended lattice (``margin_bins`` beyond the grid
  on each side) is absorbed: it is counted as lost on that side at every later level, never
  silently dropped (docs/model.md#monte-carlo). Such mass would need to climb back a whole margin to
  re-enter. (It is not followed on the other axis, and ``mean`` excludes it.)

Probability bookkeeping per level: ``probability.sum() + off_grid + truncated = 1`` up to the
kernel-tail cut (``<= 4e-18`` per level) and rounding (``<= 3e-14`` by level 60 at 2000^2).
``lost[axis, side]`` is the probability that ``log10 C`` (axis 0) or ``log10 S`` (axis 1) lies
below (side 0) or at/above (side 1) the grid, matching the Monte-Carlo underflow/overflow counts
per axis.

Modules: ``lattice`` (the lattice increment kernels and their series, numpy/scipy only),
``convolution`` (the numba direct, recursive and FFT convolution passes), ``solver``
(:func:`exact_levels`) and ``reference`` (a slow direct 2-D convolution to check the solver
against).
"""

from __future__ import annotations

from pipeline.model.exact.lattice import (
    DEFAULT_MARGIN_DECADES,
    KERNEL_TAIL_TOL,
    SAMPLE_MIN_SIGMA,
    LatticeKernel,
    increment_kernels,
    increment_sigma,
    origin_position,
)
from pipeline.model.exact.reference import direct_reference_levels
from pipeline.model.exact.solver import (
    DEFAULT_FFT_MIN_TAPS,
    PRUNE_TOL,
    ExactLevel,
    exact_levels,
)

__all__ = [
    "DEFAULT_FFT_MIN_TAPS",
    "DEFAULT_MARGIN_DECADES",
    "KERNEL_TAIL_TOL",
    "PRUNE_TOL",
    "SAMPLE_MIN_SIGMA",
    "ExactLevel",
    "LatticeKernel",
    "direct_reference_levels",
    "exact_levels",
    "increment_kernels",
    "increment_sigma",
    "origin_position",
]
