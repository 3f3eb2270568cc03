"""Two workers merging at the same place at the same time make one anomaly, not two
(PostgreSQL: transaction advisory locks on the grid cells the merge touches)."""

from __future__ import annotations

import threading
import time
from datetime import UTC, datetime

import pytest
from sqlalchemy import delete, select
from sqlalchemy.orm import sessionmaker

from app.anomalies.models import Anomaly
from app.anomalies.service import merge_trip_detections, sightings_from_result
from app.core.config import Settings
from app.core.db import make_engine
from app.devices.models import Device
from app.devices.service import create_device
from app.trips.models import Trip

from .builders import anomaly, north, trip_result

ORIGIN = (-33.45, -70.66)  # a place no other test uses


@pytest.mark.postgres
def test_concurrent_merges_at_one_place_make_one_anomaly(postgres_url):
    engine = make_engine(postgres_url)
    factory = sessionmaker(bind=engine, expire_on_commit=False)
    settings = Settings(database_url=postgres_url)
    with factory() as s:
        devices = [create_device(session=s, label=f"concurrent {i}")[0] for i in range(2)]
        trips = [Trip(device_id=d.id, client_trip_id="concurrent", status="processing",
                      source="pavetrace-json", notes=[], start_time_known=True, attempts=1)
                 for d in devices]
        s.add_all(trips)
        s.commit()
    first_merged = threading.Event()
    errors = []

    def merge(i: int, hold_s: float) -> None:
        try:
            with factory() as s:
                result = trip_result([anomaly("pothole", 500, height_m=-0.05, east_m=i,
                                              origin=ORIGIN)], origin=ORIGIN)
                sightings = sightings_from_result(result, settings=settings,
                                                  start_time=datetime.now(UTC), t0=1.7e9)
                merge_trip_detections(session=s, trip_id=trips[i].id,
                                      device_id=devices[i].id, sightings=sightings,
                                      settings=settings)
                first_merged.set()
                time.sleep(hold_s)  # still uncommitted: the other worker must wait
                s.commit()
        except Exception as exc:  # reported below
            errors.append(exc)

    a = threading.Thread(target=merge, args=(0, 1.0))
    a.start()
    assert first_merged.wait(10)
    b = threading.Thread(target=merge, args=(1, 0.0))
    b.start()
    a.join(20)
    b.join(20)
    assert errors == []
    lat, lon = north(500, origin=ORIGIN)
    try:
        with factory() as s:
            found = s.scalars(select(Anomaly).where(Anomaly.lat.between(lat - 1e-3, lat + 1e-3),
                                                    Anomaly.lon.between(lon - 1e-3, lon + 1e-3)))
            found = list(found)
            assert len(found) == 1
            assert (found[0].observations, found[0].devices) == (2, 2)
    finally:
        with factory() as s:
            s.execute(delete(Anomaly).where(Anomaly.id.in_([f.id for f in found])))
            s.execute(delete(Device).where(Device.id.in_([d.id for d in devices])))
            s.commit()
        engine.dispose()
