"""Whole simulated trips: the recording, the phone, the driver, the GPS, the truth."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from app.engine.recording import validate
from app.simulator.halfcar import HalfCar, QuarterCar, body_mode, random_car
from app.simulator.road import make_road
from app.simulator.trip import EARTH_RADIUS_M, G, simulate_trip, speed_profile


def haversine_m(lat1, lon1, lat2, lon2):
    phi1, phi2 = np.radians(lat1), np.radians(lat2)
    h = (np.sin((phi2 - phi1) / 2) ** 2
         + np.cos(phi1) * np.cos(phi2) * np.sin(np.radians(lon2 - lon1) / 2) ** 2)
    return 2 * EARTH_RADIUS_M * np.arcsin(np.sqrt(h))


@pytest.fixture(scope="module")
def road():
    return make_road(21, length_m=1500.0, road_class="B", n_bumps=3, n_potholes=2)


@pytest.fixture(scope="module")
def trip(road):
    return simulate_trip(road, HalfCar(), seed=4, cruise_speed_mps=6.0)


def _phone_to_car(trip):
    """The recorded specific force turned back into the car's frame with the true tilt."""
    return trip.recording.accelerometer.xyz @ trip.truth.phone_rotation.T


def test_recording_is_valid_100_hz_with_jitter_and_unix_time(trip):
    rec = trip.recording
    validate(rec)
    t = rec.accelerometer.t
    dt = np.diff(t)
    assert t[0] > 1.6e9
    np.testing.assert_allclose(np.median(dt), 0.01, atol=2e-4)
    assert dt.min() >= 0.008 - 1e-6
    assert dt.max() <= 0.012 + 1e-6
    assert np.std(dt) > 2e-4  # not uniform
    gps_dt = np.diff(rec.gps.t)
    np.testing.assert_allclose(gps_dt, 1.0, atol=1e-6)
    assert rec.vehicle.wheelbase_m is None
    assert rec.vehicle.natural_frequency_hz is None


def test_vertical_component_is_gravity_plus_body_motion(trip):
    """Undo the tilt with the true orientation: the vertical axis is G plus the truth."""
    vertical = _phone_to_car(trip)[:, 2] - G
    residual = vertical - trip.truth.vertical_acceleration_mps2
    # what remains is the noise (0.05 per axis), the engine (0.03) and second-order pitch terms
    assert abs(np.mean(residual)) < 0.01
    np.testing.assert_allclose(np.std(residual), np.hypot(0.05, 0.03 / np.sqrt(2)), rtol=0.2)


@settings(max_examples=5, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.integers(min_value=0, max_value=2**32 - 1))
def test_any_tilt_gives_the_same_specific_force_and_gravity_magnitude(road, tilt_seed):
    tilt = Rotation.random(rng=np.random.default_rng(tilt_seed))
    kwargs = {"seed": 9, "cruise_speed_mps": 4.0, "noise": 0.0, "engine_vibration_mps2": 0.0,
              "end_m": 400.0}
    flat = simulate_trip(road, HalfCar(), phone_tilt=np.eye(3), **kwargs)
    tilted = simulate_trip(road, HalfCar(), phone_tilt=tilt, **kwargs)
    xyz = tilted.recording.accelerometer.xyz
    np.testing.assert_allclose(tilt.apply(xyz), flat.recording.accelerometer.xyz, atol=1e-9)
    # at any tilt, the magnitude of the specific force is gravity's (the car's own
    # accelerations are small and average out)
    np.testing.assert_allclose(np.median(np.linalg.norm(xyz, axis=1)), G, atol=0.01)
    # and the mean direction of the specific force is the true vertical, within 1 degree
    mean = xyz.mean(axis=0)
    up_in_phone = tilt.inv().apply([0.0, 0.0, 1.0])
    cos = mean @ up_in_phone / np.linalg.norm(mean)
    assert np.degrees(np.arccos(min(cos, 1.0))) < 1.0


def test_same_road_seed_same_features_at_same_place_for_two_cars(road):
    a = simulate_trip(road, random_car(np.random.default_rng(1)), seed=1)
    b = simulate_trip(make_road(21, length_m=1500.0, road_class="B", n_bumps=3, n_potholes=2),
                      random_car(np.random.default_rng(2)), seed=2, cruise_speed_mps=3.0)
    assert len(a.truth.features) == len(b.truth.features) == 5
    for fa, fb in zip(a.truth.features, b.truth.features, strict=True):
        assert fa.feature == fb.feature
        assert (fa.lat, fa.lon) == (fb.lat, fb.lon)
    assert a.truth.wheelbase_m != b.truth.wheelbase_m
    assert not np.array_equal(a.recording.gps.lat[:10], b.recording.gps.lat[:10])


def test_gps_error_is_metres_and_drifts_slowly(trip, road):
    rec, truth = trip.recording, trip.truth
    err = np.hypot(truth.gps_error_m[:, 0], truth.gps_error_m[:, 1])
    assert err.max() < 15.0
    assert 0.5 < np.sqrt(np.mean(err**2)) < 8.0
    # slowly drifting: one second changes it by decimetres, not metres
    step = np.hypot(*np.diff(truth.gps_error_m, axis=0).T)
    assert np.percentile(step, 95) < 1.5
    # the error is what separates the fix from the phone's true position
    t_rel = rec.gps.t - truth.t_s[0]
    s_front = np.interp(t_rel, truth.t_s - truth.t_s[0], truth.front_distance_m)
    lat, lon = road.route.position(s_front - truth.phone_behind_front_axle_m)
    np.testing.assert_allclose(haversine_m(lat, lon, rec.gps.lat, rec.gps.lon), err, atol=0.5)
    assert np.all((rec.gps.accuracy >= 3.0) & (rec.gps.accuracy <= 8.0))
    speed_error = rec.gps.speed - np.interp(rec.gps.t, truth.t_s, truth.speed_mps)
    np.testing.assert_allclose(np.std(speed_error), 0.2, rtol=0.3)


def test_driver_slows_for_speed_bumps_and_cruises_elsewhere(trip):
    truth = trip.truth
    for ft in truth.features:
        if ft.feature.type == "speed_bump":
            assert 1.9 <= ft.speed_mps <= 3.1
        else:
            assert ft.speed_mps > 4.5
    assert 5.0 < np.median(truth.speed_mps) < 7.0
    s, v = speed_profile(truth.road, np.random.default_rng(0), cruise_speed_mps=6.0)
    accel = v * np.gradient(v, s)
    assert np.max(np.abs(accel)) < 1.6  # gentle: the driver's 1.2 and 0.9 m/s^2, smoothed


def test_truth_times_and_distances_are_consistent(trip):
    truth = trip.truth
    t_rel = truth.t_s - truth.t_s[0]
    for ft in truth.features:
        s_at = np.interp(ft.t_centre_s - truth.t_s[0], t_rel, truth.front_distance_m)
        np.testing.assert_allclose(s_at, ft.feature.centre_m, atol=0.05)
        np.testing.assert_allclose(ft.trip_distance_m, ft.feature.centre_m - truth.start_m)
        lag = (ft.t_rear_centre_s - ft.t_centre_s) * ft.speed_mps
        np.testing.assert_allclose(lag, truth.wheelbase_m, rtol=0.15)
    # the truth's profile is the road, shifted to the trip's distance
    i = np.searchsorted(truth.distance_m, 100.0)
    j = np.searchsorted(truth.road.distance_m, truth.start_m + truth.distance_m[i])
    np.testing.assert_allclose(truth.elevation_m[i], truth.road.elevation_m[j])
    assert np.all(truth.envelope_m >= truth.elevation_m - 1e-12)


def test_the_phone_moved_mid_trip_changes_its_gravity_direction(road):
    before, after = Rotation.from_euler("x", 80, degrees=True), Rotation.from_euler("y", -30,
                                                                                      degrees=True)
    trip = simulate_trip(road, HalfCar(), seed=3, end_m=600.0, phone_tilt=before,
                         orientation_change_at_s=40.0, orientation_after=after)
    rec = trip.recording
    t = rec.accelerometer.t - rec.accelerometer.t[0]
    for rot, part in ((before, t < 38.0), (after, t > 43.0)):
        mean = rec.accelerometer.xyz[part].mean(axis=0)
        np.testing.assert_allclose(mean / np.linalg.norm(mean),
                                   rot.inv().apply([0.0, 0.0, 1.0]), atol=0.02)
    np.testing.assert_allclose(trip.truth.phone_rotation_after, after.as_matrix())


def test_quarter_car_drives_the_same_trip_interface(road):
    car = QuarterCar(natural_frequency_hz=1.3, damping_ratio=0.35)
    trip = simulate_trip(road, car, seed=5, end_m=800.0)
    validate(trip.recording)
    assert trip.truth.wheelbase_m == 0.0
    np.testing.assert_allclose(body_mode(car).frequency_hz, 1.3, rtol=1e-9)
    for ft in trip.truth.features:
        assert ft.t_rear_centre_s == ft.t_centre_s


def test_bad_arguments_are_refused_clearly(road):
    with pytest.raises(ValueError, match="phone_tilt"):
        simulate_trip(road, HalfCar(), seed=0, phone_tilt=np.ones((3, 3)))
    with pytest.raises(ValueError, match="cruise_speed_mps"):
        simulate_trip(road, HalfCar(), seed=0, cruise_speed_mps=-1.0)
    with pytest.raises(ValueError, match="between the axles"):
        simulate_trip(road, HalfCar(), seed=0, phone_offset_m=5.0)
