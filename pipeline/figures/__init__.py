"""Figures of the cascade model (docs/model.md#figures, HC20 Figs. 2-11) and the run report.

One function per figure kind, each taking datasets, arrays and selectors and returning a
:class:`matplotlib.figure.Figure` on its own Agg canvas (no pyplot state):

1. :func:`joint_pdf_figure` — joint PDF of ``Phi`` and ``S`` with the thresholds (Fig. 2a);
2. :func:`imf_figure` — the IMF, ``I_P`` against ``D`` (Fig. 2b);
3. :func:`peak_scatter_figure` — ``D_peak`` against ``Mdot_pa/Mdot_goal`` (Figs. 3-8);
4. :func:`concentration_figure` — ``F_p(>C)`` against ``C`` (Fig. 9, no run needed);
5. :func:`settling_figure` — ``H/h_d`` against particle radius (Fig. 10, no run needed);
6. :func:`diameter_scale_figure` — planetesimal diameter against clump size (Fig. 11).

The data come from :mod:`pipeline.store.reader`; :func:`make_figure` picks defaults for the
selectors a user leaves out, and :mod:`pipeline.figures.report` renders one HTML page per run.
Importing this package draws nothing and touches no global matplotlib state.
"""

from __future__ import annotations

from pipeline.figures._common import save_figure
from pipeline.figures.concentration import concentration_figure
from pipeline.figures.diameter import diameter_scale_figure
from pipeline.figures.imf import imf_figure
from pipeline.figures.joint_pdf import joint_pdf_figure
from pipeline.figures.kinds import KINDS, SelectionError, make_figure
from pipeline.figures.peaks import peak_scatter_figure
from pipeline.figures.settling import settling_figure

__all__ = [
    "KINDS",
    "SelectionError",
    "concentration_figure",
    "diameter_scale_figure",
    "imf_figure",
    "joint_pdf_figure",
    "make_figure",
    "peak_scatter_figure",
    "save_figure",
    "settling_figure",
]
