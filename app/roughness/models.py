from __future__ import annotations

from datetime import datetime

from sqlalchemy import DateTime, Float, ForeignKey, Integer, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from app.core.db import Base, utcnow


class _Stretch:
    """What a stretch of road and one trip's observation of it both hold: its centre, start
    and end (WGS 84), its direction of travel (degrees from north), its length and IRI."""

    lat: Mapped[float] = mapped_column(Float)
    lon: Mapped[float] = mapped_column(Float)
    start_lat: Mapped[float] = mapped_column(Float)
    start_lon: Mapped[float] = mapped_column(Float)
    end_lat: Mapped[float] = mapped_column(Float)
    end_lon: Mapped[float] = mapped_column(Float)
    heading_deg: Mapped[float] = mapped_column(Float)
    length_m: Mapped[float] = mapped_column(Float)
    #: The stretch's: the median over its trips of each trip's IRI there (m/km); the
    #: observation's: the trip's IRI there.
    iri_m_per_km: Mapped[float] = mapped_column(Float)


class RoughnessStretch(_Stretch, Base):
    """A stretch of road in one direction of travel and its roughness: the merge of the
    stretches of many trips that covered it (``app.roughness.service``).

    Its extent (start to end, in the direction of travel) is that of its oldest observation.
    On PostgreSQL the migration adds ``geom``, the PostGIS LineString from start to end
    generated from the columns, with a GiST index; on SQLite an R*Tree table
    ``roughness_rtree`` of its box and devices, kept by triggers. Neither is mapped here.
    """

    __tablename__ = "roughness_stretches"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    #: The interquartile range of its trips' IRIs (m/km); 0 with one trip.
    spread_m_per_km: Mapped[float] = mapped_column(Float)
    #: Distinct trips and distinct devices whose stretches merged into it.
    observations: Mapped[int] = mapped_column(Integer, default=1)
    devices: Mapped[int] = mapped_column(Integer, default=1)
    first_seen: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    last_seen: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    updated_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class RoughnessObservation(_Stretch, Base):
    """One trip's IRI over one stretch (unique per trip and position in its result)."""

    __tablename__ = "roughness_observations"
    __table_args__ = (UniqueConstraint("trip_id", "seq"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    trip_id: Mapped[str] = mapped_column(String(36), ForeignKey("trips.id", ondelete="CASCADE"))
    seq: Mapped[int] = mapped_column(Integer)
    stretch_id: Mapped[int] = mapped_column(
        Integer, ForeignKey("roughness_stretches.id", ondelete="CASCADE"), index=True)
    device_id: Mapped[str] = mapped_column(String(36), index=True)
    #: The share (0..1) of the stretch whose profile the engine trusted.
    coverage: Mapped[float] = mapped_column(Float)
    seen_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
