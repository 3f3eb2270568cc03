"""What the engine says about a trip reaches the driver (``GET /v1/trips/{id}``) and the road
agency (the public GeoJSON): severity, whether a height was resolved, the detector, each
stretch's coverage, the cuts, the distance's source and GPS fixes, the warnings; a value
that was not measured is null, never NaN."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from datetime import UTC, datetime

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.core.config import Settings
from app.core.deps import get_session, get_settings_dep
from app.devices.service import create_device
from app.engine.results import Cut, Diagnostics, RoughnessSegment
from app.geojson import feature_collection
from app.main import create_app
from app.trips.jobs import store_result
from app.trips.models import Trip
from app.trips.schemas import result_json
from app.trips.service import trip_out

from .builders import anomaly, north, parked_recording, trip_result

T0 = 1.7e9  # the recording's first sample (parked_recording's default)
NAN = float("nan")
WARNING = ("The distance from 120 s to 160 s could not be trusted (the GPS jumped 400 m); "
           "that stretch is left out.")


def _strict(text: str):
    """JSON as a strict parser reads it: NaN or Infinity is an error."""
    def refuse(name):
        raise AssertionError(f"{name} in the JSON")
    return json.loads(text, parse_constant=refuse)


def _result():
    anomalies = [
        anomaly("speed_bump", 400, height_m=0.031, length_m=0.15, severity_mps2=7.25,
                height_resolved=False, detected_by="impact", t=T0 + 80.0),
        anomaly("pothole", 600, height_m=-0.045, length_m=0.9, severity_mps2=NAN,
                detected_by="both", t=T0 + 120.0),
        anomaly("speed_bump", 100, height_m=0.07, severity_mps2=3.5, t=T0 + 20.0),  # private
    ]
    roughness = (
        RoughnessSegment(start_m=0.0, end_m=100.0, iri_m_per_km=2.4567, lat=45.0, lon=7.0,
                         coverage=1.0),
        RoughnessSegment(start_m=100.0, end_m=200.0, iri_m_per_km=3.1, lat=45.001, lon=7.0,
                         coverage=0.625),
        RoughnessSegment(start_m=200.0, end_m=300.0, iri_m_per_km=NAN, lat=NAN, lon=NAN,
                         coverage=0.0),
    )
    diagnostics = Diagnostics(
        stabilization=None, echo_lag_m=2.7, echo_ratio=0.6, echo_source="recording", parts=2,
        sample_rate_hz=100.0, warnings=(WARNING,),
        cuts=(Cut(t=T0 + 95.25, kind="moved", reason="The phone was turned in its holder."),
              Cut(t=T0 + 150.0, kind="pause", reason="No samples for 4 s.")),
        distance_source="gps-kalman", gps_fixes_used=187, gps_fixes_rejected=9,
        untrusted_distance_m=412.34,
    )
    return trip_result(anomalies, roughness=roughness, diagnostics=diagnostics)


def _store(session, settings, label: str):
    """The result stored by the worker's own function for a new device; the trip, the token."""
    device, token = create_device(session=session, label=label)
    trip = Trip(device_id=device.id, client_trip_id="results", status="processing",
                source="pavetrace-json", notes=[], start_time_known=True, attempts=1)
    session.add(trip)
    session.flush()
    assert store_result(session=session, settings=settings, trip_id=trip.id, claim=1,
                        recording=parked_recording(start_unix_s=T0), result=_result())
    session.flush()
    return trip, token


@pytest.fixture
def stored(session, settings):
    """The result stored by the worker's own function; a device and its token."""
    return _store(session, settings, "results")


@pytest.fixture
def client(session, settings):
    """The API on the test's own session (everything is rolled back after the test)."""
    app = create_app(settings)

    def same_session():
        yield session

    app.dependency_overrides[get_session] = same_session
    app.dependency_overrides[get_settings_dep] = lambda: settings
    return TestClient(app)


def test_the_trip_shows_severity_resolution_coverage_and_diagnostics(stored, client):
    trip, token = stored
    r = client.get(f"/v1/trips/{trip.id}", headers={"Authorization": f"Bearer {token}"})
    assert r.status_code == 200, r.text
    body = _strict(r.text)
    bump, pothole, private = body["anomalies"]
    assert (bump["severity_mps2"], bump["height_resolved"], bump["detected_by"]) == (
        7.25, False, "impact")
    assert (pothole["severity_mps2"], pothole["height_resolved"], pothole["detected_by"]) == (
        None, True, "both")
    assert (private["severity_mps2"], private["public"]) == (3.5, False)
    assert [s["coverage"] for s in body["roughness"]] == [1.0, 0.625, 0.0]
    assert [s["iri_m_per_km"] for s in body["roughness"]] == [2.457, 3.1, None]
    assert body["diagnostics"] == {
        "parts": 2,
        "cuts": [{"t": 95.25, "kind": "moved", "reason": "The phone was turned in its holder."},
                 {"t": 150.0, "kind": "pause", "reason": "No samples for 4 s."}],
        "distance_source": "gps-kalman", "gps_fixes_used": 187, "gps_fixes_rejected": 9,
        "untrusted_distance_m": 412.3,
    }
    assert body["warnings"] == [WARNING]


def test_the_public_geojson_shows_severity_and_resolution(stored, client, session, settings):
    _store(session, settings, "results, a second driver")  # published once two devices saw it
    (lat0, lon0), (lat1, lon1) = north(300), north(700)
    r = client.get(f"/v1/anomalies?bbox={lon0 - 1e-3},{lat0},{lon1 + 1e-3},{lat1}")
    assert r.status_code == 200, r.text
    features = _strict(r.text)["features"]
    by_type = {f["properties"]["type"]: f["properties"] for f in features}
    assert len(features) == 2  # the one within 200 m of the start is private
    assert (by_type["speed_bump"]["severity_mps2"], by_type["speed_bump"]["height_resolved"]) \
        == (7.25, False)
    assert (by_type["pothole"]["severity_mps2"], by_type["pothole"]["height_resolved"]) == (
        None, True)
    one = client.get(f"/v1/anomalies/{by_type['speed_bump']['id']}")
    assert one.status_code == 200
    assert _strict(one.text)["properties"] == by_type["speed_bump"]


def test_the_command_lines_geojson_says_the_same():
    result = _result()
    fc = _strict(json.dumps(feature_collection(result.anomalies)))
    props = [f["properties"] for f in fc["features"]]
    assert [(p["severity_mps2"], p["height_resolved"], p["detected_by"]) for p in props] == [
        (7.25, False, "impact"), (None, True, "both"), (3.5, True, "profile")]
    geometry = fc["features"][0]["geometry"]
    assert geometry["type"] == "LineString"  # start to end (here one point: the builder's)
    for lon, lat in geometry["coordinates"]:
        np.testing.assert_allclose((lat, lon), north(400), atol=1e-8)


def test_nan_never_reaches_the_json():
    a = anomaly("pothole", 500, height_m=-0.05, severity_mps2=NAN)
    # a detection in a stretch without a GPS fix
    nowhere = replace(anomaly("pothole", 520, height_m=-0.05, severity_mps2=4.0), lat=NAN)
    diagnostics = Diagnostics(stabilization=None, echo_lag_m=NAN, echo_ratio=NAN,
                              echo_source="default", parts=1, sample_rate_hz=100.0,
                              untrusted_distance_m=NAN,
                              cuts=(Cut(t=NAN, kind="pause", reason="A gap."),))
    result = trip_result([a, nowhere], diagnostics=diagnostics, roughness=(
        RoughnessSegment(start_m=0.0, end_m=100.0, iri_m_per_km=NAN, lat=NAN, lon=NAN,
                         coverage=NAN),))
    body = _strict(json.dumps(result_json(result, set(), T0)))
    (shown,) = body["anomalies"]  # the one without a position is left out
    assert shown["severity_mps2"] is None
    assert body["roughness"][0]["coverage"] is None
    assert body["diagnostics"]["untrusted_distance_m"] is None
    assert body["diagnostics"]["cuts"][0]["t"] is None
    assert body["diagnostics"]["distance_source"] is None  # the engine did not say
    assert not math.isnan(body["roughness"][0]["start_m"])
    assert len(_strict(json.dumps(feature_collection(result.anomalies)))["features"]) == 1


def test_the_openapi_says_what_each_new_field_is_with_units():
    schemas = TestClient(create_app(Settings())).get("/openapi.json").json()["components"][
        "schemas"]
    for model in ("AnomalyProperties", "TripAnomaly"):
        props = schemas[model]["properties"]
        assert "m/s^2" in props["severity_mps2"]["description"]
        assert "profile" in props["height_resolved"]["description"]
    assert set(schemas["TripAnomaly"]["properties"]["detected_by"]["enum"]) == {
        "profile", "impact", "both"}
    assert "0..1" in schemas["TripRoughness"]["properties"]["coverage"]["description"]
    diag = schemas["TripDiagnostics"]["properties"]
    assert {"parts", "cuts", "distance_source", "gps_fixes_used", "gps_fixes_rejected",
            "untrusted_distance_m"} <= set(diag)
    assert "(m)" in diag["untrusted_distance_m"]["description"]
    assert "s from the start" in schemas["TripCut"]["properties"]["t"]["description"]


def test_a_result_stored_before_these_fields_still_reads():
    old = {"vehicle": None, "warnings": [], "anomalies": [{
        "type": "pothole", "height_m": -0.04, "length_m": 0.8, "lat": 45.0, "lon": 7.0,
        "start": {"lat": 45.0, "lon": 7.0}, "end": {"lat": 45.0, "lon": 7.0},
        "speed_mps": 5.0, "confidence": 0.9, "public": True}],
        "roughness": [{"start_m": 0.0, "end_m": 100.0, "iri_m_per_km": 2.0, "lat": 45.0,
                       "lon": 7.0}]}
    trip = Trip(id="old", client_trip_id="old", status="done", source="pavetrace-json",
                notes=[], uploaded_at=datetime(2026, 1, 1, tzinfo=UTC), result=old)
    out = trip_out(trip, None)
    (a,) = out.anomalies
    assert (a.severity_mps2, a.height_resolved, a.detected_by) == (None, True, "profile")
    assert out.roughness[0].coverage is None
    assert out.diagnostics is None
