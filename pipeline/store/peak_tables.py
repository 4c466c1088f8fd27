"""The ``imf`` group's peaks with the bookkeeping taken off, and tables of its combinations.

The store marks "no peak" and "outside the budget" alike with ``N_peak = -1`` and keeps the
peak variables of every combination; :func:`masked_peaks` gives them NaN wherever there is no
admissible peak (docs/model.md#imf), with the three facts of :mod:`pipeline.model.forming`.
:func:`combination_table` turns a selection into one row per combination. The reader
(:class:`pipeline.store.reader.RunReader`) serves both; figures and users go through it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import xarray as xr

from pipeline.store import imf_attrs, imf_names
from pipeline.store.vocabulary import SELECTOR_DIMS, THRESHOLD_DIM

if TYPE_CHECKING:
    import pandas as pd

#: Peak variables of the ``imf`` group that :meth:`pipeline.store.reader.RunReader.peaks` returns
#: (masked).
PEAK_VARIABLES = (
    "D_peak_km",
    "I_P_peak",
    "Phibar_peak",
    "M_peak_g",
    "Mdot_pa",
    "Mdot_ratio",
    "r_p_cm",
)
#: The peak without the mass-loading limit (evaluation version 2), for extrapolations.
UNRESTRICTED_VARIABLES = (
    "N_peak_unrestricted",
    "D_peak_unrestricted_km",
    "Phibar_peak_unrestricted",
    "Mdot_ratio_unrestricted",
)
#: The stored ``N_peak`` of a combination without a peak (or outside the budget).
NO_PEAK_LEVEL = -1


def masked_peaks(ds: xr.Dataset) -> xr.Dataset:
    """The peaks of an ``imf`` group ``ds`` in memory, NaN where there is no admissible peak.

    Variables as :meth:`pipeline.store.reader.RunReader.peaks` describes them; the stored
    variables keep their attributes, and the dataset the group's.
    """
    dims = ds["in_budget"].dims
    coords = ds["in_budget"].coords
    facts = imf_attrs.stored_forming_facts(ds)
    in_budget = ds["in_budget"].load().astype(bool)
    peak = xr.DataArray(facts.has_admissible_peak, dims=dims, coords=coords)
    out = xr.Dataset({"forms": peak, "in_budget": in_budget})
    for fact, name in imf_names.STORED_FACTS.items():  # the current stored names, any version
        out[name] = xr.DataArray(getattr(facts, fact), dims=dims, coords=coords)
    for name in PEAK_VARIABLES:
        out[name] = ds[name].load().astype(np.float64).where(peak)
    out["N_peak"] = ds["N_peak"].load().where(peak & (ds["N_peak"] != NO_PEAK_LEVEL))
    out["over_mass_limit"] = (
        ds["over_mass_limit"].load().astype(bool) & out["has_forming_probability"] & ~peak
    )
    for name in UNRESTRICTED_VARIABLES:
        if name in ds:  # evaluation version 2
            out[name] = ds[name].load().astype(np.float64).where(out["has_forming_probability"])
    for var in list(out.data_vars):
        if var in ds:
            out[var].attrs = dict(ds[var].attrs)
    out["forms"].attrs = {
        "long_name": "an admissible IMF peak exists (legacy name of has_admissible_peak)"
    }
    out["forming"].attrs = {
        "long_name": "forms planetesimals: admissible peak with a rate in the plausible band"
    }
    out["N_peak"].attrs["long_name"] = "cascade level of the IMF peak (NaN: none)"
    out.attrs = dict(ds.attrs)
    return out


def with_selector_dims(ds: xr.Dataset) -> xr.Dataset:
    """Scalar selector coordinates (left by ``.sel`` of one label) back as length-1 dims."""
    scalar = [d for d in SELECTOR_DIMS if d in ds.coords and d not in ds.dims]
    return ds.expand_dims(scalar) if scalar else ds


def combination_table(ds: xr.Dataset, keep: xr.DataArray) -> pd.DataFrame:
    """Rows of ``ds`` (one per combination) where ``keep``, selector columns first."""
    frame = ds.assign(_keep=keep).to_dataframe().reset_index()
    frame = frame[frame["_keep"].to_numpy(dtype=bool)]
    columns = [c for c in SELECTOR_DIMS if c in frame.columns]
    frame = frame[columns + [c for c in ds.data_vars if c != "_keep"]].copy()
    if THRESHOLD_DIM in frame.columns:
        frame[THRESHOLD_DIM] = frame[THRESHOLD_DIM].astype(str)
    return frame.reset_index(drop=True)
