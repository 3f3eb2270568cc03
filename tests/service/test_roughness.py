"""The roughness layer: every processed trip's IRI of its 100 m stretches merged per stretch
of road across trips (same road, same direction: median IRI, trips, spread), what cannot be
trusted left out, published as anomalies are, recomputed when a trip is deleted. On both
databases, with real engine results built by hand (builders.py) stored as a processed
trip's are, and through the HTTP route on the embedded app."""

from __future__ import annotations

import itertools
from dataclasses import replace
from datetime import UTC, datetime

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.agencies.service import create_key
from app.anomalies import geo
from app.core.config import Settings
from app.devices.service import create_device
from app.engine.results import RoughnessSegment
from app.main import create_app
from app.roughness.models import RoughnessObservation, RoughnessStretch
from app.roughness.service import (
    MATCH_ACROSS_M,
    MIN_COVERAGE,
    merge_trip_roughness,
    query_stretches,
    stretches_from_result,
)
from app.trips.models import Trip
from app.trips.service import delete_trip

from .builders import ORIGIN, north, trip_result
from .test_segments import southbound

START = datetime(2026, 1, 1, tzinfo=UTC)
_TRIPS = itertools.count(1)
BOX = (ORIGIN[1] - 0.01, ORIGIN[0] - 0.01, ORIGIN[1] + 0.01, ORIGIN[0] + 0.02)
LENGTH_M = 1000.0


def stretches(iri: list[float], *, offset_m: float = 0.0, coverage: float = 1.0,
              east_m: float = 0.0) -> tuple[RoughnessSegment, ...]:
    """100 m stretches of the builders' road from ``offset_m`` on, with these IRIs."""
    out = []
    for k, value in enumerate(iri):
        a = offset_m + 100.0 * k
        lat, lon = north(a + 50.0, east_m)
        out.append(RoughnessSegment(a, a + 100.0, value, lat, lon, coverage=coverage))
    return tuple(out)


def result_of(segments, *, east_m: float = 0.0, south: bool = False):
    r = trip_result([], length_m=LENGTH_M, roughness=segments)
    if east_m:
        p = r.profile
        r = replace(r, profile=replace(p, lon=np.full(p.lon.size, north(0.0, east_m)[1])))
    return southbound(r) if south else r


def store(session, settings, device, result) -> tuple[Trip, list[int]]:
    trip = Trip(device_id=device.id, client_trip_id=f"rough-{next(_TRIPS)}",
                status="processing", source="pavetrace-json", notes=[], start_time_known=True,
                attempts=1)
    session.add(trip)
    session.flush()
    found = stretches_from_result(result, settings=settings, start_time=START, t0=1.7e9)
    ids = merge_trip_roughness(session=session, trip_id=trip.id, device_id=device.id,
                               stretches=found)
    return trip, ids


def _all(session, **kwargs) -> list[RoughnessStretch]:
    rows, matched = query_stretches(session=session, bbox=BOX, limit=1000, offset=0, **kwargs)
    assert matched == len(rows)
    return rows


def test_stretches_of_two_devices_merge_with_the_median_and_the_spread(session, settings,
                                                                       device_factory):
    # the first trip cuts the road at 0, 100, ...; the second 30 m further on
    a_iri = [1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 5.5]
    _, ids_a = store(session, settings, device_factory(), result_of(stretches(a_iri)))
    _, ids_b = store(session, settings, device_factory(), result_of(
        stretches([v * 2 for v in a_iri[:9]], offset_m=30.0)))
    # nothing within 200 m of the ends: stretches 200-300 ... 700-800 of the first
    assert len(ids_a) == 6
    assert set(ids_b) <= set(ids_a)
    assert len(ids_b) == 5
    rows = {r.id: r for r in _all(session)}
    assert set(rows) == set(ids_a)
    for k, stretch_id in enumerate(ids_a):
        s = rows[stretch_id]
        mine = a_iri[k + 2]
        if stretch_id in ids_b:
            assert (s.observations, s.devices) == (2, 2)
            other = 2 * a_iri[k + 2]
            assert s.iri_m_per_km == pytest.approx((mine + other) / 2)
            assert s.spread_m_per_km == pytest.approx(abs(other - mine) / 2)  # IQR of two
        else:
            assert (s.observations, s.devices) == (1, 1)
            assert (s.iri_m_per_km, s.spread_m_per_km) == (pytest.approx(mine), 0.0)
        # the oldest observation's extent, 100 m northward
        assert geo.distance_m(s.start_lat, s.start_lon, *north(200.0 + 100 * k)) < 0.01
        assert s.length_m == pytest.approx(100.0)
        assert s.heading_deg == pytest.approx(0.0, abs=0.1)
    # the public sees the stretches two devices covered; a device its own
    assert {r.id for r in _all(session, min_devices=2)} == set(ids_b)


def test_the_median_of_three_trips_and_a_trip_counts_once(session, settings, device_factory):
    one = device_factory()
    for values in ([1.0] * 10, [2.0] * 10, [9.0] * 10):
        store(session, settings, one, result_of(stretches(values)))
    s = _all(session)[0]
    assert (s.observations, s.devices) == (3, 1)
    assert s.iri_m_per_km == pytest.approx(2.0)  # the median: the outlier does not pull it
    assert s.spread_m_per_km == pytest.approx(np.subtract(*np.percentile([9.0, 2, 1], [75, 25])))


def test_other_direction_and_a_parallel_street_stay_apart(session, settings, device_factory):
    store(session, settings, device_factory(), result_of(stretches([2.0] * 10)))
    store(session, settings, device_factory(), result_of(stretches([2.0] * 10), south=True))
    far = 3 * MATCH_ACROSS_M
    store(session, settings, device_factory(), result_of(stretches([2.0] * 10, east_m=far),
                                                          east_m=far))
    rows = _all(session)
    assert len(rows) == 18
    assert all(r.observations == 1 for r in rows)
    assert sorted({round(r.heading_deg) % 360 for r in rows}) == [0, 180]


def test_a_stretch_that_cannot_be_trusted_contributes_nothing(session, settings, device_factory):
    good = list(stretches([2.0] * 10))
    bad = [replace(good[2], coverage=MIN_COVERAGE - 0.1),
           replace(good[3], iri_m_per_km=float("nan")),
           replace(good[4], end_m=good[4].start_m + 40.0)]  # cut short
    segments = (*good[:2], *bad, *good[5:])
    _, ids = store(session, settings, device_factory(), result_of(segments))
    assert len(ids) == 3  # 500-600, 600-700, 700-800
    starts = sorted(geo.distance_m(ORIGIN[0], ORIGIN[1], r.start_lat, r.start_lon)
                    for r in _all(session))
    np.testing.assert_allclose(starts, [500.0, 600.0, 700.0], atol=0.01)


def test_reprocessing_counts_nothing_twice_and_deleting_a_trip_recomputes(
        session, settings, device_factory):
    first, second = device_factory(), device_factory()
    trip_a, ids = store(session, settings, first, result_of(stretches([1.0] * 10)))
    trip_b, _ = store(session, settings, second, result_of(stretches([3.0] * 10)))
    again = stretches_from_result(result_of(stretches([3.0] * 10)), settings=settings,
                                  start_time=START, t0=1.7e9)
    assert merge_trip_roughness(session=session, trip_id=trip_b.id, device_id=second.id,
                                stretches=again) == ids
    assert {(r.observations, r.iri_m_per_km) for r in _all(session)} == {(2, 2.0)}
    trip_b.status = "done"
    session.flush()
    delete_trip(session=session, settings=settings, device=second, trip_id=trip_b.id)
    assert {(r.observations, r.devices, r.iri_m_per_km) for r in _all(session)} == {
        (1, 1, 1.0)}
    delete_trip(session=session, settings=settings, device=first, trip_id=trip_a.id)
    assert _all(session) == []
    assert session.query(RoughnessObservation).count() == 0


# -- the route ----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def app_client(tmp_path_factory):
    path = tmp_path_factory.mktemp("roughness") / "r.sqlite3"
    settings = Settings(database_url=f"sqlite:///{path}")
    with TestClient(create_app(settings)) as c:
        yield c


def test_the_route_publishes_pages_and_answers_agencies_and_devices(app_client):
    c = app_client
    settings = c.app.state.runtime.settings
    with c.app.state.runtime.session_factory() as s:
        devices = [create_device(session=s, label=f"r{k}") for k in range(2)]
        _agency, key = create_key(session=s, name="roughness agency")
        (d1, token1), (d2, _t2) = devices
        store(s, settings, d1, result_of(stretches([2.0] * 10)))
        store(s, settings, d2, result_of(stretches([4.0] * 9, offset_m=20.0)))
        store(s, settings, d1, result_of(stretches([5.0] * 10), east_m=100.0))  # d1 alone
        s.commit()
    box = ",".join(str(v) for v in BOX)
    r = c.get("/v1/roughness", params={"bbox": box, "limit": 2})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("application/geo+json")
    page = r.json()
    assert (page["numberMatched"], page["numberReturned"]) == (5, 2)
    features = list(page["features"])
    while nxt := [link["href"] for link in page["links"] if link["rel"] == "next"]:
        page = c.get(nxt[0]).json()
        features += page["features"]
    assert len(features) == 5
    for f in features:
        assert f["geometry"]["type"] == "LineString"
        (lon0, lat0), (lon1, lat1) = f["geometry"]["coordinates"]
        assert geo.distance_m(lat0, lon0, lat1, lon1) == pytest.approx(100.0, abs=0.5)
        p = f["properties"]
        assert (p["iri_m_per_km"], p["observations"], p["spread"]) == (3.0, 2, 1.0)
    one = c.get(f"/v1/roughness/{features[0]['id']}", params={"geometry": "point"})
    assert one.status_code == 200
    assert one.json()["geometry"]["type"] == "Point"
    assert one.json()["properties"] == features[0]["properties"]
    agency = c.get("/v1/roughness", params={"bbox": box}, headers={"X-API-Key": key}).json()
    assert agency["numberMatched"] == 12
    mine = c.get("/v1/roughness", params={"bbox": box, "mine": "true"},
                 headers={"Authorization": f"Bearer {token1}"}).json()
    assert mine["numberMatched"] == 12  # d1 fed every stretch
    lonely = [f for f in agency["features"] if f["properties"]["devices"] == 1]
    assert c.get(f"/v1/roughness/{lonely[0]['id']}").status_code == 404
    assert c.get("/v1/roughness", params={"bbox": box, "mine": "true"}).status_code == 401
    bad = c.get("/v1/roughness", params={"bbox": "1,2,3"})
    assert bad.status_code == 422
    assert "bbox" in bad.json()["detail"]
