"""Agency API keys: ``agency_keys`` holds each key's name and hash (SHA-256, as device
tokens), when it was made and when it was revoked.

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


def downgrade() -> None:
    op.drop_table("agency_keys")
