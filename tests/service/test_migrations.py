"""The migrations are code: they build the models' schema on both databases, and go down
and up again."""

from __future__ import annotations

import os
from datetime import UTC, datetime

import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import create_engine, inspect, text

from app.core.db import Base
from app.run import alembic_config, migrate


def _differences(url: str) -> list:
    engine = create_engine(url)
    with engine.connect() as conn:
        diffs = compare_metadata(MigrationContext.configure(conn), Base.metadata)
    engine.dispose()
    # what the models do not map on purpose: PostGIS's geom and tables, SQLite's R*Tree
    ignored = ("geom", "anomalies_rtree", "roughness_rtree", "spatial_ref_sys")
    return [d for d in diffs if not any(name in repr(d) for name in ignored)]


def test_sqlite_schema_matches_the_models_and_goes_down_and_up(tmp_path):
    url = f"sqlite:///{tmp_path / 'm.sqlite3'}"
    migrate(url=url)
    assert _differences(url) == []
    engine = create_engine(url)
    assert "anomalies_rtree" in inspect(engine).get_table_names()
    engine.dispose()
    command.downgrade(alembic_config(url), "base")
    engine = create_engine(url)
    assert set(inspect(engine).get_table_names()) == {"alembic_version"}
    engine.dispose()
    migrate(url=url)
    assert _differences(url) == []


@pytest.mark.postgres
def test_postgres_schema_matches_the_models_with_a_gist_index(postgres_url):
    assert _differences(postgres_url) == []
    engine = create_engine(postgres_url)
    indexes = {i["name"] for i in inspect(engine).get_indexes("anomalies")}
    engine.dispose()
    assert "ix_anomalies_geom" in indexes


@pytest.mark.postgres
def test_postgres_goes_down_and_up():
    from .conftest import drop_postgres_database, fresh_postgres_database

    name = "pavetrace_test_migrations"
    url = fresh_postgres_database(name)
    try:
        migrate(url=url)
        command.downgrade(alembic_config(url), "base")
        engine = create_engine(url)
        tables = set(inspect(engine).get_table_names()) - {"spatial_ref_sys"}
        engine.dispose()
        assert tables == {"alembic_version"}
        migrate(url=url)
        assert _differences(url) == []
    finally:
        drop_postgres_database(name)


# -- 0002: severity, height resolution and detector ------------------------------------------

_NEW_COLUMNS = {("detections", "severity_mps2"), ("detections", "height_resolved"),
                ("detections", "detected_by"), ("anomalies", "severity_mps2"),
                ("anomalies", "height_resolved")}


#: Columns that later revisions add (0003: the job lease), absent at 0002.
_LATER_COLUMNS = {("trips", "lease_expires_at"), ("trips", "lease_owner"), ("trips", "retry_at"),
                  ("devices", "revoked_at"), ("trips", "anomaly_count"),
                  ("trip_uploads", "dropped_at"), ("trips", "samples"),
                  # 0007: segments and repaired potholes
                  *{(table, column) for table in ("anomalies", "detections")
                    for column in ("start_lat", "start_lon", "end_lat", "end_lon", "heading_deg")},
                  ("anomalies", "status"), ("anomalies", "misses"), ("anomalies", "last_missed")}
#: Indexes that later revisions add (0005: a device's trips, the uploads still kept; 0006: the
#: push sessions' and messages').
_LATER_INDEXES = {"ix_trips_device_id_uploaded_at", "ix_trip_uploads_kept",
                  "ix_push_secrets_device_id", "ix_push_sessions_status_last_message_at",
                  "ix_push_sessions_trip_id", "ix_push_messages_push_session_id"}
#: Tables that later revisions add (0004: agency keys; 0006: push; 0007: repairs, roughness),
#: absent at 0002.
_LATER_TABLES = {"agency_keys", "push_secrets", "push_sessions", "push_messages",
                 "anomaly_misses", "roughness_stretches", "roughness_observations"}


def _but_later_columns(diffs: list) -> list:
    return [d for d in diffs
            if not (d[0] == "add_column" and (d[2], d[3].name) in _LATER_COLUMNS)
            and not (d[0] == "add_table" and d[1].name in _LATER_TABLES)
            and not (d[0] == "add_index" and (d[1].name in _LATER_INDEXES
                                              or d[1].table.name in _LATER_TABLES))]


def _rows_at_0001(conn) -> None:
    """A device, a trip, an anomaly and its detection as revision 0001 stored them."""
    now = datetime(2026, 6, 1, tzinfo=UTC)
    conn.execute(text("INSERT INTO devices (id, token_hash, created_at) VALUES ('d', 'h', :now)"),
                 {"now": now})
    conn.execute(text(
        "INSERT INTO trips (id, device_id, client_trip_id, status, source, notes, "
        "start_time_known, uploaded_at, enqueued_at, attempts) VALUES ('t', 'd', 'c', 'done', "
        "'native', '[]', :yes, :now, :now, 1)"), {"now": now, "yes": True})
    conn.execute(text(
        "INSERT INTO anomalies (id, type, lat, lon, accuracy_m, detection_accuracy_m, height_m, "
        "length_m, confidence, observations, devices, first_seen, last_seen, updated_at) "
        "VALUES (1, 'pothole', 45.1, 7.2, 3, 3, -0.04, 0.8, 0.9, 1, 1, :now, :now, :now)"),
        {"now": now})
    conn.execute(text(
        "INSERT INTO detections (trip_id, seq, anomaly_id, device_id, type, lat, lon, "
        "accuracy_m, height_m, length_m, confidence, seen_at) VALUES ('t', 0, 1, 'd', "
        "'pothole', 45.1, 7.2, 3, -0.04, 0.8, 0.9, :now)"), {"now": now})


def _columns(url: str) -> set[tuple[str, str]]:
    engine = create_engine(url)
    found = {(table, c["name"]) for table in ("anomalies", "detections")
             for c in inspect(engine).get_columns(table)}
    engine.dispose()
    return found


def _anomalies_near(conn, dialect: str, lon: float, lat: float = 45.1) -> list[int]:
    """The spatial index's answer for a box of +-0.001 degree around (lon, lat)."""
    box = {"x0": lon - 1e-3, "y0": lat - 1e-3, "x1": lon + 1e-3, "y1": lat + 1e-3}
    if dialect == "sqlite":
        sql = ("SELECT id FROM anomalies_rtree WHERE min_lon >= :x0 * 1e7 AND max_lon <= :x1 * 1e7 "
               "AND min_lat >= :y0 * 1e7 AND max_lat <= :y1 * 1e7")
    else:
        sql = "SELECT id FROM anomalies WHERE geom && ST_MakeEnvelope(:x0, :y0, :x1, :y1, 4326)"
    return [row[0] for row in conn.execute(text(sql), box)]


def _severity_revision_goes_up_and_down(url: str) -> None:
    config = alembic_config(url)
    command.upgrade(config, "0001")
    engine = create_engine(url)
    with engine.begin() as conn:
        _rows_at_0001(conn)
    engine.dispose()

    command.upgrade(config, "0002")
    assert _but_later_columns(_differences(url)) == []
    engine = create_engine(url)
    dialect = engine.dialect.name
    with engine.begin() as conn:
        det = conn.execute(text("SELECT severity_mps2, height_resolved, detected_by "
                                "FROM detections")).one()
        ano = conn.execute(text("SELECT severity_mps2, height_resolved FROM anomalies")).one()
        # rows stored before were the profile detector's, resolved, with no severity
        assert (det[0], bool(det[1]), det[2]) == (None, True, "profile")
        assert (ano[0], bool(ano[1])) == (None, True)
        assert _anomalies_near(conn, dialect, 7.2) == [1]
        conn.execute(text("UPDATE anomalies SET severity_mps2 = 7.5, lon = 7.21"))
        # the spatial index still follows the table
        assert (_anomalies_near(conn, dialect, 7.2), _anomalies_near(conn, dialect, 7.21)) == (
            [], [1])
    engine.dispose()

    command.downgrade(config, "0001")
    assert _NEW_COLUMNS.isdisjoint(_columns(url))
    # only the new columns differ from the models; the rows and the spatial index are kept
    diffs = _but_later_columns(_differences(url))
    assert [d[0] for d in diffs] == ["add_column"] * len(_NEW_COLUMNS)
    assert {(d[2], d[3].name) for d in diffs} == _NEW_COLUMNS
    engine = create_engine(url)
    with engine.begin() as conn:
        assert conn.execute(text("SELECT count(*) FROM detections")).scalar() == 1
        conn.execute(text("UPDATE anomalies SET lon = 7.22"))
        assert (_anomalies_near(conn, dialect, 7.21), _anomalies_near(conn, dialect, 7.22)) == (
            [], [1])
    engine.dispose()

    command.upgrade(config, "head")
    assert _differences(url) == []


def test_sqlite_severity_revision_keeps_rows_and_the_rtree(tmp_path):
    _severity_revision_goes_up_and_down(f"sqlite:///{tmp_path / 'm2.sqlite3'}")


def _on_a_fresh_postgres(name: str, check) -> None:
    """``check(url)`` on a fresh PostgreSQL database ``name``, dropped after."""
    from .conftest import drop_postgres_database, fresh_postgres_database

    url = fresh_postgres_database(name)
    try:
        check(url)
    finally:
        drop_postgres_database(name)


@pytest.mark.postgres
def test_postgres_severity_revision_keeps_rows_and_the_gist_index():
    _on_a_fresh_postgres(f"pavetrace_test_migration_0002_{os.getpid()}",
                         _severity_revision_goes_up_and_down)


# -- 0007: segments, repaired potholes, roughness ---------------------------------------------

def _segments_revision_goes_up_and_down(url: str) -> None:
    """An anomaly and its detection stored before 0007 get start = end = centre and no
    heading; the spatial index finds the segment, follows its extent and its status; the
    way down keeps the rows and the index."""
    config = alembic_config(url)
    command.upgrade(config, "0001")
    engine = create_engine(url)
    with engine.begin() as conn:
        _rows_at_0001(conn)
    engine.dispose()
    command.upgrade(config, "0005")
    command.upgrade(config, "0007")
    engine = create_engine(url)
    dialect = engine.dialect.name
    with engine.begin() as conn:
        for table in ("anomalies", "detections"):
            row = conn.execute(text(f"SELECT start_lat, start_lon, end_lat, end_lon, heading_deg "
                                    f"FROM {table}")).one()
            assert tuple(row) == (45.1, 7.2, 45.1, 7.2, None)
        assert conn.execute(text("SELECT status, misses, last_missed FROM anomalies")).one(
        ) == ("active", 0, None)
        assert _anomalies_near(conn, dialect, 7.2) == [1]
        # a segment from 7.2 to 7.215 is found from a box around its far end only
        conn.execute(text("UPDATE anomalies SET end_lon = 7.215"))
        box = {"x0": 7.214, "y0": 45.099, "x1": 7.216, "y1": 45.101}
        if dialect == "sqlite":
            found = conn.execute(text(
                "SELECT id FROM anomalies_rtree WHERE max_lon >= :x0 * 1e7 AND min_lon <= :x1 "
                "* 1e7 AND max_lat >= :y0 * 1e7 AND min_lat <= :y1 * 1e7 AND min_status <= 1"),
                box).scalars().all()
            conn.execute(text("UPDATE anomalies SET status = 'repaired'"))
            # the rank (2) as the interval [4, 5]; the devices (1) as [2, 3]
            assert tuple(conn.execute(text(
                "SELECT min_status, max_status, min_devices, max_devices FROM anomalies_rtree"
            )).one()) == (4, 5, 2, 3)
        else:
            found = conn.execute(text("SELECT id FROM anomalies WHERE geom && "
                                      "ST_MakeEnvelope(:x0, :y0, :x1, :y1, 4326)"),
                                 box).scalars().all()
        assert found == [1]
    engine.dispose()
    assert _differences(url) == []
    command.downgrade(config, "0005")
    engine = create_engine(url)
    with engine.begin() as conn:
        assert conn.execute(text("SELECT count(*) FROM detections")).scalar() == 1
        assert _anomalies_near(conn, dialect, 7.2) == [1]
        conn.execute(text("UPDATE anomalies SET lon = 7.22"))
        assert _anomalies_near(conn, dialect, 7.22) == [1]
    engine.dispose()
    assert {"anomaly_misses", "roughness_stretches", "roughness_observations"}.isdisjoint(
        _tables(url))
    command.upgrade(config, "head")
    assert _differences(url) == []


def _tables(url: str) -> set[str]:
    engine = create_engine(url)
    names = set(inspect(engine).get_table_names())
    engine.dispose()
    return names


def test_sqlite_segments_revision_keeps_rows_and_the_rtree(tmp_path):
    _segments_revision_goes_up_and_down(f"sqlite:///{tmp_path / 'm7.sqlite3'}")


@pytest.mark.postgres
def test_postgres_segments_revision_keeps_rows_and_the_gist_index():
    _on_a_fresh_postgres(f"pavetrace_test_migration_0007_{os.getpid()}",
                         _segments_revision_goes_up_and_down)


# -- 0006: push sessions ------------------------------------------------------------------------

def test_going_below_the_push_revision_fails_the_trips_still_recording(tmp_path):
    """The code before 0006 knows no trip that is recording: on the way down such a trip ends
    failed with a sentence, and one done stays done."""
    url = f"sqlite:///{tmp_path / 'push.sqlite3'}"
    config = alembic_config(url)
    command.upgrade(config, "0001")
    engine = create_engine(url)
    with engine.begin() as conn:
        _rows_at_0001(conn)  # one done trip
    engine.dispose()
    command.upgrade(config, "head")
    engine = create_engine(url)
    with engine.begin() as conn:
        conn.execute(text(
            "INSERT INTO trips (id, device_id, client_trip_id, status, source, notes, "
            "start_time_known, uploaded_at, enqueued_at, attempts) VALUES ('rec', 'd', 'push-1', "
            "'recording', 'sensorlogger-push', '[]', :yes, :now, :now, 0)"),
            {"now": datetime.now(UTC), "yes": True})
    engine.dispose()
    command.downgrade(config, "0005")
    engine = create_engine(url)
    with engine.begin() as conn:
        rows = dict(conn.execute(text("SELECT id, status FROM trips")).all())
        error = conn.execute(text("SELECT error FROM trips WHERE id = 'rec'")).scalar()
    engine.dispose()
    assert rows["rec"] == "failed"
    assert "still recording" in error
    assert "recording" not in {s for t, s in rows.items() if t != "rec"}
