from __future__ import annotations

from datetime import datetime

from sqlalchemy import and_, or_, select, update
from sqlalchemy.orm import Session

from app.trips.models import Trip, TripStatus


def find_by_client_id(session: Session, device_id: str, client_trip_id: str) -> Trip | None:
    return session.scalar(
        select(Trip).where(Trip.device_id == device_id, Trip.client_trip_id == client_trip_id)
    )


def claim(session: Session, trip_id: str, now: datetime, stale_before: datetime) -> int | None:
    """Mark the trip processing if it is queued (or processing but stale); returns the new
    attempt number, which is this worker's claim, or None when another worker has it."""
    result = session.execute(
        update(Trip)
        .where(Trip.id == trip_id, or_(
            Trip.status == TripStatus.queued,
            and_(Trip.status == TripStatus.processing, Trip.started_at < stale_before),
        ))
        .values(status=TripStatus.processing, started_at=now, attempts=Trip.attempts + 1)
        .execution_options(synchronize_session=False)
    )
    if result.rowcount != 1:
        return None
    return session.scalar(select(Trip.attempts).where(Trip.id == trip_id))


def lock(session: Session, trip_id: str) -> Trip | None:
    return session.scalar(
        select(Trip).where(Trip.id == trip_id).with_for_update().execution_options(
            populate_existing=True)
    )


def stuck(session: Session, cutoff: datetime, *, include_fresh: bool, limit: int) -> list[Trip]:
    queued = Trip.status == TripStatus.queued
    if not include_fresh:
        queued = and_(queued, Trip.enqueued_at < cutoff)
    stale = and_(Trip.status == TripStatus.processing, Trip.started_at < cutoff,
                 Trip.enqueued_at < cutoff)
    return list(session.scalars(
        select(Trip).where(or_(queued, stale)).order_by(Trip.enqueued_at).limit(limit)
    ))
