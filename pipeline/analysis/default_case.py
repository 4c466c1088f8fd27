"""The one rule that picks the combination a run's single-combination figures draw and its
claims call "the Fig. 9 case" when the user names none (docs/figures.md): in the analysis layer
so that the claims (C15) and the figures (``imf``, ``diameter``, ...) use the same choice.

Among the combinations with an IMF peak that match the given labels, in this order of
preference: the :data:`DEFAULT_THRESHOLD` variant (the one ``peaks`` draws, so every figure of a
report shows the same thresholds); for Monte-Carlo runs, at least :data:`MIN_REGION_SAMPLES`
samples in the forming region at the peak (fewer is sampling noise); forming (the reader's
``forming``, docs/thresholds.md#forming); then the production rate closest to the goal.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import xarray as xr

from pipeline.store.vocabulary import SELECTOR_DIMS, THRESHOLD_DIM

if TYPE_CHECKING:
    import pandas as pd

    from pipeline.store.reader import RunReader

__all__ = [
    "DEFAULT_THRESHOLD",
    "MIN_REGION_SAMPLES",
    "UNDERSAMPLED",
    "preferred_labels",
    "region_samples",
]

DEFAULT_THRESHOLD = "nominal"
#: A Monte-Carlo default combination needs this many samples in its forming region at the peak.
MIN_REGION_SAMPLES = 100
UNDERSAMPLED = "no combination has"


def region_samples(reader: RunReader, frame: pd.DataFrame) -> np.ndarray | None:
    """Monte-Carlo samples inside the forming region at the peak level, one per row of
    ``frame`` (a table of combinations); ``None`` for runs without them (exact runs)."""
    results = reader.results()
    if "n_region_samples" not in results or not len(frame):
        return None
    ns = results["n_region_samples"].load()
    index = {d: xr.DataArray(frame[d].to_numpy(), dims="row") for d in SELECTOR_DIMS}
    return np.asarray(ns.sel(index).values, dtype=np.int64)


def preferred_labels(
    reader: RunReader, given: Mapping[str, Any]
) -> tuple[dict[str, Any], str] | None:
    """The labels of the preferred combination among those with a peak matching ``given``
    (the run's own labels), and why it was chosen; if none has a peak, the first evaluated one;
    ``None`` when no evaluated combination matches."""
    peaked = reader.forming_combinations(**given)
    if len(peaked):
        thresholds = peaked[THRESHOLD_DIM].to_numpy()
        prefer_t = (
            (thresholds == DEFAULT_THRESHOLD)
            if THRESHOLD_DIM not in given and (thresholds == DEFAULT_THRESHOLD).any()
            else np.ones(len(peaked), dtype=bool)
        )
        samples = region_samples(reader, peaked)
        sampled = (
            np.ones(len(peaked), dtype=bool) if samples is None else samples >= MIN_REGION_SAMPLES
        )
        ratio = peaked["Mdot_ratio"].to_numpy()
        plausible = peaked["forming"].to_numpy(dtype=bool)
        score = np.abs(np.log10(ratio))
        key = np.lexsort((score, ~plausible, ~sampled, ~prefer_t))
        i = int(key[0])
        row = peaked.iloc[i]
        labels = {d: (str(row[d]) if d == THRESHOLD_DIM else float(row[d])) for d in SELECTOR_DIMS}
        why = "the " + ("forming" if plausible[i] else "peaked") + " combination"
        why += " with Mdot_pa/Mdot_goal closest to 1"
        if samples is not None:
            if sampled[i]:
                why += f" among those with >= {MIN_REGION_SAMPLES} Monte-Carlo samples at the peak"
            else:
                why += (
                    f"; {UNDERSAMPLED} {MIN_REGION_SAMPLES} Monte-Carlo samples in its "
                    f"forming region at the peak (this one has {int(samples[i])}): its IMF and "
                    "peak are sampling noise; run more cascades"
                )
        if not plausible[i]:
            lo, hi = reader.model_parameters.rate_band
            why += f"; nothing matching forms (trusted peak, rate within {lo:g}..{hi:g})"
        return labels, why
    flat = reader.evaluated_combinations(**given)
    if not len(flat):
        return None
    row = flat.iloc[0]
    labels = {d: (str(row[d]) if d == THRESHOLD_DIM else float(row[d])) for d in SELECTOR_DIMS}
    return labels, "no matching combination forms planetesimals; the first evaluated one"
