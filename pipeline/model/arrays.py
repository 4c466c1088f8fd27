"""Array conversion shared by the physics modules."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def f64(x: ArrayLike) -> np.ndarray:
    """``x`` as a float64 array (no copy when it already is one)."""
    return np.asarray(x, dtype=np.float64)
