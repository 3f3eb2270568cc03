"""Queries of anomalies by bounding box: GiST on PostGIS, R*Tree on SQLite, never a table scan."""

from __future__ import annotations

from collections.abc import Sequence

from geoalchemy2 import Geometry
from sqlalchemy import Column, Float, Integer, MetaData, Select, Table, func, literal_column, select
from sqlalchemy.orm import Session

from app.anomalies.models import Anomaly, Detection

#: The SQLite R*Tree virtual table (made by the migration, kept by triggers).
anomalies_rtree = Table(
    "anomalies_rtree", MetaData(),
    Column("id", Integer, primary_key=True),
    Column("min_lon", Float), Column("max_lon", Float),
    Column("min_lat", Float), Column("max_lat", Float),
)
#: The PostGIS point generated from lon/lat (made by the migration, GiST-indexed).
anomalies_geom = literal_column("anomalies.geom", type_=Geometry("POINT", srid=4326))

BBox = tuple[float, float, float, float]


def in_bbox(stmt: Select, dialect: str, bbox: BBox) -> Select:
    """Restrict a select over anomalies to the box (min_lon, min_lat, max_lon, max_lat)."""
    min_lon, min_lat, max_lon, max_lat = bbox
    if dialect == "postgresql":
        envelope = func.ST_MakeEnvelope(min_lon, min_lat, max_lon, max_lat, 4326)
        return stmt.where(anomalies_geom.op("&&")(envelope))
    if dialect == "sqlite":
        r = anomalies_rtree
        stmt = stmt.join(r, r.c.id == Anomaly.id).where(
            r.c.max_lon >= min_lon, r.c.min_lon <= max_lon,
            r.c.max_lat >= min_lat, r.c.min_lat <= max_lat,
        )
    # the R*Tree keeps 32-bit bounds rounded outwards: filter exactly too
    return stmt.where(Anomaly.lon.between(min_lon, max_lon), Anomaly.lat.between(min_lat, max_lat))


def bbox_select(
    dialect: str, bbox: BBox, *, type_: str | None = None, min_observations: int | None = None
) -> Select:
    stmt = in_bbox(select(Anomaly), dialect, bbox)
    if type_ is not None:
        stmt = stmt.where(Anomaly.type == type_)
    if min_observations is not None:
        stmt = stmt.where(Anomaly.observations >= min_observations)
    return stmt


def page_select(dialect: str, bbox: BBox, *, type_: str | None = None,
                min_observations: int | None = None, limit: int = 100, offset: int = 0) -> Select:
    """One page of the box, in id order. The order is on ``id + 0`` so that the planner
    takes the matches from the spatial index and sorts them (a few ms for a city's 10^4),
    rather than walking the primary key and testing every row against the box."""
    stmt = bbox_select(dialect, bbox, type_=type_, min_observations=min_observations)
    return stmt.order_by(Anomaly.id + 0).limit(limit).offset(offset)


def find_in_bbox(
    session: Session, bbox: BBox, *, type_: str | None = None, min_observations: int | None = None,
    limit: int = 100, offset: int = 0,
) -> tuple[list[Anomaly], int]:
    """One page of the anomalies in the box, ordered by id, and how many match in all."""
    dialect = session.get_bind().dialect.name
    stmt = bbox_select(dialect, bbox, type_=type_, min_observations=min_observations)
    rows = list(session.scalars(page_select(dialect, bbox, type_=type_,
                                            min_observations=min_observations, limit=limit,
                                            offset=offset)))
    if offset == 0 and len(rows) < limit:
        matched = len(rows)
    else:
        matched = session.scalar(select(func.count()).select_from(stmt.subquery())) or 0
    return rows, int(matched)


def candidates(session: Session, bbox: BBox, type_: str) -> list[Anomaly]:
    dialect = session.get_bind().dialect.name
    return list(session.scalars(bbox_select(dialect, bbox, type_=type_)))


def detections_of(session: Session, anomaly_id: int) -> Sequence[Detection]:
    return session.scalars(select(Detection).where(Detection.anomaly_id == anomaly_id)).all()


def detections_of_trip(session: Session, trip_id: str) -> Sequence[Detection]:
    return session.scalars(select(Detection).where(Detection.trip_id == trip_id)).all()
