"""``cascade explore``: one interactive, self-contained HTML page per run (Bokeh).

Every combination with an IMF peak is one point of ``D_peak`` [km] (horizontal, log) against
``Mdot_pa / Mdot_goal`` (vertical, log), with the conventions of ``cascade plot peaks``: colour
``F_rho``, marker ``A/A_o``, fill ``F_beta`` (the largest filled, the smallest faded to white),
size ``St_L`` (colour and size from :mod:`pipeline.figures.encoding`, as the figures), the
plausible band shaded. A combination whose every forming level is above the mass-loading limit
(``over_mass_limit``, docs/variables.md#over-mass-limit) has no trusted peak; it is drawn
apart (faint, dotted outline) at its unrestricted peak and can be hidden. Check boxes filter
the points by every swept parameter and the
threshold variant; a slider moves the plausible band. Hovering shows a point's parameters and
peak; selecting it draws its IMF (``I_P`` against ``D`` over levels, HC20 Fig. 2b) and the joint
PDF of its ``St_L`` at its peak level with its three thresholds (HC20 Fig. 2a).

The page is one file: Bokeh's scripts and styles are inlined (``bokeh.resources.INLINE``) and
the data are embedded as binary arrays, so it opens from disk with no server and no network.
What the page holds, per drawn combination: its peak and parameters, its IMF over the levels
where ``I_P > 0``, and the thresholds at its peak level; per distinct ``(St_L, N_peak)``: the
probability plane block-summed to at most :data:`PLANE_BINS` bins per axis and stored as the
log10 density per decade squared in :data:`PLANE_DECADES` decades below its maximum, quantised
to one byte (steps of ``PLANE_DECADES / 254`` decades).

Model names a browser test (or a user's console) can query through
``Bokeh.documents[0].get_model_by_name(NAME)``: :data:`MODEL_NAMES`.

This module writes the page; what it embeds is :mod:`pipeline.figures.explore_data`, how it is
laid out :mod:`pipeline.figures.explore_layout` and its two callbacks
:mod:`pipeline.figures.explore_js`; a radial run's distance and particle panel is
:mod:`pipeline.figures.explore_radial` (docs/explore.md#radial).
"""

from __future__ import annotations

import html
import logging
import os
import time
from pathlib import Path

from pipeline.figures.explore_data import (
    PLANE_BINS,
    PLANE_DECADES,
    PLAUSIBLE_BAND,
    ExplorerData,
    explorer_data,
)
from pipeline.figures.explore_layout import FILTER_PREFIX, MODEL_NAMES, build_layout
from pipeline.store.atomic import write_atomically
from pipeline.store.location import is_remote
from pipeline.store.reader import RunReader

log = logging.getLogger(__name__)


def default_explorer_path(reader: RunReader) -> Path:
    """``DIR/<name>-explore.html`` beside the run's ``DIR/<name>.zarr`` store;
    ``<name>-explore.html`` in the current directory for a store in a bucket (as
    :func:`pipeline.figures.report.default_report_path`, so the report's link finds it)."""
    name = f"{reader.store.stem}-explore.html"
    if is_remote(reader.store):
        return Path(name)
    return reader.store.with_name(name)


def explorer_link_html(reader: RunReader) -> str:
    """A paragraph linking the explorer beside the store, or ``""`` when it does not exist."""
    path = default_explorer_path(reader)
    if not path.exists():
        return ""
    name = html.escape(path.name, quote=True)
    where = "in the current directory" if is_remote(reader.store) else "beside the store"
    return (
        f'<p>Interactive explorer (every combination, its IMF and thresholds): <a href="{name}">'
        f"{name}</a>, {where}; rewrite it with <code>cascade explore RUN</code>.</p>"
    )


def render_explorer(reader: RunReader) -> str:
    """The explorer page of a complete run as one HTML document (a string)."""
    from bokeh.embed import file_html
    from bokeh.resources import INLINE

    data = explorer_data(reader)
    t0 = time.perf_counter()
    text = file_html(build_layout(data), INLINE, title=f"cascade explore {reader.name}")
    log.info(
        "explorer page rendered in %.2f s (%.1f MB)", time.perf_counter() - t0, len(text) / 1e6
    )
    return text


def write_explorer(reader: RunReader, path: str | os.PathLike[str]) -> Path:
    """Render the explorer and write it to ``path`` atomically; returns the path."""
    return write_atomically(path, render_explorer(reader))


__all__ = [
    "FILTER_PREFIX",
    "MODEL_NAMES",
    "PLANE_BINS",
    "PLANE_DECADES",
    "PLAUSIBLE_BAND",
    "ExplorerData",
    "build_layout",
    "default_explorer_path",
    "explorer_data",
    "explorer_link_html",
    "render_explorer",
    "write_explorer",
]
