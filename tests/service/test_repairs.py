"""Repaired potholes: trips that drive over a published anomaly in its direction, where their
profile could be trusted, without detecting it count as misses; most of the recent passes
missed make it possibly_repaired, all of the last ones (from two devices) repaired, and the
repaired drop out of the listing unless status=all. On both databases, with real engine
results built by hand (builders.py) stored as a processed trip's are."""

from __future__ import annotations

import itertools
from dataclasses import replace
from datetime import UTC, datetime, timedelta

import pytest
from fastapi.testclient import TestClient

from app.anomalies import repairs, repository
from app.anomalies.models import Anomaly
from app.anomalies.repairs import (
    POSSIBLY_REPAIRED_MISSES,
    RECENT_PASSES,
    REPAIRED_MISSES,
    status_of,
)
from app.anomalies.service import merge_trip, query_anomalies, statuses_for
from app.core.config import Settings
from app.core.db import make_engine
from app.devices.service import create_device
from app.main import create_app
from app.roughness.service import trusted_spans
from app.trips.models import Trip
from app.trips.service import delete_trip

from .builders import ORIGIN
from .test_roughness import BOX, result_of, stretches
from .test_segments import along

START = datetime(2026, 1, 1, tzinfo=UTC)
_TRIPS = itertools.count(1)
_HOURS = itertools.count(1)


def drive(session, settings, device, anomalies=(), *, south: bool = False,
          coverage: float = 1.0, east_m: float = 0.0, roughness: bool = True) -> Trip:
    """One processed trip over the builders' 1 km road, an hour after the last one."""
    trip = Trip(device_id=device.id, client_trip_id=f"rep-{next(_TRIPS)}", status="processing",
                source="pavetrace-json", notes=[], start_time_known=True, attempts=1)
    session.add(trip)
    session.flush()
    segments = stretches([2.0] * 10, coverage=coverage, east_m=east_m) if roughness else ()
    result = result_of(segments, east_m=east_m, south=south)
    result = replace(result, anomalies=tuple(anomalies))
    merge_trip(session=session, trip_id=trip.id, device_id=device.id, result=result,
               settings=settings, start_time=START + timedelta(hours=next(_HOURS)), t0=1.7e9,
               trusted=trusted_spans(result))
    trip.status = "done"
    session.flush()
    return trip


def published_pothole(session, settings, device_factory, kind: str = "pothole") -> Anomaly:
    """A pothole (or bump) at 500 m, seen northbound by two devices: published."""
    height = -0.05 if kind == "pothole" else 0.07
    for _ in range(2):
        drive(session, settings, device_factory(), [along(kind, 500.0, height_m=height)])
    [a] = session.query(Anomaly).filter(Anomaly.type == kind).all()
    assert a.devices == 2
    return a


def _listed(session, status: str = "current") -> list[int]:
    rows, _ = query_anomalies(session=session, bbox=BOX, type_=None, min_observations=None,
                              limit=100, offset=0, min_devices=2, statuses=statuses_for(status))
    return [r.id for r in rows]


def test_passes_without_detection_make_it_possibly_then_repaired(session, settings,
                                                                 device_factory):
    a = published_pothole(session, settings, device_factory)
    first_seen = a.first_seen
    cars = [device_factory(), device_factory()]
    statuses = []
    for k in range(REPAIRED_MISSES):
        drive(session, settings, cars[k % 2])
        session.refresh(a)
        statuses.append(a.status)
    # two hits then misses: possibly repaired once 3 of the last 5 passes are misses,
    # repaired when the last 5 all are
    assert statuses == ["active", "active", "possibly_repaired", "possibly_repaired",
                        "repaired"]
    assert a.misses == REPAIRED_MISSES
    assert a.last_missed > a.last_seen
    assert a.first_seen == first_seen
    assert _listed(session) == []
    assert _listed(session, "all") == [a.id]
    assert _listed(session, "repaired") == [a.id]
    # a trip that feels it again brings it back (4 misses of the last 5: still possibly)
    drive(session, settings, device_factory(), [along("pothole", 500.0, height_m=-0.05)])
    session.refresh(a)
    assert a.status == "possibly_repaired"
    assert _listed(session) == [a.id]
    for _ in range(2):
        drive(session, settings, device_factory(), [along("pothole", 500.0, height_m=-0.05)])
    session.refresh(a)
    assert a.status == "active"


def test_one_device_alone_cannot_repair_it(session, settings, device_factory):
    a = published_pothole(session, settings, device_factory)
    car = device_factory()
    for _ in range(REPAIRED_MISSES + 2):
        drive(session, settings, car)
    session.refresh(a)
    assert (a.status, a.misses) == ("possibly_repaired", REPAIRED_MISSES + 2)


@pytest.mark.parametrize(("kind", "counted"), [("pothole", False), ("speed_bump", True)])
def test_the_other_direction_misses_a_bump_but_not_a_pothole(session, settings,
                                                            device_factory, kind, counted):
    a = published_pothole(session, settings, device_factory, kind)
    drive(session, settings, device_factory(), south=True)
    session.refresh(a)
    assert a.misses == (1 if counted else 0)


def test_only_trusted_passes_over_it_count(session, settings, device_factory):
    a = published_pothole(session, settings, device_factory)
    drive(session, settings, device_factory(), coverage=0.3)  # profile not trusted there
    drive(session, settings, device_factory(), roughness=False)  # no stretch at all
    drive(session, settings, device_factory(), east_m=40.0)  # a parallel street
    session.refresh(a)
    assert (a.misses, a.last_missed, a.status) == (0, None, "active")


def test_an_unpublished_anomaly_is_never_missed(session, settings, device_factory):
    drive(session, settings, device_factory(), [along("pothole", 500.0, height_m=-0.05)])
    [a] = session.query(Anomaly).all()
    drive(session, settings, device_factory())
    session.refresh(a)
    assert a.misses == 0


def test_deleting_a_trip_takes_its_miss_out(session, settings, device_factory):
    a = published_pothole(session, settings, device_factory)
    cars = [device_factory() for _ in range(3)]
    trips = [drive(session, settings, car) for car in cars]
    session.refresh(a)
    assert (a.misses, a.status) == (3, "possibly_repaired")
    delete_trip(session=session, settings=settings, device=cars[0], trip_id=trips[0].id)
    session.refresh(a)
    assert (a.misses, a.status) == (2, "active")
    assert len(repository.misses_of(session, a.id)) == 2


def test_the_status_rule():
    t = [START + timedelta(days=k) for k in range(10)]
    hit, miss = (lambda k, d="a": (t[k], d)), (lambda k, d="b": (t[k], d))
    assert status_of([hit(0)], []) == "active"
    assert status_of([hit(0), hit(1)], [miss(2), miss(3)]) == "active"
    assert status_of([hit(0), hit(1)], [miss(2), miss(3), miss(4)]) == "possibly_repaired"
    assert status_of([hit(0)], [miss(k, d) for k, d in zip(range(1, 6), "bcbcb", strict=True)]
                     ) == "repaired"
    assert status_of([hit(0)], [miss(k) for k in range(1, 6)]) == "possibly_repaired"
    # the order is time's: the misses before the hits do not count as recent
    assert status_of([hit(k) for k in range(5, 10)], [miss(k) for k in range(5)]) == "active"
    assert POSSIBLY_REPAIRED_MISSES * 2 > RECENT_PASSES


def test_sqlite_leaves_the_repaired_out_from_the_rtree_alone(sqlite_url):
    from sqlalchemy import text

    engine = make_engine(sqlite_url)
    box = (ORIGIN[1] - 0.01, ORIGIN[0] - 0.01, ORIGIN[1] + 0.01, ORIGIN[0] + 0.02)
    with engine.connect() as conn:
        for stmt in (repository.page_select("sqlite", box, min_devices=2,
                                            statuses=repairs.CURRENT),
                     repository.count_select("sqlite", box, min_devices=2,
                                             statuses=repairs.CURRENT)):
            compiled = stmt.compile(dialect=engine.dialect,
                                    compile_kwargs={"literal_binds": True})
            plan = "\n".join(str(r[-1]) for r in conn.execute(
                text(f"EXPLAIN QUERY PLAN {compiled}")))
            assert "SCAN anomalies_rtree VIRTUAL TABLE INDEX" in plan, plan
            assert "SCAN anomalies\n" not in plan + "\n", plan
    engine.dispose()


def test_the_listing_says_status_and_misses(tmp_path):
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'rep.sqlite3'}")
    with TestClient(create_app(settings)) as c:
        with c.app.state.runtime.session_factory() as s:
            devices = [create_device(session=s, label=None)[0] for _ in range(4)]
            for d in devices[:2]:
                drive(s, settings, d, [along("pothole", 500.0, height_m=-0.05)])
            for k in range(REPAIRED_MISSES):
                drive(s, settings, devices[2 + k % 2])
            s.commit()
        box = ",".join(str(v) for v in BOX)
        assert c.get("/v1/anomalies", params={"bbox": box}).json()["numberMatched"] == 0
        every = c.get("/v1/anomalies", params={"bbox": box, "status": "all"})
        assert every.status_code == 200
        [f] = every.json()["features"]
        p = f["properties"]
        assert (p["status"], p["misses"]) == ("repaired", REPAIRED_MISSES)
        assert p["first_seen"] <= p["last_seen"] <= p["last_missed"]
        assert c.get(f"/v1/anomalies/{f['id']}").json()["properties"]["status"] == "repaired"
        bad = c.get("/v1/anomalies", params={"bbox": box, "status": "fixed"})
        assert bad.status_code == 422
        assert "status" in bad.text

