"""GeoJSON (RFC 7946) of the roughness stretches, with the paging members of OGC API Features."""

from __future__ import annotations

from datetime import date
from typing import Literal

from pydantic import BaseModel, Field

from app.anomalies.schemas import (
    POSITION_COLUMNS,
    LineStringGeometry,
    Link,
    PointGeometry,
    geometry,
    position_row,
    public_day,
)
from app.roughness.models import RoughnessStretch


class RoughnessProperties(BaseModel):
    id: int
    iri_m_per_km: float = Field(
        description="International Roughness Index of the stretch (m/km, ASTM E1926): the "
        "median over its trips of each trip's IRI there")
    spread: float = Field(description="Interquartile range of its trips' IRIs (m/km); 0 with "
                          "one trip")
    observations: int = Field(description="Distinct trips whose stretches merged into it")
    devices: int = Field(description="Distinct devices whose trips covered it")
    length_m: float = Field(description="Length of the stretch (m), that of its oldest trip's")
    heading_deg: float = Field(description="The direction of travel (degrees clockwise from "
                               "north), from start to end")
    first_seen: date = Field(description="The day (UTC) a trip first covered it")
    last_seen: date = Field(description="The day (UTC) a trip last covered it")


class RoughnessFeature(BaseModel):
    type: Literal["Feature"] = "Feature"
    id: int
    geometry: LineStringGeometry | PointGeometry
    properties: RoughnessProperties


class RoughnessCollection(BaseModel):
    type: Literal["FeatureCollection"] = "FeatureCollection"
    features: list[RoughnessFeature]
    numberMatched: int  # noqa: N815  (OGC API Features names)
    numberReturned: int  # noqa: N815
    links: list[Link]


def properties(s: RoughnessStretch) -> dict:
    return {
        "id": s.id, "iri_m_per_km": round(s.iri_m_per_km, 3),
        "spread": round(s.spread_m_per_km, 3), "observations": s.observations,
        "devices": s.devices, "length_m": round(s.length_m, 1),
        "heading_deg": round(s.heading_deg, 1),
        "first_seen": public_day(s.first_seen), "last_seen": public_day(s.last_seen),
    }


def feature(s: RoughnessStretch, geometry_kind: str = "line") -> dict:
    return {
        "type": "Feature", "id": s.id,
        "geometry": geometry(geometry_kind, s.lat, s.lon, (s.start_lat, s.start_lon),
                             (s.end_lat, s.end_lon)),
        "properties": properties(s),
    }


#: The columns of the roughness's CSV: the id, the positions, then the properties.
CSV_COLUMNS = ("id", *POSITION_COLUMNS, *(name for name in RoughnessProperties.model_fields
                                          if name != "id"))


def row(s: RoughnessStretch) -> dict:
    """A stretch as one CSV row (CSV_COLUMNS)."""
    return {"id": s.id, **position_row(s.lat, s.lon, (s.start_lat, s.start_lon),
                                       (s.end_lat, s.end_lon)), **properties(s)}
