from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.vehicles.models import Vehicle, VehicleEstimate


def find_vehicle(session: Session, device_id: str, external_id: str) -> Vehicle | None:
    return session.scalar(
        select(Vehicle).where(Vehicle.device_id == device_id, Vehicle.external_id == external_id)
    )


def lock_vehicle(session: Session, vehicle_id: int) -> Vehicle | None:
    """The vehicle row, locked until the end of the transaction on PostgreSQL."""
    return session.scalar(select(Vehicle).where(Vehicle.id == vehicle_id).with_for_update())


def estimates(session: Session, vehicle_id: int) -> list[VehicleEstimate]:
    return list(session.scalars(
        select(VehicleEstimate).where(VehicleEstimate.vehicle_id == vehicle_id)
    ))
