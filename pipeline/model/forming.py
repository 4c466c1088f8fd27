"""What "forming planetesimals" means: one definition for the run summary, the reader, reports,
figures and analyses (docs/thresholds.md#forming).

A combination (one ``St_L`` and nebula combination, one threshold variant) is described by three
separate facts, each implying the one before:

1. ``has_forming_probability``: some cascade level has ``I_P > 0`` (some clumps pass the
   thresholds), whatever their mass loading;
2. ``has_admissible_peak``: the IMF has a peak the model trusts, ``Phibar <= phi_limit`` under
   the ``peak_rule`` (:func:`pipeline.model.imf.imf_peak`);
3. ``rate_in_band``: that peak's production rate ``Mdot_pa / Mdot_goal`` lies inside the
   plausible band ``[rate_band_min, rate_band_max]`` (``[1e-2, 1e2]`` by default), limits
   inclusive.

*Forming* means the third, HC20's sense ("planetesimals form at reasonable rates"): headline
counts and the smallest forming ``St_L`` use :func:`is_forming`. The first two are kept to say
why a combination does not form. Pure functions on arrays; the store holds the three facts as
variables (``forming`` for the third, since evaluation version 3), and the reader derives them
for older stores.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from pipeline.model.parameters import DEFAULT_PARAMETERS

__all__ = [
    "EVALUATION_VERSION",
    "FORMING_FACTS",
    "HANDFUL",
    "FormingFacts",
    "SmallestForming",
    "forming_facts",
    "is_forming",
    "smallest_forming",
]

#: The version of the evaluation's definitions (thresholds, peak rule, what "forming" means) that
#: a store's ``imf`` results were computed with; recorded as the group's ``evaluation_version``
#: attribute. Version 1 (stores without the attribute): thresholds at ``a_o`` as printed, peak
#: among the levels under the mass-loading limit or else the global peak flagged,
#: ``forms_planetesimals`` = "some level has I_P > 0". Version 2: ``threshold_location``,
#: ``peak_rule`` and the rate band are model parameters (docs/thresholds.md), a combination
#: without an admissible level has no peak, and the three facts of :mod:`pipeline.model.forming`
#: are stored. Version 3: the same values, the facts stored under the names of what they mean
#: (``forming`` for ``rate_in_band``; ``forms_planetesimals`` no longer written,
#: :mod:`pipeline.store.imf_names`). Bump it whenever a change alters the ``imf`` results of an
#: unchanged spec, their values or their names.
EVALUATION_VERSION = 3

#: The names of the three facts (stored in the ``imf`` group under these names by evaluation
#: version 2, under ``pipeline.store.imf_names.STORED_FACTS`` since version 3).
FORMING_FACTS = ("has_forming_probability", "has_admissible_peak", "rate_in_band")

#: At most this many forming combinations at the smallest forming ``St_L`` make that statement
#: rest "on a handful": the summary then names them and their rates.
HANDFUL = 5


@dataclass(frozen=True, eq=False)
class FormingFacts:
    """The three facts of every combination (boolean arrays of one shape)."""

    has_forming_probability: np.ndarray
    has_admissible_peak: np.ndarray
    rate_in_band: np.ndarray

    @property
    def forming(self) -> np.ndarray:
        """What "forming" means: the rate lies in the plausible band (:func:`is_forming`)."""
        return self.rate_in_band


def forming_facts(
    has_forming_probability: ArrayLike,
    has_admissible_peak: ArrayLike,
    Mdot_ratio: ArrayLike,
    rate_band: tuple[float, float] = DEFAULT_PARAMETERS.rate_band,
) -> FormingFacts:
    """The three facts from their inputs (docs/thresholds.md#forming).

    ``has_forming_probability``: some level has ``I_P > 0``; ``has_admissible_peak``: the peak
    rule kept a peak; ``Mdot_ratio``: ``Mdot_pa / Mdot_goal`` at that peak (NaN or anything where
    there is none: it is not read there). Each fact is made to imply the one before, so a
    masked (NaN) combination is False in all three.
    """
    lo, hi = (float(x) for x in rate_band)
    if not 0.0 < lo < hi:
        raise ValueError(f"rate band must satisfy 0 < min < max, got {rate_band!r}")
    prob = np.asarray(has_forming_probability, dtype=bool)
    peak = np.asarray(has_admissible_peak, dtype=bool) & prob
    ratio = np.asarray(Mdot_ratio, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        in_band = peak & (ratio >= lo) & (ratio <= hi)  # NaN compares False
    return FormingFacts(prob, peak, np.asarray(in_band, dtype=bool))


def is_forming(
    has_admissible_peak: ArrayLike,
    Mdot_ratio: ArrayLike,
    rate_band: tuple[float, float] = DEFAULT_PARAMETERS.rate_band,
) -> np.ndarray:
    """Whether each combination forms planetesimals: an admissible peak whose production rate
    ``Mdot_pa / Mdot_goal`` lies in ``rate_band`` (limits inclusive)."""
    peak = np.asarray(has_admissible_peak, dtype=bool)
    return forming_facts(peak, peak, Mdot_ratio, rate_band).rate_in_band


@dataclass(frozen=True)
class SmallestForming:
    """The smallest ``St_L`` at which some combination forms, and what that rests on.

    ``St_L`` is None when nothing forms; ``count`` is the number of forming combinations at that
    ``St_L`` and ``Mdot_ratio`` their rates (ascending). ``handful`` is True when ``count <=``
    :data:`HANDFUL`: the statement then rests on a few combinations, which a summary names.
    """

    St_L: float | None
    count: int
    Mdot_ratio: tuple[float, ...]

    @property
    def handful(self) -> bool:
        return self.St_L is not None and self.count <= HANDFUL


def smallest_forming(St_L: ArrayLike, forming: ArrayLike, Mdot_ratio: ArrayLike) -> SmallestForming:
    """The smallest forming ``St_L`` of arrays whose first axis is ``St_L`` (``forming`` and
    ``Mdot_ratio`` of one shape, e.g. one threshold variant's combinations)."""
    st = np.asarray(St_L, dtype=np.float64)
    f = np.asarray(forming, dtype=bool)
    m = np.asarray(Mdot_ratio, dtype=np.float64)
    if f.shape != m.shape or f.shape[:1] != st.shape:
        raise ValueError(f"shapes differ: St_L {st.shape}, forming {f.shape}, Mdot {m.shape}")
    per_st = f.reshape(st.size, -1)
    any_st = per_st.any(axis=1)
    if not any_st.any():
        return SmallestForming(None, 0, ())
    k = int(np.argmin(np.where(any_st, st, np.inf)))
    rates = np.sort(m.reshape(st.size, -1)[k][per_st[k]])
    return SmallestForming(float(st[k]), int(per_st[k].sum()), tuple(float(r) for r in rates))
