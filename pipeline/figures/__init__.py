"""Figures of the cascade model (HC20 Figs. 2-11 in the paper's order) and the run report.

One function per figure kind, each taking datasets, arrays and selectors and returning a
:class:`matplotlib.figure.Figure` on its own Agg canvas (no pyplot state):

- ``joint-pdf``, :func:`joint_pdf_figure` — joint PDF of ``Phi`` and ``S`` with the thresholds
  (HC20 Fig. 2a);
- ``imf``, :func:`imf_figure` — the IMF, ``I_P`` against ``D`` (Fig. 2b);
- ``peaks``, :func:`peak_scatter_figure` — ``Mdot_pa/Mdot_goal`` against ``D_peak``
  (Figs. 3-8);
- ``diameter``, :func:`diameter_scale_figure` — planetesimal diameter against clump size, the
  size limits (Fig. 9);
- ``concentration``, :func:`concentration_figure` — ``F_p(>C)`` against ``C`` (Fig. 10, no run
  needed);
- ``settling``, :func:`settling_figure` — ``H/h_d`` against particle radius (Fig. 11, no run
  needed).

HC20's Fig. 1 (a cartoon of the multipliers) has no kind.

The data come from :mod:`pipeline.store.reader`; :func:`make_figure` picks defaults for the
selectors a user leaves out, and :func:`write_report` (:mod:`pipeline.figures.report`) renders
one HTML page per run.

The names are loaded on first use (PEP 562), so ``import pipeline.figures`` stays cheap for the
command line's help; importing draws nothing and touches no global matplotlib state.
"""

from __future__ import annotations

import importlib
from typing import Any

_WHERE = {
    "KINDS": "pipeline.figures.names",
    "SelectionError": "pipeline.figures.kinds",
    "make_figure": "pipeline.figures.kinds",
    "save_figure": "pipeline.figures._common",
    "joint_pdf_figure": "pipeline.figures.joint_pdf",
    "imf_figure": "pipeline.figures.imf",
    "peak_scatter_figure": "pipeline.figures.peaks",
    "concentration_figure": "pipeline.figures.concentration",
    "settling_figure": "pipeline.figures.settling",
    "diameter_scale_figure": "pipeline.figures.diameter",
    "write_report": "pipeline.figures.report",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(_WHERE[name]), name)
    raise AttributeError(f"module 'pipeline.figures' has no attribute {name!r}")


def __dir__() -> list[str]:
    return __all__
