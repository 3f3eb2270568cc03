"""Queries of features (anomalies, roughness) by bounding box: GiST on PostGIS, R*Tree on
SQLite, never a table scan."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import datetime

from geoalchemy2 import Geometry
from sqlalchemy import (
    Column,
    ColumnElement,
    Integer,
    MetaData,
    Select,
    Table,
    func,
    literal_column,
    select,
)
from sqlalchemy.orm import Session

from app.anomalies.models import Anomaly, AnomalyMiss, Detection

#: SQLite's R*Tree (made by the migrations, kept by triggers) holds each segment's box as
#: 32-bit integers of 1e-7 degree (``rtree_i32``): exact at about 1 cm, so it can answer a box
#: on its own, counts included, without touching the table; its third dimension (0004) is the
#: anomaly's distinct devices, so that it answers the published ones on its own, and its fourth
#: (0007) the rank of its status (STATUS_RANK), so that it leaves the repaired out on its own
#: too. Since 0007 both hold a value v as the interval [2 v, 2 v + 1] (an interval of zero
#: width in every entry leaves SQLite's R*Tree unsorted; see the migration).
RTREE_SCALE = 10_000_000


def rtree_table(name: str, *dimensions: str) -> Table:
    """An R*Tree virtual table as the queries see it: the id, then min_ and max_ of each
    dimension (made by the migrations; not in the models' metadata)."""
    return Table(name, MetaData(), Column("id", Integer, primary_key=True),
                 *(Column(f"{m}_{d}", Integer) for d in dimensions for m in ("min", "max")))


anomalies_rtree = rtree_table("anomalies_rtree", "lon", "lat", "devices", "status")
#: The PostGIS LineString from start to end generated from the columns (made by the
#: migrations, GiST-indexed).
anomalies_geom = literal_column("anomalies.geom", type_=Geometry("LINESTRING", srid=4326))
#: Each status's rank in the R*Tree (the migration 0007 writes the same numbers).
STATUS_RANK = {"active": 0, "possibly_repaired": 1, "repaired": 2}

BBox = tuple[float, float, float, float]
#: A time interval (aware datetimes), either end None when open.
Interval = tuple[datetime | None, datetime | None]


@dataclass(frozen=True)
class Layer:
    """A table of features queried by bounding box: its model (with ``id`` and ``devices``
    columns), SQLite's R*Tree of it, PostGIS's indexed geometry of it, and the ids of the
    features a device's trips fed. The anomalies are one (ANOMALIES), the roughness's
    stretches another (``app.roughness.repository``)."""

    model: type
    rtree: Table
    geom: ColumnElement
    fed_by: Callable[[str], Select]
    #: Whether the features have a status (its rank the R*Tree's fourth dimension).
    has_status: bool = False


ANOMALIES = Layer(
    model=Anomaly, rtree=anomalies_rtree, geom=anomalies_geom,
    fed_by=lambda device_id: select(Detection.anomaly_id).where(
        Detection.device_id == device_id),
    has_status=True)


def _in_rtree(bbox: BBox, layer: Layer = ANOMALIES) -> tuple:
    """The R*Tree's condition for the box: boxes on the 1e-7 degree grid that meet it."""
    min_lon, min_lat, max_lon, max_lat = bbox
    r, s = layer.rtree, RTREE_SCALE
    return (r.c.max_lon >= math.ceil(min_lon * s), r.c.min_lon <= math.floor(max_lon * s),
            r.c.max_lat >= math.ceil(min_lat * s), r.c.min_lat <= math.floor(max_lat * s))


def in_bbox(stmt: Select, dialect: str, bbox: BBox, layer: Layer = ANOMALIES) -> Select:
    """Restrict a select over the layer to the features whose box meets the box
    (min_lon, min_lat, max_lon, max_lat)."""
    min_lon, min_lat, max_lon, max_lat = bbox
    model = layer.model
    if dialect == "postgresql":
        envelope = func.ST_MakeEnvelope(min_lon, min_lat, max_lon, max_lat, 4326)
        return stmt.where(layer.geom.op("&&")(envelope))
    if dialect == "sqlite":
        r = layer.rtree
        return stmt.join(r, r.c.id == model.id).where(*_in_rtree(bbox, layer))
    return stmt.where(model.lon.between(min_lon, max_lon), model.lat.between(min_lat, max_lat))


def bbox_select(
    dialect: str, bbox: BBox, *, type_: str | None = None, min_observations: int | None = None,
    min_devices: int | None = None, fed_by: str | None = None,
    statuses: tuple[str, ...] | None = None, seen: Interval | None = None,
    layer: Layer = ANOMALIES,
) -> Select:
    """The features in the box: of ``type_``, seen by at least ``min_observations`` trips and
    ``min_devices`` devices, fed by a trip of device ``fed_by``, of one of ``statuses``, and
    seen by a trip at some time of ``seen`` (from first_seen to last_seen; each when
    given)."""
    model = layer.model
    stmt = in_bbox(select(model), dialect, bbox, layer)
    if seen is not None:
        start, end = seen
        if start is not None:
            stmt = stmt.where(model.last_seen >= start)
        if end is not None:
            stmt = stmt.where(model.first_seen <= end)
    if type_ is not None:
        stmt = stmt.where(model.type == type_)
    if min_observations is not None:
        stmt = stmt.where(model.observations >= min_observations)
    if min_devices is not None:
        stmt = stmt.where(model.devices >= min_devices)
    if fed_by is not None:
        stmt = stmt.where(model.id.in_(layer.fed_by(fed_by)))
    if statuses is not None:
        stmt = stmt.where(model.status.in_(statuses))
    return stmt


def _rtree_alone(dialect: str, filters: dict) -> bool:
    """Whether SQLite's R*Tree answers on its own: no filter but the devices floor and the
    statuses (when they are a range of ranks)."""
    return dialect == "sqlite" and _rank_range(filters.get("statuses")) is not False and all(
        v is None for k, v in filters.items() if k not in ("min_devices", "statuses"))


def _rank_range(statuses: tuple[str, ...] | None) -> tuple[int, int] | None | bool:
    """The statuses as a range of R*Tree ranks (None: any; False: not a range)."""
    if statuses is None:
        return None
    ranks = sorted(STATUS_RANK[s] for s in set(statuses))
    return (ranks[0], ranks[-1]) if ranks == list(range(ranks[0], ranks[-1] + 1)) else False


def _rtree_select(bbox: BBox, columns, min_devices: int | None = None,
                  statuses: tuple[str, ...] | None = None, layer: Layer = ANOMALIES) -> Select:
    r = layer.rtree
    stmt = select(*columns).select_from(r).where(*_in_rtree(bbox, layer))
    if min_devices is not None:
        stmt = stmt.where(r.c.max_devices >= 2 * min_devices)
    ranks = _rank_range(statuses)
    if ranks:
        stmt = stmt.where(r.c.max_status >= 2 * ranks[0], r.c.min_status <= 2 * ranks[1] + 1)
    return stmt


def page_select(dialect: str, bbox: BBox, *, limit: int = 100, offset: int = 0,
                layer: Layer = ANOMALIES, **filters) -> Select:
    """One page of the box, in id order (``filters`` those of :func:`bbox_select`).

    PostgreSQL orders on ``id + 0`` so that the planner takes the matches from the GiST
    index and sorts them (a few ms for a city's 10^4) rather than walking the primary key
    and testing every row; SQLite, without filters but the devices floor and the statuses,
    pages the R*Tree's ids alone and reads only the page's rows."""
    model = layer.model
    if _rtree_alone(dialect, filters):
        r = layer.rtree
        ids = (_rtree_select(bbox, [r.c.id], filters.get("min_devices"),
                             filters.get("statuses"), layer)
               .order_by(r.c.id).limit(limit).offset(offset))
        return select(model).where(model.id.in_(ids)).order_by(model.id)
    stmt = bbox_select(dialect, bbox, layer=layer, **filters)
    return stmt.order_by(model.id + 0).limit(limit).offset(offset)


def count_select(dialect: str, bbox: BBox, layer: Layer = ANOMALIES, **filters) -> Select:
    """How many features the box holds (from the R*Tree alone on SQLite without filters but
    the devices floor and the statuses)."""
    if _rtree_alone(dialect, filters):
        return _rtree_select(bbox, [func.count()], filters.get("min_devices"),
                             filters.get("statuses"), layer)
    stmt = bbox_select(dialect, bbox, layer=layer, **filters)
    return select(func.count()).select_from(stmt.with_only_columns(layer.model.id).subquery())


def find_in_bbox(
    session: Session, bbox: BBox, *, limit: int = 100, offset: int = 0,
    layer: Layer = ANOMALIES, **filters,
) -> tuple[list, int]:
    """One page of the features in the box, ordered by id, and how many match in all
    (``filters`` those of :func:`bbox_select`; None for each filter not given)."""
    dialect = session.get_bind().dialect.name
    filters = dict(filters.items())
    for name in ("type_", "min_observations", "min_devices", "fed_by", "statuses", "seen"):
        filters.setdefault(name, None)
    rows = list(session.scalars(page_select(dialect, bbox, limit=limit, offset=offset,
                                            layer=layer, **filters)))
    if offset == 0 and len(rows) < limit:
        matched = len(rows)
    else:
        matched = session.scalar(count_select(dialect, bbox, layer=layer, **filters)) or 0
    return rows, int(matched)


def candidates(session: Session, bbox: BBox, type_: str) -> list[Anomaly]:
    dialect = session.get_bind().dialect.name
    return list(session.scalars(bbox_select(dialect, bbox, type_=type_)))


def detections_of(session: Session, anomaly_id: int) -> Sequence[Detection]:
    return session.scalars(select(Detection).where(Detection.anomaly_id == anomaly_id)).all()


def detections_of_trip(session: Session, trip_id: str) -> Sequence[Detection]:
    return session.scalars(select(Detection).where(Detection.trip_id == trip_id)).all()


def misses_of(session: Session, anomaly_id: int) -> Sequence[AnomalyMiss]:
    return session.scalars(select(AnomalyMiss).where(AnomalyMiss.anomaly_id == anomaly_id)).all()


def misses_of_trip(session: Session, trip_id: str) -> Sequence[AnomalyMiss]:
    return session.scalars(select(AnomalyMiss).where(AnomalyMiss.trip_id == trip_id)).all()


def extent(session: Session, *, min_devices: int | None = None,
           statuses: tuple[str, ...] | None = None, layer: Layer = ANOMALIES) -> tuple | None:
    """``(min_lon, min_lat, max_lon, max_lat, first_seen, last_seen)`` of the layer's features
    (their centres, starts and ends) seen by at least ``min_devices`` devices (all without)
    and of one of ``statuses`` (any without), None when there is none."""
    m = layer.model
    lons, lats = (m.lon, m.start_lon, m.end_lon), (m.lat, m.start_lat, m.end_lat)
    stmt = select(*(func.min(c) for c in lons), *(func.min(c) for c in lats),
                  *(func.max(c) for c in lons), *(func.max(c) for c in lats),
                  func.min(m.first_seen), func.max(m.last_seen))
    if min_devices is not None:
        stmt = stmt.where(m.devices >= min_devices)
    if statuses is not None:
        stmt = stmt.where(m.status.in_(statuses))
    row = session.execute(stmt).one()
    if row[0] is None:
        return None

    def known(values):
        return [v for v in values if v is not None]

    return (min(known(row[0:3])), min(known(row[3:6])), max(known(row[6:9])),
            max(known(row[9:12])), row[12], row[13])
