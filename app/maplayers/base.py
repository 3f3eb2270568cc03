"""What a published layer is, whatever it holds: :class:`MapLayer`."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from datetime import date, datetime

from pydantic import BaseModel
from sqlalchemy import Select
from sqlalchemy.orm import Session

from app.core.config import Settings

BBox = tuple[float, float, float, float]
#: The whole world in longitude and latitude: a query without a box.
WORLD: BBox = (-180.0, -90.0, 180.0, 90.0)


@dataclass(frozen=True)
class Query:
    """What a reader asks of a layer: a box (WGS 84, the world when None), a time interval
    (aware datetimes, either end None when open; no interval: any time), one page, and
    whether the reader sees everything (an agency's key) or only what is published."""

    bbox: BBox | None = None
    start: datetime | None = None
    end: datetime | None = None
    limit: int = 10
    offset: int = 0
    everything: bool = False
    #: The features' geometry: "line" (the segment of road) or "point" (its centre).
    geometry: str = "line"
    #: The status asked for (``StatusQuery`` of app/anomalies: current, all or one), for a
    #: layer whose features have one; None: the layer's default (current).
    status: str | None = None


@dataclass(frozen=True)
class Extent:
    """Where and when a layer's features are: their box and the first and last day."""

    bbox: BBox
    first_day: date
    last_day: date


@dataclass(frozen=True)
class MapLayer:
    """A layer of GeoJSON features with integer ids.

    ``page(session, settings, query)``: one page of features (GeoJSON dicts) in id order and
    how many match in all; ``one(session, settings, feature_id, everything)``: a feature, or
    None when it does not exist or the reader may not see it (its geometry a line, or a
    point); ``extent(session, settings,
    everything)``: None when the layer shows nothing to that reader.

    ``tile_select(settings, bbox, everything)`` is the SQL (PostGIS) of a vector tile's rows:
    a column ``geom`` (the feature's geometry in EPSG:4326), ``fid`` (the feature's id) and
    one column for each name of ``tile_properties``, valued as the GeoJSON feature's
    properties of the same names (the tiles of SQLite take those from ``page``)."""

    id: str
    title: str
    description: str
    #: The model of a feature's properties (the OpenAPI document of /ogc describes them).
    properties: type[BaseModel]
    page: Callable[[Session, Settings, Query], tuple[list[dict], int]]
    one: Callable[[Session, Settings, int, bool, str], dict | None]
    extent: Callable[[Session, Settings, bool], Extent | None]
    tile_select: Callable[[Settings, BBox, bool], Select]
    tile_properties: tuple[str, ...]
