"""The detection step: heights against the road on either side, lobes and rebounds, the
impacts fused with the profile, and a 3 cm pothole at 12 m/s through the whole engine."""

from dataclasses import dataclass

import numpy as np
import pytest
from scipy import signal

from app.engine import process_recording
from app.engine.detect import (
    DetectionSettings,
    baseline,
    find_anomalies,
    measure,
    resolvable_length_m,
)
from app.engine.orientation import VerticalSignal
from app.engine.results import Profile
from app.simulator import Feature, HalfCar, make_road, simulate_trip
from app.simulator.road import feature_profile, iso8608_profile
from app.simulator.scenario import score

DX = 0.05


@dataclass(frozen=True)
class _Odometry:
    """A car at constant speed from t = 0: what find_anomalies reads of an odometry."""

    speed_mps: float

    def at(self, t):
        t = np.asarray(t, dtype=float)
        return {"distance_m": self.speed_mps * t, "speed_mps": np.full(t.shape, self.speed_mps),
                "accuracy_m": np.full(t.shape, 4.0)}

    def value(self, name, t):
        return self.at(t)[name]

    def time_at_distance(self, s):
        return np.asarray(s, dtype=float) / self.speed_mps


def _profile(elevation, speed):
    s = np.arange(elevation.size) * DX
    n = s.size
    return Profile(distance_m=s, elevation_m=elevation, lat=45 + s / 111_195, lon=np.zeros(n),
                   t=s / speed, speed_mps=np.full(n, speed), displacement_m=elevation,
                   smnd_m=elevation)


def _jolt(t, t_hit, amplitude, f_hz=12.0, decay=25.0):
    """A wheel-hop ring from ``t_hit``, starting up (a bump) or down (a pothole, negative)."""
    u = np.clip(t - t_hit, 0.0, None)
    return (t >= t_hit) * amplitude * np.exp(-decay * u) * np.sin(2 * np.pi * f_hz * u)


def _vertical(duration_s, hits, rng, fs=100.0, noise=0.3):
    """Vertical acceleration with road noise and a jolt (time, amplitude) per hit."""
    t = np.arange(0.0, duration_s, 1 / fs)
    acc = noise * rng.standard_normal(t.size)
    for t_hit, amplitude in hits:
        acc += _jolt(t, t_hit, amplitude)
    return [VerticalSignal(0.0, fs, acc, np.zeros(t.size, bool), 0.0)]


def _rough_road(length_m, road_class, seed, drift_m=60.0):
    """An ISO 8608 road as the engine's profile has it: waves longer than the drift
    high-pass keeps (about 60 m at 5 m/s and 0.08 Hz) removed."""
    road = iso8608_profile(length_m, DX, road_class, np.random.default_rng(seed))
    sos = signal.butter(2, 1 / drift_m, "highpass", fs=1 / DX, output="sos")
    return signal.sosfiltfilt(sos, road)


def test_long_humps_are_measured_against_the_road_on_either_side():
    """A 6.7 m speed table, a 4.7 m hump and an 8 m table on class B and C roads keep their
    heights (median error under 1 cm; the road's own waves under a table move it by a
    centimetre or two); the moving median alone, dragged up by the tables, reports far less."""
    features = [Feature.make("speed_bump", 100.0, 6.7, 0.08, "flat-top"),
                Feature.make("speed_bump", 180.0, 4.7, 0.075, "sinusoidal"),
                Feature.make("speed_bump", 260.0, 8.0, 0.09, "flat-top")]
    errors = []
    for road_class, seed in [(c, k) for c in "BC" for k in (1, 2, 3)]:
        road = _rough_road(360.0, road_class, seed)
        s = np.arange(road.size) * DX
        elevation = road + sum(feature_profile(f, s) for f in features)
        found = find_anomalies(_profile(elevation, 5.0), np.ones(s.size, bool), [],
                               _Odometry(5.0), echo_lag_m=None, front_offset_m=0.0)
        assert len(found) == len(features)
        for a, f in zip(found, features, strict=True):
            assert a.type == "speed_bump"
            assert abs(a.centre_m - f.centre_m) < 0.5
            assert a.detected_by == "profile"
            assert a.height_resolved
            # (a raised cosine is 21 % longer than its width at a fifth of its height
            # times length_factor, which is fitted on the simulator's mix of shapes)
            np.testing.assert_allclose(a.length_m, f.length_m, rtol=0.25)
            errors.append(a.height_m - f.height_m)
            if road_class == "B":
                np.testing.assert_allclose(a.height_m, f.height_m, atol=0.02)
            # what the moving median alone gives the tables
            i = int(round(f.centre_m / DX))
            naive = (elevation - baseline(elevation, DX))[i - 20: i + 21].max()
            assert f.length_m < 6.0 or naive < 0.75 * a.height_m
    assert np.median(np.abs(errors)) < 0.01


def test_measure_settles_on_the_feature_from_a_narrow_start():
    x = np.zeros(2000)
    s = np.arange(x.size) * DX
    x += 0.07 * np.clip((2.35 - np.abs(s - 50.0)) / 1.2, 0.0, 1.0)  # a 4.7 m trapezoid
    lo, peak, hi, h = measure(x, 990, 1010, 1.0, DX)
    np.testing.assert_allclose(h, 0.07, atol=1e-9)
    np.testing.assert_allclose([lo * DX, hi * DX], [47.9, 52.1], atol=0.06)


def test_a_rebound_and_a_residual_echo_are_no_anomalies_of_their_own():
    """A pothole, its rebound 1.5 m on and a residual echo of the rear axle 5.5 m on:
    one anomaly. The same weaker excursion with an impact of its own is a feature."""
    rng = np.random.default_rng(4)
    s = np.arange(0.0, 200.0, DX)
    bump = lambda c, h, w: h * np.exp(-(((s - c) / w) ** 2))  # noqa: E731
    elevation = (0.002 * rng.standard_normal(s.size) + bump(80.0, -0.06, 0.35)
                 + bump(81.5, 0.035, 0.5) + bump(85.5, -0.028, 0.4))
    profile = _profile(elevation, 6.0)
    usable = np.ones(s.size, bool)
    calm = _vertical(34.0, [(80.0 / 6.0, -6.0), ((80.0 + 2.7) / 6.0, -5.0)], rng)
    found = find_anomalies(profile, usable, calm, _Odometry(6.0), echo_lag_m=2.7,
                           front_offset_m=0.0)
    assert [(a.type, round(a.centre_m)) for a in found] == [("pothole", 80)]
    assert found[0].detected_by == "both"
    # an impact at the weaker excursion 5.5 m on (not the rear axle's, 2.7 m on) makes it one
    hit = _vertical(34.0, [(80.0 / 6.0, -6.0), ((80.0 + 2.7) / 6.0, -5.0), (85.3 / 6.0, -6.0),
                           ((85.3 + 2.7) / 6.0, -5.0)], rng)
    found = find_anomalies(profile, usable, hit, _Odometry(6.0), echo_lag_m=2.7,
                           front_offset_m=0.0)
    assert [(a.type, round(a.centre_m)) for a in found] == [("pothole", 80), ("pothole", 86)]


@pytest.mark.parametrize("lag", [2.6, None])
def test_a_short_sharp_bump_the_profile_misses_is_one_impact_anomaly(lag):
    """A metal bump felt as a jolt by both axles, barely in the profile: one anomaly, at
    the front wheel's hit, with its jolt as severity and its height not resolved."""
    rng = np.random.default_rng(6)
    speed = 15.0
    s = np.arange(0.0, 400.0, DX)
    elevation = 0.002 * rng.standard_normal(s.size) + 0.006 * np.exp(-(((s - 200.1) / 0.15) ** 2))
    hits = [(200.0 / speed, 8.0), ((200.0 + 2.6) / speed, 7.0)]
    found = find_anomalies(_profile(elevation, speed), np.ones(s.size, bool),
                           _vertical(400.0 / speed, hits, rng), _Odometry(speed),
                           echo_lag_m=lag, front_offset_m=0.0)
    assert len(found) == 1
    a = found[0]
    assert a.detected_by == "impact"
    assert a.type == "speed_bump"
    assert not a.height_resolved
    assert a.start_m == pytest.approx(200.0, abs=1.0)
    assert a.height_m > 0
    assert a.start_m < a.centre_m < a.end_m
    peak = np.max(np.abs(_jolt(np.arange(0, 30, 0.01), 200.0 / speed, 8.0)))
    np.testing.assert_allclose(a.severity_mps2, peak, atol=1.0)


def test_every_anomaly_gets_the_peak_acceleration_felt_around_it():
    rng = np.random.default_rng(9)
    s = np.arange(0.0, 300.0, DX)
    elevation = 0.002 * rng.standard_normal(s.size)
    for c, h in ((80.0, 0.06), (200.0, -0.05)):
        elevation += h * np.exp(-(((s - c) / 0.5) ** 2))
    vertical = _vertical(60.0, [(80.0 / 5.0, 3.0), (200.0 / 5.0 + 0.55, 4.0)], rng)
    found = find_anomalies(_profile(elevation, 5.0), np.ones(s.size, bool), vertical,
                           _Odometry(5.0), echo_lag_m=2.7, front_offset_m=0.0)
    assert [a.type for a in found] == ["speed_bump", "pothole"]
    acc, t = vertical[0].acc, vertical[0].t
    for a in found:
        near = (t > a.t - 1.5) & (t < a.t + 1.5)
        assert np.isfinite(a.severity_mps2)
        assert 0.8 * np.max(np.abs(acc[near])) <= a.severity_mps2 <= np.max(np.abs(acc[near]))


def test_the_resolvable_length_follows_the_speed_and_the_rate():
    s = DetectionSettings()
    assert resolvable_length_m(2.0, 100.0) == s.contact_patch_m
    assert resolvable_length_m(12.0, 100.0) == pytest.approx(12.0 * s.min_resolved_s)
    assert resolvable_length_m(12.0, 50.0) == pytest.approx(12.0 * s.min_resolved_samples / 50)


def test_potholes_of_3_cm_and_0_6_m_at_12_mps_through_the_engine():
    """Issue 7's held-out misses: potholes of 3 to 3.5 cm and 0.6 to 0.8 m at 9 to 12 m/s."""
    road = make_road(31, 700.0, "B", 0, 4, pothole_depth_m=(0.03, 0.032),
                     pothole_length_m=(0.6, 0.65), min_separation_m=80.0)
    trip = simulate_trip(road, HalfCar(), seed=31, cruise_speed_mps=12.0,
                         slow_speed_mps=(12.0, 12.0), speed_variation=0.02)
    result = process_recording(trip.recording)
    sc = score(trip, result.anomalies)
    assert all(m.detected is not None for m in sc.matches)
    assert not sc.false_positives
    for m in sc.matches:
        assert m.detected.detected_by in ("impact", "both")
        assert m.detected.severity_mps2 > 2.0


def test_a_shape_the_car_did_not_feel_is_no_anomaly():
    """A profile-only bump must come with the jolt its shape implies at its speed
    (h (2 pi v / L)^2 / 2): 8.8 cm over 3.4 m at 5.6 m/s implies 4.9 m/s^2."""
    from app.engine.detect import _felt
    from app.engine.results import Anomaly

    def bump(severity, speed=5.6, by="profile"):
        return Anomaly(type="speed_bump", height_m=0.088, length_m=3.36, start_m=0.0,
                       end_m=3.36, centre_m=1.7, lat=0.0, lon=0.0, start_lat=0.0,
                       start_lon=0.0, end_lat=0.0, end_lon=0.0, speed_mps=speed,
                       confidence=0.9, t=0.0, severity_mps2=severity, detected_by=by)

    s = DetectionSettings()
    assert not _felt(bump(0.65), s)  # a phone rocking in a pocket: seen, not felt
    assert _felt(bump(3.0), s)
    assert _felt(bump(0.65, speed=2.0), s)  # at a crawl a hump is barely felt: kept
    assert _felt(bump(0.65, by="both"), s)  # an impact was felt there
    assert _felt(bump(float("nan")), s)  # nothing measured: nothing to hold against it


def test_a_feature_longer_than_any_table_must_rise_like_one():
    """Over 8.4 m only a speed table, measured long, is a feature: it must rise 6 cm.
    A wave of 4.6 cm measured 9.8 m long (the road's, or a pocket's rocking) is none;
    an 8 cm excursion as long (an 8 m table the profile lengthened) is a speed bump."""
    rng = np.random.default_rng(12)
    s = np.arange(0.0, 400.0, DX)
    u = lambda c, length: np.clip((s - c) / length, -0.5, 0.5)  # noqa: E731
    wave = lambda c, length, h: h * 0.5 * (1 + np.cos(2 * np.pi * u(c, length)))  # noqa: E731
    for height, expected in [(0.046, []), (0.08, ["speed_bump"])]:
        elevation = 0.001 * rng.standard_normal(s.size) + wave(200.0, 13.0, height)
        found = find_anomalies(_profile(elevation, 8.0), np.ones(s.size, bool), [],
                               _Odometry(8.0), echo_lag_m=None, front_offset_m=0.0)
        assert [a.type for a in found] == expected
        assert all(a.length_m > 8.4 for a in found)


def test_both_axles_hitting_softly_is_a_feature_one_soft_hit_is_not():
    """A pocket's cushion takes most of a pothole's jolt away: 1.5 m/s^2, under the
    2 m/s^2 an impact alone needs. Hit by both axles a wheelbase apart, well above the
    quiet road's floor, it is a feature; the same soft hit once is not."""
    rng = np.random.default_rng(8)
    speed = 12.0
    s = np.arange(0.0, 400.0, DX)
    elevation = 0.001 * rng.standard_normal(s.size) - 0.01 * np.exp(-(((s - 200.2) / 0.2) ** 2))
    usable = np.ones(s.size, bool)
    both = _vertical(400.0 / speed, [(200.0 / speed, -1.5), ((200.0 + 2.7) / speed, -1.4)],
                     rng, noise=0.05)
    found = find_anomalies(_profile(elevation, speed), usable, both, _Odometry(speed),
                           echo_lag_m=2.7, front_offset_m=0.0)
    assert [(a.type, a.detected_by) for a in found] in ([("pothole", "impact")],
                                                        [("pothole", "both")])
    assert found[0].severity_mps2 < DetectionSettings().min_jolt_mps2
    once = _vertical(400.0 / speed, [(200.0 / speed, -1.5)], rng, noise=0.05)
    flat = 0.001 * rng.standard_normal(s.size)
    assert find_anomalies(_profile(flat, speed), usable, once, _Odometry(speed),
                          echo_lag_m=2.7, front_offset_m=0.0) == ()


def test_an_impact_whose_first_swing_the_profile_plainly_contradicts_takes_the_profile():
    """A cushion smooths a wheel's drop into a hole away, so the far edge's hit comes
    first and swings up; where the profile shows a dip several times the rise near the
    impact, the anomaly is a pothole."""
    rng = np.random.default_rng(3)
    speed = 12.0
    s = np.arange(0.0, 400.0, DX)
    dip = lambda c, h: h * np.exp(-(((s - c) / 0.2) ** 2))  # noqa: E731
    hits = [(200.0 / speed, 6.0), ((200.0 + 2.7) / speed, 5.0)]  # first swings up
    for profile_shape, expected in [(dip(200.4, -0.012) + dip(201.0, 0.002), "pothole"),
                                    (dip(200.4, -0.004) + dip(201.0, 0.004), "speed_bump")]:
        elevation = 0.0005 * rng.standard_normal(s.size) + profile_shape
        found = find_anomalies(_profile(elevation, speed), np.ones(s.size, bool),
                               _vertical(400.0 / speed, hits, rng), _Odometry(speed),
                               echo_lag_m=2.7, front_offset_m=0.0)
        assert [a.type for a in found] == [expected]
