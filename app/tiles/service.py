"""Tiles of the Web Mercator grid (EPSG:3857, the XYZ scheme of web maps: tile 0/0/0 is the
world, y grows southwards) and their encoding as Mapbox vector tiles (MVT 2.1)."""

from __future__ import annotations

import math

import mapbox_vector_tile
import numpy as np
import shapely
from sqlalchemy.orm import Session

from app.core.config import Settings
from app.core.errors import NotFound
from app.maplayers import LAYERS, MapLayer, Query
from app.maplayers.base import BBox
from app.tiles import repository

#: The radius of the Web Mercator sphere (EPSG:3857: WGS 84's semi-major axis, m).
MERCATOR_RADIUS_M = 6_378_137.0
#: Half the width of the Web Mercator world (m): its x and y run from -this to +this.
MERCATOR_HALF_M = math.pi * MERCATOR_RADIUS_M
#: The southern and northern limit of the Web Mercator grid (degrees): atan(sinh(pi)).
MERCATOR_MAX_LAT = math.degrees(math.atan(math.sinh(math.pi)))
#: Units across a tile: the default of the MVT specification and of ST_AsMVT.
TILE_EXTENT = 4096
#: Units kept around a tile, so that symbols at its edge are not cut: ST_AsMVTGeom's default.
TILE_BUFFER = 64
#: The deepest zoom served: web maps (Leaflet, MapLibre) go to 22; a tile there is ~10 m wide.
MAX_ZOOM = 22
#: The most features of one layer in one tile: a city at low zoom; beyond it, those with the
#: smallest ids (a page of the layer).
MAX_TILE_FEATURES = 20_000
#: The media type of a Mapbox vector tile (IANA).
MVT_MEDIA_TYPE = "application/vnd.mapbox-vector-tile"


def layer_or_404(name: str) -> MapLayer:
    layer = LAYERS.get(name)
    if layer is None:
        raise NotFound(f"There is no tile layer {name!r}; the layers are {', '.join(LAYERS)}.",
                       field="layer")
    return layer


def check_tile(z: int, x: int, y: int) -> None:
    """404 for a tile the grid does not have, saying which are."""
    if z > MAX_ZOOM:
        raise NotFound(f"There is no tile at zoom {z}: the zoom levels go from 0 to {MAX_ZOOM}.",
                       field="z")
    last = 2 ** z - 1
    if x > last or y > last:
        raise NotFound(f"There is no tile {z}/{x}/{y}: at zoom {z}, x and y go from 0 to "
                       f"{last}.", field="x" if x > last else "y")


def _lonlat(mx: float, my: float) -> tuple[float, float]:
    return (math.degrees(mx / MERCATOR_RADIUS_M),
            math.degrees(2 * math.atan(math.exp(my / MERCATOR_RADIUS_M)) - math.pi / 2))


def tile_envelope(z: int, x: int, y: int, *, buffer: float = 0.0) -> BBox:
    """The tile's (min_x, min_y, max_x, max_y) in Web Mercator (m), widened by ``buffer``
    tile units on every side (ST_TileEnvelope, and the margin of ST_AsMVTGeom)."""
    size = 2 * MERCATOR_HALF_M / 2 ** z
    margin = size * buffer / TILE_EXTENT
    min_x = -MERCATOR_HALF_M + x * size
    max_y = MERCATOR_HALF_M - y * size
    return (min_x - margin, max_y - size - margin, min_x + size + margin, max_y + margin)


def tile_bbox(z: int, x: int, y: int) -> BBox:
    """The longitudes and latitudes of the tile and its buffer: the box its features are
    read from."""
    min_x, min_y, max_x, max_y = tile_envelope(z, x, y, buffer=TILE_BUFFER)
    lon0, lat0 = _lonlat(max(min_x, -MERCATOR_HALF_M), min_y)
    lon1, lat1 = _lonlat(min(max_x, MERCATOR_HALF_M), max_y)
    return (max(lon0, -180.0), max(lat0, -90.0), min(lon1, 180.0), min(lat1, 90.0))


def encode(layer: MapLayer, features: list[dict], z: int, x: int, y: int) -> bytes:
    """GeoJSON features (Points and LineStrings) as one layer of a vector tile, as ST_AsMVT
    makes it: in tile units, cut at the tile's buffer, a line shorter than a tile unit the
    point where it starts, with the layer's tile properties (nulls left out).

    Every position is projected, put in tile units and rounded at once (numpy), and the
    features whose positions all lie within the buffer are made at once (shapely's array
    constructors); only a line that leaves the buffer is cut one by one."""
    if not features:
        return b""
    geometries = [f["geometry"] for f in features]
    parts = [[g["coordinates"]] if g["type"] == "Point" else g["coordinates"]
             for g in geometries]
    lengths = np.array([len(p) for p in parts])
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    units = _tile_units(np.array([c for p in parts for c in p], dtype=float), z, x, y)
    rounded = np.round(units)
    low, high = -TILE_BUFFER, TILE_EXTENT + TILE_BUFFER
    inside = np.logical_and.reduceat(np.all((units >= low) & (units <= high), axis=1), starts)
    is_line = np.array([g["type"] == "LineString" for g in geometries])
    # a line that rounds to one tile unit: the point where it starts
    one_unit = np.logical_and.reduceat(
        np.all(rounded == np.repeat(rounded[starts], lengths, axis=0), axis=1), starts)
    lines = inside & is_line & ~one_unit
    points = inside & ~lines
    made = np.empty(len(features), dtype=object)
    made[points] = shapely.points(rounded[starts[points]])
    if lines.any():
        which = np.repeat(lines, lengths)
        made[lines] = shapely.linestrings(rounded[which],
                                          indices=np.repeat(np.arange(lines.sum()),
                                                            lengths[lines]))
    for i in np.flatnonzero(~inside):  # partly or wholly beyond the buffer: cut
        coords = units[starts[i]:starts[i] + lengths[i]]
        made[i] = _in_tile(geometries[i]["type"], coords, low, high)
    rows = []
    for f, geometry in zip(features, made, strict=True):
        if geometry is None:
            continue
        props = {k: f["properties"][k] for k in layer.tile_properties
                 if f["properties"].get(k) is not None}
        rows.append({"geometry": geometry, "properties": props, "id": f["id"]})
    if not rows:
        return b""
    return mapbox_vector_tile.encode([{"name": layer.id, "features": rows}],
                                     default_options={"extents": TILE_EXTENT})


def _tile_units(lonlat: np.ndarray, z: int, x: int, y: int) -> np.ndarray:
    """Positions in the tile's units, y upwards (0 at its bottom edge, TILE_EXTENT at its
    top: the encoder turns them downwards), not yet rounded."""
    min_x, min_y, max_x, _max_y = tile_envelope(z, x, y)
    return (_projected(lonlat) - [min_x, min_y]) * (TILE_EXTENT / (max_x - min_x))


def _in_tile(kind: str, coords: np.ndarray, low: float, high: float):
    """A feature's geometry in the tile (its coordinates in tile units), or None when none of
    it is within the buffer: a Point, a LineString cut at the buffer, or, for a line that is
    shorter than a tile unit once rounded, the point where it starts (ST_AsMVTGeom drops
    such a line; app/tiles/repository.py takes its start)."""
    inside = bool(np.all((coords >= low) & (coords <= high)))
    if kind == "LineString":
        line = coords if inside else _cut(coords, low, high)
        if line is not None:
            rounded = np.round(line)
            if not np.all(rounded == rounded[0]):
                return shapely.linestrings(rounded)
        coords = coords[:1]
        inside = bool(np.all((coords >= low) & (coords <= high)))
    return shapely.points(np.round(coords[0])) if inside else None


def _cut(coords: np.ndarray, low: float, high: float) -> np.ndarray | None:
    """The part of a line within the square [low, high]^2 (its first, when several)."""
    cut = shapely.clip_by_rect(shapely.linestrings(coords), low, low, high, high)
    if cut.is_empty:
        return None
    if cut.geom_type == "MultiLineString":
        cut = cut.geoms[0]
    return np.asarray(cut.coords) if cut.geom_type == "LineString" else None


def _projected(lonlat: np.ndarray) -> np.ndarray:
    """Web Mercator x and y (m) of an (n, 2) array of WGS 84 longitudes and latitudes."""
    lat = np.radians(np.clip(lonlat[:, 1], -MERCATOR_MAX_LAT, MERCATOR_MAX_LAT))
    return np.column_stack([np.radians(lonlat[:, 0]) * MERCATOR_RADIUS_M,
                            np.log(np.tan(np.pi / 4 + lat / 2)) * MERCATOR_RADIUS_M])


def tile(*, session: Session, settings: Settings, layer: MapLayer, z: int, x: int, y: int,
         everything: bool) -> bytes:
    """The layer's tile z/x/y: what the reader may see (published, or everything for an
    agency); empty bytes for a tile with no feature (a valid, empty tile)."""
    check_tile(z, x, y)
    box = tile_bbox(z, x, y)
    if session.get_bind().dialect.name == "postgresql":
        return repository.postgis_tile(session, layer.tile_select(settings, box, everything),
                                       name=layer.id, properties=layer.tile_properties,
                                       z=z, x=x, y=y, extent=TILE_EXTENT, buffer=TILE_BUFFER,
                                       limit=MAX_TILE_FEATURES)
    features, _matched = layer.page(session, settings, Query(
        bbox=box, limit=MAX_TILE_FEATURES, offset=0, everything=everything))
    return encode(layer, features, z, x, y)
