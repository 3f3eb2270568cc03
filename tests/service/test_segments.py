"""Anomalies are segments of road: each keeps its extent (start to end, merged from its
detections as its centre is) and its heading of travel; potholes merge only with detections
travelling the same way, speed bumps across both directions. On both databases, with real
engine results built by hand (builders.py) merged as a processed trip's are."""

from __future__ import annotations

import itertools
from dataclasses import replace
from datetime import UTC, datetime

import numpy as np
import pytest

from app.anomalies import geo
from app.anomalies.models import Anomaly
from app.anomalies.schemas import feature
from app.anomalies.service import (
    HEADING_TOLERANCE_DEG,
    Sighting,
    merge_trip_detections,
    query_anomalies,
    sightings_from_result,
)
from app.trips.models import Trip

from .builders import ORIGIN, anomaly, north, trip_result

START = datetime(2026, 1, 1, tzinfo=UTC)
_TRIPS = itertools.count(1)
BOX = (ORIGIN[1] - 0.01, ORIGIN[0] - 0.01, ORIGIN[1] + 0.01, ORIGIN[0] + 0.02)
LENGTH_M = 1000.0


def along(kind: str, northing_m: float, *, south: bool = False, half_m: float = 1.0,
          east_m: float = 0.0, **kwargs):
    """An anomaly ``northing_m`` north of ORIGIN, 2 * ``half_m`` long, as a trip northbound
    (or southbound, ``south``) over the builders' 1 km road sees it: its start is where that
    trip reaches it first."""
    a = anomaly(kind, northing_m, east_m=east_m, length_m=2 * half_m, **kwargs)
    first, last = (northing_m + half_m, northing_m - half_m) if south else (
        northing_m - half_m, northing_m + half_m)
    (slat, slon), (elat, elon) = north(first, east_m), north(last, east_m)
    centre = LENGTH_M - northing_m if south else northing_m
    return replace(a, start_lat=slat, start_lon=slon, end_lat=elat, end_lon=elon,
                   centre_m=centre, start_m=centre - half_m, end_m=centre + half_m)


def southbound(result):
    """The builders' northbound result driven the other way (from the north end south)."""
    p = result.profile
    return replace(result, profile=replace(p, lat=p.lat[::-1].copy(), lon=p.lon[::-1].copy()))


def merge(session, settings, device, anomalies, *, south: bool = False) -> list[int]:
    trip = Trip(device_id=device.id, client_trip_id=f"seg-{next(_TRIPS)}", status="processing",
                source="pavetrace-json", notes=[], start_time_known=True, attempts=1)
    session.add(trip)
    session.flush()
    result = trip_result(anomalies, length_m=LENGTH_M)
    if south:
        result = southbound(result)
    sightings = sightings_from_result(result, settings=settings, start_time=START, t0=1.7e9)
    return merge_trip_detections(session=session, trip_id=trip.id, device_id=device.id,
                                 sightings=sightings, settings=settings)


def test_a_detection_keeps_its_extent_and_the_trips_heading(session, settings, device_factory):
    [north_id] = merge(session, settings, device_factory(), [
        along("pothole", 500.0, height_m=-0.05, half_m=1.5)])
    [south_id] = merge(session, settings, device_factory(), [
        along("pothole", 600.0, south=True, height_m=-0.05)], south=True)
    a, b = session.get(Anomaly, north_id), session.get(Anomaly, south_id)
    assert a.heading_deg == pytest.approx(0.0, abs=0.5) or a.heading_deg == pytest.approx(
        360.0, abs=0.5)
    assert b.heading_deg == pytest.approx(180.0, abs=0.5)
    assert geo.distance_m(a.start_lat, a.start_lon, *north(498.5)) < 0.05
    assert geo.distance_m(a.end_lat, a.end_lon, *north(501.5)) < 0.05
    # southbound: it starts at its north end
    assert b.start_lat > b.end_lat
    line = feature(a)["geometry"]
    assert line["type"] == "LineString"
    assert line["coordinates"] == [[round(a.start_lon, 8), round(a.start_lat, 8)],
                                   [round(a.end_lon, 8), round(a.end_lat, 8)]]
    point = feature(a, "point")["geometry"]
    assert point == {"type": "Point", "coordinates": [round(a.lon, 8), round(a.lat, 8)]}


def test_potholes_merge_only_with_trips_travelling_their_way(session, settings,
                                                             device_factory):
    pothole = {"height_m": -0.05}
    north_ids = [merge(session, settings, device_factory(), [
        along("pothole", 500.0, **pothole)]) for _ in range(2)]
    south_ids = [merge(session, settings, device_factory(), [
        along("pothole", 500.0, south=True, **pothole)], south=True) for _ in range(2)]
    assert north_ids[0] == north_ids[1]
    assert south_ids[0] == south_ids[1]
    assert north_ids[0] != south_ids[0]
    rows, matched = query_anomalies(session=session, bbox=BOX, type_="pothole",
                                    min_observations=None, limit=10, offset=0)
    assert matched == 2
    headings = sorted(round(r.heading_deg) % 360 for r in rows)
    assert headings == [0, 180]
    assert all(r.observations == 2 and r.devices == 2 for r in rows)


def test_speed_bumps_merge_across_both_directions_and_keep_their_extent(session, settings,
                                                                       device_factory):
    bump = {"height_m": 0.07, "half_m": 2.0}
    [a] = merge(session, settings, device_factory(), [along("speed_bump", 500.0, **bump)])
    [b] = merge(session, settings, device_factory(), [
        along("speed_bump", 500.0, south=True, **bump)], south=True)
    assert a == b
    merged = session.get(Anomaly, a)
    assert merged.observations == 2
    assert merged.devices == 2
    # the southbound detection was turned round: the extent keeps its 4 m, in the
    # direction of the first detection, and does not collapse to its centre
    assert merged.heading_deg == pytest.approx(0.0, abs=0.5) or merged.heading_deg == (
        pytest.approx(360.0, abs=0.5))
    assert geo.distance_m(merged.start_lat, merged.start_lon, *north(498.0)) < 0.05
    assert geo.distance_m(merged.end_lat, merged.end_lon, *north(502.0)) < 0.05


def _sighting(seq: int, heading: float | None, kind: str = "pothole") -> Sighting:
    lat, lon = north(500.0)
    return Sighting(seq=seq, type=kind, lat=lat, lon=lon, accuracy_m=3.0, height_m=-0.05,
                    length_m=0.8, confidence=0.8, speed_mps=5.0, seen_at=START,
                    heading_deg=heading)


def _merge_one(session, settings, device, heading: float | None) -> int:
    """One trip of ``device`` with a pothole at 500 m seen heading ``heading``: its anomaly."""
    trip = Trip(device_id=device.id, client_trip_id=f"seg-{next(_TRIPS)}", status="processing",
                source="pavetrace-json", notes=[], start_time_known=True, attempts=1)
    session.add(trip)
    session.flush()
    [anomaly_id] = merge_trip_detections(session=session, trip_id=trip.id, device_id=device.id,
                                         sightings=[_sighting(0, heading)], settings=settings)
    return anomaly_id


@pytest.mark.parametrize(("turn", "together"), [
    (HEADING_TOLERANCE_DEG - 5.0, True), (HEADING_TOLERANCE_DEG + 5.0, False),
    (-(HEADING_TOLERANCE_DEG - 5.0), True), (180.0, False)])
def test_the_heading_tolerance_decides_for_potholes(session, settings, device_factory, turn,
                                                     together):
    ids = [_merge_one(session, settings, device_factory(), heading)
           for heading in (10.0, (10.0 + turn) % 360.0)]
    assert (ids[0] == ids[1]) is together


def test_an_anomaly_stored_without_heading_merges_either_way(session, settings,
                                                             device_factory):
    ids = [_merge_one(session, settings, device_factory(), heading)
           for heading in (None, 0.0, 180.0)]
    # the first has none; the second gives the anomaly its heading (0); the third, the
    # other way, no longer joins it
    assert ids[0] == ids[1] != ids[2]


def test_the_bbox_finds_a_segment_that_crosses_it(session, settings, device_factory):
    """A long segment whose centre lies outside the box but which crosses it is found."""
    [a] = merge(session, settings, device_factory(), [
        along("speed_bump", 500.0, height_m=0.07, half_m=6.0)])
    merged = session.get(Anomaly, a)
    lat_start = north(495.0)[0]
    box = (ORIGIN[1] - 1e-4, lat_start - 2e-6, ORIGIN[1] + 1e-4, lat_start + 2e-6)
    assert merged.lat > box[3]
    rows, _ = query_anomalies(session=session, bbox=box, type_=None, min_observations=None,
                              limit=10, offset=0)
    assert [r.id for r in rows] == [a]
    assert np.isfinite(merged.heading_deg)
