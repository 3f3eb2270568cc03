"""The paper's SDOF quarter car: Newmark against closed forms, and the paper's roads."""

import numpy as np
import pytest
from scipy import signal

from app.engine.recording import validate
from app.simulator.quarter import (
    G,
    paper_double_bump,
    paper_recording,
    paper_road,
    simulate_sdof,
)


def test_free_vibration_matches_closed_form():
    fn, zeta, x0, dt = 1.2, 0.3, 0.02, 0.01
    t = np.arange(0, 8, dt)
    x, xd, xdd = simulate_sdof(np.zeros(t.size), dt, fn, zeta, yd=np.zeros(t.size), x0=x0, v0=0.0)
    wn = 2 * np.pi * fn
    wd = wn * np.sqrt(1 - zeta**2)
    exact = np.exp(-zeta * wn * t) * (x0 * np.cos(wd * t) + zeta * wn * x0 / wd * np.sin(wd * t))
    np.testing.assert_allclose(x, exact, atol=2e-5)
    # the equation of motion holds at every step
    np.testing.assert_allclose(xdd, -2 * zeta * wn * xd - wn**2 * x, atol=1e-12)


@pytest.mark.parametrize(("fn", "zeta", "f_road"), [(1.18, 0.5, 0.7), (1.5, 0.33, 2.0)])
def test_harmonic_road_steady_state_matches_transmissibility(fn, zeta, f_road):
    dt, amp = 0.01, 0.03
    t = np.arange(0, 40, dt)
    w = 2 * np.pi * f_road
    y = amp * np.sin(w * t)
    yd = amp * w * np.cos(w * t)
    x, _, xdd = simulate_sdof(y, dt, fn, zeta, yd=yd)
    wn = 2 * np.pi * fn
    h = (wn**2 + 2j * zeta * wn * w) / (wn**2 - w**2 + 2j * zeta * wn * w)
    steady = t > 25
    exact = amp * np.imag(h * np.exp(1j * w * t))
    np.testing.assert_allclose(x[steady], exact[steady], atol=5e-3 * amp)
    np.testing.assert_allclose(xdd[steady], -(w**2) * exact[steady], atol=1e-2 * amp * w**2)


def test_newmark_agrees_with_exact_response_on_paper_road():
    """The paper: Newmark's approximation costs less than 0.3 cm (Section 3.1)."""
    run = paper_recording(paper_road(), speed_mps=2.6)
    wn = 2 * np.pi * run.natural_frequency_hz
    zeta = run.damping_ratio
    system = signal.lti([2 * zeta * wn, wn**2], [1, 2 * zeta * wn, wn**2])
    _, x_exact, _ = signal.lsim(system, run.road_m, run.t_s)
    assert np.max(np.abs(run.displacement_m - x_exact)) < 0.003
    assert np.max(np.abs(run.displacement_m - x_exact)) < 0.1 * np.max(np.abs(run.road_m))


def test_body_follows_a_uniform_rise_of_the_road():
    dt = 0.01
    t = np.arange(0, 30, dt)
    ramp = np.clip((t - 2) / 3, 0, 1)
    y = 0.05 * 0.5 * (1 - np.cos(np.pi * ramp))
    x, xd, xdd = simulate_sdof(y, dt, 1.3, 0.3)
    np.testing.assert_allclose(x[-1], 0.05, atol=1e-5)
    np.testing.assert_allclose([xd[-1], xdd[-1]], [0.0, 0.0], atol=1e-4)


def test_second_order_convergence():
    fn, zeta, x0 = 1.4, 0.25, 0.01
    wn = 2 * np.pi * fn
    wd = wn * np.sqrt(1 - zeta**2)
    errors = []
    for dt in (0.02, 0.01):
        t = np.arange(0, 4 + dt / 2, dt)
        x, _, _ = simulate_sdof(np.zeros(t.size), dt, fn, zeta, yd=np.zeros(t.size), x0=x0, v0=0)
        decay = np.exp(-zeta * wn * t)
        exact = decay * (x0 * np.cos(wd * t) + zeta * wn * x0 / wd * np.sin(wd * t))
        errors.append(np.max(np.abs(x - exact)))
    assert 3.0 < errors[0] / errors[1] < 5.0


def test_paper_road_and_double_bump_geometry():
    road = paper_road()
    np.testing.assert_allclose(road.distance_m[-1], 10.2)
    assert 0.02 <= np.max(np.abs(road.elevation_m)) <= 0.05
    np.testing.assert_allclose([road.elevation_m[0], road.elevation_m[-1]], 0.0, atol=1e-12)
    doubled = paper_road(scale=2.0)
    np.testing.assert_allclose(doubled.elevation_m, 2 * road.elevation_m)

    p = paper_double_bump(echo_ratio=0.8)
    lag = int(round(p.wheelbase_m / (p.distance_m[1] - p.distance_m[0])))
    echo = p.elevation_m - p.true_elevation_m
    np.testing.assert_allclose(echo[lag:], 0.8 * p.true_elevation_m[:-lag], atol=1e-12)
    np.testing.assert_allclose(p.true_elevation_m.max(), 0.075, rtol=1e-3)


def test_paper_recording_is_a_valid_recording_with_the_requested_noise():
    run = paper_recording(paper_double_bump(), noise_sigma_mps2=0.2, seed=3)
    validate(run.recording)
    acc = run.recording.accelerometer
    np.testing.assert_allclose(np.diff(acc.t), 0.01, atol=1e-6)
    np.testing.assert_allclose(acc.xyz[:, 2] - G, run.acceleration_mps2)
    noise = run.acceleration_mps2 - run.clean_acceleration_mps2
    np.testing.assert_allclose(np.std(noise), 0.2, rtol=0.1)
    # the wheel is on the profile at the speed asked for
    np.testing.assert_allclose(np.diff(run.distance_m), 2.24 * 0.01, rtol=1e-9)
    assert run.recording.vehicle.natural_frequency_hz == 1.18


def test_bad_parameters_are_refused_clearly():
    with pytest.raises(ValueError, match="damping_ratio"):
        simulate_sdof(np.zeros(10), 0.01, 1.2, 1.5)
    with pytest.raises(ValueError, match="natural_frequency_hz"):
        simulate_sdof(np.zeros(10), 0.01, -1.0, 0.3)
    with pytest.raises(ValueError, match="speed_mps"):
        paper_recording(paper_road(), speed_mps=0.0)
