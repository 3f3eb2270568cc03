from __future__ import annotations

from datetime import datetime

from sqlalchemy import (
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    String,
    UniqueConstraint,
    true,
)
from sqlalchemy.orm import Mapped, mapped_column

from app.core.db import Base, utcnow


class Anomaly(Base):
    """A public road feature: the merge of detections from many trips, a segment of road
    from ``start`` to ``end`` in its direction of travel ``heading_deg``.

    On PostgreSQL the migrations add ``geom``, the PostGIS LineString from start to end
    generated from the columns, with a GiST index; on SQLite an R*Tree table
    ``anomalies_rtree`` of the segment's box, kept by triggers. Neither is mapped here: the
    repository queries them.
    """

    __tablename__ = "anomalies"
    __table_args__ = (Index("ix_anomalies_type", "type"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    type: Mapped[str] = mapped_column(String(16))
    lat: Mapped[float] = mapped_column(Float)
    lon: Mapped[float] = mapped_column(Float)
    #: Where it starts and ends along the road in its direction of travel: the weighted mean
    #: of its detections' starts and ends, as the centre (lat, lon) is of theirs. The merge
    #: always writes them; a row written without them (NULL) stands at its centre, as the
    #: spatial indexes read it.
    start_lat: Mapped[float | None] = mapped_column(Float)
    start_lon: Mapped[float | None] = mapped_column(Float)
    end_lat: Mapped[float | None] = mapped_column(Float)
    end_lon: Mapped[float | None] = mapped_column(Float)
    #: The direction of travel over it (degrees clockwise from north); None when none of its
    #: detections knew it (those stored before segments were).
    heading_deg: Mapped[float | None] = mapped_column(Float)
    #: One-sigma uncertainty of the weighted mean position (m).
    accuracy_m: Mapped[float] = mapped_column(Float)
    #: Root mean square of its detections' own accuracies (m): what the merge radius uses.
    detection_accuracy_m: Mapped[float] = mapped_column(Float)
    #: Median height of the detections that resolved it, else of all (m, signed).
    height_m: Mapped[float] = mapped_column(Float)
    length_m: Mapped[float] = mapped_column(Float)
    confidence: Mapped[float] = mapped_column(Float)
    #: Median of its detections' severities (m/s^2); None when none was measured.
    severity_mps2: Mapped[float | None] = mapped_column(Float)
    #: True when any of its detections resolved the height from the profile.
    height_resolved: Mapped[bool] = mapped_column(Boolean, default=True, server_default=true())
    observations: Mapped[int] = mapped_column(Integer, default=1)
    devices: Mapped[int] = mapped_column(Integer, default=1)
    first_seen: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    last_seen: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    #: "active", "possibly_repaired" or "repaired": from its recent passes (see
    #: ``app.anomalies.repairs``).
    status: Mapped[str] = mapped_column(String(20), default="active", server_default="active")
    #: Trips that passed over it in its direction without detecting it, and when the last did.
    misses: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    last_missed: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    updated_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class Detection(Base):
    """One trip's sighting of an anomaly (unique per trip and position in its result)."""

    __tablename__ = "detections"
    __table_args__ = (UniqueConstraint("trip_id", "seq"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    trip_id: Mapped[str] = mapped_column(String(36), ForeignKey("trips.id", ondelete="CASCADE"))
    seq: Mapped[int] = mapped_column(Integer)
    anomaly_id: Mapped[int] = mapped_column(
        Integer, ForeignKey("anomalies.id", ondelete="CASCADE"), index=True
    )
    device_id: Mapped[str] = mapped_column(String(36), index=True)
    type: Mapped[str] = mapped_column(String(16))
    lat: Mapped[float] = mapped_column(Float)
    lon: Mapped[float] = mapped_column(Float)
    #: Its extent along the road in the trip's direction (the centre when not known).
    start_lat: Mapped[float | None] = mapped_column(Float)
    start_lon: Mapped[float | None] = mapped_column(Float)
    end_lat: Mapped[float | None] = mapped_column(Float)
    end_lon: Mapped[float | None] = mapped_column(Float)
    #: The trip's direction of travel over it (degrees clockwise from north); None when not
    #: known (detections stored before segments were).
    heading_deg: Mapped[float | None] = mapped_column(Float)
    accuracy_m: Mapped[float] = mapped_column(Float)
    height_m: Mapped[float] = mapped_column(Float)
    length_m: Mapped[float] = mapped_column(Float)
    confidence: Mapped[float] = mapped_column(Float)
    speed_mps: Mapped[float | None] = mapped_column(Float)
    #: Peak vertical acceleration felt at the phone around it (m/s^2); None when not measured.
    severity_mps2: Mapped[float | None] = mapped_column(Float)
    #: False when the feature was too short for its height to be resolved from the profile.
    height_resolved: Mapped[bool] = mapped_column(Boolean, default=True, server_default=true())
    #: The engine's detector: "profile", "impact" or "both".
    detected_by: Mapped[str] = mapped_column(String(16), default="profile",
                                             server_default="profile")
    seen_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))


class AnomalyMiss(Base):
    """A trip that passed over a published anomaly, in its direction of travel, without
    detecting it (one a trip and anomaly)."""

    __tablename__ = "anomaly_misses"
    __table_args__ = (UniqueConstraint("anomaly_id", "trip_id"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    anomaly_id: Mapped[int] = mapped_column(
        Integer, ForeignKey("anomalies.id", ondelete="CASCADE"))
    trip_id: Mapped[str] = mapped_column(String(36), ForeignKey("trips.id", ondelete="CASCADE"),
                                         index=True)
    device_id: Mapped[str] = mapped_column(String(36))
    missed_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
