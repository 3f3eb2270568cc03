"""Roughness: every processed trip's IRI of its 100 m stretches merged per stretch of road.

The engine gives a trip's IRI stretch by stretch with the share of each that it could trust
(``coverage``; untrusted distance and unusable profile are left out of it). A stretch
contributes only when it can be trusted: covered at least MIN_COVERAGE, at least
MIN_LENGTH_M long (the trip's last stretch is cut short), with a position at its start,
centre and end, and not within the privacy margin of the trip's start or end (as
anomalies). A stretch that cannot be trusted contributes nothing: it is never a smooth
road.

A trip's stretch joins the stretch of road travelled the same way (heading within
``app.anomalies.service.HEADING_TOLERANCE_DEG``) whose centre is nearest, less than
MATCH_ALONG_M from its own and less than MATCH_ACROSS_M to the side of its line; else it
starts one. A stretch of road keeps the extent of its oldest observation; its IRI is the
median over its trips of each trip's IRI there (a trip that drove it twice counts once,
the coverage-weighted mean of its passes), its spread the interquartile range of those,
its observations the trips and its devices the distinct devices. A trip's stretches are
replaced as a whole in one transaction, as its detections are.

Publishing is the anomalies' rule: a stretch is shown to anyone once trips of
PAVETRACE_PUBLISH_MIN_DEVICES distinct devices covered it, else to agencies' keys and
(``mine=true``) to the devices whose trips fed it."""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import datetime, timedelta

import numpy as np
from sqlalchemy.orm import Session

from app.anomalies import geo
from app.anomalies.privacy import trip_ends
from app.anomalies.service import HEADING_TOLERANCE_DEG, lock_cells
from app.anomalies.support import Support
from app.core.config import Settings
from app.core.db import utcnow
from app.core.errors import NotFound
from app.engine.results import RoughnessSegment, TripResult
from app.roughness import repository
from app.roughness.models import RoughnessObservation, RoughnessStretch

#: The least share of a stretch whose profile the engine trusted for its IRI to count: the
#: IRI of less is that of a shorter, different piece of road than the stretches it would
#: be merged with (ASTM E1926 reports the IRI of a whole section), and a stretch mostly in a
#: gap says more about the gap than about the road.
MIN_COVERAGE = 0.8
#: The least length (m) of a stretch that counts: the engine's stretches are 100 m
#: (``EngineConfig.roughness_segment_m``) but for a trip's last, cut where it ended; one
#: shorter than 90 m covers a different piece of road than the full ones it would merge with.
MIN_LENGTH_M = 90.0
#: How far apart (m) the centres of two trips' stretches of one stretch of road may be: half
#: a 100 m stretch, since trips start anywhere and cut the road into stretches at any offset.
MATCH_ALONG_M = 50.0
#: How far to the side (m) of a stretch's line another's centre may be: two GPS tracks of
#: one lane differ by a few metres (phones report 3-10 m), a parallel street is a block
#: (50 m or more) away, and a dual carriageway's other side fails the heading test.
MATCH_ACROSS_M = 15.0
#: The advisory locks' namespace of roughness merges (the anomalies' is 7401).
LOCK_NAMESPACE = 7402


@dataclass(frozen=True)
class StretchSighting:
    """One trip's trusted stretch, ready to merge."""

    seq: int
    lat: float
    lon: float
    start_lat: float
    start_lon: float
    end_lat: float
    end_lon: float
    heading_deg: float
    length_m: float
    iri_m_per_km: float
    coverage: float
    seen_at: datetime


def trusted(r: RoughnessSegment) -> bool:
    """Whether the engine's stretch can be trusted: an IRI, over at least MIN_COVERAGE of it."""
    return (math.isfinite(r.iri_m_per_km) and math.isfinite(r.coverage)
            and r.coverage >= MIN_COVERAGE)


def trusted_spans(result: TripResult) -> list[tuple[float, float]]:
    """The spans (start_m, end_m) of the trip's distance whose profile can be trusted: its
    trusted stretches. Where a trip's pass over an anomaly may count as a miss."""
    return [(float(r.start_m), float(r.end_m)) for r in result.roughness if trusted(r)]


def stretches_from_result(
    result: TripResult, *, settings: Settings, start_time: datetime, t0: float
) -> list[StretchSighting]:
    """The trip's stretches that can be trusted and may be published (module docstring)."""
    p = result.profile
    ok = np.isfinite(p.lat) & np.isfinite(p.lon) & np.isfinite(p.distance_m)
    if ok.sum() < 2:
        return []
    d, lat, lon, t = p.distance_m[ok], p.lat[ok], p.lon[ok], p.t[ok]
    ends = trip_ends(result, settings)
    out = []
    for seq, r in enumerate(result.roughness):
        if not (trusted(r) and r.end_m - r.start_m >= MIN_LENGTH_M):
            continue
        if r.start_m < d[0] or r.end_m > d[-1]:
            continue  # no position at one of its ends
        mid = 0.5 * (r.start_m + r.end_m)
        (sla, slo), (cla, clo), (ela, elo) = (
            (float(np.interp(x, d, lat)), float(np.interp(x, d, lon)))
            for x in (r.start_m, mid, r.end_m))
        if ends.private(r.start_m, r.end_m, cla, clo):
            continue
        if geo.distance_m(sla, slo, ela, elo) < 1.0:
            continue  # no direction: the positions stood still
        seen = start_time + timedelta(seconds=max(0.0, float(np.interp(mid, d, t)) - t0))
        out.append(StretchSighting(
            seq=seq, lat=cla, lon=clo, start_lat=sla, start_lon=slo, end_lat=ela,
            end_lon=elo, heading_deg=geo.bearing_deg(sla, slo, ela, elo),
            length_m=float(r.end_m - r.start_m), iri_m_per_km=float(r.iri_m_per_km),
            coverage=float(min(1.0, r.coverage)), seen_at=seen))
    return out


def _across_m(s: StretchSighting, stretch: RoughnessStretch) -> float:
    """How far (m) the sighting's centre lies to the side of the stretch's line."""
    ex, ny = geo.local_xy(stretch.end_lat, stretch.end_lon, stretch.start_lat,
                          stretch.start_lon)
    px, py = geo.local_xy(s.lat, s.lon, stretch.start_lat, stretch.start_lon)
    length = math.hypot(ex, ny)
    return abs(ex * py - ny * px) / length if length > 0 else math.hypot(px, py)


def _lock(session: Session, positions) -> None:
    lock_cells(session, positions, MATCH_ALONG_M + MATCH_ACROSS_M, LOCK_NAMESPACE)


def refresh_stretch(session: Session, stretch: RoughnessStretch) -> bool:
    """Recompute a stretch from its observations; delete it when none is left (False)."""
    rows = sorted(OBSERVATIONS.rows_of(session, stretch.id), key=lambda r: r.id)
    if not rows:
        session.delete(stretch)
        return False
    oldest = rows[0]
    for name in ("lat", "lon", "start_lat", "start_lon", "end_lat", "end_lon", "heading_deg",
                 "length_m"):
        setattr(stretch, name, getattr(oldest, name))
    by_trip: dict[str, list] = {}
    for r in rows:
        by_trip.setdefault(r.trip_id, []).append(r)
    values = np.array([np.average([r.iri_m_per_km for r in rs], weights=[r.coverage for r in rs])
                       for rs in by_trip.values()])
    stretch.iri_m_per_km = float(np.median(values))
    q1, q3 = np.percentile(values, [25, 75])
    stretch.spread_m_per_km = float(q3 - q1)
    stretch.observations = len(by_trip)
    stretch.devices = len({r.device_id for r in rows})
    stretch.first_seen = min(r.seen_at for r in rows)
    stretch.last_seen = max(r.seen_at for r in rows)
    stretch.updated_at = utcnow()
    return True


#: The stretches rest on the trips' observations.
OBSERVATIONS = Support(feature=RoughnessStretch, row=RoughnessObservation,
                       feature_id="stretch_id", refresh=refresh_stretch)


def merge_trip_roughness(
    *, session: Session, trip_id: str, device_id: str, stretches: list[StretchSighting],
) -> list[int]:
    """Replace the trip's observations and merge them into stretches of road; returns
    their stretch ids."""
    old = OBSERVATIONS.rows_of_trip(session, trip_id)
    _lock(session, [(s.lat, s.lon) for s in stretches] + [(o.lat, o.lon) for o in old])
    touched = OBSERVATIONS.remove_trip(session, trip_id)
    ids = []
    for s in stretches:
        box = geo.box_around(s.lat, s.lon, MATCH_ALONG_M)
        best, best_d = None, math.inf
        for c in repository.candidates(session, box):
            if geo.heading_difference_deg(s.heading_deg, c.heading_deg) > HEADING_TOLERANCE_DEG:
                continue
            d = geo.distance_m(s.lat, s.lon, c.lat, c.lon)
            if d < MATCH_ALONG_M and d < best_d and _across_m(s, c) <= MATCH_ACROSS_M:
                best, best_d = c, d
        if best is None:
            best = RoughnessStretch(
                lat=s.lat, lon=s.lon, start_lat=s.start_lat, start_lon=s.start_lon,
                end_lat=s.end_lat, end_lon=s.end_lon, heading_deg=s.heading_deg,
                length_m=s.length_m, iri_m_per_km=s.iri_m_per_km, spread_m_per_km=0.0,
                observations=1, devices=1, first_seen=s.seen_at, last_seen=s.seen_at)
            session.add(best)
            session.flush()
        session.add(RoughnessObservation(
            trip_id=trip_id, seq=s.seq, stretch_id=best.id, device_id=device_id, lat=s.lat,
            lon=s.lon, start_lat=s.start_lat, start_lon=s.start_lon, end_lat=s.end_lat,
            end_lon=s.end_lon, heading_deg=s.heading_deg, length_m=s.length_m,
            iri_m_per_km=s.iri_m_per_km, coverage=s.coverage, seen_at=s.seen_at))
        session.flush()
        refresh_stretch(session, best)
        session.flush()
        ids.append(best.id)
    OBSERVATIONS.drop_empty(session, touched - set(ids))
    return ids


def delete_trip_roughness(*, session: Session, trip_id: str) -> set[int]:
    """A deleted trip's stretches leave the roughness: each stretch it fed is recomputed
    from the others' observations, and one left with none is deleted. Returns those
    touched."""
    old = OBSERVATIONS.rows_of_trip(session, trip_id)
    _lock(session, [(o.lat, o.lon) for o in old])
    touched = OBSERVATIONS.remove_trip(session, trip_id)
    OBSERVATIONS.drop_empty(session, touched)
    return touched


# -- the public query --------------------------------------------------------------------

def query_stretches(
    *, session: Session, bbox, limit: int, offset: int, min_observations: int | None = None,
    min_devices: int | None = None, fed_by: str | None = None,
) -> tuple[list[RoughnessStretch], int]:
    """The stretches in the box (ordered by id) and how many match, under the anomalies'
    publishing rule (``min_devices`` the public floor, None for an agency; ``fed_by`` a
    device's own)."""
    return repository.find_stretches(session, bbox, limit=limit, offset=offset,
                                      min_observations=min_observations,
                                      min_devices=min_devices, fed_by=fed_by)


def get_stretch(*, session: Session, stretch_id: int, min_devices: int | None = None,
                device_id: str | None = None) -> RoughnessStretch:
    """The stretch, when the reader may see it (as :func:`app.anomalies.service.get_anomaly`)."""
    stretch = OBSERVATIONS.visible(session, stretch_id, min_devices=min_devices,
                                   device_id=device_id)
    if stretch is None:
        raise NotFound(f"There is no roughness stretch {stretch_id}.", field="stretch_id")
    return stretch
