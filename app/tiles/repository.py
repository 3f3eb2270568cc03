"""A vector tile made by PostGIS: ST_AsMVT over ST_AsMVTGeom of a layer's rows."""

from __future__ import annotations

from sqlalchemy import Select, func, literal_column, select
from sqlalchemy.orm import Session


def postgis_tile(session: Session, rows: Select, *, name: str, properties: tuple[str, ...],
                 z: int, x: int, y: int, extent: int, buffer: int, limit: int) -> bytes:
    """The tile z/x/y of ``rows`` (columns ``geom`` in EPSG:4326, ``fid`` and
    ``properties``): their geometries in tile units, cut at ``buffer``, as layer ``name``. A
    line shorter than a tile unit, which ST_AsMVTGeom drops, is the point where it starts."""
    # the smallest ids first, as on SQLite; "+ 0" keeps the planner on the spatial index
    # rather than walking the primary key in order
    src = rows.order_by(rows.selected_columns.fid + 0).limit(limit).subquery("src")
    envelope = func.ST_TileEnvelope(z, x, y)

    def in_tile(geometry):
        return func.ST_AsMVTGeom(func.ST_Transform(geometry, 3857), envelope, extent, buffer,
                                 True)

    geom = func.coalesce(in_tile(src.c.geom),
                         in_tile(func.ST_StartPoint(src.c.geom))).label("geom")
    t = select(geom, src.c.fid, *(src.c[p] for p in properties)).subquery("t")
    stmt = (select(func.ST_AsMVT(literal_column("t"), name, extent, "geom", "fid"))
            .select_from(t).where(t.c.geom.is_not(None)))
    data = session.scalar(stmt)
    return bytes(data) if data else b""
