"""Agency API keys, and the anomalies' device count in SQLite's R*Tree.

``agency_keys`` holds each key's name and hash (SHA-256, as device tokens), when it was
made and when it was revoked.

On SQLite the R*Tree of the anomalies gains a third dimension, the anomaly's distinct
devices (``min_devices`` = ``max_devices`` = ``devices``, kept by its triggers, which now
also follow updates of ``devices``): the public query counts and pages the published
anomalies (seen by at least PAVETRACE_PUBLISH_MIN_DEVICES devices) from the R*Tree's nodes
alone, as it did every anomaly, without reading each match's row. (An auxiliary column
would not do: SQLite keeps those outside the nodes, one lookup a match.) PostgreSQL is
unchanged.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-15
"""

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None

_TRIGGERS = ("anomalies_rtree_insert", "anomalies_rtree_update", "anomalies_rtree_delete")
#: Positions as integers of 1e-7 degree, as revision 0001 stores them.
_LON, _LAT = "CAST(round({0}.lon * 1e7) AS INTEGER)", "CAST(round({0}.lat * 1e7) AS INTEGER)"


def _rtree(with_devices: bool) -> None:
    """Build the R*Tree again, with the devices dimension (this revision) or without (0001's)."""
    for name in _TRIGGERS:
        op.execute(f"DROP TRIGGER IF EXISTS {name}")
    op.execute("DROP TABLE IF EXISTS anomalies_rtree")
    cols = "id, min_lon, max_lon, min_lat, max_lat" + (
        ", min_devices, max_devices" if with_devices else "")
    op.execute(f"CREATE VIRTUAL TABLE anomalies_rtree USING rtree_i32({cols})")

    def values(row: str) -> str:
        lon, lat = _LON.format(row), _LAT.format(row)
        devices = f", {row}.devices, {row}.devices" if with_devices else ""
        return f"{row}.id, {lon}, {lon}, {lat}, {lat}{devices}"

    op.execute(f"INSERT INTO anomalies_rtree ({cols}) SELECT {values('anomalies')} "
               "FROM anomalies")
    op.execute(f"CREATE TRIGGER anomalies_rtree_insert AFTER INSERT ON anomalies BEGIN "
               f"INSERT INTO anomalies_rtree ({cols}) VALUES ({values('new')}); END")
    lon, lat = _LON.format("new"), _LAT.format("new")
    devices = ", min_devices = new.devices, max_devices = new.devices" if with_devices else ""
    op.execute(
        f"CREATE TRIGGER anomalies_rtree_update AFTER UPDATE OF lat, lon"
        f"{', devices' if with_devices else ''} ON anomalies BEGIN "
        f"UPDATE anomalies_rtree SET min_lon = {lon}, max_lon = {lon}, min_lat = {lat}, "
        f"max_lat = {lat}{devices} WHERE id = new.id; END")
    op.execute("CREATE TRIGGER anomalies_rtree_delete AFTER DELETE ON anomalies BEGIN "
               "DELETE FROM anomalies_rtree WHERE id = old.id; END")


def upgrade() -> None:
    op.create_table(
        "agency_keys",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("key_hash", sa.String(64), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("revoked_at", sa.DateTime(timezone=True)),
        sa.PrimaryKeyConstraint("id", name="pk_agency_keys"),
        sa.UniqueConstraint("name", name="uq_agency_keys_name"),
        sa.UniqueConstraint("key_hash", name="uq_agency_keys_key_hash"),
    )
    if op.get_bind().dialect.name == "sqlite":
        _rtree(with_devices=True)


def downgrade() -> None:
    if op.get_bind().dialect.name == "sqlite":
        _rtree(with_devices=False)
    op.drop_table("agency_keys")
