"""Odometry: distance and position that a real phone's GPS cannot fool.

The synthetic drives here have a known trajectory; their GPS error is a
first-order Gauss-Markov process (2.5 m per axis, 60 s correlation, as the
project's simulator draws it) plus 0.7 m of white noise, and their Doppler speed
carries 0.2 m/s of white noise.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass

import numpy as np
import pytest

from app.engine.odometry import (
    EARTH_RADIUS_M,
    OdometrySettings,
    distance_grid,
    haversine_m,
    odometry,
)
from app.engine.recording import Gps
from app.importers import load_path

LAT0, LON0 = 47.68, 17.68
#: the drive as (duration s, acceleration m/s^2, yaw rate rad/s), from standing
DRIVE = (
    (10, 1.2, 0.0),  # 0-10 s: to 12 m/s
    (30, 0.0, 0.0),
    (8, 0.0, np.pi / 16),  # 40-48 s: a right turn of 90 degrees at 12 m/s
    (22, 0.0, 0.0),
    (6, -1.0, 0.0),  # 70-76 s: braking to 6 m/s
    (4, 0.0, 0.0),
    (10, 0.0, -np.pi / 20),  # 80-90 s: a left turn of 90 degrees at 6 m/s
    (5, 0.0, 0.0),
    (8, 1.0, 0.0),  # 95-103 s: to 14 m/s
    (117, 0.0, 0.0),
    (14, -1.0, 0.0),  # 220-234 s: to a stop
    (20, 0.0, 0.0),  # 234-254 s: standing
    (10, 1.0, 0.0),  # 254-264 s: to 10 m/s
    (36, 0.0, 0.0),
)


@dataclass
class Truth:
    t: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    speed: np.ndarray
    heading: np.ndarray
    distance: np.ndarray

    def at(self, t):
        return {name: np.interp(t, self.t, getattr(self, name))
                for name in ("lat", "lon", "speed", "heading", "distance")}


def _truth(drive=DRIVE, dt=0.01) -> Truth:
    acc = np.concatenate([np.full(int(round(d / dt)), a) for d, a, _ in drive])
    yaw = np.concatenate([np.full(int(round(d / dt)), w) for d, _, w in drive])
    t = np.arange(acc.size + 1) * dt
    speed = np.concatenate(([0.0], np.cumsum(acc) * dt))
    heading = np.concatenate(([0.0], np.cumsum(yaw) * dt))
    step = np.concatenate(([0.0], 0.5 * (speed[1:] + speed[:-1]) * dt))
    ve, vn = speed * np.sin(heading), speed * np.cos(heading)
    e = np.concatenate(([0.0], np.cumsum(0.5 * (ve[1:] + ve[:-1]) * dt)))
    n = np.concatenate(([0.0], np.cumsum(0.5 * (vn[1:] + vn[:-1]) * dt)))
    lat = LAT0 + np.degrees(n / EARTH_RADIUS_M)
    lon = LON0 + np.degrees(e / (EARTH_RADIUS_M * np.cos(np.radians(LAT0))))
    return Truth(t, lat, lon, speed, heading, np.cumsum(step))


def _offset(lat, lon, east_m, north_m):
    return (lat + np.degrees(north_m / EARTH_RADIUS_M),
            lon + np.degrees(east_m / (EARTH_RADIUS_M * np.cos(np.radians(LAT0)))))


def _clean_fixes(truth: Truth, seed: int, bearing: bool = False) -> dict[str, np.ndarray]:
    """1 Hz fixes with drifting position error, their accuracy and a noisy Doppler speed."""
    rng = np.random.default_rng(seed)
    n = int(truth.t[-1] - 0.3) + 1
    t = 0.3 + np.arange(n) + rng.normal(0.0, 0.02, n)
    t = t[t < truth.t[-1]]
    rho = np.exp(-1.0 / 60.0)
    err = np.empty((t.size, 2))
    err[0] = rng.normal(0.0, 2.5, 2)
    for k in range(1, t.size):
        err[k] = rho * err[k - 1] + rng.normal(0.0, 2.5 * np.sqrt(1 - rho**2), 2)
    err += rng.normal(0.0, 0.7, err.shape)
    at = truth.at(t)
    lat, lon = _offset(at["lat"], at["lon"], err[:, 0], err[:, 1])
    speed = np.maximum(at["speed"] + rng.normal(0.0, 0.2, t.size), 0.0)
    out = {"t": t, "lat": lat, "lon": lon, "speed": speed,
           "accuracy": np.round(5.5 + 2.0 * np.sin(2 * np.pi * t / 200.0), 1)}
    if bearing:
        b = np.degrees(at["heading"] + np.radians(rng.normal(0.0, 2.0, t.size))) % 360
        out["bearing"] = np.where(at["speed"] > 2.0, b, np.nan)
    return out


def _gps(fixes: dict[str, np.ndarray]) -> Gps:
    return Gps(fixes["t"], fixes["lat"], fixes["lon"], fixes["speed"], fixes["accuracy"],
               fixes.get("bearing"))


def _rows(fixes):
    return [dict(zip(fixes, values, strict=True)) for values in zip(*fixes.values(), strict=True)]


def _columns(rows):
    return {name: np.array([r[name] for r in rows], dtype=float) for name in rows[0]}


#: where the faults lie in the faulty drive (s)
NETWORK = (120.0, 127.0)
GAP = (180.0, 200.0)
STANDING = (234.0, 254.0)


def _faulty_fixes(truth: Truth, seed: int):
    """The clean fixes with what real phones add: a first fix 1.2 km off, 7 network fixes
    jumping 140 to 1,000 m away and back, 3 stale and 2 duplicated fixes, one late fix
    and a 20 s gap."""
    rows = _rows(_clean_fixes(truth, seed))
    lat, lon = _offset(rows[0]["lat"], rows[0]["lon"], 900.0, -800.0)
    rows[0].update(lat=lat, lon=lon, accuracy=1500.0, speed=np.nan)
    jumps = iter((140.0, 300.0, 500.0, 700.0, 1000.0, 700.0, 300.0))
    out = []
    for k, r in enumerate(rows):
        if GAP[0] <= r["t"] < GAP[1]:
            continue
        if NETWORK[0] <= r["t"] < NETWORK[1]:
            d = next(jumps) / np.sqrt(2.0)
            lat, lon = _offset(r["lat"], r["lon"], d, d)
            r = dict(r, lat=lat, lon=lon, speed=np.nan, accuracy=65.0)
        if k in (60, 150, 270):  # the phone gives the last position again
            r = dict(r, lat=out[-1]["lat"], lon=out[-1]["lon"])
        out.append(r)
        if k in (30, 210):  # the same fix twice
            out.append(dict(r))
        if k == 100:  # a fix that arrives after two later ones
            out.append(dict(rows[98]))
    return _columns(out)


@pytest.fixture(scope="module")
def truth() -> Truth:
    return _truth()


@pytest.fixture(scope="module")
def faulty(truth):
    fixes = _faulty_fixes(truth, seed=11)
    return fixes, odometry(_gps(fixes), t_start=0.0, t_end=truth.t[-1])


# ---------------------------------------------------------------------------
# the real export


@pytest.fixture(scope="module")
def real(real_city_drive):
    gps = load_path(real_city_drive).recording.gps
    return gps, odometry(gps, t_start=float(gps.t[0]), t_end=float(gps.t[-1]))


def _doppler_integral(gps, t0=None, t1=None):
    """The integral of the GPS's own speed, linear between the fixes that have one."""
    ok = np.isfinite(gps.speed)
    if t0 is None:
        return float(np.trapezoid(gps.speed[ok], gps.t[ok]))
    t = np.linspace(t0, t1, 10_000)
    return float(np.trapezoid(np.interp(t, gps.t[ok], gps.speed[ok]), t))


def test_real_drive_distance_is_the_doppler_integral(real):
    gps, odo = real
    reference = _doppler_integral(gps)  # about 3,980 m; integrating the jumps gave 5,764 m
    assert 3900 < reference < 4050
    np.testing.assert_allclose(odo.distance_m[-1], reference, rtol=0.03)
    assert odo.source == "gps-doppler"
    assert np.all(np.diff(odo.distance_m) > 0)


def test_real_drive_first_fix_and_network_jumps_are_left_out(real):
    gps, odo = real
    status = odo.fix_status
    assert status.size == gps.t.size
    assert odo.rejected_by_kind["first"] == 1
    assert status[0] == "first"
    fused = odo.at(gps.t)
    off = haversine_m(gps.lat, gps.lon, fused["lat"], fused["lon"])
    assert off[0] > 1000.0  # the first fix, 1.1 km off, claiming 2,017 m
    # network fall-backs: no speed, 65 m; every one is left out, and the track did not follow
    network = ~np.isfinite(gps.speed) & (gps.accuracy >= 60) & (gps.accuracy <= 70)
    assert network.sum() >= 1
    assert odo.rejected_by_kind["network"] == int(network.sum())
    assert np.all(status[network] == "network")
    assert np.all(off[network] > 140.0)
    assert odo.fixes_used + odo.fixes_rejected == gps.t.size
    assert any("first fix 1.1 km off" in w for w in odo.warnings)


def test_real_drive_gps_detour_is_untrusted_but_its_speed_still_counts(real):
    """From 158 s to 204 s the receiver followed a false track 430 to 650 m away while
    claiming 6 to 16 m: the fixes before it and after it meet at the same corner, and
    the drive after it retraces the streets before it. Its positions are left out,
    its Doppler speeds still carry the distance, and the stretch is not trusted."""
    gps, odo = real
    t0 = gps.t[0]
    detour = (gps.t > t0 + 159) & (gps.t < t0 + 201) & (odo.fix_status == "jump")
    assert detour.sum() >= 30
    inside = (odo.t > t0 + 159) & (odo.t < t0 + 203)
    assert not odo.trusted[inside].any()
    a, b = np.interp([t0 + 158.0, t0 + 203.7], odo.t, odo.distance_m)
    np.testing.assert_allclose(b - a, _doppler_integral(gps, t0 + 158.0, t0 + 203.7), rtol=0.03)
    # the rest is trusted but for the 2 s jump at 49-51 s and the edges of the fixes
    assert odo.trusted.mean() > 0.85
    runs = [(odo.t[i] - t0, odo.t[j - 1] - t0) for i, j in
            zip(*np.flatnonzero(np.diff(np.r_[0, ~odo.trusted, 0]) != 0).reshape(-1, 2).T,
                strict=True)]
    long_runs = [r for r in runs if r[1] - r[0] > 1.0]
    assert len(long_runs) == 2
    np.testing.assert_allclose(long_runs[0], (49.2, 51.1), atol=0.3)
    np.testing.assert_allclose(long_runs[1], (158.0, 203.7), atol=0.3)


# ---------------------------------------------------------------------------
# a synthetic drive with what real phones give


def test_faulty_gps_distance_matches_the_truth(truth, faulty):
    fixes, odo = faulty
    # the Doppler noise (0.2 m/s at 1 Hz) integrates to about 3.5 m over 300 s; the gap and
    # the network stretch are driven at constant speed, so straight-line bridging is exact:
    # 16 m (0.5 %) is four and a half sigma
    np.testing.assert_allclose(odo.distance_m[-1], truth.distance[-1], atol=16.0)
    at = truth.at(odo.t)
    assert np.max(np.abs(odo.distance_m - at["distance"])) < 16.0
    assert odo.source == "gps-doppler"


def test_faulty_gps_rejections_are_counted_by_kind(faulty):
    fixes, odo = faulty
    assert odo.rejected_by_kind == {"first": 1, "network": 7, "repeated": 5, "late": 1}
    assert odo.fixes_rejected == 14
    assert odo.fixes_used == fixes["t"].size - 14
    assert odo.warnings[0] == ("14 GPS fixes were left out: 1 first fix 1.2 km off, 7 network "
                               "fixes that jumped up to 1.0 km, 5 repeated fixes, 1 late fix "
                               "(out of order).")
    late = np.flatnonzero(odo.fix_status == "late")
    assert late.size == 1
    assert fixes["t"][late[0]] < fixes["t"][late[0] - 1]


def test_faulty_gps_positions_are_within_metres_of_the_truth(truth, faulty):
    fixes, odo = faulty
    clean = _clean_fixes(truth, seed=11)
    away = (clean["t"] > 3.0) & ~((clean["t"] > NETWORK[0] - 3) & (clean["t"] < NETWORK[1] + 3))
    away &= ~((clean["t"] > GAP[0] - 3) & (clean["t"] < GAP[1] + 3))
    t = clean["t"][away]
    true, fused = truth.at(t), odo.at(t)
    err_fused = haversine_m(fused["lat"], fused["lon"], true["lat"], true["lon"])
    err_raw = haversine_m(clean["lat"][away], clean["lon"][away], true["lat"], true["lon"])
    # the drifting part of the GPS error cannot be removed; the fused track is no worse than
    # the fixes themselves, and within a few metres (the drift's 2.5 m per axis reaches
    # 9.3 m at the 99.9th percentile)
    assert np.percentile(err_fused, 95) <= np.percentile(err_raw, 95)
    assert err_fused.max() < 10.0


def test_faulty_gps_is_untrusted_on_the_long_gap_only(faulty):
    fixes, odo = faulty
    before = fixes["t"][fixes["t"] < GAP[0]].max()
    after = fixes["t"][fixes["t"] > GAP[1]].min()
    in_gap = (odo.t > before) & (odo.t < after)
    assert not odo.trusted[in_gap].any()
    assert odo.trusted[(odo.t < before) | (odo.t > after)].all()
    assert not odo.trusted_at(np.array([190.0]))[0]
    assert odo.trusted_at(np.array([100.0, 123.0, 240.0])).all()  # incl. network and standing
    assert any("from 179 s to 200 s could not be trusted (no GPS fix for 21 s)" in w
               for w in odo.warnings)
    assert odo.untrusted_distance_m == pytest.approx(14.0 * (after - before), rel=0.02)


def test_standing_still_gives_no_distance(faulty):
    _, odo = faulty
    standing = (odo.t > STANDING[0] + 1) & (odo.t < STANDING[1] - 1)
    assert np.ptp(odo.distance_m[standing]) < 0.01
    assert np.all(odo.speed_mps[standing] == 0.0)
    assert np.all(np.diff(odo.distance_m) > 0)  # still strictly increasing


def test_heading_and_the_cars_own_acceleration(truth, faulty):
    _, odo = faulty
    t = odo.t
    true = truth.at(t)
    moving = (true["speed"] > 2.0) & odo.trusted
    dh = np.angle(np.exp(1j * (odo.heading_rad - true["heading"])))
    assert np.degrees(np.percentile(np.abs(dh[moving]), 95)) < 5.0
    # within 0.5 m/s^2 (the turns, from positions) and 0.2 m/s^2 (braking, from the Doppler
    # speed): the worst of 40 other seeds was 0.39 and 0.12
    right = (t > 42) & (t < 46)
    left = (t > 82) & (t < 88)
    braking = (t > 71) & (t < 75)
    np.testing.assert_allclose(np.median(odo.across_accel_mps2[right]), 12 * np.pi / 16, atol=0.5)
    np.testing.assert_allclose(np.median(odo.across_accel_mps2[left]), -6 * np.pi / 20, atol=0.5)
    np.testing.assert_allclose(np.median(odo.along_accel_mps2[braking]), -1.0, atol=0.2)
    cruising = (t > 110) & (t < 118)
    assert np.all(np.abs(odo.along_accel_mps2[cruising]) < 0.8)  # 40 other seeds: under 0.6
    assert np.all(np.abs(odo.across_accel_mps2[cruising]) < 0.8)


# ---------------------------------------------------------------------------
# clean GPS, and other faults one at a time


@pytest.mark.parametrize("bearing", [False, True])
def test_clean_gps_matches_the_doppler_integral(truth, bearing):
    fixes = _clean_fixes(truth, seed=21, bearing=bearing)
    t0, t1 = fixes["t"][0], fixes["t"][-1]
    odo = odometry(_gps(fixes), t_start=t0, t_end=t1)
    np.testing.assert_allclose(odo.distance_m[-1], np.trapezoid(fixes["speed"], fixes["t"]),
                               rtol=0.002)
    assert odo.trusted.all()
    assert odo.fixes_rejected == 0
    assert odo.warnings == ()
    assert odo.source == "gps-doppler"


def test_a_gps_detour_is_left_out_and_its_speed_kept(truth):
    """For 30 s the receiver follows a track 420 m off, claiming 8 m, then comes back."""
    fixes = _clean_fixes(truth, seed=31)
    detour = (fixes["t"] >= 140.0) & (fixes["t"] < 170.0)
    fixes["lat"][detour], fixes["lon"][detour] = _offset(fixes["lat"][detour],
                                                         fixes["lon"][detour], 300.0, 300.0)
    fixes["accuracy"][detour] = 8.0
    odo = odometry(_gps(fixes), t_start=0.0, t_end=truth.t[-1])
    assert odo.rejected_by_kind == {"jump": int(detour.sum())}
    np.testing.assert_allclose(odo.distance_m[-1], truth.distance[-1], atol=16.0)
    inside = (odo.t > 140.0) & (odo.t < 169.0)
    assert not odo.trusted[inside].any()
    assert odo.trusted[(odo.t < 139.0) | (odo.t > 171.0)].all()
    back = truth.at(np.array([175.0, 200.0]))
    fused = odo.at(np.array([175.0, 200.0]))
    assert np.all(haversine_m(fused["lat"], fused["lon"], back["lat"], back["lon"]) < 8.0)


def test_a_track_that_jumps_for_good_restarts(truth):
    """The first 60 s follow a track 500 m off; then the receiver settles on the true one."""
    fixes = _clean_fixes(truth, seed=41)
    early = fixes["t"] < 60.0
    fixes["lat"][early], fixes["lon"][early] = _offset(fixes["lat"][early],
                                                       fixes["lon"][early], -400.0, 300.0)
    odo = odometry(_gps(fixes), t_start=0.0, t_end=truth.t[-1])
    assert odo.fixes_rejected == 0  # both tracks are used, each on its own
    assert any(re.match(r"The GPS track jumped (49|50|51)0 m at 60 s", w) for w in odo.warnings)
    jump = (odo.t > 59.5) & (odo.t < 60.2)
    assert not odo.trusted[jump].any()
    assert odo.trusted[(odo.t < 59.0) | (odo.t > 61.0)].all()
    np.testing.assert_allclose(odo.distance_m[-1], truth.distance[-1], atol=16.0)
    later = np.array([80.0, 150.0, 280.0])
    true, fused = truth.at(later), odo.at(later)
    assert np.all(haversine_m(fused["lat"], fused["lon"], true["lat"], true["lon"]) < 8.0)


def test_a_long_network_fallback_is_untrusted(truth):
    fixes = _clean_fixes(truth, seed=51)
    network = (fixes["t"] >= 150.0) & (fixes["t"] < 170.0)
    fixes["lat"][network], fixes["lon"][network] = _offset(fixes["lat"][network],
                                                           fixes["lon"][network], 200.0, 0.0)
    fixes["speed"][network] = np.nan
    fixes["accuracy"][network] = 65.0
    odo = odometry(_gps(fixes), t_start=0.0, t_end=truth.t[-1])
    assert odo.rejected_by_kind == {"network": int(network.sum())}
    assert not odo.trusted[(odo.t > 150.0) & (odo.t < 169.5)].any()
    assert any("(only network fixes, no GPS fix with a speed)" in w for w in odo.warnings)
    # the speed on either side (14 m/s both) bridges the distance
    np.testing.assert_allclose(odo.distance_m[-1], truth.distance[-1], atol=16.0)


def test_a_doppler_spike_is_left_out(truth):
    fixes = _clean_fixes(truth, seed=61)
    spike = np.argmin(np.abs(fixes["t"] - 150.0))
    fixes["speed"][spike] += 25.0
    odo = odometry(_gps(fixes), t_start=0.0, t_end=truth.t[-1])
    assert odo.speeds_rejected == 1
    assert odo.fixes_rejected == 0
    np.testing.assert_allclose(odo.distance_m[-1], truth.distance[-1], atol=16.0)


def test_positions_alone_carry_the_distance(truth):
    fixes = _clean_fixes(truth, seed=71)
    fixes["speed"][:] = np.nan
    odo = odometry(_gps(fixes), t_start=0.0, t_end=truth.t[-1])
    assert odo.source == "gps-positions"
    assert odo.fixes_rejected == 0
    # smoothed positions trace the path within 1 % (their white noise lengthens it, the
    # smoother's corner cutting shortens it; 40 other seeds: within 0.41 %)
    np.testing.assert_allclose(odo.distance_m[-1], truth.distance[-1], rtol=0.01)


def test_no_usable_fix_trusts_nothing():
    t = np.arange(0.0, 30.0)
    gps = Gps(t, np.full(t.size, LAT0) + 1e-4 * np.sin(t), np.full(t.size, LON0),
              np.full(t.size, np.nan), np.full(t.size, 65.0))
    odo = odometry(gps, t_start=0.0, t_end=29.0)
    assert odo.source == "none"
    assert not odo.trusted.any()
    assert odo.rejected_by_kind == {"network": 30}
    assert odo.distance_m[-1] < 0.01
    assert np.all(np.diff(odo.distance_m) > 0)
    assert odo.warnings[0].startswith("No GPS fix could be used")


def test_fixes_without_a_position_are_left_out(truth):
    fixes = _clean_fixes(truth, seed=81)
    fixes["lat"][10] = np.nan
    odo = odometry(_gps(fixes), t_start=0.0, t_end=truth.t[-1])
    assert odo.rejected_by_kind == {"invalid": 1}
    assert odo.trusted.all()


def test_reading_back_time_and_trust(faulty):
    _, odo = faulty
    s = np.array([10.0, 500.0, 2500.0])
    np.testing.assert_allclose(odo.at(odo.time_at_distance(s))["distance_m"], s, atol=1e-6)
    h = odo.at(odo.t)["heading_rad"]
    assert np.all((h >= 0) & (h < 2 * np.pi))
    np.testing.assert_allclose(np.angle(np.exp(1j * (h - odo.heading_rad))), 0.0, atol=1e-9)
    assert not odo.trusted_at(np.array([odo.t[0] - 1.0, odo.t[-1] + 1.0])).any()
    assert odo.trusted_at(float(odo.t[5])) == bool(odo.trusted[5] and odo.trusted[6])


def test_settings_change_what_is_trusted(faulty):
    fixes, _ = faulty
    odo = odometry(_gps(fixes), t_start=0.0, t_end=300.0,
                   settings=OdometrySettings(max_gap_s=30.0))
    assert odo.trusted.all()  # the 21 s gap is now bridged


def test_distance_helpers():
    np.testing.assert_allclose(haversine_m(0.0, 0.0, 0.0, 1.0), EARTH_RADIUS_M * np.pi / 180)
    np.testing.assert_allclose(distance_grid(1.0, 0.25), [0.0, 0.25, 0.5, 0.75, 1.0])


def test_the_accuracy_given_with_a_position_is_not_overconfident():
    """A receiver's errors are correlated over tens of seconds, so the smoothed position is
    off by about what the fixes claim; an accuracy far below that (the filter's own, which
    assumes independent fixes) would make the service's merge radius too tight."""
    from app.simulator import scenario
    from app.simulator.road import latlon_to_local

    trip = scenario.simulated_trip(seed=5, road_seed=5, length_m=900.0, road_class="B",
                                   cruise_speed_mps=6.0)
    g = trip.recording.gps
    o = odometry(g, t_start=float(g.t[0]), t_end=float(g.t[-1]))
    at = o.at(g.t)
    lat0, lon0 = float(g.lat[0]), float(g.lon[0])
    e, n = latlon_to_local(at["lat"], at["lon"], lat0, lon0)
    fe, fn = latlon_to_local(g.lat, g.lon, lat0, lon0)
    err = trip.truth.gps_error_m
    miss = np.hypot(e - (fe - err[:, 0]), n - (fn - err[:, 1]))  # from the true position
    assert np.all(at["accuracy_m"] >= 0.9 * np.interp(g.t, g.t, g.accuracy))
    # the claimed accuracy (the fixes' convention, about 1.5 sigma per axis) covers
    # most of the true errors, as a 68 % radius should
    assert np.mean(miss <= at["accuracy_m"]) > 0.6


def test_a_lone_fix_is_not_stretched_into_a_trip():
    """With its first fix left out (2 km off), a recording has one usable fix at its end:
    the speed it gives must not be held back over the whole recording as road."""
    t = np.array([0.0, 100.0])
    gps = Gps(t, np.array([LAT0 + 0.018, LAT0]), np.array([LON0, LON0]),
              np.array([np.nan, 10.0]), np.array([2000.0, 5.0]))
    o = odometry(gps, t_start=0.0, t_end=100.0)
    assert o.fixes_rejected == 1
    settings = OdometrySettings()
    assert o.distance_m[-1] <= 10.0 * settings.max_extrapolation_s + 1.0
    assert not o.trusted_at(np.array([50.0]))[0]


def test_a_speed_the_phone_itself_doubts_counts_for_less(truth):
    """Four seconds of Doppler speed 3 m/s too high, which the phone says are worth
    +-5 m/s (Android's speedAccuracy): the claim keeps most of the error out of the
    distance; without it the error goes in whole."""
    fixes = _clean_fixes(truth, seed=71)
    clean = odometry(_gps(fixes), t_start=0.0, t_end=truth.t[-1]).distance_m[-1]
    burst = (fixes["t"] > 150.0) & (fixes["t"] < 154.0)
    fixes["speed"] = np.where(burst, fixes["speed"] + 3.0, fixes["speed"])
    doubted = dataclasses.replace(_gps(fixes), speed_accuracy=np.where(burst, 5.0, 0.4))
    believed = odometry(_gps(fixes), t_start=0.0, t_end=truth.t[-1]).distance_m[-1]
    weighed = odometry(doubted, t_start=0.0, t_end=truth.t[-1]).distance_m[-1]
    assert believed - clean > 8.0  # the four seconds' 12 m, less the smoother's share
    assert abs(weighed - clean) < 0.3 * (believed - clean)
