"""The whole engine on simulated phone trips, and its answers to bad recordings."""

import subprocess
import sys

import numpy as np
import pytest

from app.engine import EngineConfig, RecordingError, make_recording, process_recording
from app.simulator import scenario


@pytest.fixture(scope="module")
def trips():
    """Three short half-car trips over different roads, cars and speeds (not the tuning seeds)."""
    cases = [(201, "A", 4.0), (202, "B", 6.0), (203, "C", 8.0)]
    out = []
    for seed, road_class, speed in cases:
        trip = scenario.simulated_trip(seed=seed, road_seed=seed, length_m=900.0,
                                       road_class=road_class, cruise_speed_mps=speed,
                                       n_bumps=3, n_potholes=3)
        out.append((trip, process_recording(trip.recording)))
    return out


def test_the_target_features_are_found_and_little_else(trips):
    total = None
    for trip, result in trips:
        s = scenario.score(trip, result.anomalies)
        total = s if total is None else total + s
    assert total.recall() >= 0.9
    assert total.precision() >= 0.85
    heights, lengths = total.errors()
    assert np.median(heights) < 0.015
    assert np.median(lengths) < 0.3


def test_the_car_is_identified_from_its_own_vibration(trips):
    """Every one of these ordinary drives (over 100 s of driving each) identifies its car."""
    for i, (trip, result) in enumerate(trips):
        bounce = [m for m in trip.truth.modes if m.name == "bounce"][0]
        v = result.vehicle
        assert v.source == "recording", (i, v)
        assert v.natural_frequency_hz == pytest.approx(bounce.frequency_hz, rel=0.3)
        assert 0.1 < v.damping_ratio < 0.7
        assert v.identified_seconds >= 20
        assert result.diagnostics.stabilization is not None


def test_the_echo_lag_is_the_wheelbase(trips):
    for trip, result in trips:
        assert result.diagnostics.echo_lag_m == pytest.approx(trip.truth.wheelbase_m, abs=0.25)
        assert 0.2 < result.diagnostics.echo_ratio < 2.0


def test_profile_and_roughness_are_on_a_uniform_grid_with_positions(trips):
    trip, result = trips[1]
    p = result.profile
    assert p.spacing_m <= 0.05 + 1e-12
    np.testing.assert_allclose(np.diff(p.distance_m), p.spacing_m, rtol=1e-9)
    assert p.lat.shape == p.elevation_m.shape == p.lon.shape
    assert np.all(np.abs(p.lat - trip.recording.gps.lat.mean()) < 0.05)
    assert result.roughness
    assert all(r.end_m - r.start_m <= 100.0 + 1e-9 for r in result.roughness)
    assert all(0 < r.iri_m_per_km < 30 for r in result.roughness)
    for a in result.anomalies:
        assert a.start_m < a.centre_m < a.end_m
        assert 0 <= a.confidence <= 1
        assert (a.height_m > 0) == (a.type == "speed_bump")


def test_a_prior_is_used_when_identification_is_off(trips):
    trip, _ = trips[0]
    from dataclasses import replace

    from app.engine.recording import VehicleHints

    rec = replace(trip.recording, vehicle=VehicleHints(2.7, 1.25, 0.3))
    result = process_recording(rec, EngineConfig(identify=False))
    assert (result.vehicle.source, result.vehicle.natural_frequency_hz) == ("prior", 1.25)
    assert result.diagnostics.echo_lag_m == 2.7
    bare = process_recording(trip.recording, EngineConfig(identify=False))
    assert bare.vehicle.source == "default"
    assert bare.diagnostics.warnings


def _recording(**change):
    t = np.arange(0, 30, 0.01)
    still = np.column_stack((np.zeros_like(t), np.zeros_like(t), np.full_like(t, 9.81)))
    base = {"t": t, "xyz": still,
                "gps_t": np.arange(0, 31.0), "lat": 45 + np.arange(31) * 5e-5, "lon": np.zeros(31),
                "speed": np.full(31, 5.0), "accuracy": np.full(31, 4.0)}
    base.update(change)
    return base


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({"t": np.arange(0, 4, 0.01), "xyz": np.ones((400, 3))}, "too short"),
        ({"t": np.arange(0, 30, 0.05), "xyz": np.ones((600, 3))}, "samples per second"),
        ({"t": np.r_[np.arange(0, 15, 0.01), np.arange(14, 29, 0.01)], "xyz": np.ones((3000, 3))},
         "goes backwards"),
        ({"xyz": np.where(np.arange(3000)[:, None] == 7, np.nan, 9.81) * np.ones((1, 3))}, "NaN"),
        ({"gps_t": [], "lat": [], "lon": [], "speed": [], "accuracy": []}, "no GPS fix"),
        ({"lat": np.full(31, 95.0)}, "outside -90..90"),
        ({"xyz": np.ones((2999, 3))}, "samples but the axes"),
    ],
)
def test_bad_recordings_get_a_sentence(change, words):
    with pytest.raises(RecordingError, match=words):
        make_recording(**_recording(**change))


def test_a_car_that_never_moves_is_refused():
    rec = make_recording(**_recording(speed=np.zeros(31), lat=np.full(31, 45.0)))
    with pytest.raises(RecordingError, match="moved only"):
        process_recording(rec)


def test_the_engine_imports_no_web_or_database_code():
    code = ("import sys, app.engine, app.simulator; "
            "bad = [m for m in ('fastapi', 'starlette', 'sqlalchemy', 'celery', 'redis', "
            "'geoalchemy2', 'psycopg', 'pydantic', 'matplotlib') if m in sys.modules]; "
            "print(bad); sys.exit(1 if bad else 0)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


def test_a_pass_that_ends_before_the_gps_settles_is_refused_with_the_reason():
    """A 5.7 s pass whose GPS gives three first fixes hundreds of metres off and then two
    settling ones (48 and 43 m): it moved 72 m, none of which can be placed on the map."""
    rec = scenario.realistic_trip(148).recording
    with pytest.raises(RecordingError, match=r"moved 7\d m, but only 0 m of it can be trusted"
                                             r".*position uncertain by up to 4\d m"):
        process_recording(rec)
