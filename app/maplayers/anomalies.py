"""The anomalies layer: the published bumps and potholes of app/anomalies, as
``GET /v1/anomalies`` shows them (the same features, the same publishing rule)."""

from __future__ import annotations

from datetime import date, datetime

from sqlalchemy import Float, Numeric, Select, cast, func
from sqlalchemy.orm import Session

from app.anomalies import repository, service
from app.anomalies.models import Anomaly
from app.anomalies.schemas import AnomalyProperties, feature, public_day
from app.core.config import Settings
from app.core.errors import NotFound
from app.maplayers.base import WORLD, BBox, Extent, MapLayer, Query


def _floor(settings: Settings, everything: bool) -> int | None:
    return None if everything else service.publish_floor(settings)


def _page(session: Session, settings: Settings, query: Query) -> tuple[list[dict], int]:
    seen = None if query.start is None and query.end is None else (query.start, query.end)
    rows, matched = service.query_anomalies(
        session=session, bbox=query.bbox or WORLD, type_=None, min_observations=None,
        min_devices=_floor(settings, query.everything), seen=seen, limit=query.limit,
        offset=query.offset)
    return [feature(a) for a in rows], matched


def _one(session: Session, settings: Settings, feature_id: int, everything: bool) -> dict | None:
    try:
        return feature(service.get_anomaly(session=session, anomaly_id=feature_id,
                                           min_devices=_floor(settings, everything)))
    except NotFound:
        return None


def _extent(session: Session, settings: Settings, everything: bool) -> Extent | None:
    found = repository.extent(session, min_devices=_floor(settings, everything))
    if found is None:
        return None
    min_lon, min_lat, max_lon, max_lat, first, last = found
    return Extent(bbox=(min_lon, min_lat, max_lon, max_lat),
                  first_day=_day(first), last_day=_day(last))


def _day(moment: datetime) -> date:
    return date.fromisoformat(public_day(moment))


def _rounded(column, digits: int):
    """``round(column, digits)`` as a double, as :func:`app.anomalies.schemas.feature` rounds."""
    return cast(func.round(cast(column, Numeric), digits), Float)


def _utc_day(column):
    """The UTC day of a timestamp as ``YYYY-MM-DD`` (:func:`public_day` in SQL)."""
    return func.to_char(func.timezone("UTC", column), "YYYY-MM-DD")


TILE_PROPERTIES = ("id", "type", "height_m", "length_m", "severity_mps2", "height_resolved",
                   "observations", "devices", "confidence", "first_seen", "last_seen")


def _tile_select(settings: Settings, bbox: BBox, everything: bool) -> Select:
    stmt = repository.bbox_select("postgresql", bbox, min_devices=_floor(settings, everything))
    return stmt.with_only_columns(
        repository.anomalies_geom.label("geom"), Anomaly.id.label("fid"),
        Anomaly.id.label("id"), Anomaly.type.label("type"),
        _rounded(Anomaly.height_m, 4).label("height_m"),
        _rounded(Anomaly.length_m, 3).label("length_m"),
        _rounded(Anomaly.severity_mps2, 3).label("severity_mps2"),
        Anomaly.height_resolved.label("height_resolved"),
        Anomaly.observations.label("observations"), Anomaly.devices.label("devices"),
        _rounded(Anomaly.confidence, 3).label("confidence"),
        _utc_day(Anomaly.first_seen).label("first_seen"),
        _utc_day(Anomaly.last_seen).label("last_seen"))


ANOMALIES = MapLayer(
    id="anomalies",
    title="Road anomalies",
    description="Speed bumps and potholes found by the phones of ordinary drivers, merged "
    "across trips. Anyone sees those seen by trips of at least PAVETRACE_PUBLISH_MIN_DEVICES "
    "distinct devices; an agency's X-API-Key sees all.",
    geometry_type="Point",
    properties=AnomalyProperties,
    page=_page,
    one=_one,
    extent=_extent,
    tile_select=_tile_select,
    tile_properties=TILE_PROPERTIES,
)
