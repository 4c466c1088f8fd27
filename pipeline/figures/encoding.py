"""One visual encoding of a nebula combination, used by ``cascade plot peaks``, the report,
``cascade paper`` (both through :mod:`pipeline.figures.peaks`) and ``cascade explore``
(:mod:`pipeline.figures.explore_data`, :mod:`pipeline.figures.explore_layout`), so that a
figure and the explorer of the same run say the same thing (issue 38, item 4):

- **colour is ``F_rho``**: the run's ``F_rho`` values in ascending order take
  :data:`F_RHO_COLOURS` in order (the same value, the same colour, on every page of a run);
- **marker size is ``St_L``**: bigger particles, bigger symbol (HC20 §3.1), the run's ``St_L``
  values spread evenly over :data:`ST_L_SIZE_RANGE_PT`, so that even the smallest is read
  (a hollow 6 pt triangle under an error bar was not);
- marker shape is ``A/A_o`` and fill ``F_beta`` (each drawing library spells those its own way).

Every colour is readable on white: its contrast ratio against white (WCAG 2's definition) is
at least :data:`MIN_CONTRAST_ON_WHITE`, the ratio WCAG asks of graphical objects. The palette is
Okabe & Ito's (distinguishable under the common colour-vision deficiencies) without its yellow,
orange and sky blue, which are too pale on white, and with two darker colours after it.
"""

from __future__ import annotations

from collections.abc import Iterable

#: ``F_rho`` colours, for the run's values in ascending order (cycled beyond seven values).
F_RHO_COLOURS = (
    "#0072B2",  # Okabe-Ito blue
    "#D55E00",  # Okabe-Ito vermillion
    "#009E73",  # Okabe-Ito bluish green
    "#CC79A7",  # Okabe-Ito reddish purple
    "#8C6D00",  # dark ochre (the orange's hue, darkened)
    "#7F3C8D",  # dark violet
    "#000000",
)
#: WCAG 2's minimum contrast of graphical objects against their background.
MIN_CONTRAST_ON_WHITE = 3.0
#: Marker sizes [pt] from the smallest to the largest ``St_L`` of a run.
ST_L_SIZE_RANGE_PT = (7.0, 12.0)
#: Marker size [pt] when a run has one ``St_L`` (or a panel shows one).
ONE_ST_L_SIZE_PT = 8.0
#: Screen pixels per point (CSS: 96 px per inch, 72 pt per inch), for the explorer's sizes.
PX_PER_PT = 96.0 / 72.0


def f_rho_colours(F_rho: Iterable[float]) -> dict[float, str]:
    """The colour of each ``F_rho`` value (``#rrggbb``), by its rank among ``F_rho``."""
    ordered = sorted({float(f) for f in F_rho})
    return {f: F_RHO_COLOURS[i % len(F_RHO_COLOURS)] for i, f in enumerate(ordered)}


def st_l_sizes(St_L: Iterable[float]) -> dict[float, float]:
    """The marker size [pt] of each ``St_L`` value, growing with ``St_L``."""
    ordered = sorted({float(s) for s in St_L})
    if len(ordered) == 1:
        return {ordered[0]: ONE_ST_L_SIZE_PT}
    lo, hi = ST_L_SIZE_RANGE_PT
    return {s: lo + (hi - lo) * i / (len(ordered) - 1) for i, s in enumerate(ordered)}


def hex_rgb(colour: str) -> tuple[float, float, float]:
    """``#rrggbb`` as an RGB triple in [0, 1]."""
    r, g, b = (int(colour[k : k + 2], 16) / 255.0 for k in (1, 3, 5))
    return r, g, b


def contrast_on_white(colour: str) -> float:
    """WCAG 2's contrast ratio of ``colour`` (``#rrggbb``) against white, 1 .. 21."""

    def linear(c: float) -> float:
        return c / 12.92 if c <= 0.03928 else ((c + 0.055) / 1.055) ** 2.4

    r, g, b = (linear(c) for c in hex_rgb(colour))
    luminance = 0.2126 * r + 0.7152 * g + 0.0722 * b
    return 1.05 / (luminance + 0.05)
