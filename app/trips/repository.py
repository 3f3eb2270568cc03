from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.trips.models import Trip


def find_by_client_id(session: Session, device_id: str, client_trip_id: str) -> Trip | None:
    return session.scalar(
        select(Trip).where(Trip.device_id == device_id, Trip.client_trip_id == client_trip_id)
    )


def lock(session: Session, trip_id: str) -> Trip | None:
    return session.scalar(
        select(Trip).where(Trip.id == trip_id).with_for_update().execution_options(
            populate_existing=True)
    )
