"""The impact detector on the vertical acceleration itself: jolts in road noise and engine
vibration, the rear axle's hit, a standing car, and the half car's own wheel hop."""

import numpy as np
import pytest
from scipy import signal

from app.engine.impact import ImpactSettings, find_impacts, strength, whiten
from app.engine.orientation import VerticalSignal
from app.simulator.halfcar import HalfCar, simulate_car
from app.simulator.road import Feature, feature_profile, tyre_envelope


def _road_noise(rng, n, fs, rms=0.6):
    """Body acceleration on ordinary road: bounce at 1.2 Hz and wheel hop at 11 Hz, rms m/s^2."""
    out = np.zeros(n)
    for f0, zeta, share in ((1.2, 0.25, 0.5), (11.0, 0.25, 0.5)):
        b, a = signal.iirpeak(f0, f0 / (2 * zeta), fs=fs)
        x = signal.lfilter(b, a, rng.standard_normal(n))
        out += np.sqrt(share) * x / np.std(x)
    return rms * out / np.std(out)


def _engine(t, rng, amplitude=0.4):
    """An engine tone of 20 to 60 Hz (and its harmonic) that jumps at gear changes."""
    shifts = np.cumsum(rng.uniform(5.0, 15.0, 100))
    freq = rng.uniform(20.0, 60.0, shifts.size + 1)[np.searchsorted(shifts, t)]
    phase = 2 * np.pi * np.cumsum(freq) * (t[1] - t[0])
    return amplitude * (np.sin(phase) + 0.5 * np.sin(2 * phase + 1.0))


def _jolt(t, t_hit, amplitude, f_hz=12.0, decay=25.0):
    """A wheel-hop ring starting at ``t_hit``: what a short, sharp feature gives the body."""
    u = np.clip(t - t_hit, 0.0, None)
    return (t >= t_hit) * amplitude * np.exp(-decay * u) * np.sin(2 * np.pi * f_hz * u)


def _amplitude_for(noise, unit, fs, level, amps):
    """The amplitude of ``unit`` in ``noise`` whose strength peaks nearest ``level`` (the
    jolt lies at 30 s)."""
    s = ImpactSettings()
    peaks = [strength(noise + a * unit, fs, s)[2990:3030].max() for a in amps]
    return amps[np.argmin(np.abs(np.array(peaks) - level))]


def _to_rate(x, fs_in, fs_out):
    """The sensor's averaging over one period, at a slower rate."""
    q = int(round(fs_in / fs_out))
    m = x.size // q
    return x[: m * q].reshape(m, q).mean(axis=1)


@pytest.mark.parametrize("fs", [100.0, 50.0])
def test_jolts_in_road_noise_and_engine_vibration_are_found_with_their_peak_and_time(fs):
    rng = np.random.default_rng(11)
    fine = 200.0
    t = np.arange(0.0, 180.0, 1 / fine)
    hits = np.arange(10.0, 170.0, 16.0) + rng.uniform(-2.0, 2.0, 10)
    amplitude = rng.uniform(5.0, 9.0, hits.size)  # 5 to 10 m/s^2 peak to peak
    delay = 0.45  # the rear axle, 2.7 m behind at 6 m/s
    jolts = sum(_jolt(t, h, a) + _jolt(t, h + delay, 0.8 * a)
                for h, a in zip(hits, amplitude, strict=True))
    acc = _to_rate(_road_noise(rng, t.size, fine) + _engine(t, rng) + jolts
                   + 0.05 * rng.standard_normal(t.size), fine, fs)
    v = VerticalSignal(0.0, fs, acc, np.zeros(acc.size, bool), 0.0)
    found = find_impacts(v, rear_delay_s=delay)
    times = np.array([i.t for i in found])
    # every jolt found once, at its onset, with its rear hit folded in; nothing else (the
    # onset within 0.06 s: hit_delay_s is the half car's, whose body lags its wheel)
    assert len(found) == hits.size
    np.testing.assert_allclose(times, hits, atol=0.06)
    np.testing.assert_allclose([i.t_rear - i.t for i in found], delay, atol=0.06)
    # the peak is the time domain's |acceleration| around it: the jolt's and the noise's
    true_peak = np.array([np.max(np.abs(_jolt(t, h, a)))
                          for h, a in zip(hits, amplitude, strict=True)])
    background = np.std(acc[np.all(np.abs(np.arange(acc.size)[:, None] / fs - hits) > 2, 1)])
    np.testing.assert_allclose([i.peak_mps2 for i in found], true_peak, atol=3 * background)
    assert all(0.1 < i.duration_s < 2.0 for i in found)


def test_ordinary_road_with_a_loud_steady_engine_gives_no_impacts():
    """A tone louder than the jolts is predictable, hence whitened away; so is road noise."""
    rng = np.random.default_rng(5)
    fs = 100.0
    t = np.arange(0.0, 600.0, 1 / fs)  # 10 minutes, 3.6 km at 6 m/s
    phase = 2 * np.pi * np.cumsum(33.0 + 8.0 * np.sin(2 * np.pi * t / 200.0)) / fs
    acc = _road_noise(rng, t.size, fs) + 2.0 * np.sin(phase) + 1.0 * np.sin(2 * phase + 1)
    v = VerticalSignal(0.0, fs, acc, np.zeros(t.size, bool), 0.0)
    assert len(find_impacts(v, rear_delay_s=0.45)) <= 1  # 0.3 per km at most
    # what the whitening does to the tone: a hundredfold less power at the tone's frequency
    y = signal.sosfiltfilt(signal.butter(4, 3.0, "highpass", fs=fs, output="sos"), acc)
    e = whiten(y, fs)
    f, p_in = signal.welch(y, fs, nperseg=512)
    _, p_out = signal.welch(e, fs, nperseg=512)
    tone = np.argmax(p_in * (f > 15))
    assert p_out[tone] / np.median(p_out[(f > 3) & (f < 25)]) < 0.01 * (
        p_in[tone] / np.median(p_in[(f > 3) & (f < 25)]))


def test_the_floor_follows_the_speed_and_a_standing_car_has_no_impacts():
    """Road noise whose level follows the speed (a stop, then pulling away) makes no
    impacts when the speed is given; while standing, nothing is an impact."""
    rng = np.random.default_rng(8)
    fs = 100.0
    t = np.arange(0.0, 120.0, 1 / fs)
    speed = np.interp(t, [0, 40, 50, 70, 80, 120], [10, 10, 0, 0, 10, 10])
    acc = _road_noise(rng, t.size, fs) * np.sqrt(np.maximum(speed, 0.2) / 10)
    acc += _jolt(t, 60.0, 4.0)  # a door slammed at the traffic light
    v = VerticalSignal(0.0, fs, acc, np.zeros(t.size, bool), 0.0)
    d = strength(acc, fs, ImpactSettings(), speed_mps=speed)
    assert np.all(d[speed < 1.0] == 0.0)
    assert find_impacts(v, speed_mps=speed) == ()


def test_a_weak_pair_of_hits_a_wheelbase_apart_is_an_impact_and_a_lone_one_is_not():
    rng = np.random.default_rng(3)
    fs = 100.0
    t = np.arange(0.0, 60.0, 1 / fs)
    noise = _road_noise(rng, t.size, fs, rms=0.5)
    s = ImpactSettings()
    # scale a jolt until it stands between the pair's and the lone threshold
    unit = _jolt(t, 30.0, 1.0)
    a = _amplitude_for(noise, unit, fs, 0.5 * (s.threshold + s.pair_threshold),
                       np.linspace(0.5, 4.0, 36))
    lone = VerticalSignal(0.0, fs, noise + a * unit, np.zeros(t.size, bool), 0.0)
    pair = VerticalSignal(0.0, fs, noise + a * (unit + _jolt(t, 30.4, 1.0)),
                          np.zeros(t.size, bool), 0.0)
    assert pair_found(pair, 0.4)
    assert not pair_found(lone, 0.4)
    assert not pair_found(pair, None)  # without the delay, neither hit is strong enough


def pair_found(v, delay):
    return any(abs(i.t - 30.0) < 0.1 for i in find_impacts(v, rear_delay_s=delay))


@pytest.mark.parametrize(("kind", "sign"), [("speed_bump", 1), ("pothole", -1)])
def test_the_half_cars_wheel_hop_over_a_short_feature_and_its_first_swing(kind, sign):
    """The simulator's half car over a 6 cm metal bump or a 4 cm x 0.5 m pothole at 10 m/s:
    one impact, where the front wheel met the feature, the first swing telling which."""
    car = HalfCar()
    dx, speed, fs_sim, fs = 0.01, 10.0, 1000.0, 100.0
    x = np.arange(0.0, 400.0, dx)
    rng = np.random.default_rng(2)
    road = np.cumsum(rng.standard_normal(x.size)) * 2e-5  # a smooth random road
    length, height = (0.35, 0.06) if kind == "speed_bump" else (0.5, -0.04)
    feature = Feature.make(kind, 200.0, length, height, "flat" if sign < 0 else "round")
    env = tyre_envelope(x, road + feature_profile(feature, x), car.tyre_radius_m)
    t_sim = np.arange(0.0, 30.0, 1 / fs_sim)
    s_front = 60.0 + speed * t_sim
    motion = simulate_car(car, 1 / fs_sim, np.interp(s_front, x, env),
                          np.interp(s_front - car.wheelbase_m, x, env))
    acc = _to_rate(np.asarray(motion.body_acc_mps2), fs_sim, fs)
    acc = acc + 0.05 * rng.standard_normal(acc.size)
    v = VerticalSignal(0.0, fs, acc, np.zeros(acc.size, bool), 0.0)
    found = find_impacts(v, rear_delay_s=car.wheelbase_m / speed)
    t_front = (feature.start_m - 60.0) / speed
    assert len(found) == 1
    np.testing.assert_allclose(found[0].t, t_front, atol=0.05)
    np.testing.assert_allclose(found[0].t_rear - found[0].t, car.wheelbase_m / speed, atol=0.06)
    assert found[0].first_sign == sign


def test_a_weak_run_one_delay_ahead_of_a_lone_strong_hit_is_not_its_front_hit():
    """A pothole whose rear hit the phone hardly feels (a phone near the front axle), with
    a ripple of the road one wheelbase ahead of it, in the same run: the impact is the
    pothole's own hit, at its time, not the ripple's (the ripple is too weak to pair)."""
    rng = np.random.default_rng(4)
    fs, delay = 100.0, 0.22
    t = np.arange(0.0, 60.0, 1 / fs)
    noise = _road_noise(rng, t.size, fs, rms=0.5)
    s = ImpactSettings()
    unit = _jolt(t, 30.0, 1.0)
    ripple = _amplitude_for(noise, unit, fs, 0.5 * (s.edge + s.pair_threshold),
                            np.linspace(0.2, 3.0, 57))
    hit = 30.0 + delay
    acc = noise + ripple * unit - 8.0 * _jolt(t, hit, 1.0, decay=60.0)
    found = find_impacts(VerticalSignal(0.0, fs, acc, np.zeros(t.size, bool), 0.0),
                         rear_delay_s=delay)
    near = [i for i in found if abs(i.t - 30.1) < 0.5]
    assert len(near) == 1
    assert abs(near[0].t - hit) < 0.1  # the ripple is 0.22 s earlier
    assert np.isnan(near[0].t_rear)
