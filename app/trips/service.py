"""Trips: a checked upload stored raw before the 202 (its job enqueued after the commit), a
device's trips listed, read and deleted, their results and profiles served.

The upload's transport (gzip, 413, 415) is ``app/trips/transport.py``, its decoding
``app/trips/decoding.py`` (by ``app.importers``), the result's JSON ``app/trips/schemas.py``,
the processing of a trip as a job ``app/trips/jobs.py``."""

from __future__ import annotations

import gzip
import logging
import zlib
from datetime import UTC, datetime

from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.anomalies import service as anomalies_service
from app.core.config import Settings
from app.core.db import as_utc
from app.core.errors import Conflict, NotFound
from app.core.jobs import PROCESS_TRIP, enqueue
from app.devices.models import Device
from app.roughness import service as roughness_service
from app.trips import repository
from app.trips.decoding import Upload
from app.trips.models import Trip, TripProfile, TripStatus, TripUpload
from app.trips.schemas import ProfileOut, TripOut, TripSummary
from app.vehicles import service as vehicles_service
from app.vehicles.models import Vehicle

log = logging.getLogger(__name__)


def _same_trip(session: Session, existing: Trip, upload: Upload, sha256: str) -> Trip:
    """The idempotency-key rule: the same client_trip_id with the same body is a retry (the
    stored trip); with another body it is a conflict (409), and nothing is stored."""
    stored = session.scalar(select(TripUpload.sha256).where(TripUpload.trip_id == existing.id))
    if stored != sha256:
        raise Conflict(
            f"This device already uploaded a different trip as client_trip_id "
            f"{upload.client_trip_id!r}; a retry must send the same body again, and a new trip "
            "needs a client_trip_id of its own.", field="client_trip_id")
    return existing


def create_trip(*, session: Session, device: Device, upload: Upload) -> tuple[Trip, bool]:
    """Store the trip and its raw upload and enqueue it (after the commit). The same
    client_trip_id with the same body again returns the stored trip (``created`` False);
    with another body it raises :class:`~app.core.errors.Conflict` (409)."""
    sha256 = upload.sha256
    existing = repository.find_by_client_id(session, device.id, upload.client_trip_id)
    if existing is not None:
        return _same_trip(session, existing, upload, sha256), False
    try:
        with session.begin_nested():
            vehicle = None
            if upload.vehicle_id is not None:
                vehicle = vehicles_service.get_or_create_vehicle(
                    session=session, device_id=device.id, external_id=upload.vehicle_id,
                    wheelbase_m=upload.wheelbase_m)
                session.flush()
            now = datetime.fromtimestamp(upload.received_at, UTC)
            trip = Trip(
                device_id=device.id, client_trip_id=upload.client_trip_id,
                vehicle_id=vehicle.id if vehicle else None, status=TripStatus.queued,
                source=upload.decoded.source, notes=list(upload.decoded.notes),
                start_time_known=upload.decoded.start_time_known, wheelbase_m=upload.wheelbase_m,
                uploaded_at=now, enqueued_at=now, attempts=0,
                duration_s=upload.decoded.recording.duration_s,
            )
            session.add(trip)
            session.flush()
            session.add(TripUpload(
                trip_id=trip.id, content_type=upload.content_type, filename=upload.filename,
                size_bytes=len(upload.data), sha256=sha256,
                data=upload.gzip_body or gzip.compress(upload.data, 1, mtime=0),
            ))
            session.flush()
    except IntegrityError:  # the same upload arrived twice at once
        existing = repository.find_by_client_id(session, device.id, upload.client_trip_id)
        if existing is None:
            raise
        return _same_trip(session, existing, upload, sha256), False
    enqueue(session, PROCESS_TRIP, trip.id)
    return trip, True


def get_trip(*, session: Session, device: Device, trip_id: str) -> Trip:
    """The device's own trip (404 for anyone else's)."""
    trip = session.get(Trip, trip_id)
    if trip is None or trip.device_id != device.id:
        raise NotFound(f"This device has no trip {trip_id!r}.", field="trip_id")
    return trip


def trip_out(trip: Trip, vehicle_external_id: str | None,
             upload_dropped_at: datetime | None = None, upload_kept: bool = True) -> TripOut:
    result = trip.result or {}
    vehicle = result.get("vehicle")
    if vehicle is not None:
        vehicle = {**vehicle, "id": vehicle_external_id}
    return TripOut(
        trip_id=trip.id, client_trip_id=trip.client_trip_id, status=trip.status,
        error=trip.error, source=trip.source, notes=list(trip.notes or []),
        uploaded_at=as_utc(trip.uploaded_at), finished_at=as_utc(trip.finished_at),
        distance_m=trip.distance_m, duration_s=trip.duration_s, vehicle=vehicle,
        anomalies=result.get("anomalies", []), roughness=result.get("roughness", []),
        diagnostics=result.get("diagnostics"), warnings=result.get("warnings", []),
        upload_kept=upload_kept, upload_dropped_at=as_utc(upload_dropped_at),
    )


def _uploads(session: Session, trip_ids: list[str]) -> dict[str, tuple[bool, datetime | None]]:
    """Whether each trip's raw upload is kept, and when it was dropped."""
    found = repository.dropped_at(session, trip_ids)
    return {t: (t in found and found[t] is None, found.get(t)) for t in trip_ids}


def read_trip(*, session: Session, device: Device, trip_id: str) -> TripOut:
    trip = get_trip(session=session, device=device, trip_id=trip_id)
    vehicle = session.get(Vehicle, trip.vehicle_id) if trip.vehicle_id is not None else None
    kept, dropped = _uploads(session, [trip.id])[trip.id]
    return trip_out(trip, vehicle.external_id if vehicle else None, upload_dropped_at=dropped,
                    upload_kept=kept)


def list_trips(*, session: Session, device: Device, limit: int,
               offset: int) -> tuple[list[TripSummary], int]:
    """A page of the device's trips, newest first, and how many it has in all."""
    rows, matched = repository.page_of_device(session, device.id, limit=limit, offset=offset)
    ids = [t.id for t in rows]
    published = repository.published_counts(session, ids)
    uploads = _uploads(session, ids)
    return [TripSummary(
        trip_id=t.id, client_trip_id=t.client_trip_id, status=t.status, source=t.source,
        uploaded_at=as_utc(t.uploaded_at), finished_at=as_utc(t.finished_at),
        duration_s=t.duration_s, distance_m=t.distance_m, anomalies=t.anomaly_count,
        anomalies_published=published.get(t.id, 0), upload_kept=uploads[t.id][0],
    ) for t in rows], matched


def delete_trip(*, session: Session, settings: Settings, device: Device, trip_id: str) -> None:
    """Delete the device's trip (404 for anyone else's): its upload, profile and result go,
    its detections leave the anomalies they fed and its stretches the roughness they fed
    (each recomputed from what is left; one left with none is deleted), and its estimate
    leaves its vehicle's median.

    The trip's row is locked first. A worker storing the trip's result holds that lock from
    its first UPDATE (:func:`app.trips.jobs.hold_for_result`) to its commit, so the delete
    waits for it and then takes out what it stored; a worker that stores after the delete
    finds no row under its claim and stores nothing. The anomalies are changed under the
    same advisory locks as a merge (on PostgreSQL), so that a merge of another trip at the
    same place never recomputes one from detections this delete has taken out."""
    trip = repository.lock(session, trip_id)
    if trip is None or trip.device_id != device.id:
        raise NotFound(f"This device has no trip {trip_id!r}.", field="trip_id")
    touched = anomalies_service.delete_trip_anomalies(session=session, trip_id=trip.id,
                                                      settings=settings)
    stretches = roughness_service.delete_trip_roughness(session=session, trip_id=trip.id)
    if trip.vehicle_id is not None:
        vehicles_service.forget_trip(session=session, vehicle_id=trip.vehicle_id,
                                     trip_id=trip.id)
    repository.delete_trip_rows(session, trip.id)
    session.flush()
    log.info("trip %s of device %s deleted; %d anomalies and %d roughness stretches it fed "
             "recomputed", trip.id, device.id, len(touched), len(stretches))


def read_profile(*, session: Session, device: Device, trip_id: str) -> ProfileOut:
    """The trip's estimated profile (409 while it is not done)."""
    trip = get_trip(session=session, device=device, trip_id=trip_id)
    row = session.get(TripProfile, trip.id)
    if row is None:
        raise Conflict(f"The trip is {trip.status}; its profile exists once it is done.",
                       field="trip_id")
    return ProfileOut.model_validate_json(zlib.decompress(row.data))
