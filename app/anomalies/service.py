"""Crowdsourcing: every trip's detections merged into public road anomalies.

A detection joins the nearest anomaly of the same type within the merge radius
``clip(2 sqrt(acc_d^2 + acc_a^2), min, max)``, where acc_d is the detection's GPS
accuracy and acc_a the root mean square of the accuracies of the anomaly's
detections (not the shrinking uncertainty of their mean: phones under-report
their error, and two sightings of one feature are measured to be within
2 sqrt(acc_1^2 + acc_2^2) of each other 99 % of the time), else it starts a new
anomaly. An anomaly's position is the mean of its detections weighted by
1/accuracy^2, its height and length the medians, its observations the distinct
trips and its devices the distinct devices.

An anomaly is a segment of road: its start and end are the weighted means of its
detections' starts and ends (as its centre is of their centres), each detection turned to
the anomaly's direction of travel first (a speed bump's detections from the other
direction have start and end swapped), and its heading the weighted circular mean of
theirs. A pothole lies in one lane: its detections merge only with an anomaly whose
heading is within HEADING_TOLERANCE_DEG of theirs; a speed bump spans the road and merges
across both directions. A detection or anomaly whose heading is not known (stored before
segments were) merges either way. A trip's detections are replaced as
a whole in one transaction, so processing a trip twice never counts it twice.

Publishing: an anomaly is shown to anyone only once trips of at least
``PAVETRACE_PUBLISH_MIN_DEVICES`` distinct devices (2) have seen it, since anyone may
register any number of devices but a script's single device must not paint a city
with potholes. Below that it is kept, and shown only to an agency's key
(``X-API-Key``) and to the devices whose trips fed it (``mine=true``).

A detection whose feature was too short for its height to be resolved from the
profile (``height_resolved`` False) keeps a height that is only an estimate of
what the car felt. An anomaly's height is therefore the median over the
detections that resolved it when there are any (an unresolved estimate never moves a
resolved median), else over all of them; ``height_resolved`` says which
(True when any detection resolved it). Its length stays the median over all
detections, as the engine reports no resolution for lengths. Its severity
(``severity_mps2``, the peak vertical acceleration felt at the phone) is the
median over the detections that measured one, None when none did.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from datetime import datetime, timedelta

import numpy as np
from sqlalchemy import text
from sqlalchemy.orm import Session

from app.anomalies import geo, repairs, repository
from app.anomalies.geo import (  # noqa: F401  (the merge's rules, named here too)
    ACROSS_BOTH_DIRECTIONS,
    HEADING_TOLERANCE_DEG,
    same_way,
)
from app.anomalies.models import Anomaly, Detection
from app.anomalies.privacy import TripEnds, trip_ends  # noqa: F401
from app.anomalies.schemas import end_of, start_of
from app.anomalies.support import Support
from app.core.config import Settings
from app.core.db import utcnow
from app.core.errors import InvalidInput, NotFound
from app.engine.results import TripResult

#: Cell size of the advisory locks that keep concurrent merges apart (degrees).
LOCK_CELL_DEG = 0.01
_LOCK_NAMESPACE = 7401


@dataclass(frozen=True)
class Sighting:
    """One detection of one trip, ready to merge."""

    seq: int
    type: str
    lat: float
    lon: float
    accuracy_m: float
    height_m: float
    length_m: float
    confidence: float
    speed_mps: float | None
    seen_at: datetime
    #: Peak vertical acceleration felt at the phone around it (m/s^2); None when not measured.
    severity_mps2: float | None = None
    height_resolved: bool = True
    detected_by: str = "profile"
    #: Its extent along the road (the centre when the engine gave none) and the trip's
    #: direction of travel over it (None when the track does not tell).
    start_lat: float | None = None
    start_lon: float | None = None
    end_lat: float | None = None
    end_lon: float | None = None
    heading_deg: float | None = None

    @property
    def start(self) -> tuple[float, float]:
        return (self.lat, self.lon) if self.start_lat is None else (self.start_lat,
                                                                    self.start_lon)

    @property
    def end(self) -> tuple[float, float]:
        return (self.lat, self.lon) if self.end_lat is None else (self.end_lat, self.end_lon)


def _finite(x: float | None, default: float) -> float:
    return float(x) if x is not None and math.isfinite(x) else default


def sightings_from_result(
    result: TripResult, *, settings: Settings, start_time: datetime, t0: float
) -> list[Sighting]:
    """The trip's detections that may be published: not within ``privacy_margin_m`` of the
    trip's start or end, along the road or in a straight line from its first or last fix."""
    ends = trip_ends(result, settings)
    track = geo.Track(result.profile.distance_m, result.profile.lat, result.profile.lon)
    out = []
    for seq, a in enumerate(result.anomalies):
        if not (math.isfinite(a.lat) and math.isfinite(a.lon)):
            continue
        if ends.private(a.start_m, a.end_m, a.lat, a.lon):
            continue
        extent = {}
        if all(math.isfinite(v) for v in (a.start_lat, a.start_lon, a.end_lat, a.end_lon)):
            extent = {"start_lat": float(a.start_lat), "start_lon": float(a.start_lon),
                      "end_lat": float(a.end_lat), "end_lon": float(a.end_lon)}
        out.append(Sighting(
            **extent, heading_deg=track.heading_at(float(a.centre_m)),
            seq=seq, type=a.type, lat=float(a.lat), lon=float(a.lon),
            accuracy_m=max(1.0, _finite(a.position_accuracy_m, settings.default_accuracy_m)),
            height_m=float(a.height_m), length_m=float(a.length_m),
            confidence=min(1.0, max(0.0, _finite(a.confidence, 0.5))),
            speed_mps=a.speed_mps if math.isfinite(a.speed_mps) else None,
            seen_at=start_time + timedelta(seconds=max(0.0, float(a.t) - t0)),
            severity_mps2=float(a.severity_mps2) if math.isfinite(a.severity_mps2) else None,
            height_resolved=bool(a.height_resolved), detected_by=str(a.detected_by),
        ))
    return out


def merge_radius_m(accuracy_a: float, accuracy_b: float, settings: Settings) -> float:
    """How far apart two sightings of one feature may be: 2 sqrt(a^2 + b^2), clipped."""
    r = 2.0 * math.hypot(accuracy_a, accuracy_b)
    return min(settings.merge_radius_max_m, max(settings.merge_radius_min_m, r))


def lock_cells(session: Session, positions: Iterable[tuple[float, float]], radius_m: float,
               namespace: int) -> None:
    """On PostgreSQL, take transaction advisory locks (in ``namespace``) on the grid cells
    within ``radius_m`` of the positions (lat, lon), in one sorted order (no deadlock), so
    that two workers never merge at one place at once."""
    if session.get_bind().dialect.name != "postgresql":
        return
    cells = set()
    for lat, lon in positions:
        lo0, la0, lo1, la1 = geo.box_around(lat, lon, radius_m)
        for i in range(math.floor(la0 / LOCK_CELL_DEG), math.floor(la1 / LOCK_CELL_DEG) + 1):
            for j in range(math.floor(lo0 / LOCK_CELL_DEG), math.floor(lo1 / LOCK_CELL_DEG) + 1):
                cells.add((i + 9000) * 36001 + (j + 18000))
    for key in sorted(cells):
        session.execute(text("SELECT pg_advisory_xact_lock(:ns, :key)"),
                        {"ns": namespace, "key": key})


def _oriented(rows) -> tuple[float | None, list[tuple[float, float, float, float]]]:
    """The anomaly's heading and each detection's (start_lat, start_lon, end_lat, end_lon)
    turned to it: a detection travelling the other way (more than 90 degrees from the
    first detection that knew its heading: a speed bump's across both directions) has its
    start and end swapped and its heading turned round, so that the extents add up."""
    ordered = sorted(rows, key=lambda r: r.id or 0)
    ref = next((r.heading_deg for r in ordered if r.heading_deg is not None), None)
    headings, weights, ends = [], [], []
    for r in rows:
        (sla, slo), (ela, elo) = start_of(r), end_of(r)
        se = (sla, slo, ela, elo)
        h = r.heading_deg
        if h is not None and ref is not None and geo.heading_difference_deg(h, ref) > 90.0:
            se, h = (ela, elo, sla, slo), (h + 180.0) % 360.0
        if h is not None:
            headings.append(h)
            weights.append(1.0 / r.accuracy_m ** 2)
        ends.append(se)
    return geo.mean_heading_deg(headings, weights), ends


def refresh_anomaly(session: Session, anomaly: Anomaly) -> bool:
    """Recompute an anomaly from its detections; delete it when none is left (returns False)."""
    rows = repository.detections_of(session, anomaly.id)
    if not rows:
        session.delete(anomaly)
        return False
    w = np.array([1.0 / r.accuracy_m ** 2 for r in rows])
    anomaly.lat = float(np.sum(w * [r.lat for r in rows]) / w.sum())
    anomaly.lon = float(np.sum(w * [r.lon for r in rows]) / w.sum())
    anomaly.heading_deg, ends = _oriented(rows)
    e = np.array(ends, float)
    anomaly.start_lat, anomaly.start_lon, anomaly.end_lat, anomaly.end_lon = (
        float(v) for v in (w @ e) / w.sum())
    anomaly.accuracy_m = float(1.0 / math.sqrt(w.sum()))
    anomaly.detection_accuracy_m = float(np.sqrt(np.mean([r.accuracy_m ** 2 for r in rows])))
    resolved = [r for r in rows if r.height_resolved]
    anomaly.height_resolved = bool(resolved)
    anomaly.height_m = float(np.median([r.height_m for r in (resolved or rows)]))
    anomaly.length_m = float(np.median([r.length_m for r in rows]))
    severities = [r.severity_mps2 for r in rows if r.severity_mps2 is not None]
    anomaly.severity_mps2 = float(np.median(severities)) if severities else None
    by_trip: dict[str, float] = {}
    for r in rows:
        by_trip[r.trip_id] = max(by_trip.get(r.trip_id, 0.0), r.confidence)
    anomaly.confidence = float(1.0 - np.prod([1.0 - c for c in by_trip.values()]))
    anomaly.observations = len(by_trip)
    anomaly.devices = len({r.device_id for r in rows})
    anomaly.first_seen = min(r.seen_at for r in rows)
    anomaly.last_seen = max(r.seen_at for r in rows)
    repairs.update_status(session, anomaly, rows)
    anomaly.updated_at = utcnow()
    return True


#: The anomalies rest on their detections.
DETECTIONS = Support(feature=Anomaly, row=Detection, feature_id="anomaly_id",
                     refresh=refresh_anomaly)


def remove_trip_detections(*, session: Session, trip_id: str) -> set[int]:
    """Take a trip's detections out of the anomalies (before it is merged again); returns
    the anomalies it touched (:meth:`Support.remove_trip`)."""
    return DETECTIONS.remove_trip(session, trip_id)


def drop_empty(session: Session, anomaly_ids: set[int]) -> None:
    """Delete the anomalies among ``anomaly_ids`` that no detection supports any more."""
    DETECTIONS.drop_empty(session, anomaly_ids)


def merge_trip_detections(
    *, session: Session, trip_id: str, device_id: str, sightings: list[Sighting],
    settings: Settings, also_lock: Iterable[tuple[float, float]] = (),
) -> list[int]:
    """Replace the trip's detections and merge them into anomalies; returns their anomaly ids.
    The advisory locks cover the sightings and the positions (lat, lon) of ``also_lock``."""
    lock_cells(session, [(s.lat, s.lon) for s in sightings] + list(also_lock),
               settings.merge_radius_max_m, _LOCK_NAMESPACE)
    touched = remove_trip_detections(session=session, trip_id=trip_id)
    ids = []
    for s in sightings:
        box = geo.box_around(s.lat, s.lon, settings.merge_radius_max_m)
        best, best_d = None, math.inf
        for a in repository.candidates(session, box, s.type):
            if not same_way(s.type, s.heading_deg, a.heading_deg):
                continue
            d = geo.distance_m(s.lat, s.lon, a.lat, a.lon)
            if d <= merge_radius_m(s.accuracy_m, a.detection_accuracy_m, settings) and d < best_d:
                best, best_d = a, d
        (start_lat, start_lon), (end_lat, end_lon) = s.start, s.end
        if best is None:
            best = Anomaly(type=s.type, lat=s.lat, lon=s.lon, start_lat=start_lat,
                           start_lon=start_lon, end_lat=end_lat, end_lon=end_lon,
                           heading_deg=s.heading_deg, accuracy_m=s.accuracy_m,
                           detection_accuracy_m=s.accuracy_m, height_m=s.height_m,
                           length_m=s.length_m, confidence=s.confidence,
                           severity_mps2=s.severity_mps2, height_resolved=s.height_resolved,
                           observations=1, devices=1, first_seen=s.seen_at, last_seen=s.seen_at)
            session.add(best)
            session.flush()
        session.add(Detection(
            trip_id=trip_id, seq=s.seq, anomaly_id=best.id, device_id=device_id, type=s.type,
            lat=s.lat, lon=s.lon, start_lat=start_lat, start_lon=start_lon, end_lat=end_lat,
            end_lon=end_lon, heading_deg=s.heading_deg, accuracy_m=s.accuracy_m,
            height_m=s.height_m, length_m=s.length_m, confidence=s.confidence,
            speed_mps=s.speed_mps, seen_at=s.seen_at,
            severity_mps2=s.severity_mps2, height_resolved=s.height_resolved,
            detected_by=s.detected_by,
        ))
        session.flush()
        refresh_anomaly(session, best)
        session.flush()
        ids.append(best.id)
    drop_empty(session, touched - set(ids))
    return ids


def merge_trip(
    *, session: Session, trip_id: str, device_id: str, result: TripResult, settings: Settings,
    start_time: datetime, t0: float, trusted: list[tuple[float, float]],
) -> list[Sighting]:
    """A processed trip's part in the anomalies: its detections merged, and its passes over
    published anomalies it did not detect stored as misses (``app.anomalies.repairs``;
    ``trusted`` the spans of its distance whose profile could be trusted). Returns the
    sightings merged."""
    sightings = sightings_from_result(result, settings=settings, start_time=start_time, t0=t0)
    passes = repairs.passes_over(session, result, ends=trip_ends(result, settings),
                                 trusted=trusted, min_devices=publish_floor(settings),
                                 start_time=start_time, t0=t0,
                                 radius_of=lambda a: merge_radius_m(
                                     a.detection_accuracy_m, a.detection_accuracy_m, settings))
    ids = merge_trip_detections(session=session, trip_id=trip_id, device_id=device_id,
                                sightings=sightings, settings=settings,
                                also_lock=[(q.lat, q.lon) for q in passes])
    repairs.record_misses(session, trip_id=trip_id, device_id=device_id, passes=passes,
                          detected=ids, sightings=sightings, radius_m=settings.merge_radius_max_m)
    return sightings


def delete_trip_anomalies(*, session: Session, trip_id: str, settings: Settings) -> set[int]:
    """A deleted trip leaves the anomalies: its detections (each anomaly recomputed from those
    left, one left with none deleted) and its misses (statuses recomputed), under the same
    advisory locks as a merge. Returns the anomalies touched."""
    detections = repository.detections_of_trip(session, trip_id)
    missed = [session.get(Anomaly, m.anomaly_id)
              for m in repository.misses_of_trip(session, trip_id)]
    lock_cells(session, [(d.lat, d.lon) for d in detections]
               + [(a.lat, a.lon) for a in missed if a is not None],
               settings.merge_radius_max_m, _LOCK_NAMESPACE)
    touched = remove_trip_detections(session=session, trip_id=trip_id)
    drop_empty(session, touched)
    return touched | repairs.forget_trip(session, trip_id)


# -- the public query --------------------------------------------------------------------

def parse_bbox(text_: str, settings: Settings) -> repository.BBox:
    """``minLon,minLat,maxLon,maxLat`` checked: numbers, in range, not inverted, not too large."""
    min_lon, min_lat, max_lon, max_lat = read_bbox(text_)
    area = geo.bbox_area_km2(min_lon, min_lat, max_lon, max_lat)
    if area > settings.max_bbox_area_km2:
        raise InvalidInput(
            f"bbox covers {area:.0f} km^2, more than the limit of "
            f"{settings.max_bbox_area_km2:.0f} km^2; ask for a smaller box.", field="bbox")
    return min_lon, min_lat, max_lon, max_lat


def read_bbox(text_: str) -> repository.BBox:
    """``minLon,minLat,maxLon,maxLat`` checked: numbers, in range, not inverted (any size)."""
    parts = text_.split(",")
    if len(parts) != 4:
        raise InvalidInput("bbox must be four numbers: minLon,minLat,maxLon,maxLat.", field="bbox")
    try:
        min_lon, min_lat, max_lon, max_lat = (float(p) for p in parts)
    except ValueError:
        raise InvalidInput("bbox must be four numbers: minLon,minLat,maxLon,maxLat.",
                           field="bbox") from None
    if not all(math.isfinite(v) for v in (min_lon, min_lat, max_lon, max_lat)):
        raise InvalidInput("bbox holds a value that is not a finite number.", field="bbox")
    if not (-180 <= min_lon <= 180 and -180 <= max_lon <= 180):
        raise InvalidInput("bbox longitudes must lie within -180..180.", field="bbox")
    if not (-90 <= min_lat <= 90 and -90 <= max_lat <= 90):
        raise InvalidInput("bbox latitudes must lie within -90..90.", field="bbox")
    if min_lon >= max_lon or min_lat >= max_lat:
        raise InvalidInput(
            "bbox is inverted or empty: minLon must be below maxLon and minLat below maxLat "
            "(boxes across the antimeridian are not supported).", field="bbox")
    return min_lon, min_lat, max_lon, max_lat


def publish_floor(settings: Settings) -> int | None:
    """The fewest distinct devices an anomaly needs to be shown to anyone (None: no floor)."""
    return settings.publish_min_devices if settings.publish_min_devices > 1 else None


def query_anomalies(
    *, session: Session, bbox: repository.BBox, type_: str | None, min_observations: int | None,
    limit: int, offset: int, min_devices: int | None = None, fed_by: str | None = None,
    statuses: tuple[str, ...] | None = None, seen: repository.Interval | None = None,
) -> tuple[list[Anomaly], int]:
    """The anomalies in the box (ordered by id) and how many match: those seen by at least
    ``min_devices`` devices (the public floor, :func:`publish_floor`; None for an agency), or,
    with ``fed_by``, those a detection of that device is part of; of ``statuses`` (None: any);
    with ``seen``, those a trip saw at some time of that interval."""
    return repository.find_in_bbox(session, bbox, type_=type_, min_observations=min_observations,
                                   min_devices=min_devices, fed_by=fed_by, statuses=statuses,
                                   seen=seen, limit=limit, offset=offset)


def statuses_for(status: str) -> tuple[str, ...] | None:
    """The statuses a listing's ``status`` parameter asks for: ``current`` (the default) all
    but the repaired, ``all`` any (None), else that one."""
    if status == "all":
        return None
    return repairs.CURRENT if status == "current" else (status,)


def get_anomaly(
    *, session: Session, anomaly_id: int, min_devices: int | None = None,
    device_id: str | None = None,
) -> Anomaly:
    """The anomaly, when the reader may see it: seen by at least ``min_devices`` devices, or
    fed by a detection of ``device_id``. Else 404, with the sentence of an anomaly that does
    not exist (an unpublished one is not told apart)."""
    anomaly = DETECTIONS.visible(session, anomaly_id, min_devices=min_devices,
                                 device_id=device_id)
    if anomaly is None:
        raise NotFound(f"There is no anomaly {anomaly_id}.", field="anomaly_id")
    return anomaly
