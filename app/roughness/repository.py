"""Queries of the roughness stretches: by bounding box as the anomalies are (the same
``app.anomalies.repository`` code over another Layer), and their observations."""

from __future__ import annotations

from collections.abc import Sequence

from geoalchemy2 import Geometry
from sqlalchemy import Column, Integer, MetaData, Table, literal_column, select
from sqlalchemy.orm import Session

from app.anomalies.repository import BBox, Layer, bbox_select, find_in_bbox
from app.roughness.models import RoughnessObservation, RoughnessStretch

#: SQLite's R*Tree of the stretches (made by the migration 0007, kept by triggers): each
#: stretch's box in integers of 1e-7 degree and its devices, as the anomalies' R*Tree.
roughness_rtree = Table(
    "roughness_rtree", MetaData(),
    Column("id", Integer, primary_key=True),
    Column("min_lon", Integer), Column("max_lon", Integer),
    Column("min_lat", Integer), Column("max_lat", Integer),
    Column("min_devices", Integer), Column("max_devices", Integer),
)
#: The PostGIS LineString from start to end (made by the migration, GiST-indexed).
roughness_geom = literal_column("roughness_stretches.geom",
                                type_=Geometry("LINESTRING", srid=4326))

STRETCHES = Layer(
    model=RoughnessStretch, rtree=roughness_rtree, geom=roughness_geom,
    fed_by=lambda device_id: select(RoughnessObservation.stretch_id).where(
        RoughnessObservation.device_id == device_id))


def find_stretches(session: Session, bbox: BBox, *, limit: int, offset: int, **filters
                   ) -> tuple[list[RoughnessStretch], int]:
    """One page of the stretches in the box, by id, and how many match."""
    return find_in_bbox(session, bbox, limit=limit, offset=offset, layer=STRETCHES, **filters)


def candidates(session: Session, bbox: BBox) -> list[RoughnessStretch]:
    """Every stretch whose box meets ``bbox``."""
    dialect = session.get_bind().dialect.name
    return list(session.scalars(bbox_select(dialect, bbox, layer=STRETCHES)))


def observations_of(session: Session, stretch_id: int) -> Sequence[RoughnessObservation]:
    return session.scalars(select(RoughnessObservation).where(
        RoughnessObservation.stretch_id == stretch_id)).all()


def observations_of_trip(session: Session, trip_id: str) -> Sequence[RoughnessObservation]:
    return session.scalars(select(RoughnessObservation).where(
        RoughnessObservation.trip_id == trip_id)).all()


def fed_by(session: Session, stretch_id: int, device_id: str) -> bool:
    """Whether an observation of device ``device_id`` is part of the stretch."""
    return session.scalar(select(RoughnessObservation.id).where(
        RoughnessObservation.stretch_id == stretch_id,
        RoughnessObservation.device_id == device_id).limit(1)) is not None
