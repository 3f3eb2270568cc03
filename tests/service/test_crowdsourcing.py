"""Simulated phones on the same road, through the whole service, both ways to run it:
the embedded default (SQLite, in-process worker) and production (PostgreSQL with PostGIS,
Redis and a real ``pavetrace worker`` process). The known bumps and potholes must come
back where they are, merged across trips and devices, with their observation counts."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.anomalies.geo import distance_m
from app.main import create_app
from app.simulator import paper_recording, paper_road
from app.simulator.halfcar import random_car
from app.simulator.road import feature_positions, make_road
from app.simulator.trip import simulate_trip

from .phone import Phone

N_CARS, TRIPS_PER_CAR = 3, 2
N_TRIPS = N_CARS * TRIPS_PER_CAR


@dataclass(frozen=True)
class Drive:
    car: int
    client_trip_id: str
    recording: object


@pytest.fixture(scope="module")
def road():
    # 1 km with its features between 240 m and 760 m: beyond the 200 m kept private
    return make_road(11, length_m=1000.0, n_bumps=3, n_potholes=2, margin_m=240.0,
                     bump_length_m=(0.5, 1.0), bump_height_m=(0.05, 0.09),
                     pothole_depth_m=(0.04, 0.07), pothole_length_m=(0.6, 1.2))


@pytest.fixture(scope="module")
def drives(road) -> list[Drive]:
    """Three cars, two trips each, of about 2.5 minutes over the same road."""
    out = []
    for k in range(N_CARS):
        car = random_car(np.random.default_rng(100 + k))
        for j in range(TRIPS_PER_CAR):
            sim = simulate_trip(road, car, seed=1000 * k + j, cruise_speed_mps=7.0)
            out.append(Drive(k, f"drive-{k}-{j}", sim.recording))
    return out


@pytest.fixture(scope="module", params=["embedded", pytest.param("production",
                                                                  marks=pytest.mark.postgres)])
def stack(request):
    name = "embedded_settings" if request.param == "embedded" else "production_settings"
    settings = request.getfixturevalue(name)
    with TestClient(create_app(settings)) as client:
        yield request.param, client


@pytest.fixture(scope="module")
def crowd(stack, drives):
    """Every drive uploaded by its car's phone and processed."""
    kind, client = stack
    phones = [Phone(client, f"car {k}") for k in range(N_CARS)]
    accepted = []
    for d in drives:
        r = phones[d.car].upload(d.recording, d.client_trip_id, vehicle_id=f"car-{d.car}")
        assert r.status_code == 202, r.text
        assert r.json()["status"] == "queued"
        accepted.append((d, r.json()["trip_id"]))
    results = [(d, phones[d.car].wait(trip_id, timeout=240)) for d, trip_id in accepted]
    return kind, client, phones, results


def _bbox(road, pad_deg=0.002):
    lat, lon = np.array([road.route.position(s) for s in (0.0, road.length_m / 2,
                                                           road.length_m)]).T
    return (float(lon.min() - pad_deg), float(lat.min() - pad_deg),
            float(lon.max() + pad_deg), float(lat.max() + pad_deg))


def _all_features(client, bbox, limit=2, **params) -> list[dict]:
    url = "/v1/anomalies?" + "&".join(
        [f"bbox={','.join(f'{v:.6f}' for v in bbox)}", f"limit={limit}"]
        + [f"{k}={v}" for k, v in params.items()])
    features, pages = [], 0
    while url:
        r = client.get(url)
        assert r.status_code == 200, r.text
        assert r.headers["content-type"].startswith("application/geo+json")
        page = r.json()
        assert page["type"] == "FeatureCollection"
        assert page["numberReturned"] == len(page["features"]) <= limit
        features += page["features"]
        nxt = [link["href"] for link in page["links"] if link["rel"] == "next"]
        url = nxt[0].replace("http://testserver", "") if nxt else None
        pages += 1
    assert len(features) == page["numberMatched"]
    ids = [f["id"] for f in features]
    assert ids == sorted(ids)
    return features


def test_every_trip_is_done(crowd):
    _, _, _, results = crowd
    for d, trip in results:
        assert trip["status"] == "done", trip["error"]
        assert trip["distance_m"] == pytest.approx(1000.0, rel=0.1)
        assert trip["vehicle"]["id"] == f"car-{d.car}"
        assert trip["vehicle"]["source"] in ("trip", "vehicle", "default")
        assert trip["diagnostics"]["parts"] == 1  # the phone stayed in its holder


def test_known_features_come_back_merged_where_they_are(crowd, road):
    _, client, _, _ = crowd
    features = _all_features(client, _bbox(road), geometry="point")
    truth = feature_positions(road)
    for f, lat, lon in truth:
        same = [a for a in features if a["properties"]["type"] == f.type]
        near = min(same, key=lambda a: distance_m(lat, lon, a["geometry"]["coordinates"][1],
                                                   a["geometry"]["coordinates"][0]))
        lon_a, lat_a = near["geometry"]["coordinates"]
        p = near["properties"]
        # the merged position is the accuracy-weighted mean of 5 or 6 GPS positions
        assert distance_m(lat, lon, lat_a, lon_a) < 6.0, (f, p)
        assert p["observations"] >= N_TRIPS - 1, (f, p)
        assert p["devices"] == N_CARS, (f, p)
        np.testing.assert_allclose(p["height_m"], f.height_m, atol=0.02)
        assert np.sign(p["height_m"]) == (1 if f.type == "speed_bump" else -1)
        assert p["first_seen"] <= p["last_seen"]
        # trips that felt it keep it active: a pass is a miss only when a trip did not
        assert p["status"] == "active", (f, p)
        assert p["misses"] <= 1, (f, p)
        # what the engine said of it came through the worker (a severity is a jolt, > 0)
        assert isinstance(p["height_resolved"], bool), (f, p)
        assert p["severity_mps2"] is None or p["severity_mps2"] > 0, (f, p)
    # what several trips agree on is real: every anomaly seen by half the trips is a feature
    for a in features:
        if a["properties"]["observations"] >= N_TRIPS // 2:
            lon_a, lat_a = a["geometry"]["coordinates"]
            assert min(distance_m(lat, lon, lat_a, lon_a) for f, lat, lon in truth
                       if f.type == a["properties"]["type"]) < 6.0, a


def test_anomalies_are_segments_of_road_around_their_centres(crowd, road):
    """By default each feature is the LineString of its extent: as long as the feature
    along the road (within the GPS's few metres), with its centre between start and end,
    and its heading the road's direction there."""
    _, client, _, _ = crowd
    bbox = _bbox(road)
    lines = {f["id"]: f for f in _all_features(client, bbox, limit=100)}
    points = {f["id"]: f for f in _all_features(client, bbox, limit=100, geometry="point")}
    assert lines.keys() == points.keys()
    for i, f in lines.items():
        assert f["geometry"]["type"] == "LineString"
        (lon0, lat0), (lon1, lat1) = f["geometry"]["coordinates"]
        lon_c, lat_c = points[i]["geometry"]["coordinates"]
        p = f["properties"]
        span = distance_m(lat0, lon0, lat1, lon1)
        assert span <= p["length_m"] + 3.0, (span, p)
        assert distance_m(lat0, lon0, lat_c, lon_c) <= span + 1.0
        assert distance_m(lat1, lon1, lat_c, lon_c) <= span + 1.0
        assert p["heading_deg"] is not None
        assert 0.0 <= p["heading_deg"] < 360.0


def test_the_roads_roughness_comes_back_merged_across_trips_and_devices(crowd, road):
    """Every trip's trusted 100 m stretches merge per stretch of road: the public layer holds
    the stretches beyond the private 200 m, each covered by trips of every car, its IRI
    between the trips' own values there."""
    _, client, _, results = crowd
    box = ",".join(f"{v:.6f}" for v in _bbox(road))
    r = client.get(f"/v1/roughness?bbox={box}&geometry=point&limit=100")
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("application/geo+json")
    stretches = r.json()["features"]
    lines = {f["id"]: f for f in client.get(f"/v1/roughness?bbox={box}&limit=100").json()[
        "features"]}
    assert 4 <= len(stretches) <= 6  # 200-800 m of a 1 km road, in 100 m stretches
    for f in stretches:
        p = f["properties"]
        lon, lat = f["geometry"]["coordinates"]
        (lon0, lat0), (lon1, lat1) = lines[f["id"]]["geometry"]["coordinates"]
        assert distance_m(lat0, lon0, lat1, lon1) == pytest.approx(100.0, abs=15.0)
        assert p["devices"] == N_CARS, p
        assert p["observations"] >= N_TRIPS - 1, p
        own = [s["iri_m_per_km"] for _, trip in results for s in trip["roughness"]
               if s["coverage"] >= 0.8 and distance_m(lat, lon, s["lat"], s["lon"]) < 50.0]
        assert len(own) >= p["observations"]
        assert min(own) <= p["iri_m_per_km"] <= max(own), (p, own)
        assert 0.0 <= p["spread"] <= max(own) - min(own)


def test_filters_and_single_feature(crowd, road):
    _, client, _, _ = crowd
    bbox = _bbox(road)
    strong = _all_features(client, bbox, limit=100, min_observations=N_TRIPS - 1)
    assert all(a["geometry"]["type"] == "LineString" for a in strong)
    assert len(strong) >= len(road.features)
    potholes = _all_features(client, bbox, limit=100, type="pothole")
    assert all(a["properties"]["type"] == "pothole" for a in potholes)
    one = client.get(f"/v1/anomalies/{strong[0]['id']}")
    assert one.status_code == 200
    assert one.json() == strong[0]
    elsewhere = client.get("/v1/anomalies?bbox=-58.5,-34.7,-58.3,-34.5").json()
    assert elsewhere["numberMatched"] == 0


def test_nothing_is_published_near_where_trips_start_and_end(crowd, road):
    _, client, _, results = crowd
    features = _all_features(client, _bbox(road), limit=1000, geometry="point")
    ends = []
    for d, _ in results:
        g = d.recording.gps
        ends += [(g.lat[0], g.lon[0]), (g.lat[-1], g.lon[-1])]
    for a in features:
        lon_a, lat_a = a["geometry"]["coordinates"]
        assert min(distance_m(lat_a, lon_a, la, lo) for la, lo in ends) >= 200.0 - 10.0


def test_uploading_again_counts_nothing_twice(crowd, road, drives):
    _, client, phones, results = crowd
    before = _all_features(client, _bbox(road), limit=1000)
    d, trip = results[0]
    r = phones[d.car].upload(d.recording, d.client_trip_id, vehicle_id=f"car-{d.car}")
    assert r.status_code == 200
    assert r.json()["trip_id"] == trip["trip_id"]
    after = _all_features(client, _bbox(road), limit=1000)
    assert json.dumps(after, sort_keys=True) == json.dumps(before, sort_keys=True)


def test_vehicles_keep_their_parameters_and_lend_them_to_short_trips(crowd):
    _, client, phones, results = crowd
    for k, phone in enumerate(phones):
        r = client.get(f"/v1/vehicles/car-{k}", headers=phone.headers)
        assert r.status_code == 200
        v = r.json()
        # the median of the trips' own estimates (not of the ones weighed against the prior)
        identified = [t["vehicle"]["identified_frequency_hz"] for d, t in results
                      if d.car == k and t["vehicle"]["source"] == "trip"]
        assert v["identified_trips"] == len(identified)
        if identified:
            np.testing.assert_allclose(v["identified_frequency_median_hz"],
                                       np.median(identified), rtol=1e-3)
    # a 17 s trip is too short to identify the car: it gets the vehicle's (or a default)
    k = next((k for k in range(N_CARS)
              if client.get(f"/v1/vehicles/car-{k}",
                            headers=phones[k].headers).json()["identified_trips"]),
             None)
    assert k is not None, "the engine identified none of the cars on these trips"
    v = client.get(f"/v1/vehicles/car-{k}", headers=phones[k].headers).json()
    short = paper_recording(paper_road(), with_hints=False, noise_sigma_mps2=0.01)
    r = phones[k].upload(short.recording, "short", vehicle_id=f"car-{k}")
    trip = phones[k].wait(r.json()["trip_id"], timeout=120)
    assert trip["status"] == "done", trip["error"]
    if trip["vehicle"]["source"] == "vehicle":
        np.testing.assert_allclose(trip["vehicle"]["frequency_used_hz"],
                                   v["identified_frequency_median_hz"], rtol=1e-3)
    else:  # the engine found the car on its own after all
        assert trip["vehicle"]["source"] == "trip"


def test_the_profile_is_the_owners(crowd):
    _, client, phones, results = crowd
    d, trip = results[0]
    r = client.get(f"/v1/trips/{trip['trip_id']}/profile", headers=phones[d.car].headers)
    assert r.status_code == 200
    p = r.json()
    assert len(p["distance_m"]) == len(p["elevation_m"]) == len(p["lat"]) == len(p["lon"])
    assert p["distance_m"][-1] == pytest.approx(trip["distance_m"], abs=0.1)
    other = phones[(d.car + 1) % N_CARS]
    assert client.get(f"/v1/trips/{trip['trip_id']}/profile",
                      headers=other.headers).status_code == 404


def test_a_trip_whose_job_was_lost_is_found_by_the_sweep(stack):
    """The broker was down when the trip was committed: no job was ever sent. The sweep of
    the worker (the embedded one, or the ``pavetrace worker`` process) finds it."""
    import json as _json
    from datetime import timedelta

    from app.core.db import utcnow
    from app.devices.models import Device
    from app.importers.native import from_recording as _from_recording
    from app.trips.decoding import read_upload
    from app.trips.service import create_trip

    from .builders import parked_recording

    _, client = stack
    phone = Phone(client, "lost job")
    runtime = client.app.state.runtime
    body = _json.dumps(_from_recording(parked_recording(seconds=12.0), client_trip_id="lost"))
    upload = read_upload(body.encode(), content_type="application/json", filename=None,
                         client_trip_id=None, vehicle_id=None, wheelbase_m=None,
                         received_at=1.8e9)
    with runtime.session_factory() as s:
        trip, _ = create_trip(session=s, device=s.get(Device, phone.device_id), upload=upload)
        trip.enqueued_at = utcnow() - timedelta(seconds=runtime.settings.stuck_after_s + 1)
        s.commit()  # committed, and the job dropped: as if the broker had been down
        trip_id = trip.id
    done = phone.wait(trip_id, timeout=60)
    assert done["status"] == "failed"
    assert "moved only" in done["error"]
