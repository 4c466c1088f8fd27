"""Drag laws, stopping time and its inverse (docs/model.md#drag)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.model.constants import AU, GAMMA_ADIABATIC, K_B, M_H2
from pipeline.model.drag import (
    DRAG_LAWS,
    estrada2016_gap,
    gas_viscosity,
    mean_free_path,
    particle_radius,
    particle_radius_from_stokes,
    stopping_time,
    thermal_speed,
)
from pipeline.model.nebula import gas_density, kepler_frequency, sound_speed, temperature

radii = st.floats(min_value=-6.0, max_value=3.0).map(lambda e: 10.0**e)  # 1e-6 .. 1e3 cm
a_aus = st.floats(min_value=1.0, max_value=30.0)
F_rhos = st.floats(min_value=0.3, max_value=30.0)
rho_ms = st.floats(min_value=0.5, max_value=8.0)


def _local(a_au: float, F_rho: float) -> tuple[float, float]:
    a = a_au * AU
    return float(gas_density(a, F_rho)), float(temperature(a))


def test_gas_properties() -> None:
    T = np.array([20.0, 60.0, 173.2, 300.0, 1500.0])
    # v_th / c = sqrt(8 / (pi gamma)): both are sqrt(k_B T / m_H2) times a number
    np.testing.assert_allclose(
        thermal_speed(T) / sound_speed(T), np.sqrt(8.0 / (np.pi * GAMMA_ADIABATIC)), rtol=1e-14
    )
    assert float(thermal_speed(300.0)) == pytest.approx(
        np.sqrt(8.0 * K_B * 300.0 / (np.pi * M_H2)), rel=1e-14
    )
    assert float(mean_free_path(1e-9)) == pytest.approx(3.35e-24 / (1e-9 * 2e-15), rel=1e-14)
    # Sutherland form: the reference value at the reference temperature, ~T^(1/2) when T >> 72 K
    assert float(gas_viscosity(293.85)) == pytest.approx(8.76e-5, rel=1e-14)
    ratio = gas_viscosity(4e6) / gas_viscosity(1e6)
    assert float(ratio) == pytest.approx(2.0, rel=1e-4)


@settings(max_examples=80, deadline=None)
@given(r=radii, a_au=a_aus, F_rho=F_rhos, rho_m=rho_ms, law=st.sampled_from(tuple(DRAG_LAWS)))
def test_round_trip(r: float, a_au: float, F_rho: float, rho_m: float, law: str) -> None:
    rho_g, T = _local(a_au, F_rho)
    t = stopping_time(r, rho_g, T, rho_m, law)
    assert float(particle_radius(t, rho_g, T, rho_m, law)) == pytest.approx(r, rel=1e-12)


@pytest.mark.parametrize("law", tuple(DRAG_LAWS))
def test_round_trip_vectorised_many_decades(law: str) -> None:
    r = np.logspace(-10, 10, 401)
    rho_g, T = _local(3.0, 1.0)
    t = stopping_time(r, rho_g, T, law=law)
    assert np.all(np.diff(t) > 0)  # strictly increasing: one radius per reachable t_s
    np.testing.assert_allclose(particle_radius(t, rho_g, T, law=law), r, rtol=1e-12)
    # broadcasting over a grid of nebula states
    rho_grid = np.array([1e-13, 1e-11, 1e-9])[:, None]
    out = particle_radius(t[None, :], rho_grid, 100.0, law=law)
    assert out.shape == (3, r.size)
    assert np.all(np.isfinite(out))


@settings(max_examples=40, deadline=None)
@given(a_au=a_aus, F_rho=F_rhos, rho_m=rho_ms)
def test_epstein_limit(a_au: float, F_rho: float, rho_m: float) -> None:
    rho_g, T = _local(a_au, F_rho)
    lam = float(mean_free_path(rho_g))
    r = 1e-7 * lam
    epstein = rho_m * r / (rho_g * float(thermal_speed(T)))
    for law in DRAG_LAWS:
        # default law: correction 4 r / (9 lambda) ~ 4e-8; estrada2016: exactly Epstein
        assert float(stopping_time(r, rho_g, T, rho_m, law)) == pytest.approx(epstein, rel=1e-6)
    # both laws agree for r << lambda
    assert float(stopping_time(r, rho_g, T, rho_m, "epstein-stokes")) == pytest.approx(
        float(stopping_time(r, rho_g, T, rho_m, "estrada2016")), rel=1e-6
    )


@settings(max_examples=40, deadline=None)
@given(a_au=a_aus, F_rho=F_rhos, rho_m=rho_ms)
def test_stokes_limits(a_au: float, F_rho: float, rho_m: float) -> None:
    rho_g, T = _local(a_au, F_rho)
    lam = float(mean_free_path(rho_g))
    v_th = float(thermal_speed(T))
    r = 1e7 * lam
    # default law, r >> lambda: 4 rho_m r^2 / (9 rho_g v_th lambda), i.e. Stokes drag with the
    # kinetic viscosity rho_g v_th lambda / 2 (relative correction 9 lambda / (4 r))
    stokes_kinetic = 4.0 * rho_m * r * r / (9.0 * rho_g * v_th * lam)
    assert float(stopping_time(r, rho_g, T, rho_m)) == pytest.approx(stokes_kinetic, rel=1e-6)
    # estrada2016 above 9 lambda/4: 2 rho_m r^2 / (9 eta) with the Sutherland viscosity
    for r_s in (2.25 * lam * (1.0 + 1e-9), 10.0 * lam, r):
        expected = 2.0 * rho_m * r_s * r_s / (9.0 * float(gas_viscosity(T)))
        assert float(stopping_time(r_s, rho_g, T, rho_m, "estrada2016")) == pytest.approx(
            expected, rel=1e-14
        )
    assert float(stopping_time(2.25 * lam * (1.0 - 1e-9), rho_g, T, rho_m, "estrada2016")) == (
        pytest.approx(rho_m * 2.25 * lam * (1.0 - 1e-9) / (rho_g * v_th), rel=1e-14)
    )


@settings(max_examples=40, deadline=None)
@given(
    a_au=a_aus,
    F_rho=F_rhos,
    rho_m=rho_ms,
    u=st.floats(min_value=0.0, max_value=1.0, exclude_min=True, exclude_max=True),
)
def test_estrada2016_gap_maps_to_transition_radius(
    a_au: float, F_rho: float, rho_m: float, u: float
) -> None:
    rho_g, T = _local(a_au, F_rho)
    t_lo, t_hi = (float(x) for x in estrada2016_gap(rho_g, T, rho_m))
    # With the constants of docs/model.md#constants the Sutherland viscosity is below the kinetic
    # one, so the stopping time jumps *up* at the transition: a gap, not an overlap.
    assert t_hi > t_lo
    r_star = 2.25 * float(mean_free_path(rho_g))
    t_gap = t_lo + u * (t_hi - t_lo)
    assert float(particle_radius(t_gap, rho_g, T, rho_m, "estrada2016")) == pytest.approx(
        r_star, rel=1e-12
    )
    # just outside the gap the ordinary inverses take over
    below = float(particle_radius(t_lo * (1.0 - 1e-6), rho_g, T, rho_m, "estrada2016"))
    above = float(particle_radius(t_hi * (1.0 + 1e-6), rho_g, T, rho_m, "estrada2016"))
    assert below == pytest.approx(r_star * (1.0 - 1e-6), rel=1e-9)
    assert above == pytest.approx(r_star * (1.0 + 0.5e-6), rel=1e-9)


def test_inverse_is_monotone_and_continuous_across_gap() -> None:
    rho_g, T = _local(25.0, 1.0)
    t = np.logspace(0, 20, 20001)
    for law in DRAG_LAWS:
        r = particle_radius(t, rho_g, T, law=law)
        assert np.all(np.diff(r) >= 0.0)
        # no jumps: neighbouring t differ by 0.23 %, so radii differ by at most that
        assert np.max(r[1:] / r[:-1]) < 1.0025


def test_special_inputs() -> None:
    rho_g, T = _local(3.0, 1.0)
    for law in DRAG_LAWS:
        out = particle_radius(np.array([0.0, -1.0, np.nan]), rho_g, T, law=law)
        assert out[0] == 0.0
        assert np.isnan(out[1])
        assert np.isnan(out[2])
        assert float(stopping_time(0.0, rho_g, T, law=law)) == 0.0


def test_unknown_law_names_choices() -> None:
    with pytest.raises(ValueError, match=r"'epstein-stokes'.*'estrada2016'"):
        stopping_time(1.0, 1e-10, 100.0, law="stokes")
    with pytest.raises(ValueError, match=r"'epstein-stokes'.*'estrada2016'"):
        particle_radius(1.0, 1e-10, 100.0, law="Epstein")
    with pytest.raises(ValueError, match="valid choices"):
        particle_radius_from_stokes(0.04, 3.0 * AU, law="nope")


def test_registry_dispatches_to_each_law_and_the_spec_offers_exactly_those() -> None:
    from pipeline.model.drag import drag_law
    from pipeline.sweep.spec import DRAG_LAWS as SPEC_CHOICES

    assert tuple(DRAG_LAWS) == SPEC_CHOICES
    r = np.logspace(-4, 3, 50)
    rho_g, T = 1e-9, 150.0
    times = {law: stopping_time(r, rho_g, T, law=law) for law in DRAG_LAWS}
    # Different laws give different times (a law falling through to another would not).
    assert not np.allclose(times["epstein-stokes"], times["estrada2016"])
    for name, law in DRAG_LAWS.items():
        assert drag_law(name) is law and law.name == name
        np.testing.assert_array_equal(times[name], law.stopping_time(r, rho_g, T, 3.0))


@settings(max_examples=40, deadline=None)
@given(
    St_L=st.floats(min_value=-4.0, max_value=0.0).map(lambda e: 10.0**e),
    a_au=a_aus,
    F_rho=F_rhos,
    law=st.sampled_from(tuple(DRAG_LAWS)),
)
def test_particle_radius_from_stokes(St_L: float, a_au: float, F_rho: float, law: str) -> None:
    a = a_au * AU
    r = float(particle_radius_from_stokes(St_L, a, F_rho, law=law))
    rho_g, T = _local(a_au, F_rho)
    t_s = float(stopping_time(r, rho_g, T, law=law))
    t_lo, t_hi = (float(x) for x in estrada2016_gap(rho_g, T))
    target = St_L / float(kepler_frequency(a))
    if law == "estrada2016" and t_lo < target < t_hi:
        assert r == pytest.approx(2.25 * float(mean_free_path(rho_g)), rel=1e-12)
    else:
        # St_L = t_s Omega at that location
        assert t_s * float(kepler_frequency(a)) == pytest.approx(St_L, rel=1e-12)


def test_particle_radius_from_stokes_epstein_value() -> None:
    # Outer nebula (25 AU), small St_L: Epstein, r = St_L rho_g v_th / (rho_m Omega)
    a = 25.0 * AU
    rho_g, T = _local(25.0, 1.0)
    expected = 1e-4 * rho_g * float(thermal_speed(T)) / (3.0 * float(kepler_frequency(a)))
    assert float(particle_radius_from_stokes(1e-4, a)) == pytest.approx(expected, rel=1e-5)


def test_model_modules_import_pure() -> None:
    code = (
        "import sys; import pipeline.model.nebula, pipeline.model.thresholds, "
        "pipeline.model.drag; "
        "bad = [m for m in ('dask', 'zarr', 'xarray', 'distributed') if m in sys.modules]; "
        "print(','.join(bad))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60
    )
    assert out.stdout.strip() == ""
    assert out.stderr.strip() == ""
