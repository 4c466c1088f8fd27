"""Shared helpers of the figure modules: Agg figures without pyplot, saving, labels.

Library code never touches pyplot's global state: every figure is a
:class:`matplotlib.figure.Figure` with its own Agg canvas, so figures can be made from worker
threads, tests and servers without a display and without leaking between calls.
"""

from __future__ import annotations

import functools
import io
import math
import os
from collections.abc import Sequence
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.axis import Axis
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, LogLocator, MaxNLocator, NullFormatter

from pipeline.store.atomic import write_atomically as write_atomically  # (the figures' too)

#: Output formats by file extension.
FORMATS = {".png": "png", ".pdf": "pdf", ".svg": "svg"}
DPI = 110
#: Font sizes [pt] of titles, axis labels and ticks, legends, and annotations: at the report's
#: display size (about 90 pixels per inch) 9 pt is 11 px, the smallest comfortably read.
FONT_TITLE, FONT_LABEL, FONT_LEGEND, FONT_SMALL = 10.5, 10.0, 9.0, 9.0
#: Okabe & Ito's palette (black first left out: it is kept for annotations), distinguishable
#: under the common colour-vision deficiencies.
OKABE_ITO = ("#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#56B4E9", "#F0E442", "#000000")
#: Report images are at most this wide [px], so their fonts are shown at their nominal size.
REPORT_WIDTH_PX = 1100


@functools.cache
def register_bundled_fonts() -> None:
    """Make sure matplotlib's font manager knows the fonts matplotlib ships (DejaVu, and the
    Computer Modern and STIX fonts mathtext falls back to), in memory, once per process.

    The figures set no font family and no mathtext font set: they use matplotlib's defaults.
    But the font cache in the user's cache directory is shared by every matplotlib of that
    user, and one written by another installation may list only the system's fonts; matplotlib
    rebuilds it only when a listed file is missing, so with such a cache every mathtext label
    warns ``findfont: Font family ['cmss10'] not found`` (and the next ones) and is drawn with
    fallbacks. Adding the missing bundled fonts restores exactly what a fresh cache holds.
    """
    from matplotlib import font_manager

    manager = font_manager.fontManager
    known = {Path(f.fname).resolve() for f in manager.ttflist}
    bundled = Path(matplotlib.get_data_path(), "fonts", "ttf")
    for path in sorted(bundled.glob("*.ttf")):
        if path.resolve() not in known:
            manager.addfont(str(path))


def new_figure(width_in: float = 6.4, height_in: float = 4.8) -> Figure:
    """A fresh figure on its own Agg canvas (constrained layout)."""
    register_bundled_fonts()
    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def figure_and_axes(
    ax: Axes | None, width_in: float = 6.4, height_in: float = 4.8
) -> tuple[Figure, Axes]:
    """``ax``'s figure and ``ax``, or a new one-panel figure."""
    if ax is not None:
        fig = ax.get_figure()
        assert isinstance(fig, Figure)
        return fig, ax
    fig = new_figure(width_in, height_in)
    return fig, fig.add_subplot()


def output_format(path: str | os.PathLike[str]) -> str:
    """The format of an output path by its extension; ``ValueError`` naming the allowed ones."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        allowed = ", ".join(FORMATS)
        raise ValueError(f"-o {path}: unsupported extension {suffix!r} (use {allowed})")
    return FORMATS[suffix]


def save_figure(fig: Figure, path: str | os.PathLike[str]) -> Path:
    """Write ``fig`` to ``path`` (format by extension) atomically: all of it or nothing."""
    fmt = output_format(Path(path))
    return write_atomically(path, lambda tmp: fig.savefig(tmp, format=fmt, dpi=DPI))


def style_axes(ax: Axes) -> None:
    """Legible ticks and labels (the sizes of :data:`FONT_LABEL`), light major grid lines."""
    ax.tick_params(labelsize=FONT_LABEL - 1)
    ax.xaxis.label.set_fontsize(FONT_LABEL)
    ax.yaxis.label.set_fontsize(FONT_LABEL)
    ax.grid(True, which="major", lw=0.3, alpha=0.45)


#: Labelled ticks a log axis should show (fewer say little of its scale, more overlap) ...
MIN_LABELLED_TICKS, MAX_LABELLED_TICKS = 3, 6
#: ... taken from the first of these sets of multiples of each decade that gives as many.
DECADE_MULTIPLES = (
    (1.0,),
    (1.0, 2.0, 5.0),
    (1.0, 2.0, 3.0, 5.0),
    tuple(float(m) for m in range(1, 10)),
)


class _PositiveMaxNLocator(MaxNLocator):
    """Round, evenly spaced ticks, the positive ones only (a log axis cannot place 0)."""

    def tick_values(self, vmin: float, vmax: float) -> Sequence[float]:
        return [float(t) for t in super().tick_values(vmin, vmax) if t > 0]


def tick_label(value: float, _pos: object = None) -> str:
    """A tick's label: ``25``, ``0.05`` or ``2000`` as a number, else ``4×10^-6`` (mathtext),
    so every labelled tick of a narrow log axis reads as a number, not only its decades."""
    if not (value > 0 and math.isfinite(value)):
        return ""
    exponent = math.floor(math.log10(value) + 1e-9)  # (1e-9: 1000 is 10^3, not 9.99...x10^2)
    if -2 <= exponent <= 3:
        return f"{value:.3g}"
    mantissa = f"{value / 10.0**exponent:.2g}"
    if mantissa == "1":
        return rf"$10^{{{exponent}}}$"
    return rf"${mantissa}\times10^{{{exponent}}}$"


def _multiples_in(lo: float, hi: float, multiples: tuple[float, ...]) -> int:
    """How many ``m * 10^k`` (``m`` in ``multiples``) lie in ``[lo, hi]``."""
    k = np.arange(math.floor(math.log10(lo)) - 1, math.ceil(math.log10(hi)) + 1)
    ticks = np.outer(np.asarray(multiples), 10.0**k).ravel()
    return int(((ticks >= lo * (1 - 1e-9)) & (ticks <= hi * (1 + 1e-9))).sum())


def legible_log_ticks(axis: Axis, lo: float, hi: float) -> None:
    """Label a log ``axis`` showing ``[lo, hi]`` with :data:`MIN_LABELLED_TICKS` or more ticks,
    each a number.

    matplotlib's default labels decades only, and on a narrow axis one or two ticks (an IMF
    between 2 and 30 km read "10^1" and "2x10^1" and nothing else). Here the first set of
    :data:`DECADE_MULTIPLES` with between :data:`MIN_LABELLED_TICKS` and
    :data:`MAX_LABELLED_TICKS` ticks inside is labelled (5, 10, 20; or 3, 5, 10, 20, 30), and an
    axis of a decade or less for which none fits gets evenly spaced round values (24, 26, 28;
    40, 60, 80, 100). Minor ticks stay unlabelled (labelled, they overlap). An axis with enough
    decades keeps matplotlib's default.
    """
    if not (lo > 0 and hi > lo):
        return
    previous: tuple[float, ...] | None = None
    chosen: tuple[float, ...] | None = None
    for multiples in DECADE_MULTIPLES:
        n = _multiples_in(lo, hi, multiples)
        if n >= MIN_LABELLED_TICKS:
            if multiples == (1.0,):
                return  # (matplotlib's default, which thins the decades of a wide axis itself)
            if n <= MAX_LABELLED_TICKS:
                chosen = multiples
            elif hi / lo > 10.0:  # too many: the sparser set before (fewer beat overlapping)
                chosen = previous
            # (else, within a decade, evenly spaced values below: 40, 60, 80, 100)
            break
        previous = multiples
    if chosen == (1.0,):
        return  # (two decades, and more ticks would overlap: the default)
    if chosen is None:
        axis.set_major_locator(
            _PositiveMaxNLocator(nbins=5, steps=[1, 2, 2.5, 5, 10], min_n_ticks=MIN_LABELLED_TICKS)
        )
    else:
        axis.set_major_locator(LogLocator(base=10.0, subs=chosen))
    axis.set_major_formatter(FuncFormatter(tick_label))
    axis.set_minor_formatter(NullFormatter())


def report_dpi(fig: Figure, width_px: int = REPORT_WIDTH_PX, most: int = DPI) -> int:
    """The resolution at which ``fig`` is at most ``width_px`` wide (never above ``most``)."""
    width_in = float(fig.get_size_inches()[0])
    return int(max(60, min(most, width_px / width_in)))


def png_bytes(fig: Figure, dpi: int = DPI) -> bytes:
    """The figure as PNG bytes (for embedding in a report)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def log10_or_nan(x: np.ndarray) -> np.ndarray:
    """``log10(x)`` where ``x > 0``, NaN elsewhere (empty bins are not drawn)."""
    x = np.asarray(x, dtype=np.float64)
    out = np.full(x.shape, np.nan)
    np.log10(x, out=out, where=x > 0)
    return out


def coarsen(
    P: np.ndarray, axis: int, centers: np.ndarray, max_bins: int
) -> tuple[np.ndarray, np.ndarray]:
    """Sum ``P`` over blocks of adjacent bins along ``axis`` so at most ``max_bins`` remain.

    Probability is summed (so densities per decade stay exact on the coarser bins); the new
    centres are the blocks' mean centres. A figure cannot show more bins than it has pixels,
    and contouring millions of cells costs seconds. Trailing bins that do not fill a block are
    kept as a smaller last block.
    """
    n = P.shape[axis]
    factor = int(np.ceil(n / max_bins))
    if factor <= 1:
        return P, centers
    starts = np.arange(0, n, factor)
    summed = np.add.reduceat(P, starts, axis=axis)
    counts = np.diff(np.append(starts, n))
    new_centers = np.add.reduceat(centers, starts) / counts
    return summed, new_centers


def fmt(value: float) -> str:
    """A compact number for labels: ``0.0001`` -> ``1e-04``, ``10.0`` -> ``10``."""
    return f"{value:g}"
