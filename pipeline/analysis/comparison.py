"""The typed result of ``cascade compare`` (:func:`pipeline.analysis.compare.compare_runs`).

Frozen dataclasses, one per part of the result; :meth:`Comparison.as_dict` is the JSON that
``cascade compare --json`` prints, with the keys in the order of the fields.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

__all__ = ["CompareError", "CompareSettings", "Comparison", "ComparisonRow", "RunDescription"]


class CompareError(ValueError):
    """Two runs cannot be compared; the message is one line naming what is wrong."""


@dataclass(frozen=True)
class RunDescription:
    """One compared run: its store, name, method and how it was sampled and binned."""

    store: str
    name: str | None
    method: str
    St_L: int  # how many St_L the run has
    levels: int
    bins: int
    has_stderr: bool  # standard errors of the compared peaks
    peaks_over_common_levels: bool  # peaks taken again over the common levels
    cascades: int | None = None  # Monte-Carlo runs only
    shards: int | None = None  # Monte-Carlo runs only

    def as_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        if self.method != "montecarlo":
            del out["cascades"], out["shards"]
        return out


@dataclass(frozen=True)
class CompareSettings:
    """``k`` (samples a forming region needs to count as resolved), the largest ``|z|`` that
    agrees, and the largest ``|Delta log10|`` that agrees without standard errors."""

    min_samples: int
    z_max: float
    tolerance_dex: float


@dataclass(frozen=True)
class ComparisonRow:
    """One ``(St_L, threshold)``: counts, largest differences and its verdict (module docstring).

    The maxima are ``None`` where no combination qualifies; ``deepest_resolved_N_*`` is ``None``
    for a run without region sample counts.
    """

    St_L: float
    threshold: str
    compared: int
    forming_a: int
    forming_b: int
    forming_both: int
    max_abs_dlog10_D_peak: float | None
    max_abs_dlog10_Mdot_ratio: float | None
    max_abs_z_D_peak: float | None
    max_abs_z_Mdot_ratio: float | None
    resolved_peaks: int
    deepest_resolved_N_a: int | None
    deepest_resolved_N_b: int | None
    n_disagree: int
    n_undersampled: int
    verdict: str


@dataclass(frozen=True)
class Comparison:
    """What :func:`compare_runs` found: both runs, their common coordinates, the settings, notes,
    one row per ``(St_L, threshold)`` and the worst verdict per ``St_L`` (keyed ``f"{St_L:g}"``).
    """

    run_a: RunDescription
    run_b: RunDescription
    common: dict[str, list[Any]]  # St_L, N and every combination dimension
    settings: CompareSettings
    notes: tuple[str, ...]
    rows: tuple[ComparisonRow, ...]
    verdicts: dict[str, str]

    def as_dict(self) -> dict[str, Any]:
        """The JSON-serialisable form (``cascade compare --json``), keys in this order."""
        return {
            "run_a": self.run_a.as_dict(),
            "run_b": self.run_b.as_dict(),
            "common": {k: list(v) for k, v in self.common.items()},
            "settings": dataclasses.asdict(self.settings),
            "notes": list(self.notes),
            "rows": [dataclasses.asdict(r) for r in self.rows],
            "verdicts": dict(self.verdicts),
        }
