"""One encoding for every figure and the explorer (issue 38, item 4): the palette is readable on
white, one colour per F_rho value, sizes grow with St_L and the smallest is readable."""

from __future__ import annotations

import itertools

from pipeline.figures.encoding import (
    F_RHO_COLOURS,
    MIN_CONTRAST_ON_WHITE,
    contrast_on_white,
    f_rho_colours,
    st_l_sizes,
)


def test_every_colour_is_readable_on_white() -> None:
    for colour in F_RHO_COLOURS:
        assert contrast_on_white(colour) >= MIN_CONTRAST_ON_WHITE, colour
    assert len(set(F_RHO_COLOURS)) == len(F_RHO_COLOURS)
    # the definition: black 21, white 1, and the yellow the explorer had for F_rho = 10 fails
    assert round(contrast_on_white("#000000"), 6) == 21.0
    assert round(contrast_on_white("#ffffff"), 6) == 1.0
    assert contrast_on_white("#bddf26") < MIN_CONTRAST_ON_WHITE  # viridis at 0.9


def test_colour_by_rank_of_the_value_and_size_by_St_L() -> None:
    colours = f_rho_colours([10, 1, 3, 1.0])
    assert colours == {1.0: F_RHO_COLOURS[0], 3.0: F_RHO_COLOURS[1], 10.0: F_RHO_COLOURS[2]}
    sizes = st_l_sizes([0.04, 0.0025, 0.01])
    ordered = [sizes[s] for s in sorted(sizes)]
    assert all(a < b for a, b in itertools.pairwise(ordered))
    assert ordered[0] >= 6.0  # no tiny dots (the report's St_L = 0.01 markers were 3.5 pt)
    assert len(st_l_sizes([0.01])) == 1
