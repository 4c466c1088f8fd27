"""One evaluated combination of a run, and finding a coordinate label from decimal input.

:class:`Combination` is what :meth:`pipeline.store.reader.RunReader.combination` returns (and
what the figures draw thresholds, clump masses and diameters for); the reader re-exports both
names.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from pipeline.model import nebula
from pipeline.store.vocabulary import SELECTOR_DIMS


@dataclass(frozen=True)
class Combination:
    """One evaluated nebula combination of a run (docs/model.md#nebula, #thresholds): what a
    figure needs to draw thresholds, clump masses and diameters for it.

    ``f_1``, ``f_2`` are the threshold variant's factors on ``Phi_1`` and ``Phi_2``.
    """

    region: nebula.Region
    St_L: float
    alpha: float
    F_rho: float
    A_ratio: float
    F_beta: float
    threshold: str
    f_1: float = 1.0
    f_2: float = 1.0

    def selectors(self) -> dict[str, Any]:
        """Label selectors of this combination for ``Dataset.sel`` on the results."""
        return {d: getattr(self, d) for d in SELECTOR_DIMS}

    def label(self) -> str:
        """A short human label, e.g. ``St_L=0.04 alpha=0.001 F_rho=10 A/A_o=3 F_beta=1 nominal``."""
        return (
            f"St_L={self.St_L:g} alpha={self.alpha:g} F_rho={self.F_rho:g} "
            f"A/A_o={self.A_ratio:g} F_beta={self.F_beta:g} {self.threshold}"
        )


def nearest_label(values: Sequence[float], value: float, rel: float = 1e-9) -> float | None:
    """The coordinate label equal to ``value`` up to a relative ``rel`` (CLI input is decimal
    text; stored labels are floats), or ``None``."""
    for v in values:
        if math.isclose(float(v), float(value), rel_tol=rel, abs_tol=0.0):
            return float(v)
    return None
