"""The push URLs' secrets, the sessions a phone pushes and their messages as stored."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import (
    BigInteger,
    DateTime,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    String,
    UniqueConstraint,
)
from sqlalchemy.orm import Mapped, mapped_column

from app.core.db import Base, new_id, utcnow


class PushSecret(Base):
    """The secret in a device's push URL, kept only as its SHA-256 hash (as device tokens
    are, ``app.devices.service.hash_token``). A device has at most one live secret: a new
    URL revokes the one before."""

    __tablename__ = "push_secrets"

    id: Mapped[str] = mapped_column(String(36), primary_key=True, default=new_id)
    device_id: Mapped[str] = mapped_column(
        String(36), ForeignKey("devices.id", ondelete="CASCADE"), index=True)
    secret_hash: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    #: When it stopped working (revoked, or replaced by a new URL); None while it works.
    revoked_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))


class SessionStatus:
    #: messages are coming in; the trip is ``recording``
    recording = "recording"
    #: longer than the longest trip the engine accepts: the sweep closes it at once
    full = "full"
    #: its trip was made (its messages dropped); the row stays, so that a late or repeated
    #: message of it is recognised
    closed = "closed"


class PushSession(Base):
    """One part of a recording session the app pushes (``sessionId``): a trip. A session that
    comes back after it was closed, or that outgrew the longest trip, goes on as the next
    part (``part`` + 1), a trip of its own."""

    __tablename__ = "push_sessions"
    __table_args__ = (
        UniqueConstraint("device_id", "session_key", "part"),
        #: the sweep's look-up: the open sessions by their last message
        Index("ix_push_sessions_status_last_message_at", "status", "last_message_at"),
    )

    id: Mapped[str] = mapped_column(String(36), primary_key=True, default=new_id)
    device_id: Mapped[str] = mapped_column(
        String(36), ForeignKey("devices.id", ondelete="CASCADE"))
    #: The app's ``sessionId``.
    session_key: Mapped[str] = mapped_column(String(100))
    part: Mapped[int] = mapped_column(Integer, default=0)
    #: The app's ``deviceId`` (the phone's own identifier), as the first message gave it.
    app_device_id: Mapped[str | None] = mapped_column(String(100))
    trip_id: Mapped[str] = mapped_column(
        String(36), ForeignKey("trips.id", ondelete="CASCADE"), index=True)
    status: Mapped[str] = mapped_column(String(16), default=SessionStatus.recording)
    #: When its first and last messages were received (the database's clock).
    first_message_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    last_message_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    #: The earliest and latest reading (the app's UTC epoch nanoseconds).
    first_time_ns: Mapped[int] = mapped_column(BigInteger)
    last_time_ns: Mapped[int] = mapped_column(BigInteger)
    messages: Mapped[int] = mapped_column(Integer, default=0)
    #: Messages received again (stored once, answered 200 each time).
    repeats: Mapped[int] = mapped_column(Integer, default=0)
    #: The highest ``messageId`` stored in this part.
    max_message_id: Mapped[int] = mapped_column(BigInteger)
    #: Accelerometer readings so far (the trip's ``samples``).
    samples: Mapped[int] = mapped_column(Integer, default=0)
    closed_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))


class PushMessage(Base):
    """One message as stored before its 200: the readings pavetrace uses, by sensor, as
    arrays of numbers (``app.push.service.message_blob``). Keyed by device, session
    and ``messageId``: a message that comes twice is stored once. Dropped when its
    session's trip is stored."""

    __tablename__ = "push_messages"

    device_id: Mapped[str] = mapped_column(
        String(36), ForeignKey("devices.id", ondelete="CASCADE"), primary_key=True)
    session_key: Mapped[str] = mapped_column(String(100), primary_key=True)
    message_id: Mapped[int] = mapped_column(BigInteger, primary_key=True)
    push_session_id: Mapped[str] = mapped_column(
        String(36), ForeignKey("push_sessions.id", ondelete="CASCADE"), index=True)
    first_time_ns: Mapped[int] = mapped_column(BigInteger)
    last_time_ns: Mapped[int] = mapped_column(BigInteger)
    readings: Mapped[int] = mapped_column(Integer)
    received_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    data: Mapped[bytes] = mapped_column(LargeBinary)
