"""Repaired potholes: a feature that trips keep driving over without feeling it has probably
been filled (or a bump taken away).

For each processed trip, the published anomalies on its path are found: within the merge
radius of its track (at most PASS_RADIUS_MAX_M), where its profile could be trusted (the
stretches the roughness layer trusts) and outside the privacy margin of its start and end,
and, for a pothole, travelled in its direction (heading within
``geo.HEADING_TOLERANCE_DEG``; a speed bump either way). Each one the trip did not detect
(no detection of the trip merged into it or lies, of its type and way, within the largest
merge radius of it) is a miss, stored with the trip (``anomaly_misses``).

An anomaly's passes are its trips that detected it (hits, at their first detection's
time) and its misses, in time order. Of the last RECENT_PASSES, when at least
POSSIBLY_REPAIRED_MISSES are misses and they are most of them, it is
``possibly_repaired``; when the last REPAIRED_MISSES passes are all misses, by trips of at
least REPAIRED_MIN_DEVICES devices (as publishing asks two devices to put a pothole on the
map, it takes two to take one off), it is ``repaired``, and drops out of the public listing
unless ``status=all`` is asked for; else ``active``. A new detection makes it active again
as soon as the recent passes are no longer mostly misses."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta

import numpy as np
from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from app.anomalies import geo, repository
from app.anomalies.models import Anomaly, AnomalyMiss
from app.anomalies.privacy import TripEnds
from app.engine.results import TripResult

#: The most (m) a trip's track may pass from an anomaly's centre to have driven over it. The
#: radius is the merge's for two sightings of the anomaly's detection accuracy (a detection
#: of the trip there would have joined it: clip(2 sqrt(2) acc, 5 m, ...)), at most this: a
#: lane is 3-3.5 m wide and a parallel street a block away, and with the phones' 3-5 m the
#: track and the anomaly's mean are measured to lie up to 6 m apart where a car did drive
#: over it (tests/service/test_repairs_stack.py: 4.3 m from the true pothole, 1-3 m
#: between the true one and the merged one).
PASS_RADIUS_MAX_M = 10.0
#: The spacing (m) at which the track is sampled to find the passes.
TRACK_STEP_M = 1.0
#: The length (m) of the track's pieces whose boxes query the anomalies.
QUERY_PIECE_M = 500.0
#: How many of an anomaly's latest passes (hits and misses) decide its status: enough that
#: one phone that did not feel it (a wheel beside it, a soft suspension) does not decide,
#: few enough that a repair shows within days on a street a few cars a day report on.
RECENT_PASSES = 5
#: Misses among the recent passes that make it "possibly_repaired" (and a majority of them).
POSSIBLY_REPAIRED_MISSES = 3
#: The latest passes that must all be misses for "repaired".
REPAIRED_MISSES = 5
#: The distinct devices those misses must come from for "repaired".
REPAIRED_MIN_DEVICES = 2

STATUSES = ("active", "possibly_repaired", "repaired")
#: What the public listing shows unless ``status`` says otherwise: all but the repaired.
CURRENT = ("active", "possibly_repaired")


@dataclass(frozen=True)
class Pass:
    """A trip's pass over an anomaly, found on its track."""

    anomaly_id: int
    lat: float
    lon: float
    type: str
    heading_deg: float | None
    passed_at: datetime


def _track(result: TripResult, ends: TripEnds, trusted: Sequence[tuple[float, float]]):
    """The trip's track sampled every TRACK_STEP_M where a pass may count: positioned, in a
    trusted stretch, outside the privacy margin. Returns (along, lat, lon, t) arrays."""
    p = result.profile
    ok = np.isfinite(p.lat) & np.isfinite(p.lon) & np.isfinite(p.distance_m)
    d, lat, lon, t = p.distance_m[ok], p.lat[ok], p.lon[ok], p.t[ok]
    if d.size < 2:
        return (np.empty(0),) * 4
    grid = np.arange(d[0], d[-1], TRACK_STEP_M)
    keep = np.zeros(grid.size, bool)
    for a, b in trusted:
        keep |= (grid >= a) & (grid <= b)
    keep &= (grid - ends.d_start >= ends.margin_m) & (ends.d_end - grid >= ends.margin_m)
    grid = grid[keep]
    la, lo, tt = (np.interp(grid, d, x) for x in (lat, lon, t))
    for end_lat, end_lon in ends.ends:
        x, y = geo.local_xy(la, lo, end_lat, end_lon)
        far = np.hypot(x, y) >= ends.margin_m
        grid, la, lo, tt = grid[far], la[far], lo[far], tt[far]
    return grid, la, lo, tt


def passes_over(
    session: Session, result: TripResult, *, ends: TripEnds,
    trusted: Sequence[tuple[float, float]], min_devices: int | None, start_time: datetime,
    t0: float, radius_of: Callable[[Anomaly], float],
) -> list[Pass]:
    """The published anomalies (seen by ``min_devices`` devices; any with None) that the trip
    drove over in their direction where a pass counts (module docstring); ``trusted`` the
    trip's trusted spans along its distance (m), ``radius_of`` how close to an anomaly the
    track must come (capped at PASS_RADIUS_MAX_M)."""
    along, lat, lon, t = _track(result, ends, trusted)
    if along.size == 0:
        return []
    track = geo.Track(result.profile.distance_m, result.profile.lat, result.profile.lon)
    dialect = session.get_bind().dialect.name
    found: dict[int, Anomaly] = {}
    pieces = np.floor((along - along[0]) / QUERY_PIECE_M).astype(int)
    for k in np.unique(pieces):
        sel = pieces == k
        la, lo = lat[sel], lon[sel]
        x0, y0, _, _ = geo.box_around(float(la.min()), float(lo.min()), PASS_RADIUS_MAX_M)
        _, _, x1, y1 = geo.box_around(float(la.max()), float(lo.max()), PASS_RADIUS_MAX_M)
        stmt = repository.bbox_select(dialect, (x0, y0, x1, y1), min_devices=min_devices)
        for a in session.scalars(stmt):
            found[a.id] = a
    out = []
    for a in found.values():
        x, y = geo.local_xy(lat, lon, a.lat, a.lon)
        r = np.hypot(x, y)
        i = int(np.argmin(r))
        if r[i] > min(PASS_RADIUS_MAX_M, radius_of(a)):
            continue
        heading = track.heading_at(float(along[i]))
        if not geo.same_way(a.type, heading, a.heading_deg):
            continue
        out.append(Pass(anomaly_id=a.id, lat=a.lat, lon=a.lon, type=a.type,
                        heading_deg=heading,
                        passed_at=start_time + timedelta(seconds=max(0.0, float(t[i]) - t0))))
    return sorted(out, key=lambda q: q.anomaly_id)


def status_of(hits: Iterable[tuple[datetime, str]], misses: Iterable[tuple[datetime, str]]
              ) -> str:
    """The status from an anomaly's hits and misses, each (time, device id)."""
    passes = sorted([(t, False, d) for t, d in hits] + [(t, True, d) for t, d in misses])
    recent = passes[-RECENT_PASSES:]
    missed = [d for _, miss, d in recent if miss]
    last = passes[-REPAIRED_MISSES:]
    if (len(last) == REPAIRED_MISSES and all(miss for _, miss, _ in last)
            and len({d for _, _, d in last}) >= REPAIRED_MIN_DEVICES):
        return "repaired"
    if len(missed) >= POSSIBLY_REPAIRED_MISSES and 2 * len(missed) > len(recent):
        return "possibly_repaired"
    return "active"


def update_status(session: Session, anomaly: Anomaly, detections=None) -> None:
    """Recompute an anomaly's status, misses and last_missed from its detections (given, or
    read) and its misses."""
    rows = repository.detections_of(session, anomaly.id) if detections is None else detections
    first_by_trip: dict[str, tuple[datetime, str]] = {}
    for r in rows:
        if r.trip_id not in first_by_trip or r.seen_at < first_by_trip[r.trip_id][0]:
            first_by_trip[r.trip_id] = (r.seen_at, r.device_id)
    misses = repository.misses_of(session, anomaly.id)
    anomaly.misses = len(misses)
    anomaly.last_missed = max((m.missed_at for m in misses), default=None)
    anomaly.status = status_of(first_by_trip.values(),
                               [(m.missed_at, m.device_id) for m in misses])


def forget_trip(session: Session, trip_id: str) -> set[int]:
    """Take a trip's misses out (deleted or processed again): the anomalies they were of get
    their status recomputed. Returns those anomalies."""
    touched = {m.anomaly_id for m in repository.misses_of_trip(session, trip_id)}
    if not touched:
        return set()
    session.execute(delete(AnomalyMiss).where(AnomalyMiss.trip_id == trip_id))
    session.flush()
    for anomaly_id in sorted(touched):
        anomaly = session.get(Anomaly, anomaly_id)
        if anomaly is not None:
            update_status(session, anomaly)
    session.flush()
    return touched


def record_misses(
    session: Session, *, trip_id: str, device_id: str, passes: Sequence[Pass],
    detected: Iterable[int], sightings: Sequence, radius_m: float,
) -> list[int]:
    """Store the trip's misses: its passes over anomalies it did not detect (none of its
    detections merged into it, nor lies of its type and way within ``radius_m``). Returns the
    anomalies missed."""
    forget_trip(session, trip_id)
    detected = set(detected)
    # the anomalies that still exist, read now (the merge's locks are held): the passes were
    # found before them, and another worker may have deleted one since (a trip of its own
    # deleted or processed again without it); the session's identity map would not say so
    candidates = {q.anomaly_id for q in passes} - detected
    alive = set(session.scalars(select(Anomaly.id).where(Anomaly.id.in_(candidates)))
                ) if candidates else set()
    missed = []
    for q in passes:
        if q.anomaly_id not in alive:
            continue  # detected, or gone
        if any(s.type == q.type and geo.same_way(q.type, s.heading_deg, q.heading_deg)
               and geo.distance_m(s.lat, s.lon, q.lat, q.lon) <= radius_m for s in sightings):
            continue
        session.add(AnomalyMiss(anomaly_id=q.anomaly_id, trip_id=trip_id, device_id=device_id,
                                missed_at=q.passed_at))
        missed.append(q.anomaly_id)
    session.flush()
    for anomaly_id in missed:
        anomaly = session.get(Anomaly, anomaly_id)
        if anomaly is not None:
            update_status(session, anomaly)
    session.flush()
    return missed
