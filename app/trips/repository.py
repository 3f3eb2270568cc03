from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime

from sqlalchemy import Connection, bindparam, delete, func, select, update
from sqlalchemy.orm import Session

from app.anomalies.models import Detection
from app.trips.models import Trip, TripProfile, TripStatus, TripUpload


def find_by_client_id(session: Session, device_id: str, client_trip_id: str) -> Trip | None:
    return session.scalar(
        select(Trip).where(Trip.device_id == device_id, Trip.client_trip_id == client_trip_id)
    )


def lock(session: Session, trip_id: str) -> Trip | None:
    return session.scalar(
        select(Trip).where(Trip.id == trip_id).with_for_update().execution_options(
            populate_existing=True)
    )


#: The statement of :func:`set_progress` (also run on a DBAPI cursor: ``app.push.repository``).
PROGRESS = (update(Trip.__table__)
             .where(Trip.__table__.c.id == bindparam("trip_id"),
                    Trip.__table__.c.status == TripStatus.recording)
             .values(duration_s=bindparam("duration_s"), samples=bindparam("samples")))


def set_progress(session: Session | Connection, trip_id: str, *, duration_s: float,
                 samples: int) -> None:
    """A trip still recording (pushed live): its duration and samples so far (a statement
    built once, on the connection: each pushed message runs it)."""
    conn = session.connection() if isinstance(session, Session) else session
    conn.execute(PROGRESS, {"trip_id": trip_id, "duration_s": duration_s,
                                             "samples": samples})


def page_of_device(session: Session, device_id: str, *, limit: int,
                   offset: int) -> tuple[list[Trip], int]:
    """The device's trips, newest first (by the time they were received, then id), and how
    many it has in all (counted only when the page does not tell)."""
    rows = list(session.scalars(
        select(Trip).where(Trip.device_id == device_id)
        .order_by(Trip.uploaded_at.desc(), Trip.id.desc()).limit(limit).offset(offset)
    ))
    if offset == 0 and len(rows) < limit:
        return rows, len(rows)
    matched = session.scalar(select(func.count()).select_from(Trip)
                             .where(Trip.device_id == device_id))
    return rows, int(matched or 0)


def published_counts(session: Session, trip_ids: Sequence[str]) -> dict[str, int]:
    """How many detections each of these trips has merged into the anomalies."""
    if not trip_ids:
        return {}
    rows = session.execute(select(Detection.trip_id, func.count()).where(
        Detection.trip_id.in_(list(trip_ids))).group_by(Detection.trip_id))
    return {trip_id: int(n) for trip_id, n in rows}


def dropped_at(session: Session, trip_ids: Sequence[str]) -> dict[str, datetime | None]:
    """When each of these trips' raw uploads was dropped (None: kept)."""
    if not trip_ids:
        return {}
    rows = session.execute(select(TripUpload.trip_id, TripUpload.dropped_at).where(
        TripUpload.trip_id.in_(list(trip_ids))))
    return dict(rows.all())


def delete_trip_rows(session: Session, trip_id: str) -> None:
    """The trip's upload, profile and row (its detections are taken out before, by
    ``app.anomalies.service``; its vehicle estimate goes with the row, by the foreign key)."""
    session.execute(delete(TripUpload).where(TripUpload.trip_id == trip_id))
    session.execute(delete(TripProfile).where(TripProfile.trip_id == trip_id))
    session.execute(delete(Trip).where(Trip.id == trip_id).execution_options(
        synchronize_session=False))


#: Trips whose processing has ended: the only ones whose upload may be dropped.
FINISHED = (TripStatus.done, TripStatus.failed)


def drop_uploads_before(session: Session, cutoff: datetime, *, now: datetime,
                        limit: int) -> list[str]:
    """Drop the raw bytes of at most ``limit`` uploads received before ``cutoff`` whose trips
    are done or failed (a queued or processing trip still needs its upload); the rows stay
    with their hash. Returns the trips' ids. The trips are locked (skipping those another
    transaction holds), so that a trip taken up again meanwhile keeps its upload."""
    ids = list(session.scalars(
        select(Trip.id).join(TripUpload, TripUpload.trip_id == Trip.id)
        .where(TripUpload.dropped_at.is_(None), Trip.uploaded_at < cutoff,
               Trip.status.in_(FINISHED))
        .order_by(Trip.uploaded_at).limit(limit)
        .with_for_update(of=Trip, skip_locked=True)
    ))
    if ids:
        session.execute(update(TripUpload).where(TripUpload.trip_id.in_(ids))
                        .values(data=b"", dropped_at=now)
                        .execution_options(synchronize_session=False))
    return ids
