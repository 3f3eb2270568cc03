from __future__ import annotations

from datetime import datetime
from enum import StrEnum

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    String,
    Text,
    UniqueConstraint,
    text,
)
from sqlalchemy.orm import Mapped, mapped_column

from app.core.db import Base, new_id, utcnow


class TripStatus(StrEnum):
    queued = "queued"
    recording = "recording"
    processing = "processing"
    done = "done"
    failed = "failed"


class Trip(Base):
    """One uploaded trip and, once processed, its result."""

    __tablename__ = "trips"
    __table_args__ = (
        UniqueConstraint("device_id", "client_trip_id"),
        Index("ix_trips_status_enqueued_at", "status", "enqueued_at"),
        #: GET /v1/trips: a device's trips, newest first.
        Index("ix_trips_device_id_uploaded_at", "device_id", "uploaded_at"),
    )

    id: Mapped[str] = mapped_column(String(36), primary_key=True, default=new_id)
    device_id: Mapped[str] = mapped_column(String(36), ForeignKey("devices.id", ondelete="CASCADE"))
    client_trip_id: Mapped[str] = mapped_column(String(200))
    vehicle_id: Mapped[int | None] = mapped_column(
        Integer, ForeignKey("vehicles.id", ondelete="SET NULL"), index=True
    )
    status: Mapped[str] = mapped_column(String(16), default=TripStatus.queued)
    error: Mapped[str | None] = mapped_column(Text)
    #: The upload's format: "native", or the importer's format name.
    source: Mapped[str] = mapped_column(String(40), default="native")
    #: Sentences about the import (for example "the start time is the upload's").
    notes: Mapped[list] = mapped_column(JSON, default=list)
    start_time_known: Mapped[bool] = mapped_column(Boolean, default=True)
    #: Wheelbase given with this upload (m).
    wheelbase_m: Mapped[float | None] = mapped_column(Float)
    uploaded_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    enqueued_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    #: Processing attempts so far; the last one is the claim of the worker that holds the
    #: lease (the result is stored only under it: see ``app/trips/jobs.py``).
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    #: While processing: when the worker's lease lapses unless its heartbeat renews it.
    lease_expires_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    #: The process that holds (or last held) the lease, ``host:pid``.
    lease_owner: Mapped[str | None] = mapped_column(String(200))
    #: While queued after a crash: no worker claims the trip before this (the backoff).
    retry_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    distance_m: Mapped[float | None] = mapped_column(Float)
    duration_s: Mapped[float | None] = mapped_column(Float)
    #: Accelerometer samples of the recording (for a trip still ``recording``, those received
    #: so far); None for trips stored before it was kept.
    samples: Mapped[int | None] = mapped_column(Integer)
    #: Anomalies the engine found on the trip (published or not); None until it is done.
    anomaly_count: Mapped[int | None] = mapped_column(Integer)
    #: The result shown by GET /v1/trips/{id}: vehicle, anomalies, roughness.
    result: Mapped[dict | None] = mapped_column(JSON)


class TripUpload(Base):
    """The upload exactly as received, gzip-compressed (the received gzip body itself when
    it came with ``Content-Encoding: gzip``); size and hash are of the decompressed bytes.

    After ``PAVETRACE_RAW_UPLOAD_RETENTION_DAYS`` the sweep drops the bytes (``data``
    becomes empty, ``dropped_at`` says when); the row stays, so that its hash still tells a
    retry of the same body from another trip."""

    __tablename__ = "trip_uploads"
    #: The uploads still kept: what the retention step of the sweep looks through.
    __table_args__ = (
        Index("ix_trip_uploads_kept", "trip_id", sqlite_where=text("dropped_at IS NULL"),
              postgresql_where=text("dropped_at IS NULL")),
    )

    trip_id: Mapped[str] = mapped_column(
        String(36), ForeignKey("trips.id", ondelete="CASCADE"), primary_key=True
    )
    content_type: Mapped[str] = mapped_column(String(100))
    filename: Mapped[str | None] = mapped_column(String(255))
    size_bytes: Mapped[int] = mapped_column(Integer)
    sha256: Mapped[str] = mapped_column(String(64))
    data: Mapped[bytes] = mapped_column(LargeBinary)
    #: When the sweep dropped ``data`` (past the retention); None while it is kept.
    dropped_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))


class TripProfile(Base):
    """The estimated profile of a trip, zlib-compressed JSON."""

    __tablename__ = "trip_profiles"

    trip_id: Mapped[str] = mapped_column(
        String(36), ForeignKey("trips.id", ondelete="CASCADE"), primary_key=True
    )
    data: Mapped[bytes] = mapped_column(LargeBinary)
