"""Nobody forges the map: an anomaly is published (shown to anyone by ``GET /v1/anomalies``
and ``/v1/anomalies/{id}``) only once trips of PAVETRACE_PUBLISH_MIN_DEVICES distinct
devices (2) saw it. Below that it is shown to an agency's ``X-API-Key`` and, with
``mine=true``, to the devices whose trips fed it, and to nobody else (404 by id).

Through the whole service on both stacks (real uploads, processed by the embedded worker
and by a real ``pavetrace worker`` on PostgreSQL), and on the queries themselves on both
databases."""

from __future__ import annotations

import itertools
from datetime import UTC, datetime

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.agencies.service import create_key
from app.anomalies.models import Anomaly
from app.anomalies.service import (
    get_anomaly,
    merge_trip_detections,
    publish_floor,
    query_anomalies,
    sightings_from_result,
)
from app.core.config import Settings
from app.core.errors import NotFound
from app.fleet.phone import Phone
from app.main import create_app
from app.simulator.halfcar import random_car
from app.simulator.road import make_road
from app.simulator.trip import simulate_trip
from app.trips.models import Trip

from .builders import ORIGIN, anomaly, north, trip_result

START = datetime(2026, 1, 1, tzinfo=UTC)
_TRIP_NUMBERS = itertools.count(1)
#: The builders' road, 1 km north of ORIGIN, with room around it.
ROAD_BOX = (ORIGIN[1] - 0.01, ORIGIN[0] - 0.01, ORIGIN[1] + 0.01, ORIGIN[0] + 0.02)


def _merge(session, settings, device, anomalies) -> list[int]:
    trip = Trip(device_id=device.id, client_trip_id=f"pub-{next(_TRIP_NUMBERS)}",
                status="processing", source="pavetrace-json", notes=[], start_time_known=True,
                attempts=1)
    session.add(trip)
    session.flush()
    sightings = sightings_from_result(trip_result(anomalies), settings=settings,
                                      start_time=START, t0=1.7e9)
    return merge_trip_detections(session=session, trip_id=trip.id, device_id=device.id,
                                 sightings=sightings, settings=settings)


def _ids(session, settings, **kwargs) -> set[int]:
    rows, matched = query_anomalies(session=session, bbox=ROAD_BOX, type_=None,
                                    min_observations=kwargs.pop("min_observations", None),
                                    limit=100, offset=0, **kwargs)
    assert matched == len(rows)
    return {a.id for a in rows}


def test_one_device_alone_never_publishes_however_often_it_drives(session, settings,
                                                                 device_factory):
    script, driver = device_factory("a script"), device_factory("a driver")
    floor = publish_floor(settings)
    assert floor == 2
    for _ in range(3):  # three trips of one device over the same pothole
        (pothole,) = _merge(session, settings, script, [anomaly("pothole", 500, height_m=-0.05)])
    assert (session.get(Anomaly, pothole).observations, session.get(Anomaly, pothole).devices) \
        == (3, 1)
    assert pothole not in _ids(session, settings, min_devices=floor)
    with pytest.raises(NotFound):
        get_anomaly(session=session, anomaly_id=pothole, min_devices=floor)
    # what agencies and its own device see
    assert pothole in _ids(session, settings, min_devices=None, min_observations=1)
    assert pothole in _ids(session, settings, fed_by=script.id)
    assert pothole not in _ids(session, settings, fed_by=driver.id)
    assert get_anomaly(session=session, anomaly_id=pothole, min_devices=floor,
                       device_id=script.id).id == pothole
    with pytest.raises(NotFound):
        get_anomaly(session=session, anomaly_id=pothole, min_devices=floor, device_id=driver.id)

    # a second device's trip over it publishes it
    assert _merge(session, settings, driver, [anomaly("pothole", 502, height_m=-0.04)]) == [
        pothole]
    assert pothole in _ids(session, settings, min_devices=floor)
    assert pothole in _ids(session, settings, fed_by=driver.id)
    assert get_anomaly(session=session, anomaly_id=pothole, min_devices=floor).devices == 2


def test_the_floor_is_a_setting(session, db_url, device_factory):
    three = Settings(database_url=db_url, publish_min_devices=3)
    one = Settings(database_url=db_url, publish_min_devices=1)
    assert publish_floor(one) is None  # every anomaly is published
    a, b = device_factory(), device_factory()
    (bump,) = _merge(session, three, a, [anomaly("speed_bump", 700, height_m=0.06)])
    assert _merge(session, three, b, [anomaly("speed_bump", 701, height_m=0.07)]) == [bump]
    assert bump not in _ids(session, three, min_devices=publish_floor(three))
    assert bump in _ids(session, one, min_devices=publish_floor(one))
    with pytest.raises(ValueError, match="publish_min_devices"):
        Settings(publish_min_devices=0)


def test_filters_and_counts_keep_the_floor(session, settings, device_factory):
    """numberMatched and the pages count published anomalies only, with the other filters."""
    a, b = device_factory(), device_factory()
    both = [anomaly("pothole", 300 + 20 * i, height_m=-0.05) for i in range(4)]
    _merge(session, settings, a, [*both, anomaly("speed_bump", 700, height_m=0.06)])
    _merge(session, settings, b, both)
    floor = publish_floor(settings)
    rows, matched = query_anomalies(session=session, bbox=ROAD_BOX, type_=None,
                                    min_observations=None, min_devices=floor, limit=3, offset=0)
    assert (len(rows), matched) == (3, 4)
    assert {a.type for a in rows} == {"pothole"}
    _, bumps = query_anomalies(session=session, bbox=ROAD_BOX, type_="speed_bump",
                               min_observations=1, min_devices=floor, limit=3, offset=0)
    assert bumps == 0
    _, everything = query_anomalies(session=session, bbox=ROAD_BOX, type_=None,
                                    min_observations=None, limit=3, offset=0)
    assert everything == 5


# -- through the whole service ------------------------------------------------------------

@pytest.fixture(scope="module")
def recording():
    """One 1 km drive over a road with two bumps and a pothole, all beyond the 200 m that
    are never published."""
    road = make_road(23, length_m=1000.0, n_bumps=2, n_potholes=1, margin_m=300.0,
                     bump_length_m=(0.6, 1.0), bump_height_m=(0.06, 0.09),
                     pothole_depth_m=(0.05, 0.07), pothole_length_m=(0.8, 1.2))
    car = random_car(np.random.default_rng(7))
    return simulate_trip(road, car, seed=7, cruise_speed_mps=7.0).recording


@pytest.fixture(scope="module")
def client(stack_client):
    return stack_client


@pytest.fixture(scope="module")
def agency(client) -> dict[str, str]:
    with client.app.state.runtime.session_factory() as s:
        _key, key = create_key(session=s, name="publishing agency")
        s.commit()
    return {"X-API-Key": key}


def _box(trip: dict) -> str:
    lats = [a["lat"] for a in trip["anomalies"]]
    lons = [a["lon"] for a in trip["anomalies"]]
    return f"{min(lons) - 0.002},{min(lats) - 0.002},{max(lons) + 0.002},{max(lats) + 0.002}"


def _features(client, box: str, headers=None, **params) -> list[dict]:
    query = "&".join([f"bbox={box}"] + [f"{k}={v}" for k, v in params.items()])
    r = client.get(f"/v1/anomalies?{query}", headers=headers or {})
    assert r.status_code == 200, r.text
    assert r.json()["numberMatched"] == len(r.json()["features"])
    return r.json()["features"]


def test_a_single_device_shows_its_own_and_agencies_see_it_but_not_the_public(
        client, recording, agency):
    first, second = Phone(client, "first driver"), Phone(client, "second driver")
    r = first.upload(recording, "publishing-1", vehicle_id="car")
    assert r.status_code == 202, r.text
    trip = first.wait(r.json()["trip_id"], timeout=240)
    assert trip["status"] == "done", trip
    public = [a for a in trip["anomalies"] if a["public"]]
    assert len(public) >= 2, trip["anomalies"]
    box = _box(trip)

    # the public: nothing of one device, not even by id
    assert _features(client, box) == []
    assert _features(client, box, min_observations=1) == []
    own = _features(client, box, headers=first.headers, mine="true")
    assert len(own) == len(public)
    assert {f["properties"]["devices"] for f in own} == {1}
    for f in own:
        hidden = client.get(f"/v1/anomalies/{f['id']}")
        assert hidden.status_code == 404
        assert hidden.json() == {"detail": f"There is no anomaly {f['id']}.",
                                 "field": "anomaly_id"}  # as if there were none
        assert client.get(f"/v1/anomalies/{f['id']}", headers=first.headers).json() == f
        assert client.get(f"/v1/anomalies/{f['id']}", headers=second.headers).status_code == 404
        assert client.get(f"/v1/anomalies/{f['id']}", headers=agency).json() == f
    # another device's mine shows none of them; an agency sees them all
    assert _features(client, box, headers=second.headers, mine="true") == []
    assert _features(client, box, headers=agency, min_observations=1) == own
    # a device's token alone, without mine=true, reads the public map
    assert _features(client, box, headers=first.headers) == []

    # a second device drives the same road: now they are published
    r = second.upload(recording, "publishing-1", vehicle_id="car")
    assert r.status_code == 202, r.text
    assert second.wait(r.json()["trip_id"], timeout=240)["status"] == "done"
    published = _features(client, box)
    assert [f["id"] for f in published] == [f["id"] for f in own]
    assert {f["properties"]["devices"] for f in published} == {2}
    assert client.get(f"/v1/anomalies/{own[0]['id']}").status_code == 200
    assert _features(client, box, headers=second.headers, mine="true") == published


def test_mine_needs_a_devices_token(client):
    box = "10,50,10.01,50.01"
    r = client.get(f"/v1/anomalies?bbox={box}&mine=true")
    assert r.status_code == 401
    assert r.headers["WWW-Authenticate"] == "Bearer"
    assert "Authorization: Bearer" in r.json()["detail"]
    r = client.get(f"/v1/anomalies?bbox={box}&mine=true",
                   headers={"Authorization": "Bearer not-a-token"})
    assert (r.status_code, r.json()["detail"]) == (401, "The bearer token is not valid.")


def test_every_anomaly_is_published_with_a_floor_of_one(tmp_path, recording):
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'one.sqlite3'}",
                        publish_min_devices=1)
    with TestClient(create_app(settings)) as c:
        phone = Phone(c, "alone")
        trip = phone.wait(phone.upload(recording, "alone").json()["trip_id"], timeout=240)
        assert trip["status"] == "done"
        shown = _features(c, _box(trip))
        assert len(shown) == sum(a["public"] for a in trip["anomalies"]) >= 2


def test_the_builders_road_is_inside_the_box():
    lat, lon = north(1000)
    assert ROAD_BOX[0] < lon < ROAD_BOX[2]
    assert ROAD_BOX[1] < lat < ROAD_BOX[3]


# -- SQLite's R*Tree answers the published ones alone ----------------------------------------

def test_sqlite_counts_and_pages_the_published_from_the_rtree_alone(sqlite_url):
    from sqlalchemy import text

    from app.anomalies import repository
    from app.core.db import make_engine

    engine = make_engine(sqlite_url)
    with engine.connect() as conn:
        for stmt in (repository.page_select("sqlite", ROAD_BOX, min_devices=2),
                     repository.count_select("sqlite", ROAD_BOX, min_devices=2)):
            compiled = stmt.compile(dialect=engine.dialect,
                                    compile_kwargs={"literal_binds": True})
            plan = "\n".join(str(r[-1]) for r in conn.execute(
                text(f"EXPLAIN QUERY PLAN {compiled}")))
            assert "SCAN anomalies_rtree VIRTUAL TABLE INDEX" in plan, plan
            assert "SCAN anomalies\n" not in plan + "\n", plan  # never the table itself
    engine.dispose()
    count = str(repository.count_select("sqlite", ROAD_BOX, min_devices=2))
    assert "FROM anomalies_rtree" in count
    assert "anomalies." not in count  # the count never reads the table's rows


def test_sqlite_rtree_keeps_the_devices_through_the_migration(tmp_path):
    from alembic import command
    from sqlalchemy import create_engine, text
    from sqlalchemy.orm import Session

    from app.run import alembic_config

    url = f"sqlite:///{tmp_path / 'rtree.sqlite3'}"
    config = alembic_config(url)
    command.upgrade(config, "0003")
    engine = create_engine(url)
    with engine.begin() as conn:
        for i, devices in enumerate((1, 2, 3), start=1):
            conn.execute(text(
                "INSERT INTO anomalies (id, type, lat, lon, accuracy_m, detection_accuracy_m, "
                "height_m, length_m, confidence, observations, devices, first_seen, last_seen, "
                "updated_at) VALUES (:id, 'pothole', :lat, :lon, 3, 3, -0.04, 0.8, 0.9, :d, :d, "
                "'2026-01-01', '2026-01-01', '2026-01-01')"),
                {"id": i, "lat": ORIGIN[0] + i * 1e-4, "lon": ORIGIN[1], "d": devices})
    engine.dispose()

    def published() -> list[int]:
        """The published ids, then the second page of one; and a second device seen by the
        first anomaly puts it in the R*Tree's answer at once (rolled back)."""
        engine = create_engine(url)
        with Session(engine) as s:
            def ids(limit: int = 10, offset: int = 0) -> list[int]:
                rows, matched = query_anomalies(session=s, bbox=ROAD_BOX, type_=None,
                                                min_observations=None, min_devices=2,
                                                limit=limit, offset=offset)
                assert matched == 2 + (s.get(Anomaly, 1).devices >= 2)
                return [a.id for a in rows]

            found = ids() + ids(limit=1, offset=1)
            s.get(Anomaly, 1).devices = 2
            s.flush()
            assert ids() == [1, 2, 3]
            s.rollback()
        engine.dispose()
        return found

    command.upgrade(config, "head")
    assert published() == [2, 3, 3]
    command.downgrade(config, "0003")
    engine = create_engine(url)
    with engine.connect() as conn:
        cols = [r[1] for r in conn.execute(text("PRAGMA table_info(anomalies_rtree)"))]
        assert conn.execute(text("SELECT count(*) FROM anomalies_rtree")).scalar() == 3
    engine.dispose()
    assert cols == ["id", "min_lon", "max_lon", "min_lat", "max_lat"]
    command.upgrade(config, "head")
    assert published() == [2, 3, 3]
