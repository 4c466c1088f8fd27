"""evaluate_stokes_choices: one pass over the levels under several model choices gives what
evaluate_stokes gives under each, and the part of I_P above the mass-loading limit is the region
integral restricted to Phi > phi_limit (a brute-force mask here)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.model import constants as const
from pipeline.model import thresholds
from pipeline.model.evaluation import evaluate_stokes, evaluate_stokes_choices
from pipeline.model.parameters import ModelParameters
from tests.model.test_evaluation import GRID, blob_levels, combos  # noqa: F401 (fixture)

CHOICES = [
    ModelParameters(threshold_location=loc, peak_rule=rule, T_pa=t, layer_beta=b, phi_limit=lim)
    for loc in ("local", "reference")
    for rule in ("levels", "peak")
    for t, b in (("inverse_omega", "F_beta"), ("orbit", "unscaled"))
    for lim in (100.0, 3.0)
]


def test_one_pass_equals_one_evaluation_per_choice(combos):  # noqa: F811
    levels = blob_levels(10, seed=3)
    many = evaluate_stokes_choices(0.04, iter(levels), GRID, combos, CHOICES, above_limit=True)
    assert len(many) == len(CHOICES)
    for params, ev in zip(CHOICES, many, strict=True):
        one = evaluate_stokes(0.04, iter(levels), GRID, combos, params=params)
        for name in ("I_P", "Phibar", "D_peak_km", "N_peak", "Mdot_ratio", "rate_in_band",
                     "over_mass_limit", "Mdot_ratio_unrestricted"):  # fmt: skip
            np.testing.assert_array_equal(getattr(ev, name), getattr(one, name), err_msg=name)
        assert one.I_P_above_limit is None and ev.I_P_above_limit is not None


@pytest.mark.parametrize("phi_limit", [100.0, 1e-3])
def test_the_part_above_the_limit_is_the_region_above_phi_limit(combos, phi_limit):  # noqa: F811
    St_L = 0.04
    levels = blob_levels(8, seed=11)
    params = ModelParameters(phi_limit=phi_limit)
    (ev,) = evaluate_stokes_choices(St_L, iter(levels), GRID, combos, [params], above_limit=True)
    a = combos.region.a_cm
    c = GRID.centers[:, None]
    s = GRID.centers[None, :]
    some_part = some_less = False
    for idx in np.ndindex(combos.shape):
        if not ev.in_budget[idx]:
            assert np.isnan(ev.I_P_above_limit[idx]).all()
            continue
        ia, ir, iA, ib, it = idx
        alpha, F_rho = combos.alpha[ia], combos.F_rho[ir]
        A_ratio, F_beta = combos.A_ratio[iA], combos.F_beta[ib]
        _, f1, f2 = combos.thresholds[it]
        log_mean = np.log10(const.A_O * A_ratio * np.sqrt(1 + St_L / alpha))
        for k, (N, P) in enumerate(levels):
            l1 = np.log10(thresholds.rotation_threshold_coefficient(N, F_rho, a, f1, params=params))
            l2 = np.log10(
                thresholds.ram_pressure_threshold(N, alpha, F_rho, F_beta, a, f2, params=params)
            )
            ls = np.log10(thresholds.minimum_enstrophy(N))
            region = (log_mean + c >= l1 + s) & (log_mean + c >= l2) & (s >= ls)
            above = region & (log_mean + c >= np.log10(phi_limit))
            want = P[np.broadcast_to(above, P.shape)].sum()
            got = ev.I_P_above_limit[idx][k]
            assert got == pytest.approx(want, rel=1e-12, abs=1e-300)
            assert got <= ev.I_P[idx][k] * (1 + 1e-12)
            some_part |= got > 0
            some_less |= 0 < got < ev.I_P[idx][k] * 0.999
    assert some_part
    if phi_limit < 1:  # below every threshold: all of I_P is above the limit
        np.testing.assert_allclose(ev.I_P_above_limit, ev.I_P, rtol=1e-12)
    else:  # the test sees a part that is neither empty nor all of I_P
        assert some_less
