"""The cars: modes, static gain, exact discretisation, closed-form responses."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.simulator.halfcar import (
    HalfCar,
    QuarterCar,
    body_mode,
    modes,
    random_car,
    simulate_car,
    simulate_lti,
    state_space,
    static_gain,
)
from app.simulator.quarter import simulate_sdof


def test_default_half_car_has_realistic_modes():
    ms = modes(HalfCar())
    names = sorted(m.name for m in ms)
    assert names == ["bounce", "front wheel hop", "pitch", "rear wheel hop"]
    bounce = body_mode(HalfCar())
    assert 1.1 <= bounce.frequency_hz <= 1.5
    assert 0.2 <= bounce.damping_ratio <= 0.35
    for m in ms:
        if "hop" in m.name:
            assert 9.0 <= m.frequency_hz <= 12.0


@pytest.mark.parametrize("seed", range(40))
def test_random_cars_lie_in_the_passenger_car_ranges(seed):
    car = random_car(np.random.default_rng(seed))
    ms = {m.name: m for m in modes(car)}
    assert set(ms) == {"bounce", "pitch", "front wheel hop", "rear wheel hop"}
    assert 1.1 <= ms["bounce"].frequency_hz <= 1.6
    assert 0.19 <= ms["bounce"].damping_ratio <= 0.35
    assert 0.9 <= ms["pitch"].frequency_hz <= 1.8
    assert 9.0 <= ms["front wheel hop"].frequency_hz <= 12.0
    assert 9.0 <= ms["rear wheel hop"].frequency_hz <= 12.0
    assert 2.4 <= car.wheelbase_m <= 3.1
    assert 0 < car.a_m < car.wheelbase_m


def test_random_cars_differ_by_seed_and_repeat_by_seed():
    assert random_car(np.random.default_rng(1)) == random_car(np.random.default_rng(1))
    assert random_car(np.random.default_rng(1)) != random_car(np.random.default_rng(2))


def test_decoupled_axles_ride_at_their_own_frequencies():
    # dynamic index 1 decouples the axles (Gillespie, Ch. 5): with little damping the
    # body modes are the ride frequencies that from_body_modes was asked for
    car = HalfCar.from_body_modes(1.2, 1.4, 0.05, dynamic_index=1.0, tyre_damping_nspm=0.0)
    body = sorted(m.frequency_hz for m in modes(car) if "hop" not in m.name)
    np.testing.assert_allclose(body, [1.2, 1.4], rtol=0.01)


def test_quarter_car_modes_are_its_parameters():
    (m,) = modes(QuarterCar(1.3, 0.4))
    np.testing.assert_allclose([m.frequency_hz, m.damping_ratio], [1.3, 0.4], rtol=1e-12)
    car = QuarterCar.from_physical(400.0, 400.0 * (2 * np.pi * 1.5) ** 2,
                                   2 * 0.3 * np.sqrt(400.0 * 400.0 * (2 * np.pi * 1.5) ** 2))
    np.testing.assert_allclose([car.natural_frequency_hz, car.damping_ratio], [1.5, 0.3])
    np.testing.assert_allclose(QuarterCar.from_wn(9.68, 0.5).wn_radps, 9.68)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_static_gain_is_one_for_any_car(seed):
    np.testing.assert_allclose(static_gain(random_car(np.random.default_rng(seed))), [1.0, 0.0],
                               atol=1e-12)


@pytest.mark.parametrize("car", [HalfCar(), QuarterCar(1.2, 0.3)], ids=["half", "quarter"])
def test_a_uniform_rise_of_the_road_lifts_the_body_by_as_much(car):
    dt = 0.001
    t = np.arange(0.0, 15.0, dt)
    rise = 0.05 * np.clip(t - 1.0, 0.0, 1.0)  # 5 cm over one second, under both axles
    motion = simulate_car(car, dt, rise, rise)
    np.testing.assert_allclose(motion.body_z_m[t > 12], 0.05, atol=1e-5)
    np.testing.assert_allclose(motion.pitch_rad[t > 12], 0.0, atol=1e-6)
    np.testing.assert_allclose(motion.body_acc_mps2[t > 12], 0.0, atol=1e-4)


def test_first_order_hold_is_exact_for_a_ramp():
    # s' = -s + u, u = t, s(0) = 0: s = t - 1 + e^-t, at any step size
    a, b = np.array([[-1.0]]), np.array([[1.0]])
    dt = 0.1
    t = np.arange(0.0, 5.0, dt)
    s = simulate_lti(a, b, t[:, None], dt, np.zeros(1))[:, 0]
    np.testing.assert_allclose(s, t - 1 + np.exp(-t), atol=1e-12)


def test_quarter_car_harmonic_response_matches_the_closed_form():
    fn, zeta, f_road, amp = 1.2, 0.3, 2.0, 0.01
    wn, w = 2 * np.pi * fn, 2 * np.pi * f_road
    dt = 0.001
    t = np.arange(0.0, 30.0, dt)
    y = amp * np.sin(w * t)
    motion = simulate_car(QuarterCar(fn, zeta), dt, y, y)
    gain = (wn**2 + 2j * zeta * wn * w) / (wn**2 - w**2 + 2j * zeta * wn * w)
    steady = amp * np.imag(gain * np.exp(1j * w * t))
    late = t > 20  # the start transient has decayed by e^-(zeta wn 20)
    np.testing.assert_allclose(motion.body_z_m[late], steady[late], atol=1e-3 * amp)
    np.testing.assert_allclose(motion.body_acc_mps2[late], -w**2 * steady[late],
                               atol=2e-3 * amp * w**2)


def test_quarter_car_agrees_with_the_papers_newmark_integration():
    dt = 0.001
    t = np.arange(0.0, 8.0, dt)
    u = np.clip((t - 1.0) / 0.45, 0.0, 1.0)
    y = 0.075 * 0.5 * (1 - np.cos(2 * np.pi * u))  # a 7.5 cm bump lasting 0.45 s
    exact = simulate_car(QuarterCar(1.18, 0.5), dt, y, y)
    x, _, xdd = simulate_sdof(y, dt, 1.18, 0.5)
    np.testing.assert_allclose(exact.body_z_m, x, atol=1e-3 * 0.075)
    np.testing.assert_allclose(exact.body_acc_mps2, xdd, atol=2e-3 * np.abs(xdd).max())


def test_front_bump_pitches_the_nose_up_then_the_rear_bump_down():
    car = HalfCar()
    dt = 0.001
    t = np.arange(0.0, 6.0, dt)
    speed = 3.0
    x_front = speed * t
    bump = lambda x: 0.05 * np.exp(-(((x - 3.0) / 0.3) ** 2))  # noqa: E731
    motion = simulate_car(car, dt, bump(x_front), bump(x_front - car.wheelbase_m))
    t_front = 3.0 / speed
    t_rear = (3.0 + car.wheelbase_m) / speed
    near_front = (t > t_front - 0.3) & (t < t_front + 0.3)
    near_rear = (t > t_rear - 0.3) & (t < t_rear + 0.3)
    assert motion.pitch_rad[near_front].max() > 0.005
    assert motion.pitch_rad[near_rear].min() < -0.005


def test_braking_dives_by_the_static_pitch_of_the_moment():
    car = HalfCar()
    dt = 0.001
    n = 20_000
    ax = np.full(n, -3.0)  # braking at 3 m/s^2 from the start, held
    road = np.zeros(n)
    motion = simulate_car(car, dt, road, road, longitudinal_acc_mps2=ax)
    # axle stiffness: spring and tyre in series
    kf = car.front_spring_npm * car.front_tyre_npm / (car.front_spring_npm + car.front_tyre_npm)
    kr = car.rear_spring_npm * car.rear_tyre_npm / (car.rear_spring_npm + car.rear_tyre_npm)
    a, b = car.a_m, car.b_m
    stiffness = np.array([[kf + kr, kf * a - kr * b], [kf * a - kr * b, kf * a * a + kr * b * b]])
    moment = car.body_mass_kg * car.pitch_arm_m * -3.0
    z, theta = np.linalg.solve(stiffness, [0.0, moment])
    assert theta < 0  # nose down
    np.testing.assert_allclose(motion.pitch_rad[-1], theta, rtol=1e-6)
    np.testing.assert_allclose(motion.body_z_m[-1], z, atol=1e-9)


def test_state_space_shapes_and_bad_cars():
    a, b = state_space(HalfCar())
    assert a.shape == (8, 8)
    assert b.shape == (8, 5)
    assert np.all(np.linalg.eigvals(a).real < 0)
    with pytest.raises(ValueError, match="body_mass_kg"):
        HalfCar(body_mass_kg=-1.0)
    with pytest.raises(ValueError, match="damping_ratio"):
        QuarterCar(1.2, 0.0)
    with pytest.raises(ValueError, match="same length"):
        simulate_car(HalfCar(), 0.001, np.zeros(10), np.zeros(11))


def test_scaled_changes_what_it_says():
    car = HalfCar()
    heavier = car.scaled(body_mass=1.2)
    assert body_mode(heavier).frequency_hz < body_mode(car).frequency_hz
    stiffer = car.scaled(stiffness=1.3)
    assert body_mode(stiffer).frequency_hz > body_mode(car).frequency_hz
    softer_damped = car.scaled(damping=0.5)
    assert body_mode(softer_damped).damping_ratio < body_mode(car).damping_ratio


@pytest.mark.parametrize("f_road", [0.8, 3.0, 10.5])
def test_half_car_harmonic_response_matches_its_transfer_function(f_road):
    # the front wheel rides a sinusoid, the rear a flat road: the steady response of
    # (z, theta) is Im(G(i w) e^{i w t}) with G = C (i w I - A)^-1 B u_hat
    car = HalfCar()
    a, b = state_space(car)
    w = 2 * np.pi * f_road
    amp = 0.005
    u_hat = np.array([1.0, 1j * w, 0.0, 0.0, 0.0]) * amp
    s_hat = np.linalg.solve(1j * w * np.eye(8) - a, b @ u_hat)
    dt = 0.001
    t = np.arange(0.0, 25.0, dt)
    motion = simulate_car(car, dt, amp * np.sin(w * t), np.zeros(t.size))
    late = t > 20
    phasor = np.exp(1j * w * t[late])
    np.testing.assert_allclose(motion.body_z_m[late], np.imag(s_hat[0] * phasor),
                               atol=2e-3 * abs(s_hat[0]) + 1e-9)
    np.testing.assert_allclose(motion.pitch_rad[late], np.imag(s_hat[1] * phasor),
                               atol=2e-3 * abs(s_hat[1]) + 1e-9)
    acc_hat = -(w**2) * s_hat[0]
    np.testing.assert_allclose(motion.body_acc_mps2[late], np.imag(acc_hat * phasor),
                               atol=3e-3 * abs(acc_hat))
