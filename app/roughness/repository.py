"""Queries of the roughness stretches: by bounding box as the anomalies are (the same
``app.anomalies.repository`` code over another Layer), and their observations."""

from __future__ import annotations

from geoalchemy2 import Geometry
from sqlalchemy import literal_column, select
from sqlalchemy.orm import Session

from app.anomalies.repository import BBox, Layer, bbox_select, find_in_bbox, rtree_table
from app.roughness.models import RoughnessObservation, RoughnessStretch

#: SQLite's R*Tree of the stretches (made by the migration 0007, kept by triggers): each
#: stretch's box in integers of 1e-7 degree and its devices, as the anomalies' R*Tree.
roughness_rtree = rtree_table("roughness_rtree", "lon", "lat", "devices")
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
