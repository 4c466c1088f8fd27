"""Shared helpers of the figure modules: Agg figures without pyplot, saving, labels.

Library code never touches pyplot's global state: every figure is a
:class:`matplotlib.figure.Figure` with its own Agg canvas, so figures can be made from worker
threads, tests and servers without a display and without leaking between calls.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

#: Output formats by file extension.
FORMATS = {".png": "png", ".pdf": "pdf", ".svg": "svg"}
DPI = 110


def new_figure(width_in: float = 6.4, height_in: float = 4.8) -> Figure:
    """A fresh figure on its own Agg canvas (constrained layout)."""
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


def output_format(path: str | os.PathLike) -> str:
    """The format of an output path by its extension; ``ValueError`` naming the allowed ones."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        allowed = ", ".join(FORMATS)
        raise ValueError(f"-o {path}: unsupported extension {suffix!r} (use {allowed})")
    return FORMATS[suffix]


def save_figure(fig: Figure, path: str | os.PathLike) -> Path:
    """Write ``fig`` to ``path`` (format by extension) atomically: all of it or nothing."""
    path = Path(path)
    fmt = output_format(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        fig.savefig(tmp, format=fmt, dpi=DPI)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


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
