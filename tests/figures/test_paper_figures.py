"""HC20's figures as the paper composes them (docs/paper.md#figures): Fig. 2b's IMF with the peak
circled and the levels above the mass-loading limit red, checked on its artists and against a
committed baseline image (regenerate as tests/figures/test_figures_images.py says)."""

from __future__ import annotations

import matplotlib.colors as mcolors
import numpy as np
import pytest
import xarray as xr
from matplotlib.testing.compare import compare_images

from pipeline.figures.imf import ABOVE_LIMIT_RED, GID_ABOVE, GID_PEAK, imf_figure
from tests.figures.test_figures_images import BASELINES, DPI, TOLERANCE, UPDATE


def _curve() -> xr.Dataset:
    """An IMF over eight levels: the first five under the limit (the peak at N = 4), the
    last three above it."""
    N = np.arange(1, 9)
    I_P = np.array([1e-6, 1e-4, 3e-3, 1e-2, 4e-3, 2e-3, 8e-4, 1e-4])
    Phibar = np.array([20.0, 30.0, 50.0, 70.0, 90.0, 150.0, 300.0, 800.0])
    D = 3.0 * 1.6**N
    ds = xr.Dataset({"I_P": ("N", I_P), "Phibar": ("N", Phibar), "D_km": ("N", D)}, coords={"N": N})
    ds["forms"], ds["over_mass_limit"] = True, False
    ds["D_peak_km"], ds["I_P_peak"] = float(D[3]), float(I_P[3])
    ds.attrs["phi_limit"] = 100.0
    return ds


def _line(fig, gid):
    (line,) = [ln for ln in fig.axes[0].get_lines() if ln.get_gid() == gid]
    return line


def test_hc20s_fig2b_circles_the_peak_and_draws_the_levels_above_the_limit_red():
    fig = imf_figure(_curve(), hc20=True)
    peak = _line(fig, GID_PEAK)
    assert peak.get_marker() == "o" and peak.get_markerfacecolor() == "none"
    assert peak.get_markersize() >= 12  # a ring around the peak's own point
    above = _line(fig, GID_ABOVE)
    assert list(above.get_xdata()) == list(_curve()["D_km"].values[5:])
    red = mcolors.to_rgba(ABOVE_LIMIT_RED)
    assert mcolors.to_rgba(above.get_markerfacecolor()) == red
    assert mcolors.to_rgba(above.get_markeredgecolor()) == red
    # the project's own style is unchanged: a star, hollow levels above the limit
    plain = imf_figure(_curve())
    assert _line(plain, GID_PEAK).get_marker() == "*"
    assert _line(plain, GID_ABOVE).get_markerfacecolor() == "none"


@pytest.mark.parametrize("name", ["imf-hc20"])
def test_hc20s_fig2b_matches_its_baseline(tmp_path, name):
    from matplotlib.text import Text

    fig = imf_figure(_curve(), hc20=True)
    for ax in fig.axes:  # text left out, as in test_figures_images
        ax.tick_params(
            which="both", labelbottom=False, labeltop=False, labelleft=False, labelright=False
        )
    for text in fig.findobj(Text):
        text.set_visible(False)
    actual = tmp_path / f"{name}.png"
    fig.savefig(actual, dpi=DPI)
    expected = BASELINES / f"{name}.png"
    if UPDATE:
        expected.write_bytes(actual.read_bytes())
    assert expected.exists(), f"no baseline {expected}: regenerate (see the module docstring)"
    assert compare_images(str(expected), str(actual), tol=TOLERANCE) is None
    # and the star of the project's style is a different picture
    plain = tmp_path / "plain.png"
    star = imf_figure(_curve())
    for t in star.findobj(Text):
        t.set_visible(False)
    for ax in star.axes:
        ax.tick_params(
            which="both", labelbottom=False, labeltop=False, labelleft=False, labelright=False
        )
    star.savefig(plain, dpi=DPI)
    assert compare_images(str(expected), str(plain), tol=TOLERANCE) is not None


def _radius_peaks(figure_runs):
    from pipeline.figures import make_figure
    from pipeline.store.reader import open_reader

    reader = open_reader(figure_runs["exact"])
    return reader, make_figure("peaks", reader, {"panels": "alpha", "sizes": "radius"}).figure


def test_symbols_sized_by_particle_radius_with_the_forming_extremes_in_the_legend(figure_runs):
    """HC20 Figs. 3-8: symbol size is the particle radius, larger radius, larger symbol, and the
    legend gives the smallest and largest radius that forms (from the stored peaks here)."""
    from pipeline.figures.peaks import GID_POINTS

    reader, fig = _radius_peaks(figure_runs)
    sizes = []
    for ax in fig.axes:
        for line in ax.get_lines():
            if line.get_gid() == GID_POINTS and len(line.get_xdata()):
                sizes.append(line.get_markersize())
    assert len(set(sizes)) > 1  # several radii, several sizes
    peaks = reader.peaks(threshold="nominal")
    r = peaks["r_p_cm"].where(peaks["forming"]).values
    r = r[np.isfinite(r)]
    labels = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
    assert "size: particle radius" in labels
    assert any(f"r_p = {r.min():.3g} cm (smallest forming)" == t for t in labels), labels
    assert any(f"r_p = {r.max():.3g} cm (largest forming)" == t for t in labels), labels
    # the size grows with the radius: the legend's largest is the largest symbol drawn
    handles = {t.get_text(): h for leg in fig.legends for t, h in zip(leg.get_texts(),
               leg.legend_handles, strict=True)}  # fmt: skip
    small = handles[f"r_p = {r.min():.3g} cm (smallest forming)"].get_markersize()
    large = handles[f"r_p = {r.max():.3g} cm (largest forming)"].get_markersize()
    assert small < large and large <= max(sizes) + 1e-9


def test_radius_sized_peaks_match_their_baseline(figure_runs, tmp_path):
    from matplotlib.text import Text

    _reader, fig = _radius_peaks(figure_runs)
    for ax in fig.axes:
        ax.tick_params(
            which="both", labelbottom=False, labeltop=False, labelleft=False, labelright=False
        )
    for text in fig.findobj(Text):
        text.set_visible(False)
    actual = tmp_path / "peaks-alpha-radius.png"
    fig.savefig(actual, dpi=DPI)
    expected = BASELINES / "peaks-alpha-radius.png"
    if UPDATE:
        expected.write_bytes(actual.read_bytes())
    assert expected.exists(), f"no baseline {expected}: regenerate (see the module docstring)"
    assert compare_images(str(expected), str(actual), tol=TOLERANCE) is None
    # not the St_L-sized figure's picture
    assert compare_images(str(BASELINES / "peaks-alpha.png"), str(actual), tol=TOLERANCE)


def test_fig10_panels_name_their_particle_radius():
    """HC20 Fig. 10's panel titles give the particle radius of each St_L (at 3 AU, ten times the
    MMSN gas): the radius printed turns back into the panel's St_L through the forward drag law
    (the stopping time of that radius)."""
    import re

    from pipeline.analysis.concentration_claims import stokes_number_of_radius
    from pipeline.figures.concentration import concentration_figure
    from pipeline.model import nebula

    region = nebula.region("inner")
    St_L = [0.16, 0.04, 0.01, 0.0001]
    fig = concentration_figure(St_L, [1e-4], [100.0], region)
    titles = [ax.get_title() for ax in fig.axes if ax.get_visible()]
    assert len(titles) == len(St_L)
    for st, title in zip(St_L, titles, strict=True):
        found = re.fullmatch(r"St_L = ([0-9.e-]+), r_p = ([0-9.e-]+) cm", title)
        assert found, title
        r = float(found.group(2))
        # two digits printed: the radius's St_L within the rounding of the radius (Epstein-like
        # St roughly proportional to r at these sizes, so a few per cent)
        assert stokes_number_of_radius(r, region) == pytest.approx(st, rel=0.06)


def test_alpha_printed_above_each_symbol_of_st_l_panels(figure_runs):
    """HC20 Figs. 5, 7, 8 print each symbol's alpha above it (cascade paper asks for it with
    alpha_labels): one label per symbol inside the frame, reading that symbol's alpha."""
    from pipeline.figures import make_figure
    from pipeline.figures.peaks import GID_ALPHA_LABEL, peak_points
    from pipeline.store.reader import open_reader

    reader = open_reader(figure_runs["exact"])
    selectors = {"panels": "St_L", "threshold": "nominal"}
    plain = make_figure("peaks", reader, selectors).figure
    labelled = make_figure("peaks", reader, {**selectors, "alpha_labels": True}).figure

    def labels(fig):
        return [t for ax in fig.axes for t in ax.texts if t.get_gid() == GID_ALPHA_LABEL]

    assert labels(plain) == []
    texts = labels(labelled)
    pts = peak_points(reader.peaks(threshold="nominal"))
    assert len(texts) == pts["D_peak_km"].size > 0  # (the data frame holds every symbol)
    want = sorted(f"{a:.0e}".replace("e-0", "e-") for a in pts["alpha"])
    assert sorted(t.get_text() for t in texts) == want
    assert all(t.get_position()[1] > 0 for t in texts)  # placed above (a positive offset)
