"""A layer of segments of road (the anomalies, the roughness stretches): rows with a centre
(``lat``, ``lon``), a ``start`` and an ``end``, ``devices`` and ``first_seen``/``last_seen``,
in a table that ``app.anomalies.repository`` queries by box (a ``repository.Layer``), under
the anomalies' publishing rule."""

from __future__ import annotations

from collections.abc import Callable
from datetime import date, datetime

from pydantic import BaseModel
from sqlalchemy import ColumnElement, Float, Numeric, Select, cast, func
from sqlalchemy.orm import Session

from app.anomalies import repository
from app.anomalies.schemas import public_day
from app.anomalies.service import publish_floor
from app.core.config import Settings
from app.core.errors import InvalidInput, NotFound
from app.maplayers.base import WORLD, BBox, Extent, MapLayer, Query


def rounded(column, digits: int) -> ColumnElement:
    """``round(column, digits)`` as a double: the SQL of the GeoJSON's ``round(x, digits)``."""
    return cast(func.round(cast(column, Numeric), digits), Float)


def utc_day(column) -> ColumnElement:
    """The UTC day of a timestamp as ``YYYY-MM-DD``: :func:`public_day` in SQL."""
    return func.to_char(func.timezone("UTC", column), "YYYY-MM-DD")


def _day(moment: datetime) -> date:
    return date.fromisoformat(public_day(moment))


def segment_layer(
    *, id: str, title: str, description: str,  # noqa: A002
    table: repository.Layer, feature: Callable[[object, str], dict],
    get: Callable[..., object], properties: type[BaseModel],
    tile_columns: Callable[[type], dict[str, ColumnElement]],
    statuses_for: Callable[[str], tuple[str, ...] | None] | None = None,
) -> MapLayer:
    """The descriptor of a layer of segments. ``feature(row, kind)`` is its GeoJSON feature
    (as its /v1 route answers it); ``get(session=, <id>=, min_devices=)`` the row or NotFound;
    ``tile_columns(model)`` the SQL of each tile property, by name; ``statuses_for(status)``,
    for a layer whose features have a status, the statuses a ``status`` parameter means
    (``current``, the default, leaves the repaired out as its /v1 route does)."""
    model = table.model

    def floor(settings: Settings, everything: bool) -> int | None:
        return None if everything else publish_floor(settings)

    def statuses(status: str | None) -> tuple[str, ...] | None:
        if statuses_for is None:
            if status is not None:
                raise InvalidInput(f"The {id} collection's features have no status; leave "
                                   "status out.", field="status")
            return None
        return statuses_for(status or "current")

    def page(session: Session, settings: Settings, query: Query) -> tuple[list[dict], int]:
        seen = None if query.start is None and query.end is None else (query.start, query.end)
        rows, matched = repository.find_in_bbox(
            session, query.bbox or WORLD, limit=query.limit, offset=query.offset, layer=table,
            min_devices=floor(settings, query.everything), statuses=statuses(query.status),
            seen=seen)
        return [feature(r, query.geometry) for r in rows], matched

    def one(session: Session, settings: Settings, feature_id: int, everything: bool,
            geometry: str) -> dict | None:
        try:
            return feature(get(session, feature_id, floor(settings, everything)), geometry)
        except NotFound:
            return None

    def extent(session: Session, settings: Settings, everything: bool) -> Extent | None:
        found = repository.extent(session, min_devices=floor(settings, everything),
                                  statuses=statuses(None), layer=table)
        if found is None:
            return None
        min_lon, min_lat, max_lon, max_lat, first, last = found
        return Extent(bbox=(min_lon, min_lat, max_lon, max_lat), first_day=_day(first),
                      last_day=_day(last))

    def tile_select(settings: Settings, bbox: BBox, everything: bool) -> Select:
        stmt = repository.bbox_select("postgresql", bbox, layer=table,
                                      min_devices=floor(settings, everything),
                                      statuses=statuses(None))
        columns = tile_columns(model)
        return stmt.with_only_columns(
            table.geom.label("geom"), model.id.label("fid"),
            *(column.label(name) for name, column in columns.items()))

    return MapLayer(id=id, title=title, description=description, properties=properties,
                    page=page, one=one, extent=extent, tile_select=tile_select,
                    tile_properties=tuple(tile_columns(model)))
