"""HC20 Fig. 9 as the paper draws it (docs/paper.md#figures): the contours are the forming
probability (purple), the clumps inside the forming region only, not every clump (grey)."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.contour import ContourSet

from pipeline.figures.diameter import GID_CONTOURS, diameter_marginals, forming_c_marginal


def _reader_and_combination(figure_runs, method="exact"):
    from pipeline.figures.kinds import choose_combination
    from pipeline.store.reader import open_reader

    reader = open_reader(figure_runs[method])
    combination, _chosen, _note = choose_combination(reader, {})
    return reader, combination


@pytest.mark.parametrize("method", ["exact", "montecarlo"])
def test_the_forming_marginal_sums_to_the_stored_I_P_at_each_level(figure_runs, method):
    """Summed over C, the forming probability of a level is the region integral I_P that the
    evaluation stored for that level (an independent code path: the region integrator), and it
    is a part of every clump's probability, bin by bin."""
    reader, combination = _reader_and_combination(figure_runs, method)
    levels = sorted(reader.levels)
    every, forming = diameter_marginals(reader, combination, levels)
    I_P = reader.imf_curve(**combination.selectors())["I_P"].sel(N=levels).values
    assert float(np.nanmax(I_P)) > 0  # something forms: the comparison has content
    np.testing.assert_allclose(forming.sum("log10_C").values, I_P, rtol=1e-9, atol=1e-300)
    assert (forming.values <= every.values * (1 + 1e-12)).all()
    assert float(forming.sum()) < float(every.sum())  # not every clump forms
    # the all-clump marginal is the reader's own
    np.testing.assert_allclose(every.values, reader.c_marginals(combination.St_L, levels).values)


def test_a_relaxed_threshold_forms_at_least_as_much(figure_runs):
    """Lowering Phi_1 and Phi_2 (relaxed) can only add bins to the forming region."""
    from dataclasses import replace

    reader, combination = _reader_and_combination(figure_runs)
    if combination.f_1 == 1.0 and combination.f_2 == 1.0:
        relaxed = replace(combination, f_1=0.5 * combination.f_1, f_2=0.5 * combination.f_2)
    else:
        relaxed = replace(combination, f_1=0.1 * combination.f_1, f_2=0.1 * combination.f_2)
    N = int(reader.imf_curve(**combination.selectors())["N_peak"])
    plane = reader.probability_plane(combination.St_L, N)
    params = reader.model_parameters
    base = forming_c_marginal(plane, combination, N, params=params)
    more = forming_c_marginal(plane, relaxed, N, params=params)
    assert (more >= base).all() and more.sum() > base.sum()


def _contours(fig) -> ContourSet:
    (cs,) = [
        a
        for ax in fig.axes
        for a in ax.get_children()
        if isinstance(a, ContourSet) and a.get_gid() == GID_CONTOURS
    ]
    return cs


def test_fig9_is_drawn_purple_from_the_forming_probability(figure_runs):
    from pipeline.figures import make_figure
    from pipeline.figures.kinds import SelectionError
    from pipeline.figures.paper import paper_figures
    from pipeline.store.reader import open_reader

    reader = open_reader(figure_runs["exact"])
    grey = make_figure("diameter", reader, {}).figure
    purple = make_figure("diameter", reader, {"contours": "forming"}).figure
    assert _contours(grey).get_cmap().name == "Greys"
    assert _contours(purple).get_cmap().name == "Purples"
    labels = [ax.get_ylabel() for ax in purple.axes]
    assert "log10 forming probability per decade of C" in labels
    # the forming contours top out lower than every clump's (a part of the probability)
    assert max(_contours(purple).levels) <= max(_contours(grey).levels)
    (fig9,) = [pf for pf in paper_figures() if pf.key == "fig-09"]
    assert _contours(fig9.draw(reader)).get_cmap().name == "Purples"
    with pytest.raises(SelectionError, match="--contours"):
        make_figure("diameter", reader, {"contours": "some"})


def test_parameter_range_bars_span_the_curves_over_the_runs_parameters(figure_runs):
    """HC20 Fig. 9's vertical bars. At fixed St_L and alpha the mass-loading maximum
    ``D ~ (Phi_limit rho_g)^(1/3)`` varies only with the gas density, ``rho_g ~ F_rho``: its bar
    spans ``(F_rho_max / F_rho_min)^(1/3)`` at every level; the unclustered line (``<Phi> ~
    A/A_o``) spans the cube root of the extreme ``F_rho A/A_o`` products of the evaluated
    combinations; and the drawn combination's own lines lie inside their bars."""
    from pipeline.figures import make_figure
    from pipeline.figures.diameter import GID_RANGES, bounding_curves, curve_ranges

    reader, combination = _reader_and_combination(figure_runs)
    N = np.asarray(sorted(reader.levels), dtype=np.float64)
    ranges = curve_ranges(reader, combination, N)
    table = reader.evaluated_combinations(St_L=combination.St_L, alpha=combination.alpha)
    F_rho = table["F_rho"].astype(float)
    lo, hi = ranges["D_max_km"]
    np.testing.assert_allclose(hi / lo, (F_rho.max() / F_rho.min()) ** (1 / 3), rtol=1e-12)
    product = F_rho * table["A_ratio"].astype(float)
    lo_u, hi_u = ranges["D_unclustered_km"]
    np.testing.assert_allclose(hi_u / lo_u, (product.max() / product.min()) ** (1 / 3), rtol=1e-12)
    own = bounding_curves(combination, N, params=reader.model_parameters)
    for name, (low, high) in ranges.items():
        ok = np.isfinite(own[name])
        assert (low[ok] <= own[name][ok] * (1 + 1e-12)).all(), name
        assert (own[name][ok] <= high[ok] * (1 + 1e-12)).all(), name
    assert (ranges["D_min_km"][1] > ranges["D_min_km"][0]).any()  # F_beta, thresholds, F_rho

    def bars(fig):
        return [c for ax in fig.axes for c in ax.collections if c.get_gid() == GID_RANGES]

    assert bars(make_figure("diameter", reader, {}).figure) == []
    with_bars = make_figure("diameter", reader, {"ranges": True}).figure
    drawn = bars(with_bars)
    legend = [t.get_text() for leg in with_bars.legends for t in leg.get_texts()]
    assert legend.count("range over the run's F_rho, A/A_o, F_beta, thresholds") == 1
    assert len(drawn) == 3  # one set of bars per line
    segments = drawn[1].get_segments()  # the mass-loading maximum's
    assert segments and all(
        seg[1, 1] / seg[0, 1] == pytest.approx((F_rho.max() / F_rho.min()) ** (1 / 3))
        for seg in segments
    )
