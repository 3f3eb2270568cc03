from __future__ import annotations

from datetime import datetime

from sqlalchemy import DateTime, Float, ForeignKey, Integer, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from app.core.db import Base, utcnow


class Vehicle(Base):
    """One car of one device, named by the device (``vehicle.id`` of the upload)."""

    __tablename__ = "vehicles"
    __table_args__ = (UniqueConstraint("device_id", "external_id"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    device_id: Mapped[str] = mapped_column(String(36), ForeignKey("devices.id", ondelete="CASCADE"))
    external_id: Mapped[str] = mapped_column(String(100))
    wheelbase_m: Mapped[float | None] = mapped_column(Float)
    natural_frequency_hz: Mapped[float | None] = mapped_column(Float)
    damping_ratio: Mapped[float | None] = mapped_column(Float)
    frequency_spread_hz: Mapped[float | None] = mapped_column(Float)
    damping_spread: Mapped[float | None] = mapped_column(Float)
    #: Trips whose own identification the estimate rests on.
    trips: Mapped[int] = mapped_column(Integer, default=0)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class VehicleEstimate(Base):
    """The SSI-Cov estimate of one trip (one row per trip, so reprocessing replaces it)."""

    __tablename__ = "vehicle_estimates"

    trip_id: Mapped[str] = mapped_column(
        String(36), ForeignKey("trips.id", ondelete="CASCADE"), primary_key=True
    )
    vehicle_id: Mapped[int] = mapped_column(
        Integer, ForeignKey("vehicles.id", ondelete="CASCADE"), index=True
    )
    natural_frequency_hz: Mapped[float] = mapped_column(Float)
    damping_ratio: Mapped[float] = mapped_column(Float)
    wheelbase_m: Mapped[float | None] = mapped_column(Float)
    windows: Mapped[int] = mapped_column(Integer, default=0)
    identified_seconds: Mapped[float] = mapped_column(Float, default=0.0)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
