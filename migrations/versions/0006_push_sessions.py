"""Sensor Logger's HTTP Push: push URLs' secrets, the sessions phones push and their
messages; a trip's ``samples`` (received so far while it is ``recording``).

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-15
"""

import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("trips", sa.Column("samples", sa.Integer(), nullable=True))
    op.create_table(
        "push_secrets",
        sa.Column("id", sa.String(36), nullable=False),
        sa.Column("device_id", sa.String(36), nullable=False),
        sa.Column("secret_hash", sa.String(64), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("revoked_at", sa.DateTime(timezone=True), nullable=True),
        sa.ForeignKeyConstraint(["device_id"], ["devices.id"], ondelete="CASCADE",
                                name="fk_push_secrets_device_id_devices"),
        sa.PrimaryKeyConstraint("id", name="pk_push_secrets"),
        sa.UniqueConstraint("secret_hash", name="uq_push_secrets_secret_hash"),
    )
    op.create_index("ix_push_secrets_device_id", "push_secrets", ["device_id"])
    op.create_table(
        "push_sessions",
        sa.Column("id", sa.String(36), nullable=False),
        sa.Column("device_id", sa.String(36), nullable=False),
        sa.Column("session_key", sa.String(100), nullable=False),
        sa.Column("part", sa.Integer(), nullable=False),
        sa.Column("app_device_id", sa.String(100), nullable=True),
        sa.Column("trip_id", sa.String(36), nullable=False),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("first_message_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("last_message_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("first_time_ns", sa.BigInteger(), nullable=False),
        sa.Column("last_time_ns", sa.BigInteger(), nullable=False),
        sa.Column("messages", sa.Integer(), nullable=False),
        sa.Column("repeats", sa.Integer(), nullable=False),
        sa.Column("max_message_id", sa.BigInteger(), nullable=False),
        sa.Column("samples", sa.Integer(), nullable=False),
        sa.Column("closed_at", sa.DateTime(timezone=True), nullable=True),
        sa.ForeignKeyConstraint(["device_id"], ["devices.id"], ondelete="CASCADE",
                                name="fk_push_sessions_device_id_devices"),
        sa.ForeignKeyConstraint(["trip_id"], ["trips.id"], ondelete="CASCADE",
                                name="fk_push_sessions_trip_id_trips"),
        sa.PrimaryKeyConstraint("id", name="pk_push_sessions"),
        sa.UniqueConstraint("device_id", "session_key", "part",
                            name="uq_push_sessions_device_id_session_key_part"),
    )
    op.create_index("ix_push_sessions_status_last_message_at", "push_sessions",
                    ["status", "last_message_at"])
    op.create_index("ix_push_sessions_trip_id", "push_sessions", ["trip_id"])
    op.create_table(
        "push_messages",
        sa.Column("device_id", sa.String(36), nullable=False),
        sa.Column("session_key", sa.String(100), nullable=False),
        sa.Column("message_id", sa.BigInteger(), nullable=False),
        sa.Column("push_session_id", sa.String(36), nullable=False),
        sa.Column("first_time_ns", sa.BigInteger(), nullable=False),
        sa.Column("last_time_ns", sa.BigInteger(), nullable=False),
        sa.Column("readings", sa.Integer(), nullable=False),
        sa.Column("received_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("data", sa.LargeBinary(), nullable=False),
        sa.ForeignKeyConstraint(["device_id"], ["devices.id"], ondelete="CASCADE",
                                name="fk_push_messages_device_id_devices"),
        sa.ForeignKeyConstraint(["push_session_id"], ["push_sessions.id"], ondelete="CASCADE",
                                name="fk_push_messages_push_session_id_push_sessions"),
        sa.PrimaryKeyConstraint("device_id", "session_key", "message_id",
                                name="pk_push_messages"),
    )
    op.create_index("ix_push_messages_push_session_id", "push_messages", ["push_session_id"])


def downgrade() -> None:
    # the code before this revision knows no trip that is still recording: such trips end
    # failed with a sentence, their messages dropped with the tables
    op.execute(sa.text(
        "UPDATE trips SET status = 'failed', error = 'The push session was still recording "
        "when the service was downgraded to a version without push; its messages are gone.' "
        "WHERE status = 'recording'"))
    op.drop_index("ix_push_messages_push_session_id", table_name="push_messages")
    op.drop_table("push_messages")
    op.drop_index("ix_push_sessions_trip_id", table_name="push_sessions")
    op.drop_index("ix_push_sessions_status_last_message_at", table_name="push_sessions")
    op.drop_table("push_sessions")
    op.drop_index("ix_push_secrets_device_id", table_name="push_secrets")
    op.drop_table("push_secrets")
    op.drop_column("trips", "samples")
