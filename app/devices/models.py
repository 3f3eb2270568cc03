from __future__ import annotations

from datetime import datetime

from sqlalchemy import DateTime, String
from sqlalchemy.orm import Mapped, mapped_column

from app.core.db import Base, new_id, utcnow


class Device(Base):
    """A phone (or any client) that uploads trips."""

    __tablename__ = "devices"

    id: Mapped[str] = mapped_column(String(36), primary_key=True, default=new_id)
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    label: Mapped[str | None] = mapped_column(String(200))
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    #: When the device was revoked (``DELETE /v1/devices/me``): its token no longer works, and
    #: no token ever will again; its trips and their detections stay.
    revoked_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
