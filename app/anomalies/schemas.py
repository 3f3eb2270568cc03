"""GeoJSON (RFC 7946) of anomalies, with the paging members of OGC API Features."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field

from app.anomalies.models import Anomaly
from app.core.db import as_utc

AnomalyType = Literal["speed_bump", "pothole"]


class PointGeometry(BaseModel):
    type: Literal["Point"] = "Point"
    coordinates: tuple[float, float] = Field(description="[longitude, latitude]")


class AnomalyProperties(BaseModel):
    id: int
    type: AnomalyType
    height_m: float = Field(description="Positive for a bump, negative for a pothole")
    length_m: float
    observations: int = Field(description="Distinct trips that saw it")
    devices: int = Field(description="Distinct devices that saw it")
    confidence: float
    first_seen: str
    last_seen: str


class AnomalyFeature(BaseModel):
    type: Literal["Feature"] = "Feature"
    id: int
    geometry: PointGeometry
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


def feature(a: Anomaly) -> dict:
    return {
        "type": "Feature",
        "id": a.id,
        "geometry": {"type": "Point", "coordinates": [round(a.lon, 8), round(a.lat, 8)]},
        "properties": {
            "id": a.id, "type": a.type, "height_m": round(a.height_m, 4),
            "length_m": round(a.length_m, 3), "observations": a.observations,
            "devices": a.devices, "confidence": round(a.confidence, 3),
            "first_seen": as_utc(a.first_seen).isoformat(),
            "last_seen": as_utc(a.last_seen).isoformat(),
        },
    }
