"""Shared helpers of the figure modules: Agg figures without pyplot, saving, labels.

Library code never touches pyplot's global state: every figure is a
:class:`matplotlib.figure.Figure` with its own Agg canvas, so figures can be made from worker
threads, tests and servers without a display and without leaking between calls.
"""

from __future__ import annotations

import functools
import io
import os
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.axis import Axis
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import LogFormatterSciNotation, LogLocator, NullFormatter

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


def legible_log_ticks(axis: Axis, lo: float, hi: float) -> None:
    """On a log ``axis`` spanning less than two decades of ``[lo, hi]``, label 1, 2 and 5 of each
    decade and nothing in between (matplotlib's default labels minor ticks there, and they
    overlap); wider axes keep the default decades."""
    if not (lo > 0 and hi > lo) or np.log10(hi / lo) >= 2.0:
        return
    axis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(LogFormatterSciNotation(labelOnlyBase=False))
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
