"""Roads: ISO 8608 synthesis, feature shapes, placement, the route, the tyre envelope."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import welch

from app.simulator.road import (
    BUMP_SHAPES,
    ISO8608_N0,
    POTHOLE_SHAPES,
    Feature,
    feature_positions,
    feature_profile,
    iso8608_profile,
    iso8608_psd,
    latlon_to_local,
    make_road,
    tyre_envelope,
)

EARTH_RADIUS_M = 6_371_008.8


def haversine_m(lat1, lon1, lat2, lon2):
    phi1, phi2 = np.radians(lat1), np.radians(lat2)
    h = (np.sin((phi2 - phi1) / 2) ** 2
         + np.cos(phi1) * np.cos(phi2) * np.sin(np.radians(lon2 - lon1) / 2) ** 2)
    return 2 * EARTH_RADIUS_M * np.arcsin(np.sqrt(h))


@pytest.mark.parametrize(("road_class", "gd0"), [("A", 16e-6), ("B", 64e-6), ("C", 256e-6),
                                                  ("D", 1024e-6)])
def test_iso8608_class_centres(road_class, gd0):
    np.testing.assert_allclose(iso8608_psd(ISO8608_N0, road_class), gd0, rtol=1e-12)
    # waviness 2: ten times the frequency, a hundredth of the PSD
    np.testing.assert_allclose(iso8608_psd(1.0, road_class), gd0 / 100, rtol=1e-12)


def test_iso8608_rejects_unknown_class():
    with pytest.raises(ValueError, match="road_class"):
        iso8608_profile(100.0, 0.05, "E", np.random.default_rng(0))


@pytest.mark.parametrize("road_class", ["A", "C"])
def test_iso8608_variance_matches_integral_of_gd(road_class):
    n_min, n_max = 0.01, 10.0
    z = iso8608_profile(2000.0, 0.05, road_class, np.random.default_rng(3), n_min, n_max)
    gd0 = iso8608_psd(ISO8608_N0, road_class)
    expected = gd0 * ISO8608_N0**2 * (1 / n_min - 1 / n_max)  # integral of Gd over the band
    np.testing.assert_allclose(np.var(z), expected, rtol=0.10)


def test_iso8608_psd_follows_gd_across_the_band():
    dx = 0.05
    z = iso8608_profile(5000.0, dx, "B", np.random.default_rng(11))
    n, pxx = welch(z, fs=1 / dx, nperseg=4096)
    band = (n >= 0.05) & (n <= 3.0)
    ratio = pxx[band] / iso8608_psd(n[band], "B")
    np.testing.assert_allclose(np.mean(ratio), 1.0, rtol=0.15)
    # no part of the band is far off (decades 0.05-0.5 and 0.5-3 separately)
    low, high = n[band] < 0.5, n[band] >= 0.5
    np.testing.assert_allclose(np.mean(ratio[low]), 1.0, rtol=0.25)
    np.testing.assert_allclose(np.mean(ratio[high]), 1.0, rtol=0.25)


def test_iso8608_short_road_keeps_the_low_band():
    # a 50 m road still carries the 0.01-0.02 cycles/m part of the spectrum: its
    # variance over many seeds is close to the band integral
    n_min, n_max = 0.01, 10.0
    v = [np.var(iso8608_profile(50.0, 0.05, "B", np.random.default_rng(s))) for s in range(40)]
    expected = 64e-6 * ISO8608_N0**2 * (1 / n_min - 1 / n_max)
    # a 50 m window sees a part of the longest waves as offset and trend; its
    # variance is smaller than the band's but of the same order
    assert 0.2 * expected < np.mean(v) < 1.1 * expected


@pytest.mark.parametrize("shape", BUMP_SHAPES)
def test_bump_shapes_have_their_height_and_length(shape):
    f = Feature.make("speed_bump", 10.0, 0.8, 0.07, shape)
    x = np.arange(8.0, 12.0, 0.001)
    z = feature_profile(f, x)
    np.testing.assert_allclose(z.max(), 0.07, rtol=1e-6)
    inside = z > 1e-9
    np.testing.assert_allclose(x[inside].max() - x[inside].min(), 0.8, atol=0.01)
    assert np.all(z >= 0)
    assert np.all(z[(x < f.start_m) | (x > f.end_m)] == 0)


def test_round_bump_is_a_circular_segment():
    f = Feature.make("speed_bump", 0.0, 1.0, 0.08, "round")
    x = np.linspace(-0.5, 0.5, 101)
    z = feature_profile(f, x)
    radius = (0.25 + 0.08**2) / (2 * 0.08)
    # every point lies on the circle of that radius centred below the top
    np.testing.assert_allclose(x**2 + (z - (0.08 - radius)) ** 2, radius**2, rtol=1e-9)


@pytest.mark.parametrize("shape", POTHOLE_SHAPES)
def test_potholes_are_depressions_with_steep_walls(shape):
    f = Feature.make("pothole", 5.0, 0.6, -0.05, shape)
    x = np.arange(4.0, 6.0, 0.001)
    z = feature_profile(f, x)
    np.testing.assert_allclose(z.min(), -0.05, rtol=1e-6)
    assert np.all(z <= 0)
    # steep walls: 1 cm inside the rim the pothole is already more than 1 cm deep
    assert feature_profile(f, np.array([f.start_m + 0.01]))[0] < -0.01


def test_feature_make_checks_its_arguments():
    with pytest.raises(ValueError, match="shape"):
        Feature.make("speed_bump", 1.0, 1.0, 0.05, "bowl")
    with pytest.raises(ValueError, match="height"):
        Feature.make("pothole", 1.0, 1.0, 0.05, "flat")
    with pytest.raises(ValueError, match="type"):
        Feature.make("crack", 1.0, 1.0, 0.05, "flat")


def test_make_road_is_deterministic_and_well_separated():
    a = make_road(5, length_m=1500.0, n_bumps=6, n_potholes=6)
    b = make_road(5, length_m=1500.0, n_bumps=6, n_potholes=6)
    c = make_road(6, length_m=1500.0, n_bumps=6, n_potholes=6)
    np.testing.assert_array_equal(a.elevation_m, b.elevation_m)
    assert a.features == b.features
    assert a.features != c.features
    kinds = [f.type for f in a.features]
    assert kinds.count("speed_bump") == 6
    assert kinds.count("pothole") == 6
    starts = np.array([f.start_m for f in a.features])
    ends = np.array([f.end_m for f in a.features])
    assert np.all(starts[1:] - ends[:-1] >= 25.0 - 1e-9)
    assert starts[0] >= 60.0
    assert ends[-1] <= 1500.0 - 60.0
    for f in a.features:
        if f.type == "speed_bump":
            assert 0.3 <= f.length_m <= 4.0
            assert 0.03 <= f.height_m <= 0.10
        else:
            assert 0.3 <= f.length_m <= 1.5
            assert -0.08 <= f.height_m <= -0.02


def test_make_road_is_roughness_plus_features():
    road = make_road(9, length_m=800.0, road_class="C", n_bumps=3, n_potholes=3)
    total = sum(feature_profile(f, road.distance_m) for f in road.features)
    np.testing.assert_allclose(road.elevation_m - road.background_m, total, atol=1e-12)


def test_make_road_refuses_features_that_do_not_fit():
    with pytest.raises(ValueError, match="do not fit"):
        make_road(1, length_m=300.0, n_bumps=10, n_potholes=0)


def test_route_distances_are_metres_on_the_earth():
    road = make_road(2, length_m=3000.0, n_bumps=1, n_potholes=1)
    s = np.arange(0.0, 3000.0, 1.0)
    lat, lon = road.route.position(s)
    step = haversine_m(lat[:-1], lon[:-1], lat[1:], lon[1:])
    # 1 m chords of the curve are 1 m long (a chord of a 50 m radius arc is 1e-5 m short)
    np.testing.assert_allclose(step, 1.0, atol=1e-4)
    # gentle turns: no radius under 40 m
    assert np.max(np.abs(road.route.curvature_per_m)) < 1 / 40.0
    # the road turns at all
    assert np.ptp(road.route.heading_rad) > np.radians(10)


def test_feature_positions_are_on_the_route_and_the_same_for_the_same_seed():
    a = feature_positions(make_road(4, length_m=1200.0))
    b = feature_positions(make_road(4, length_m=1200.0))
    assert a == b
    road = make_road(4, length_m=1200.0)
    for f, lat, lon in a:
        east, north = latlon_to_local(lat, lon, road.route.origin_lat, road.route.origin_lon)
        np.testing.assert_allclose(east, np.interp(f.centre_m, road.route.distance_m,
                                                   road.route.east_m), atol=1e-3)
        np.testing.assert_allclose(north, np.interp(f.centre_m, road.route.distance_m,
                                                    road.route.north_m), atol=1e-3)


def test_tyre_bridges_a_narrow_deep_pothole():
    radius, length, depth = 0.3, 0.2, 0.06  # 2 sqrt(2 R h) = 0.38 m > 0.2 m
    x = np.arange(0.0, 3.0, 0.001)
    z = feature_profile(Feature.make("pothole", 1.5, length, -depth, "flat"), x)
    env = tyre_envelope(x, z, radius)
    # the disc rests on both rims: it dips R - sqrt(R^2 - (L/2)^2)
    np.testing.assert_allclose(env.min(), -(radius - np.sqrt(radius**2 - (length / 2) ** 2)),
                               atol=5e-4)
    assert env.min() > -depth / 2


def test_tyre_reaches_the_bottom_of_a_long_pothole():
    x = np.arange(0.0, 4.0, 0.005)
    z = feature_profile(Feature.make("pothole", 2.0, 1.4, -0.04, "flat"), x)
    env = tyre_envelope(x, z, 0.3)
    np.testing.assert_allclose(env.min(), -0.04, atol=1e-9)


def test_tyre_rounds_a_step_along_its_circle():
    radius, h, dx = 0.3, 0.05, 0.001
    x = np.arange(-1.0, 1.0, dx)
    z = np.where(x >= 0, h, 0.0)
    env = tyre_envelope(x, z, radius)
    reach = np.sqrt(2 * radius * h - h**2)  # the edge touches the disc this far ahead
    d = np.linspace(0.02, reach - 0.02, 20)
    got = np.interp(-d, x, env)
    np.testing.assert_allclose(got, h + np.sqrt(radius**2 - d**2) - radius, atol=2e-4)
    np.testing.assert_allclose(np.interp(-reach - 0.02, x, env), 0.0, atol=1e-12)


def test_tyre_follows_a_gentle_wave():
    x = np.arange(0.0, 50.0, 0.01)
    z = 0.01 * np.sin(2 * np.pi * x / 10.0)  # curvature radius 250 m >> R
    env = tyre_envelope(x, z, 0.3)
    inner = (x > 1) & (x < 49)
    # the disc's lowest point lies R s^2 / 2 above the road (s the slope): < 1e-5 m here
    np.testing.assert_allclose(env[inner], z[inner], atol=1e-5)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), radius=st.floats(0.05, 0.4))
def test_tyre_envelope_is_never_below_the_road(seed, radius):
    road = make_road(seed, length_m=300.0, road_class="D", n_bumps=2, n_potholes=2, dx_m=0.01)
    env = tyre_envelope(road.distance_m, road.elevation_m, radius)
    assert np.all(env >= road.elevation_m - 1e-12)
    # and never above the road's own maximum nearby
    assert np.all(env <= np.max(road.elevation_m) + 1e-12)


def test_tyre_envelope_rejects_a_non_uniform_grid():
    x = np.array([0.0, 0.01, 0.03, 0.04])
    with pytest.raises(ValueError, match="uniform"):
        tyre_envelope(x, np.zeros(4), 0.3)
