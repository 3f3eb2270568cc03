"""Queries of anomalies by bounding box: GiST on PostGIS, R*Tree on SQLite, never a table scan."""

from __future__ import annotations

import math
from collections.abc import Sequence
from datetime import datetime

from geoalchemy2 import Geometry
from sqlalchemy import Column, Integer, MetaData, Select, Table, func, literal_column, select
from sqlalchemy.orm import Session

from app.anomalies.models import Anomaly, Detection

#: SQLite's R*Tree (made by the migrations, kept by triggers) holds each position as 32-bit
#: integers of 1e-7 degree (``rtree_i32``): exact at about 1 cm, so it can answer a box on its
#: own, counts included, without touching the table; its third dimension (0004) is the
#: anomaly's distinct devices (min = max), so that it answers the published ones on its own.
RTREE_SCALE = 10_000_000
anomalies_rtree = Table(
    "anomalies_rtree", MetaData(),
    Column("id", Integer, primary_key=True),
    Column("min_lon", Integer), Column("max_lon", Integer),
    Column("min_lat", Integer), Column("max_lat", Integer),
    Column("min_devices", Integer), Column("max_devices", Integer),
)
#: The PostGIS point generated from lon/lat (made by the migration, GiST-indexed).
anomalies_geom = literal_column("anomalies.geom", type_=Geometry("POINT", srid=4326))

BBox = tuple[float, float, float, float]
#: A time interval (aware datetimes), either end None when open.
Interval = tuple[datetime | None, datetime | None]


def _in_rtree(bbox: BBox) -> tuple:
    """The R*Tree's condition for the box: positions on the 1e-7 degree grid inside it."""
    min_lon, min_lat, max_lon, max_lat = bbox
    r, s = anomalies_rtree, RTREE_SCALE
    return (r.c.max_lon >= math.ceil(min_lon * s), r.c.min_lon <= math.floor(max_lon * s),
            r.c.max_lat >= math.ceil(min_lat * s), r.c.min_lat <= math.floor(max_lat * s))


def in_bbox(stmt: Select, dialect: str, bbox: BBox) -> Select:
    """Restrict a select over anomalies to the box (min_lon, min_lat, max_lon, max_lat)."""
    min_lon, min_lat, max_lon, max_lat = bbox
    if dialect == "postgresql":
        envelope = func.ST_MakeEnvelope(min_lon, min_lat, max_lon, max_lat, 4326)
        return stmt.where(anomalies_geom.op("&&")(envelope))
    if dialect == "sqlite":
        r = anomalies_rtree
        return stmt.join(r, r.c.id == Anomaly.id).where(*_in_rtree(bbox))
    return stmt.where(Anomaly.lon.between(min_lon, max_lon), Anomaly.lat.between(min_lat, max_lat))


def bbox_select(
    dialect: str, bbox: BBox, *, type_: str | None = None, min_observations: int | None = None,
    min_devices: int | None = None, fed_by: str | None = None, seen: Interval | None = None,
) -> Select:
    """The anomalies in the box: of ``type_``, seen by at least ``min_observations`` trips and
    ``min_devices`` devices, fed by a detection of device ``fed_by``, and seen by a trip at
    some time of ``seen`` (from first_seen to last_seen; each when given)."""
    stmt = in_bbox(select(Anomaly), dialect, bbox)
    if seen is not None:
        start, end = seen
        if start is not None:
            stmt = stmt.where(Anomaly.last_seen >= start)
        if end is not None:
            stmt = stmt.where(Anomaly.first_seen <= end)
    if type_ is not None:
        stmt = stmt.where(Anomaly.type == type_)
    if min_observations is not None:
        stmt = stmt.where(Anomaly.observations >= min_observations)
    if min_devices is not None:
        stmt = stmt.where(Anomaly.devices >= min_devices)
    if fed_by is not None:
        stmt = stmt.where(Anomaly.id.in_(
            select(Detection.anomaly_id).where(Detection.device_id == fed_by)))
    return stmt


def _rtree_alone(dialect: str, filters: dict) -> bool:
    """Whether SQLite's R*Tree answers on its own: no filter but the devices floor."""
    return dialect == "sqlite" and all(v is None for k, v in filters.items()
                                       if k != "min_devices")


def _rtree_select(bbox: BBox, columns, min_devices: int | None = None) -> Select:
    r = anomalies_rtree
    stmt = select(*columns).select_from(r).where(*_in_rtree(bbox))
    return stmt if min_devices is None else stmt.where(r.c.max_devices >= min_devices)


def page_select(dialect: str, bbox: BBox, *, limit: int = 100, offset: int = 0,
                **filters) -> Select:
    """One page of the box, in id order (``filters`` those of :func:`bbox_select`).

    PostgreSQL orders on ``id + 0`` so that the planner takes the matches from the GiST
    index and sorts them (a few ms for a city's 10^4) rather than walking the primary key
    and testing every row; SQLite, without filters but the devices floor, pages the R*Tree's
    ids alone and reads only the page's rows."""
    if _rtree_alone(dialect, filters):
        r = anomalies_rtree
        ids = (_rtree_select(bbox, [r.c.id], filters.get("min_devices")).order_by(r.c.id)
               .limit(limit).offset(offset))
        return select(Anomaly).where(Anomaly.id.in_(ids)).order_by(Anomaly.id)
    stmt = bbox_select(dialect, bbox, **filters)
    return stmt.order_by(Anomaly.id + 0).limit(limit).offset(offset)


def count_select(dialect: str, bbox: BBox, **filters) -> Select:
    """How many anomalies the box holds (from the R*Tree alone on SQLite without filters but
    the devices floor)."""
    if _rtree_alone(dialect, filters):
        return _rtree_select(bbox, [func.count()], filters.get("min_devices"))
    stmt = bbox_select(dialect, bbox, **filters)
    return select(func.count()).select_from(stmt.with_only_columns(Anomaly.id).subquery())


def find_in_bbox(
    session: Session, bbox: BBox, *, type_: str | None = None, min_observations: int | None = None,
    min_devices: int | None = None, fed_by: str | None = None, seen: Interval | None = None,
    limit: int = 100, offset: int = 0,
) -> tuple[list[Anomaly], int]:
    """One page of the anomalies in the box, ordered by id, and how many match in all."""
    dialect = session.get_bind().dialect.name
    filters = {"type_": type_, "min_observations": min_observations,
               "min_devices": min_devices, "fed_by": fed_by, "seen": seen}
    rows = list(session.scalars(page_select(dialect, bbox, limit=limit, offset=offset,
                                            **filters)))
    if offset == 0 and len(rows) < limit:
        matched = len(rows)
    else:
        matched = session.scalar(count_select(dialect, bbox, **filters)) or 0
    return rows, int(matched)


def candidates(session: Session, bbox: BBox, type_: str) -> list[Anomaly]:
    dialect = session.get_bind().dialect.name
    return list(session.scalars(bbox_select(dialect, bbox, type_=type_)))


def detections_of(session: Session, anomaly_id: int) -> Sequence[Detection]:
    return session.scalars(select(Detection).where(Detection.anomaly_id == anomaly_id)).all()


def fed_by(session: Session, anomaly_id: int, device_id: str) -> bool:
    """Whether a detection of device ``device_id`` is part of the anomaly."""
    return session.scalar(select(Detection.id).where(
        Detection.anomaly_id == anomaly_id, Detection.device_id == device_id).limit(1)) is not None


def detections_of_trip(session: Session, trip_id: str) -> Sequence[Detection]:
    return session.scalars(select(Detection).where(Detection.trip_id == trip_id)).all()


def extent(session: Session, *, min_devices: int | None = None) -> tuple | None:
    """``(min_lon, min_lat, max_lon, max_lat, first_seen, last_seen)`` of the anomalies seen
    by at least ``min_devices`` devices (all without), None when there is none."""
    stmt = select(func.min(Anomaly.lon), func.min(Anomaly.lat), func.max(Anomaly.lon),
                  func.max(Anomaly.lat), func.min(Anomaly.first_seen),
                  func.max(Anomaly.last_seen))
    if min_devices is not None:
        stmt = stmt.where(Anomaly.devices >= min_devices)
    row = session.execute(stmt).one()
    return None if row[0] is None else tuple(row)
