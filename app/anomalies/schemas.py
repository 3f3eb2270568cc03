"""GeoJSON (RFC 7946) of anomalies, with the paging members of OGC API Features."""

from __future__ import annotations

from datetime import UTC, date, datetime
from typing import Literal

from pydantic import BaseModel, Field

from app.anomalies.models import Anomaly
from app.core.db import as_utc

AnomalyType = Literal["speed_bump", "pothole"]
AnomalyStatus = Literal["active", "possibly_repaired", "repaired"]
#: The ``status`` parameter of the listing: ``current`` all but the repaired.
StatusQuery = Literal["current", "active", "possibly_repaired", "repaired", "all"]
#: What a feature's geometry is: the segment of road (a LineString from start to end, the
#: default) or its centre (a Point).
GeometryKind = Literal["line", "point"]


class PointGeometry(BaseModel):
    type: Literal["Point"] = "Point"
    coordinates: tuple[float, float] = Field(description="[longitude, latitude]")


class LineStringGeometry(BaseModel):
    type: Literal["LineString"] = "LineString"
    coordinates: list[tuple[float, float]] = Field(
        min_length=2, max_length=2,
        description="[[start longitude, start latitude], [end longitude, end latitude]], in "
        "the direction of travel (the two positions are one where the extent is not known)")


def geometry(kind: str, lat: float, lon: float, start: tuple[float, float],
             end: tuple[float, float]) -> dict:
    """A feature's GeoJSON geometry: the LineString from ``start`` to ``end`` (each
    (lat, lon)), or the Point at the centre for ``kind == "point"``."""
    if kind == "point":
        return {"type": "Point", "coordinates": [round(lon, 8), round(lat, 8)]}
    return {"type": "LineString", "coordinates": [[round(start[1], 8), round(start[0], 8)],
                                                  [round(end[1], 8), round(end[0], 8)]]}


class AnomalyProperties(BaseModel):
    id: int
    type: AnomalyType
    height_m: float = Field(
        description="Height above the road on either side (m): positive for a bump, negative "
        "for a pothole. The median over the detections that resolved it from the road profile "
        "when there are any (see height_resolved), else over all of them")
    length_m: float = Field(description="Length along the road (m), the median of its "
                            "detections")
    severity_mps2: float | None = Field(
        description="How hard it is felt: the peak vertical acceleration at the phone around it "
        "(m/s^2), the median of its detections that measured it; null when none did")
    height_resolved: bool = Field(
        description="True when at least one detection resolved its height from the road "
        "profile; false when every detection found it too short for that (shorter than a "
        "tyre's contact patch: a metal bump, a pothole's edge, an expansion joint), and "
        "height_m is then only an estimate of what the cars felt")
    heading_deg: float | None = Field(
        description="The direction of travel over it (degrees clockwise from north), the "
        "direction of the geometry's line; null when not known (seen before segments were "
        "stored). Potholes merge only with detections travelling within 45 degrees of it, "
        "speed bumps across both directions")
    observations: int = Field(description="Distinct trips that saw it")
    devices: int = Field(description="Distinct devices that saw it")
    confidence: float = Field(description="Confidence (0..1) that it is real: 1 - prod(1 - c) "
                              "over its trips, c the highest confidence of each trip's detections")
    first_seen: date = Field(description="The day (UTC, ISO 8601) a trip first saw it. Public "
                             "times are rounded down to the day: with one observation a "
                             "finer time would be the moment one driver passed")
    last_seen: date = Field(description="The day (UTC, ISO 8601) a trip last saw it, rounded "
                            "down to the day as first_seen")
    status: AnomalyStatus = Field(
        description="active; possibly_repaired when most of its last 5 passes (trips that "
        "drove over it in its direction, where their profile could be trusted) did not "
        "detect it, at least 3; repaired when the last 5 all did not, from at least 2 "
        "devices (left out of the listing unless status=all or status=repaired)")
    misses: int = Field(description="Trips that drove over it in its direction without "
                        "detecting it")
    last_missed: date | None = Field(description="The day (UTC) a trip last drove over it "
                                     "without detecting it; null when none did")


class AnomalyFeature(BaseModel):
    type: Literal["Feature"] = "Feature"
    id: int
    geometry: LineStringGeometry | PointGeometry
    properties: AnomalyProperties


class Link(BaseModel):
    href: str
    rel: str
    type: str = "application/geo+json"


class AnomalyCollection(BaseModel):
    type: Literal["FeatureCollection"] = "FeatureCollection"
    features: list[AnomalyFeature]
    numberMatched: int  # noqa: N815  (OGC API Features names)
    numberReturned: int  # noqa: N815
    links: list[Link]


def public_day(moment: datetime) -> str:
    """The UTC day of ``moment`` (``2026-01-01``): all the public may know of when someone
    passed."""
    return as_utc(moment).astimezone(UTC).date().isoformat()


def start_of(a) -> tuple[float, float]:
    """(lat, lon) where a segment starts; its centre when it has no extent (NULL)."""
    return (a.lat, a.lon) if a.start_lat is None else (a.start_lat, a.start_lon)


def end_of(a) -> tuple[float, float]:
    """(lat, lon) where a segment ends; its centre when it has no extent (NULL)."""
    return (a.lat, a.lon) if a.end_lat is None else (a.end_lat, a.end_lon)


def properties(a: Anomaly) -> dict:
    """An anomaly's properties, as every listing shows them (AnomalyProperties)."""
    return {
        "id": a.id, "type": a.type, "height_m": round(a.height_m, 4),
        "length_m": round(a.length_m, 3),
        "severity_mps2": None if a.severity_mps2 is None else round(a.severity_mps2, 3),
        "height_resolved": bool(a.height_resolved),
        "heading_deg": None if a.heading_deg is None else round(a.heading_deg, 1),
        "observations": a.observations,
        "devices": a.devices, "confidence": round(a.confidence, 3),
        "first_seen": public_day(a.first_seen),
        "last_seen": public_day(a.last_seen),
        "status": a.status or "active", "misses": a.misses or 0,
        "last_missed": None if a.last_missed is None else public_day(a.last_missed),
    }


def feature(a: Anomaly, geometry_kind: str = "line") -> dict:
    return {
        "type": "Feature",
        "id": a.id,
        "geometry": geometry(geometry_kind, a.lat, a.lon, start_of(a), end_of(a)),
        "properties": properties(a),
    }


#: The position columns of a CSV row, first after the id: the centre, then start and end.
POSITION_COLUMNS = ("lon", "lat", "start_lon", "start_lat", "end_lon", "end_lat")


def position_row(lat: float, lon: float, start: tuple[float, float],
                 end: tuple[float, float]) -> dict:
    """The position columns of a feature's CSV row (WGS 84 degrees)."""
    return {"lon": round(lon, 8), "lat": round(lat, 8), "start_lon": round(start[1], 8),
            "start_lat": round(start[0], 8), "end_lon": round(end[1], 8),
            "end_lat": round(end[0], 8)}


#: The columns of the anomalies' CSV: the id, the positions, then the properties.
CSV_COLUMNS = ("id", *POSITION_COLUMNS, *(name for name in AnomalyProperties.model_fields
                                          if name != "id"))


def row(a: Anomaly) -> dict:
    """An anomaly as one CSV row (CSV_COLUMNS)."""
    return {"id": a.id, **position_row(a.lat, a.lon, start_of(a), end_of(a)), **properties(a)}
