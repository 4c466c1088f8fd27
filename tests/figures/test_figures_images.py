"""Every figure kind against a committed baseline image of the small deterministic runs.

The runs of the ``figure_runs`` fixture are deterministic (the exact solver; a seeded
Monte-Carlo run), so each figure drawn from them is the same picture every time; an accidental
change of a figure (a range, a colour, a legend entry, a layout) changes pixels and fails here.
After an intended change, regenerate the baselines and look at them before committing:

    CASCADE_UPDATE_FIGURE_BASELINES=1 .venv/bin/pytest -q tests/figures/test_figures_images.py

The images are compared with matplotlib's own ``compare_images`` (RMS of the pixel
differences) at a low resolution to keep the baselines small.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from matplotlib.testing.compare import compare_images
from matplotlib.text import Text

from pipeline.figures import make_figure
from pipeline.store.reader import open_reader

BASELINES = Path(__file__).parents[1] / "data" / "figure_baselines"
UPDATE = os.environ.get("CASCADE_UPDATE_FIGURE_BASELINES") == "1"
DPI = 50
#: RMS tolerance (0-255 grey levels): the same libraries draw the same pixels (text is left out,
#: see _draw); a little slack for anti-aliasing differences between freetype builds.
TOLERANCE = 2.0

# name: (run, kind, selectors)
CASES: dict[str, tuple[str | None, str, dict]] = {
    "joint-pdf": ("exact", "joint-pdf", {}),
    "imf": ("exact", "imf", {}),
    "imf-montecarlo": ("montecarlo", "imf", {}),
    "peaks-alpha": ("exact", "peaks", {"panels": "alpha"}),
    "peaks-St_L-montecarlo": ("montecarlo", "peaks", {"panels": "St_L", "threshold": "relaxed"}),
    "peaks-threshold": ("exact", "peaks", {"panels": "threshold"}),
    "diameter": ("exact", "diameter", {}),
    "diameter-paper": ("exact", "diameter", {"contours": "forming", "ranges": True}),
    "concentration": (
        None,
        "concentration",
        {"St_L": [0.04, 0.01], "alpha": [1e-4, 3e-3], "ell_km": [100.0, 1000.0]},
    ),
    "settling": ("exact", "settling", {}),
}


def _draw(figure_runs, name: str):
    """The figure without its text: glyphs (mathtext above all) were seen to rasterise
    differently from one pytest process to another, so pixels compare the drawing (ranges,
    markers, colours, layout) and tests/figures/test_figures.py asserts the text on the artists."""
    run, kind, selectors = CASES[name]
    reader = open_reader(figure_runs[run]) if run else None
    fig = make_figure(kind, reader, selectors).figure
    axes = [*fig.axes, *(child for ax in fig.axes for child in ax.child_axes)]
    for ax in axes:  # (tick labels are made anew at each draw: switched off, not hidden)
        ax.tick_params(
            which="both", labelbottom=False, labeltop=False, labelleft=False, labelright=False
        )
    for text in fig.findobj(Text):
        text.set_visible(False)
    return fig


@pytest.mark.parametrize("name", sorted(CASES))
def test_figure_matches_its_baseline(figure_runs, tmp_path, name):
    fig = _draw(figure_runs, name)
    actual = tmp_path / f"{name}.png"
    fig.savefig(actual, dpi=DPI)
    expected = BASELINES / f"{name}.png"
    if UPDATE:
        BASELINES.mkdir(parents=True, exist_ok=True)
        expected.write_bytes(actual.read_bytes())
    assert expected.exists(), f"no baseline {expected}: regenerate (see the module docstring)"
    result = compare_images(str(expected), str(actual), tol=TOLERANCE)
    assert result is None, result


def test_the_comparison_catches_a_small_change(figure_runs, tmp_path):
    """A changed range on one axis (a decade on the rate axis) must fail the comparison, so the
    tolerance above is not so loose that figures could drift unnoticed."""
    fig = _draw(figure_runs, "peaks-alpha")
    for ax in fig.axes:
        if ax.get_visible():
            ax.set_ylim(1e-5, 1e6)
    changed = tmp_path / "changed.png"
    fig.savefig(changed, dpi=DPI)
    result = compare_images(str(BASELINES / "peaks-alpha.png"), str(changed), tol=TOLERANCE)
    assert result is not None and "did not match" in result
