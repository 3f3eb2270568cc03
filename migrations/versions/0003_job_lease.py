"""A lease on the trip a worker processes, and the backoff of a crashed trip.

``trips`` gains ``lease_expires_at`` (while processing: when the worker's lease lapses
unless its heartbeat renews it), ``lease_owner`` (``host:pid`` of the process that holds
it) and ``retry_at`` (while queued after a crash: not claimed before). A trip left
processing by the code before this revision has no lease: it is given one that has
already lapsed, so that the sweep takes it back at once.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-20
"""

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("trips", sa.Column("lease_expires_at", sa.DateTime(timezone=True), nullable=True))
    op.add_column("trips", sa.Column("lease_owner", sa.String(200), nullable=True))
    op.add_column("trips", sa.Column("retry_at", sa.DateTime(timezone=True), nullable=True))
    op.execute("UPDATE trips SET lease_expires_at = started_at WHERE status = 'processing'")


def downgrade() -> None:
    for column in ("retry_at", "lease_owner", "lease_expires_at"):
        op.drop_column("trips", column)
