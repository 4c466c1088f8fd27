"""The 2-D binning grid of log10 C by log10 S (docs/model.md#monte-carlo).

Both axes share one grid: ``bins`` equal bins spanning ``[log10_min, log10_max]``.
**Decision (docs/model.md#monte-carlo)**: bins are left-closed ``[e_i, e_{i+1})``; values outside
the grid are reported as underflow (index -1) or overflow (index ``bins``), never clipped into edge
bins. Downstream sums (IMF, concentration statistics) represent a bin by its centre.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class BinGrid:
    """Equal-width bins in log10 of C (and of S) [dimensionless decades]."""

    bins: int = 2000
    log10_min: float = -10.0
    log10_max: float = 10.0

    def __post_init__(self) -> None:
        if int(self.bins) != self.bins or self.bins < 2:
            raise ValueError(f"bins must be an integer >= 2, got {self.bins!r}")
        if not (np.isfinite(self.log10_min) and np.isfinite(self.log10_max)):
            raise ValueError("log10 range must be finite")
        if not self.log10_max > self.log10_min:
            raise ValueError(
                f"log10 range must be increasing, got [{self.log10_min}, {self.log10_max}]"
            )

    @property
    def width(self) -> float:
        """Bin width [decades]."""
        return (self.log10_max - self.log10_min) / self.bins

    @property
    def edges(self) -> np.ndarray:
        """The ``bins + 1`` bin edges [decades]."""
        return np.linspace(self.log10_min, self.log10_max, self.bins + 1)

    @property
    def centers(self) -> np.ndarray:
        """The ``bins`` bin centres [decades]."""
        e = self.edges
        return 0.5 * (e[:-1] + e[1:])

    def index(self, log10_values: np.ndarray) -> np.ndarray:
        """Bin index of each value: ``floor(t)`` with ``t = (x - log10_min) / width``; -1 below
        the grid, ``bins`` where ``t >= bins`` (at or above the upper edge, except that a value
        within rounding of that edge can land in the last bin). The Monte-Carlo kernels use the
        same rule, so both bin every value alike."""
        x = np.asarray(log10_values, dtype=np.float64)
        idx = np.floor((x - self.log10_min) / self.width).astype(np.int64)
        return np.clip(idx, -1, self.bins)
