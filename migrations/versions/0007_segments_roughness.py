"""Anomalies as segments of road, repaired potholes, and the roughness layer.

``anomalies`` and ``detections`` gain their extent along the road (``start_lat``,
``start_lon``, ``end_lat``, ``end_lon``) and the heading of travel (``heading_deg``); the
rows stored before this revision get start = end = their centre and no heading (NULL: not
known, so they merge with detections of either direction). ``anomalies`` also gains
``status`` ("active", "possibly_repaired", "repaired"), ``misses`` and ``last_missed``,
and ``anomaly_misses`` holds each trip that passed over a published anomaly without
detecting it.

The spatial indexes follow the segments: on PostgreSQL ``anomalies.geom`` becomes the
LineString from start to end (generated, GiST-indexed: the bounding-box query finds a
segment that crosses the box though its centre lies outside); on SQLite the R*Tree holds
the segment's box, and gains a fourth dimension, the status's rank (0 active, 1 possibly
repaired, 2 repaired), so that the public query, which leaves the repaired out, still
counts and pages from the R*Tree's nodes alone. Its counting dimensions (devices, status)
hold [2 v, 2 v + 1], never an interval of zero width (see ``_span``).

Revision ID: 0007
Revises: 0005
Create Date: 2026-12-15
"""

import sqlalchemy as sa
from alembic import op
from geoalchemy2 import Geometry

revision = "0007"
down_revision = "0005"
branch_labels = None
depends_on = None

_EXTENT = ("start_lat", "start_lon", "end_lat", "end_lon")
_RTREE_TRIGGERS = ("anomalies_rtree_insert", "anomalies_rtree_update", "anomalies_rtree_delete")
#: The status's rank, the R*Tree's fourth dimension (app.anomalies.repository.STATUS_RANK).
_RANK = ("CASE {0}.status WHEN 'possibly_repaired' THEN 1 WHEN 'repaired' THEN 2 "
         "ELSE 0 END")


def _e7(expr: str) -> str:
    return f"CAST(round(({expr}) * 1e7) AS INTEGER)"


def _segment_box(row: str) -> str:
    """The R*Tree's values for a row: its segment's box (the centre where the extent is NULL),
    its devices and its status's rank."""
    lon = [f"{row}.lon", f"coalesce({row}.start_lon, {row}.lon)",
           f"coalesce({row}.end_lon, {row}.lon)"]
    lat = [f"{row}.lat", f"coalesce({row}.start_lat, {row}.lat)",
           f"coalesce({row}.end_lat, {row}.lat)"]
    rank = _RANK.format(row)
    return (f"{row}.id, {_e7('min(' + ', '.join(lon) + ')')}, "
            f"{_e7('max(' + ', '.join(lon) + ')')}, {_e7('min(' + ', '.join(lat) + ')')}, "
            f"{_e7('max(' + ', '.join(lat) + ')')}, {_span(row + '.devices')}, "
            f"{_span(rank)}")


def _span(value: str) -> str:
    """A count's R*Tree interval: [2 v, 2 v + 1], never of zero width. SQLite's R*Tree puts
    each entry in the child whose volume grows least; were a dimension of zero width in
    every entry (all anomalies active, or all seen by one device), every volume would be 0,
    every child would tie, and the tree would no longer sort positions (a 200 m box over
    10^6 anomalies took 100 ms instead of a few)."""
    return f"2 * ({value}), 2 * ({value}) + 1"


def _segment_rtree() -> None:
    """SQLite: the anomalies' R*Tree of segments, devices and status, and its triggers."""
    for name in _RTREE_TRIGGERS:
        op.execute(f"DROP TRIGGER IF EXISTS {name}")
    op.execute("DROP TABLE IF EXISTS anomalies_rtree")
    cols = ("id, min_lon, max_lon, min_lat, max_lat, min_devices, max_devices, "
            "min_status, max_status")
    op.execute(f"CREATE VIRTUAL TABLE anomalies_rtree USING rtree_i32({cols})")
    op.execute(f"INSERT INTO anomalies_rtree ({cols}) SELECT {_segment_box('anomalies')} "
               "FROM anomalies")
    op.execute(f"CREATE TRIGGER anomalies_rtree_insert AFTER INSERT ON anomalies BEGIN "
               f"INSERT INTO anomalies_rtree ({cols}) VALUES ({_segment_box('new')}); END")
    op.execute("CREATE TRIGGER anomalies_rtree_update AFTER UPDATE OF lat, lon, "
               "start_lat, start_lon, end_lat, end_lon, devices, status ON anomalies BEGIN "
               f"INSERT OR REPLACE INTO anomalies_rtree ({cols}) VALUES ({_segment_box('new')});"
               " END")
    op.execute("CREATE TRIGGER anomalies_rtree_delete AFTER DELETE ON anomalies BEGIN "
               "DELETE FROM anomalies_rtree WHERE id = old.id; END")


def _point_rtree() -> None:
    """SQLite: revision 0004's R*Tree (centres and devices) again."""
    for name in _RTREE_TRIGGERS:
        op.execute(f"DROP TRIGGER IF EXISTS {name}")
    op.execute("DROP TABLE IF EXISTS anomalies_rtree")
    cols = "id, min_lon, max_lon, min_lat, max_lat, min_devices, max_devices"

    def values(row: str) -> str:
        lon, lat = _e7(f"{row}.lon"), _e7(f"{row}.lat")
        return f"{row}.id, {lon}, {lon}, {lat}, {lat}, {row}.devices, {row}.devices"

    op.execute(f"CREATE VIRTUAL TABLE anomalies_rtree USING rtree_i32({cols})")
    op.execute(f"INSERT INTO anomalies_rtree ({cols}) SELECT {values('anomalies')} "
               "FROM anomalies")
    op.execute(f"CREATE TRIGGER anomalies_rtree_insert AFTER INSERT ON anomalies BEGIN "
               f"INSERT INTO anomalies_rtree ({cols}) VALUES ({values('new')}); END")
    lon, lat = _e7("new.lon"), _e7("new.lat")
    op.execute(
        "CREATE TRIGGER anomalies_rtree_update AFTER UPDATE OF lat, lon, devices ON anomalies "
        f"BEGIN UPDATE anomalies_rtree SET min_lon = {lon}, max_lon = {lon}, min_lat = {lat}, "
        f"max_lat = {lat}, min_devices = new.devices, max_devices = new.devices "
        "WHERE id = new.id; END")
    op.execute("CREATE TRIGGER anomalies_rtree_delete AFTER DELETE ON anomalies BEGIN "
               "DELETE FROM anomalies_rtree WHERE id = old.id; END")


def _line_expr() -> str:
    def point(which: str) -> str:
        return f"ST_MakePoint(coalesce({which}_lon, lon), coalesce({which}_lat, lat))"

    return f"ST_SetSRID(ST_MakeLine({point('start')}, {point('end')}), 4326)"


def _geom(kind: str, expr: str) -> None:
    """PostgreSQL: ``anomalies.geom`` generated as ``expr`` (a ``kind``), GiST-indexed."""
    op.drop_index("ix_anomalies_geom", table_name="anomalies")
    op.drop_column("anomalies", "geom")
    op.add_column("anomalies", sa.Column(
        "geom", Geometry(kind, srid=4326, spatial_index=False),
        sa.Computed(expr, persisted=True), nullable=False))
    op.create_index("ix_anomalies_geom", "anomalies", ["geom"], postgresql_using="gist")


def _stretch_columns() -> list:
    return [sa.Column(name, sa.Float(), nullable=False)
            for name in ("lat", "lon", *_EXTENT, "heading_deg", "length_m", "iri_m_per_km")]


def _roughness() -> None:
    """The roughness layer: stretches of road and each trip's observations of them, with the
    stretches' spatial index (PostGIS LineString and GiST; SQLite R*Tree of box and
    devices, kept by triggers)."""
    op.create_table(
        "roughness_stretches",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        *_stretch_columns(),
        sa.Column("spread_m_per_km", sa.Float(), nullable=False),
        sa.Column("observations", sa.Integer(), nullable=False),
        sa.Column("devices", sa.Integer(), nullable=False),
        sa.Column("first_seen", sa.DateTime(timezone=True), nullable=False),
        sa.Column("last_seen", sa.DateTime(timezone=True), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name="pk_roughness_stretches"),
    )
    op.create_table(
        "roughness_observations",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("trip_id", sa.String(36), nullable=False),
        sa.Column("seq", sa.Integer(), nullable=False),
        sa.Column("stretch_id", sa.Integer(), nullable=False),
        sa.Column("device_id", sa.String(36), nullable=False),
        *_stretch_columns(),
        sa.Column("coverage", sa.Float(), nullable=False),
        sa.Column("seen_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["trip_id"], ["trips.id"],
                                name="fk_roughness_observations_trip_id_trips",
                                ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["stretch_id"], ["roughness_stretches.id"],
                                name="fk_roughness_observations_stretch_id_roughness_stretches",
                                ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id", name="pk_roughness_observations"),
        sa.UniqueConstraint("trip_id", "seq", name="uq_roughness_observations_trip_id_seq"),
    )
    op.create_index("ix_roughness_observations_stretch_id", "roughness_observations",
                    ["stretch_id"])
    op.create_index("ix_roughness_observations_device_id", "roughness_observations",
                    ["device_id"])
    dialect = op.get_bind().dialect.name
    if dialect == "postgresql":
        op.add_column("roughness_stretches", sa.Column(
            "geom", Geometry("LINESTRING", srid=4326, spatial_index=False),
            sa.Computed("ST_SetSRID(ST_MakeLine(ST_MakePoint(start_lon, start_lat), "
                        "ST_MakePoint(end_lon, end_lat)), 4326)", persisted=True),
            nullable=False))
        op.create_index("ix_roughness_stretches_geom", "roughness_stretches", ["geom"],
                        postgresql_using="gist")
    elif dialect == "sqlite":
        cols = "id, min_lon, max_lon, min_lat, max_lat, min_devices, max_devices"

        def values(row: str) -> str:
            lon = f"{row}.start_lon, {row}.end_lon"
            lat = f"{row}.start_lat, {row}.end_lat"
            return (f"{row}.id, {_e7(f'min({lon})')}, {_e7(f'max({lon})')}, "
                    f"{_e7(f'min({lat})')}, {_e7(f'max({lat})')}, {_span(row + '.devices')}")

        op.execute(f"CREATE VIRTUAL TABLE roughness_rtree USING rtree_i32({cols})")
        op.execute("CREATE TRIGGER roughness_rtree_insert AFTER INSERT ON roughness_stretches "
                   f"BEGIN INSERT INTO roughness_rtree ({cols}) VALUES ({values('new')}); END")
        op.execute("CREATE TRIGGER roughness_rtree_update AFTER UPDATE OF start_lat, "
                   "start_lon, end_lat, end_lon, devices ON roughness_stretches BEGIN "
                   f"INSERT OR REPLACE INTO roughness_rtree ({cols}) VALUES ({values('new')});"
                   " END")
        op.execute("CREATE TRIGGER roughness_rtree_delete AFTER DELETE ON roughness_stretches "
                   "BEGIN DELETE FROM roughness_rtree WHERE id = old.id; END")


def upgrade() -> None:
    dialect = op.get_bind().dialect.name
    for table in ("anomalies", "detections"):
        for name in _EXTENT:
            op.add_column(table, sa.Column(name, sa.Float(), nullable=True))
        op.add_column(table, sa.Column("heading_deg", sa.Float(), nullable=True))
        op.execute(f"UPDATE {table} SET start_lat = lat, start_lon = lon, end_lat = lat, "
                   "end_lon = lon")
    op.add_column("anomalies", sa.Column("status", sa.String(20), nullable=False,
                                         server_default="active"))
    op.add_column("anomalies", sa.Column("misses", sa.Integer(), nullable=False,
                                         server_default="0"))
    op.add_column("anomalies", sa.Column("last_missed", sa.DateTime(timezone=True)))
    op.create_table(
        "anomaly_misses",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("anomaly_id", sa.Integer(), nullable=False),
        sa.Column("trip_id", sa.String(36), nullable=False),
        sa.Column("device_id", sa.String(36), nullable=False),
        sa.Column("missed_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["anomaly_id"], ["anomalies.id"],
                                name="fk_anomaly_misses_anomaly_id_anomalies",
                                ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["trip_id"], ["trips.id"],
                                name="fk_anomaly_misses_trip_id_trips", ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id", name="pk_anomaly_misses"),
        sa.UniqueConstraint("anomaly_id", "trip_id", name="uq_anomaly_misses_anomaly_id_trip_id"),
    )
    op.create_index("ix_anomaly_misses_trip_id", "anomaly_misses", ["trip_id"])
    if dialect == "postgresql":
        _geom("LINESTRING", _line_expr())
    elif dialect == "sqlite":
        _segment_rtree()
    _roughness()


def downgrade() -> None:
    dialect = op.get_bind().dialect.name
    if dialect == "sqlite":
        for name in ("roughness_rtree_insert", "roughness_rtree_update",
                     "roughness_rtree_delete"):
            op.execute(f"DROP TRIGGER IF EXISTS {name}")
        op.execute("DROP TABLE IF EXISTS roughness_rtree")
    op.drop_table("roughness_observations")
    op.drop_table("roughness_stretches")
    if dialect == "postgresql":
        _geom("POINT", "ST_SetSRID(ST_MakePoint(lon, lat), 4326)")
    elif dialect == "sqlite":
        _point_rtree()
    op.drop_index("ix_anomaly_misses_trip_id", table_name="anomaly_misses")
    op.drop_table("anomaly_misses")
    for name in ("last_missed", "misses", "status"):
        op.drop_column("anomalies", name)
    for table in ("detections", "anomalies"):
        for name in (*_EXTENT, "heading_deg"):
            op.drop_column(table, name)
