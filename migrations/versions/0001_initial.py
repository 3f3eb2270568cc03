"""The initial schema: devices, vehicles, trips, uploads, profiles, anomalies, detections.

On PostgreSQL the anomalies get a PostGIS point ``geom`` generated from lon/lat
with a GiST index; on SQLite an R*Tree virtual table kept by triggers.

Revision ID: 0001
Revises:
Create Date: 2026-12-13
"""

import sqlalchemy as sa
from alembic import op
from geoalchemy2 import Geometry

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None


def _tz() -> sa.DateTime:
    return sa.DateTime(timezone=True)


def upgrade() -> None:
    dialect = op.get_bind().dialect.name
    if dialect == "postgresql":
        op.execute("CREATE EXTENSION IF NOT EXISTS postgis")

    op.create_table(
        "devices",
        sa.Column("id", sa.String(36), nullable=False),
        sa.Column("token_hash", sa.String(64), nullable=False),
        sa.Column("label", sa.String(200)),
        sa.Column("created_at", _tz(), nullable=False),
        sa.PrimaryKeyConstraint("id", name="pk_devices"),
        sa.UniqueConstraint("token_hash", name="uq_devices_token_hash"),
    )
    op.create_table(
        "vehicles",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("device_id", sa.String(36), nullable=False),
        sa.Column("external_id", sa.String(100), nullable=False),
        sa.Column("wheelbase_m", sa.Float()),
        sa.Column("natural_frequency_hz", sa.Float()),
        sa.Column("damping_ratio", sa.Float()),
        sa.Column("frequency_spread_hz", sa.Float()),
        sa.Column("damping_spread", sa.Float()),
        sa.Column("trips", sa.Integer(), nullable=False),
        sa.Column("created_at", _tz(), nullable=False),
        sa.Column("updated_at", _tz(), nullable=False),
        sa.ForeignKeyConstraint(["device_id"], ["devices.id"], name="fk_vehicles_device_id_devices",
                                ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id", name="pk_vehicles"),
        sa.UniqueConstraint("device_id", "external_id", name="uq_vehicles_device_id_external_id"),
    )
    op.create_table(
        "trips",
        sa.Column("id", sa.String(36), nullable=False),
        sa.Column("device_id", sa.String(36), nullable=False),
        sa.Column("client_trip_id", sa.String(200), nullable=False),
        sa.Column("vehicle_id", sa.Integer()),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("error", sa.Text()),
        sa.Column("source", sa.String(40), nullable=False),
        sa.Column("notes", sa.JSON(), nullable=False),
        sa.Column("start_time_known", sa.Boolean(), nullable=False),
        sa.Column("wheelbase_m", sa.Float()),
        sa.Column("uploaded_at", _tz(), nullable=False),
        sa.Column("enqueued_at", _tz(), nullable=False),
        sa.Column("started_at", _tz()),
        sa.Column("finished_at", _tz()),
        sa.Column("attempts", sa.Integer(), nullable=False),
        sa.Column("distance_m", sa.Float()),
        sa.Column("duration_s", sa.Float()),
        sa.Column("result", sa.JSON()),
        sa.ForeignKeyConstraint(["device_id"], ["devices.id"], name="fk_trips_device_id_devices",
                                ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["vehicle_id"], ["vehicles.id"], name="fk_trips_vehicle_id_vehicles",
                                ondelete="SET NULL"),
        sa.PrimaryKeyConstraint("id", name="pk_trips"),
        sa.UniqueConstraint("device_id", "client_trip_id", name="uq_trips_device_id_client_trip_id"),
    )
    op.create_index("ix_trips_status_enqueued_at", "trips", ["status", "enqueued_at"])
    op.create_index("ix_trips_vehicle_id", "trips", ["vehicle_id"])
    op.create_table(
        "trip_uploads",
        sa.Column("trip_id", sa.String(36), nullable=False),
        sa.Column("content_type", sa.String(100), nullable=False),
        sa.Column("filename", sa.String(255)),
        sa.Column("size_bytes", sa.Integer(), nullable=False),
        sa.Column("sha256", sa.String(64), nullable=False),
        sa.Column("data", sa.LargeBinary(), nullable=False),
        sa.ForeignKeyConstraint(["trip_id"], ["trips.id"], name="fk_trip_uploads_trip_id_trips",
                                ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("trip_id", name="pk_trip_uploads"),
    )
    op.create_table(
        "trip_profiles",
        sa.Column("trip_id", sa.String(36), nullable=False),
        sa.Column("data", sa.LargeBinary(), nullable=False),
        sa.ForeignKeyConstraint(["trip_id"], ["trips.id"], name="fk_trip_profiles_trip_id_trips",
                                ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("trip_id", name="pk_trip_profiles"),
    )
    op.create_table(
        "vehicle_estimates",
        sa.Column("trip_id", sa.String(36), nullable=False),
        sa.Column("vehicle_id", sa.Integer(), nullable=False),
        sa.Column("natural_frequency_hz", sa.Float(), nullable=False),
        sa.Column("damping_ratio", sa.Float(), nullable=False),
        sa.Column("wheelbase_m", sa.Float()),
        sa.Column("windows", sa.Integer(), nullable=False),
        sa.Column("identified_seconds", sa.Float(), nullable=False),
        sa.Column("created_at", _tz(), nullable=False),
        sa.ForeignKeyConstraint(["trip_id"], ["trips.id"], name="fk_vehicle_estimates_trip_id_trips",
                                ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["vehicle_id"], ["vehicles.id"],
                                name="fk_vehicle_estimates_vehicle_id_vehicles", ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("trip_id", name="pk_vehicle_estimates"),
    )
    op.create_index("ix_vehicle_estimates_vehicle_id", "vehicle_estimates", ["vehicle_id"])
    op.create_table(
        "anomalies",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("type", sa.String(16), nullable=False),
        sa.Column("lat", sa.Float(), nullable=False),
        sa.Column("lon", sa.Float(), nullable=False),
        sa.Column("accuracy_m", sa.Float(), nullable=False),
        sa.Column("detection_accuracy_m", sa.Float(), nullable=False),
        sa.Column("height_m", sa.Float(), nullable=False),
        sa.Column("length_m", sa.Float(), nullable=False),
        sa.Column("confidence", sa.Float(), nullable=False),
        sa.Column("observations", sa.Integer(), nullable=False),
        sa.Column("devices", sa.Integer(), nullable=False),
        sa.Column("first_seen", _tz(), nullable=False),
        sa.Column("last_seen", _tz(), nullable=False),
        sa.Column("updated_at", _tz(), nullable=False),
        sa.PrimaryKeyConstraint("id", name="pk_anomalies"),
    )
    op.create_index("ix_anomalies_type", "anomalies", ["type"])
    op.create_table(
        "detections",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("trip_id", sa.String(36), nullable=False),
        sa.Column("seq", sa.Integer(), nullable=False),
        sa.Column("anomaly_id", sa.Integer(), nullable=False),
        sa.Column("device_id", sa.String(36), nullable=False),
        sa.Column("type", sa.String(16), nullable=False),
        sa.Column("lat", sa.Float(), nullable=False),
        sa.Column("lon", sa.Float(), nullable=False),
        sa.Column("accuracy_m", sa.Float(), nullable=False),
        sa.Column("height_m", sa.Float(), nullable=False),
        sa.Column("length_m", sa.Float(), nullable=False),
        sa.Column("confidence", sa.Float(), nullable=False),
        sa.Column("speed_mps", sa.Float()),
        sa.Column("seen_at", _tz(), nullable=False),
        sa.ForeignKeyConstraint(["trip_id"], ["trips.id"], name="fk_detections_trip_id_trips",
                                ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["anomaly_id"], ["anomalies.id"],
                                name="fk_detections_anomaly_id_anomalies", ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id", name="pk_detections"),
        sa.UniqueConstraint("trip_id", "seq", name="uq_detections_trip_id_seq"),
    )
    op.create_index("ix_detections_anomaly_id", "detections", ["anomaly_id"])
    op.create_index("ix_detections_device_id", "detections", ["device_id"])

    if dialect == "postgresql":
        op.add_column(
            "anomalies",
            sa.Column(
                "geom",
                Geometry("POINT", srid=4326, spatial_index=False),
                sa.Computed("ST_SetSRID(ST_MakePoint(lon, lat), 4326)", persisted=True),
                nullable=False,
            ),
        )
        op.create_index("ix_anomalies_geom", "anomalies", ["geom"], postgresql_using="gist")
        # the blobs are compressed already: no second (pglz) compression in TOAST
        op.execute("ALTER TABLE trip_uploads ALTER COLUMN data SET STORAGE EXTERNAL")
        op.execute("ALTER TABLE trip_profiles ALTER COLUMN data SET STORAGE EXTERNAL")
    elif dialect == "sqlite":
        # integers of 1e-7 degree (about 1 cm): exact, so the R*Tree alone answers a box
        lon, lat = "CAST(round(new.lon * 1e7) AS INTEGER)", "CAST(round(new.lat * 1e7) AS INTEGER)"
        op.execute(
            "CREATE VIRTUAL TABLE anomalies_rtree USING "
            "rtree_i32(id, min_lon, max_lon, min_lat, max_lat)"
        )
        op.execute(
            "CREATE TRIGGER anomalies_rtree_insert AFTER INSERT ON anomalies BEGIN "
            "INSERT INTO anomalies_rtree (id, min_lon, max_lon, min_lat, max_lat) "
            f"VALUES (new.id, {lon}, {lon}, {lat}, {lat}); END"
        )
        op.execute(
            "CREATE TRIGGER anomalies_rtree_update AFTER UPDATE OF lat, lon ON anomalies BEGIN "
            f"UPDATE anomalies_rtree SET min_lon = {lon}, max_lon = {lon}, "
            f"min_lat = {lat}, max_lat = {lat} WHERE id = new.id; END"
        )
        op.execute(
            "CREATE TRIGGER anomalies_rtree_delete AFTER DELETE ON anomalies BEGIN "
            "DELETE FROM anomalies_rtree WHERE id = old.id; END"
        )


def downgrade() -> None:
    dialect = op.get_bind().dialect.name
    if dialect == "sqlite":
        for name in ("anomalies_rtree_insert", "anomalies_rtree_update", "anomalies_rtree_delete"):
            op.execute(f"DROP TRIGGER IF EXISTS {name}")
        op.execute("DROP TABLE IF EXISTS anomalies_rtree")
    for table in ("detections", "anomalies", "vehicle_estimates", "trip_profiles", "trip_uploads",
                  "trips", "vehicles", "devices"):
        op.drop_table(table)
