"""The one definition of "forms planetesimals" used by the figures, the report and the claims.

HC20 §3.1 calls production rates within two orders of magnitude of the goal plausible. A
combination *forms* (docs/paper.md#forming) when all three hold:

1. it lies inside the region's mass budget (and the spec's restrict rules): ``in_budget``;
2. it has an IMF peak the mass-loading rule admits: ``forms`` and not ``over_mass_limit``
   (a peak taken where every forming level is above ``Phi_limit`` is an extrapolation);
3. ``Mdot_pa / Mdot_goal`` lies in :data:`PLAUSIBLE_BAND`.

The evaluation stage (``pipeline.model``) stores the three ingredients; this module combines
them once, so a later shared definition in ``pipeline.model`` can replace this one function.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: ``Mdot_pa / Mdot_goal`` range HC20 §3.1 calls plausible (two decades either side of 1).
PLAUSIBLE_BAND = (1e-2, 1e2)


def forms_in_hc20_sense(
    in_budget: Any,
    has_peak: Any,
    over_mass_limit: Any,
    Mdot_ratio: Any,
    band: tuple[float, float] = PLAUSIBLE_BAND,
) -> Any:
    """Boolean array (or DataArray, following the inputs): the combinations that form.

    Parameters are the stored variables ``in_budget``, ``forms_planetesimals`` (a peak exists),
    ``over_mass_limit`` and ``Mdot_ratio`` (NaN where there is no peak), broadcast together.
    """
    lo, hi = band
    with np.errstate(invalid="ignore"):
        rate_ok = (Mdot_ratio >= lo) & (Mdot_ratio <= hi)
    return (in_budget != 0) & (has_peak != 0) & (over_mass_limit == 0) & rate_ok
