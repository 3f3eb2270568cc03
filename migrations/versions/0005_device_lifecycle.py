"""A device's life: its trips listed, deleted, its token rotated or revoked, raw uploads
dropped after their retention.

``devices`` gains ``revoked_at``; ``trips`` gains ``anomaly_count`` (the anomalies the engine
found, filled from the stored results of the trips done before this revision) and an index
on ``(device_id, uploaded_at)`` for ``GET /v1/trips``; ``trip_uploads`` gains
``dropped_at`` (when the sweep dropped the bytes) and a partial index of the uploads still
kept, which the retention step looks through.

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-22
"""

import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None

_KEPT = sa.text("dropped_at IS NULL")


def upgrade() -> None:
    op.add_column("devices", sa.Column("revoked_at", sa.DateTime(timezone=True), nullable=True))
    op.add_column("trips", sa.Column("anomaly_count", sa.Integer(), nullable=True))
    op.add_column("trip_uploads",
                  sa.Column("dropped_at", sa.DateTime(timezone=True), nullable=True))
    op.create_index("ix_trips_device_id_uploaded_at", "trips", ["device_id", "uploaded_at"])
    op.create_index("ix_trip_uploads_kept", "trip_uploads", ["trip_id"], sqlite_where=_KEPT,
                    postgresql_where=_KEPT)
    if op.get_bind().dialect.name == "postgresql":
        op.execute("UPDATE trips SET anomaly_count = json_array_length(result -> 'anomalies') "
                   "WHERE result IS NOT NULL AND json_typeof(result -> 'anomalies') = 'array'")
    else:
        op.execute("UPDATE trips SET anomaly_count = json_array_length(result, '$.anomalies') "
                   "WHERE result IS NOT NULL AND json_type(result, '$.anomalies') = 'array'")


def downgrade() -> None:
    op.drop_index("ix_trip_uploads_kept", table_name="trip_uploads")
    op.drop_index("ix_trips_device_id_uploaded_at", table_name="trips")
    op.drop_column("trip_uploads", "dropped_at")
    op.drop_column("trips", "anomaly_count")
    op.drop_column("devices", "revoked_at")
