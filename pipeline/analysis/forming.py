"""The one definition of "forms planetesimals" used by the figures, the report and the claims.

HC20 §3.1 calls production rates within two orders of magnitude of the goal plausible. A
combination *forms* (docs/paper.md#forming) when all three hold:

1. it lies inside the region's mass budget (and the spec's restrict rules): ``in_budget``;
2. it has an IMF peak the mass-loading rule admits: ``forms`` and not ``over_mass_limit``
   (a peak taken where every forming level is above ``Phi_limit`` is an extrapolation);
3. ``Mdot_pa / Mdot_goal`` lies in :data:`PLAUSIBLE_BAND`.

The rate test is :func:`pipeline.model.forming.is_forming`, the project's one definition
(docs/thresholds.md#forming); this function adds what a stored run needs around it: the mass
budget, and the peak flag of evaluation-version-1 stores, whose peaks may lie over the
mass-loading limit (version 2 keeps no such peak, so there ``over_mass_limit`` adds nothing).
"""

from __future__ import annotations

from typing import Any

import xarray as xr

from pipeline.model.forming import is_forming
from pipeline.model.parameters import DEFAULT_PARAMETERS

#: ``Mdot_pa / Mdot_goal`` range HC20 §3.1 calls plausible (two decades either side of 1): the
#: default of the ``[model]`` keys ``rate_band_min`` and ``rate_band_max``.
PLAUSIBLE_BAND: tuple[float, float] = DEFAULT_PARAMETERS.rate_band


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
    admissible = (in_budget != 0) & (has_peak != 0) & (over_mass_limit == 0)
    # apply_ufunc aligns and broadcasts DataArrays by dimension name and passes plain arrays on
    return xr.apply_ufunc(is_forming, admissible, Mdot_ratio, kwargs={"rate_band": band})
