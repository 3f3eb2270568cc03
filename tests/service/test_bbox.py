"""Bounding-box queries: checked input, paging, and an index on both databases (EXPLAIN)."""

from __future__ import annotations

from datetime import UTC, datetime

import numpy as np
import pytest
from sqlalchemy import insert, text

from app.anomalies import repository
from app.anomalies.models import Anomaly
from app.anomalies.service import parse_bbox, query_anomalies
from app.core.config import Settings
from app.core.errors import InvalidInput

NOW = datetime(2026, 1, 1, tzinfo=UTC)


def _insert_grid(session, n_side: int, lon0=7.0, lat0=45.0, step=0.001) -> None:
    rows = [
        {"type": "pothole" if (i + j) % 3 == 0 else "speed_bump", "lat": lat0 + i * step,
         "lon": lon0 + j * step, "accuracy_m": 3.0, "detection_accuracy_m": 3.0,
         "height_m": 0.05, "length_m": 0.8,
         "confidence": 0.9, "observations": 1 + (i * j) % 4, "devices": 1, "first_seen": NOW,
         "last_seen": NOW, "updated_at": NOW}
        for i in range(n_side) for j in range(n_side)
    ]
    session.execute(insert(Anomaly), rows)
    session.flush()


@pytest.mark.parametrize(("bad", "why"), [
    ("1,2,3", "four numbers"),
    ("a,b,c,d", "four numbers"),
    ("7,45,nan,46", "finite"),
    ("7,45,inf,46", "finite"),
    ("7,45,6,46", "inverted"),
    ("7,46,8,45", "inverted"),
    ("7,45,7,45", "inverted"),
    ("-181,45,8,46", "longitudes"),
    ("7,-91,8,46", "latitudes"),
    ("0,0,10,10", "km\\^2"),
])
def test_bad_bboxes_are_refused_with_a_sentence(bad, why):
    with pytest.raises(InvalidInput, match=why) as info:
        parse_bbox(bad, Settings())
    assert info.value.field == "bbox"


def test_southern_and_western_boxes_are_fine():
    assert parse_bbox("-58.5,-34.7,-58.3,-34.5", Settings()) == (-58.5, -34.7, -58.3, -34.5)


def test_query_pages_in_id_order(session):
    _insert_grid(session, 20)
    box = (7.0, 45.0, 7.0095, 45.0095)  # the 10 x 10 corner
    seen, offset = [], 0
    while True:
        rows, matched = query_anomalies(session=session, bbox=box, type_=None,
                                        min_observations=None, limit=30, offset=offset)
        assert matched == 100
        seen += [r.id for r in rows]
        offset += len(rows)
        if offset >= matched:
            break
    assert seen == sorted(seen)
    assert len(set(seen)) == 100
    rows, matched = query_anomalies(session=session, bbox=box, type_="pothole",
                                    min_observations=3, limit=1000, offset=0)
    assert matched == len(rows) > 0
    assert all(r.type == "pothole" and r.observations >= 3 for r in rows)
    for r in rows:
        assert 7.0 <= r.lon <= 7.0095
        assert 45.0 <= r.lat <= 45.0095


def _plan(session, box) -> str:
    dialect = session.get_bind().dialect.name
    stmt = repository.page_select(dialect, box)
    compiled = stmt.compile(dialect=session.get_bind().dialect,
                            compile_kwargs={"literal_binds": True})
    prefix = "EXPLAIN QUERY PLAN " if dialect == "sqlite" else "EXPLAIN "
    rows = session.execute(text(prefix + str(compiled))).all()
    return "\n".join(str(r[-1]) for r in rows)


def test_sqlite_bbox_query_uses_the_rtree_index(sqlite_url):
    from sqlalchemy.orm import Session

    from app.core.db import make_engine

    engine = make_engine(sqlite_url)
    with engine.connect() as conn:
        trans = conn.begin()
        session = Session(bind=conn, join_transaction_mode="create_savepoint")
        _insert_grid(session, 50)
        plan = _plan(session, (7.01, 45.01, 7.02, 45.02))
        trans.rollback()
    engine.dispose()
    assert "SCAN anomalies_rtree VIRTUAL TABLE INDEX" in plan, plan
    assert "SEARCH anomalies USING INTEGER PRIMARY KEY" in plan, plan
    assert "SCAN anomalies\n" not in plan + "\n", plan  # never a scan of the table itself


@pytest.mark.postgres
def test_postgis_bbox_query_uses_the_gist_index(postgres_url):
    from sqlalchemy.orm import Session

    from app.core.db import make_engine

    engine = make_engine(postgres_url)
    with engine.connect() as conn:
        trans = conn.begin()
        session = Session(bind=conn, join_transaction_mode="create_savepoint")
        _insert_grid(session, 150)  # 22 500 anomalies, so the planner has a choice
        session.execute(text("ANALYZE anomalies"))
        plan = _plan(session, (7.01, 45.01, 7.015, 45.015))
        trans.rollback()
    engine.dispose()
    assert "ix_anomalies_geom" in plan, plan
    assert "Seq Scan on anomalies" not in plan, plan


def test_the_spatial_index_follows_updates_and_deletes(session):
    """A moved anomaly is found where it went, a deleted one nowhere; the R*Tree (SQLite)
    or the generated geometry (PostGIS) follows the row."""
    sqlite = session.get_bind().dialect.name == "sqlite"
    _insert_grid(session, 3)
    a = session.query(Anomaly).order_by(Anomaly.id).first()
    a.lat, a.lon = -33.9, 18.4  # moved to Cape Town
    session.flush()
    rows, _ = query_anomalies(session=session, bbox=(18.3, -34.0, 18.5, -33.8), type_=None,
                              min_observations=None, limit=10, offset=0)
    assert [r.id for r in rows] == [a.id]
    if not sqlite:
        # a row without an extent stands at its centre: both ends of its line are there
        x, y, x1, y1 = session.execute(text(
            "SELECT ST_X(ST_StartPoint(geom)), ST_Y(ST_StartPoint(geom)), "
            "ST_X(ST_EndPoint(geom)), ST_Y(ST_EndPoint(geom)) FROM anomalies WHERE id = :i"),
            {"i": a.id}).one()
        np.testing.assert_allclose([x, y, x1, y1], [18.4, -33.9, 18.4, -33.9])
    session.delete(a)
    session.flush()
    rows, _ = query_anomalies(session=session, bbox=(18.3, -34.0, 18.5, -33.8), type_=None,
                              min_observations=None, limit=10, offset=0)
    assert rows == []
    if sqlite:
        np.testing.assert_equal(
            session.execute(text("SELECT count(*) FROM anomalies_rtree")).scalar(),
            session.execute(text("SELECT count(*) FROM anomalies")).scalar())


def test_edges_are_inside_and_counts_agree_with_pages(session):
    _insert_grid(session, 20)
    box = (7.0, 45.0, 7.009, 45.009)  # edges exactly on the grid's points: 10 x 10 inside
    rows, matched = query_anomalies(session=session, bbox=box, type_=None,
                                    min_observations=None, limit=1000, offset=0)
    assert len(rows) == 100
    _, matched = query_anomalies(session=session, bbox=box, type_=None, min_observations=None,
                                 limit=30, offset=0)  # a partial page: counted separately
    assert matched == 100
    by_type = [query_anomalies(session=session, bbox=box, type_=t, min_observations=None,
                               limit=5, offset=0)[1] for t in ("pothole", "speed_bump")]
    assert sum(by_type) == 100
