"""Trips: reading an upload, storing it raw before the 202, processing it, serving the result."""

from __future__ import annotations

import gzip
import hashlib
import json
import logging
import math
import zlib
from dataclasses import dataclass, replace
from datetime import UTC, datetime

from pydantic import ValidationError
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.anomalies import repository as anomalies_repository
from app.anomalies import service as anomalies_service
from app.core.config import Settings
from app.core.db import as_utc, utcnow
from app.core.errors import (
    Conflict,
    InvalidInput,
    NotFound,
    PayloadTooLarge,
    ServiceError,
    UnsupportedMediaType,
)
from app.core.jobs import PROCESS_TRIP, enqueue
from app.devices.models import Device
from app.engine.recording import Recording, RecordingError
from app.engine.results import TripResult
from app.geojson import anomaly_dict, diagnostics_dict, roughness_dict
from app.geojson import number as _num
from app.importers import UploadError, default_client_trip_id, load_upload
from app.importers.native import read_json
from app.trips import repository
from app.trips.jobs import hold_for_result
from app.trips.models import Trip, TripProfile, TripStatus, TripUpload
from app.trips.schemas import ProfileOut, TripOut, TripSummary
from app.vehicles import service as vehicles_service
from app.vehicles.models import Vehicle

log = logging.getLogger(__name__)

JSON_TYPES = {"application/json", "text/json"}
SOURCE_NAMES = {"recording": "trip", "prior": "vehicle", "default": "default"}
#: Unix times before this are read as times from the start of the recording.
_UNIX_EPOCH_FLOOR = 1e8


@dataclass(frozen=True)
class Decoded:
    """An upload turned into the engine's Recording, with what the file said about itself."""

    recording: Recording
    source: str
    notes: tuple[str, ...]
    start_time_known: bool
    client_trip_id: str | None
    vehicle_id: str | None
    wheelbase_m: float | None


@dataclass(frozen=True)
class Upload:
    """A checked upload, ready to store."""

    data: bytes
    content_type: str
    filename: str | None
    client_trip_id: str
    vehicle_id: str | None
    wheelbase_m: float | None
    decoded: Decoded
    #: Unix time of the upload (the start of recordings with relative times only).
    received_at: float
    #: The body as it came, when it came gzip-compressed (stored as it is).
    gzip_body: bytes | None = None

    @property
    def sha256(self) -> str:
        """The hash of the (decompressed) body: what tells a retry from another trip."""
        return hashlib.sha256(self.data).hexdigest()


def media_type(header: str | None) -> str:
    return (header or "").split(";", 1)[0].strip().lower()


def decode_transfer(body: bytes, content_encoding: str | None, settings: Settings) -> bytes:
    """Undo ``Content-Encoding: gzip`` with the size limit applied to the decompressed body."""
    enc = (content_encoding or "identity").strip().lower()
    if enc in ("", "identity"):
        return body
    if enc not in ("gzip", "x-gzip"):
        raise UnsupportedMediaType(
            f"Content-Encoding {enc!r} is not accepted; send gzip or nothing.",
            field="Content-Encoding")
    d = zlib.decompressobj(16 + zlib.MAX_WBITS)
    try:
        out = d.decompress(body, settings.max_body_bytes + 1)
    except zlib.error:
        raise InvalidInput("The body is not valid gzip.", field="Content-Encoding") from None
    if len(out) > settings.max_body_bytes or d.unconsumed_tail:
        raise PayloadTooLarge(
            f"The decompressed body is larger than the limit of {settings.max_body_bytes} bytes.")
    if not d.eof:
        raise InvalidInput("The gzip body is truncated.", field="Content-Encoding")
    if d.unused_data:
        raise InvalidInput("The body holds data after the end of its gzip stream.",
                           field="Content-Encoding")
    return out


def _first_byte(data: bytes) -> bytes:
    return data[:64].lstrip(b" \t\r\n")[:1]


def decode_upload(
    data: bytes, *, content_type: str, filename: str | None = None,
    received_at: float | None = None,
) -> Decoded:
    """The Recording in an upload: the project's JSON (by ``app.importers.native.read_json``,
    its own sentences for what is wrong), or a phone app's export (by
    ``app.importers.load_upload``). Raises ServiceError (413, 415 or 422)."""
    kind = media_type(content_type)
    if kind in JSON_TYPES and _first_byte(data) == b"{":
        try:
            native = read_json(data)
        except ValidationError as exc:
            raise _validation_error(exc) from None
        except RecordingError as exc:
            raise InvalidInput(str(exc), field=exc.field) from None
        rec = native.recording
        v = native.vehicle
        return Decoded(recording=rec, source="pavetrace-json", notes=(),
                       start_time_known=float(rec.accelerometer.t[0]) > _UNIX_EPOCH_FLOOR,
                       client_trip_id=native.client_trip_id,
                       vehicle_id=v.id if v else None, wheelbase_m=v.wheelbase_m if v else None)
    try:
        imported = load_upload(data, content_type=kind, filename=filename,
                               received_at=received_at)
    except UploadError as exc:
        raise ServiceError(exc.message, status_code=exc.status_code, field=exc.field) from None
    except RecordingError as exc:
        raise InvalidInput(str(exc), field=exc.field) from None
    return Decoded(recording=imported.recording, source=str(imported.source),
                   notes=tuple(imported.notes), start_time_known=bool(imported.start_time_known),
                   client_trip_id=imported.client_trip_id, vehicle_id=imported.vehicle_id,
                   wheelbase_m=imported.wheelbase_m)


def _validation_error(exc: ValidationError) -> InvalidInput:
    from app.core.errors import describe_validation_errors

    errors = exc.errors()
    if errors and errors[0].get("type") == "json_invalid":
        ctx = errors[0].get("ctx") or {}
        return InvalidInput(f"The body is not valid JSON: {ctx.get('error', errors[0]['msg'])}.",
                            field="body")
    detail, field, _ = describe_validation_errors(list(errors))
    return InvalidInput(detail, field=field)


def read_upload(
    data: bytes, *, content_type: str | None, filename: str | None, client_trip_id: str | None,
    vehicle_id: str | None, wheelbase_m: float | None, received_at: float,
    gzip_body: bytes | None = None,
) -> Upload:
    """Check an upload completely (nothing half-valid is ever stored)."""
    if not data:
        raise InvalidInput("The body is empty (0 bytes); a trip was expected.", field="body")
    kind = media_type(content_type)
    decoded = decode_upload(data, content_type=kind, filename=filename, received_at=received_at)
    trip_key = decoded.client_trip_id or client_trip_id or default_client_trip_id(data)
    vehicle = decoded.vehicle_id or vehicle_id
    wheelbase = decoded.wheelbase_m if decoded.wheelbase_m is not None else wheelbase_m
    if wheelbase is not None and decoded.recording.vehicle.wheelbase_m is None:
        rec = replace(decoded.recording,
                      vehicle=replace(decoded.recording.vehicle, wheelbase_m=wheelbase))
        decoded = replace(decoded, recording=rec)
    return Upload(data=data, content_type=kind, filename=filename, client_trip_id=trip_key,
                  vehicle_id=vehicle, wheelbase_m=wheelbase, decoded=decoded,
                  received_at=received_at, gzip_body=gzip_body)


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


def decode_request(
    body: bytes, *, content_encoding: str | None, content_type: str | None,
    filename: str | None, client_trip_id: str | None, vehicle_id: str | None,
    wheelbase_m: float | None, received_at: float, settings: Settings,
) -> Upload:
    """The request's body as a checked :class:`Upload`: gzip undone, then
    :func:`read_upload`. CPU-bound (about 0.8 s for a 3-hour trip): the endpoint runs it in a
    worker thread, within one of the process's decoding slots."""
    data = decode_transfer(body, content_encoding, settings)
    return read_upload(data, content_type=content_type, filename=filename,
                       client_trip_id=client_trip_id, vehicle_id=vehicle_id,
                       wheelbase_m=wheelbase_m, received_at=received_at,
                       gzip_body=body if data is not body else None)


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
    its detections leave the anomalies they fed (each recomputed from the detections left;
    one left with none is deleted), and its estimate leaves its vehicle's median.

    The trip's row is locked first. A worker storing the trip's result holds that lock from
    its first UPDATE (:func:`app.trips.jobs.hold_for_result`) to its commit, so the delete
    waits for it and then takes out what it stored; a worker that stores after the delete
    finds no row under its claim and stores nothing. The anomalies are changed under the
    same advisory locks as a merge (on PostgreSQL), so that a merge of another trip at the
    same place never recomputes one from detections this delete has taken out."""
    trip = repository.lock(session, trip_id)
    if trip is None or trip.device_id != device.id:
        raise NotFound(f"This device has no trip {trip_id!r}.", field="trip_id")
    detections = anomalies_repository.detections_of_trip(session, trip.id)
    anomalies_service._lock_cells(session, list(detections), settings)
    touched = anomalies_service.remove_trip_detections(session=session, trip_id=trip.id)
    anomalies_service.drop_empty(session, touched)
    if trip.vehicle_id is not None:
        vehicles_service.forget_trip(session=session, vehicle_id=trip.vehicle_id,
                                     trip_id=trip.id)
    repository.delete_trip_rows(session, trip.id)
    session.flush()
    log.info("trip %s of device %s deleted; %d anomalies it fed recomputed", trip.id,
             device.id, len(touched))


def read_profile(*, session: Session, device: Device, trip_id: str) -> ProfileOut:
    """The trip's estimated profile (409 while it is not done)."""
    trip = get_trip(session=session, device=device, trip_id=trip_id)
    row = session.get(TripProfile, trip.id)
    if row is None:
        raise Conflict(f"The trip is {trip.status}; its profile exists once it is done.",
                       field="trip_id")
    return ProfileOut.model_validate_json(zlib.decompress(row.data))


# -- processing (the worker side) -----------------------------------------------------------

def result_json(result: TripResult, public_seqs: set[int], t0: float) -> dict:
    """The trip's result as ``GET /v1/trips/{id}`` shows it (``TripOut``): the vehicle, the
    anomalies (``public`` for those in ``public_seqs``), the roughness of every stretch, the
    diagnostics (cuts in seconds from ``t0``, the recording's start) and the warnings.
    Anomalies without a finite position or height are left out; no NaN is kept."""
    v = result.vehicle
    anomalies = []
    for i, a in enumerate(result.anomalies):
        if not all(math.isfinite(x) for x in (a.lat, a.lon, a.height_m, a.length_m)):
            continue
        anomalies.append({**anomaly_dict(a), "public": i in public_seqs})
    return {
        "vehicle": {
            "natural_frequency_hz": _num(v.natural_frequency_hz, 4),
            "damping_ratio": _num(v.damping_ratio, 4),
            "wheelbase_m": _num(v.wheelbase_m, 3),
            "source": SOURCE_NAMES.get(v.source, "default"),
            "identified_frequency_hz": _num(v.identified_frequency_hz, 4),
            "identified_damping_ratio": _num(v.identified_damping_ratio, 4),
        },
        "anomalies": anomalies,
        "roughness": [roughness_dict(r) for r in result.roughness],
        "diagnostics": diagnostics_dict(result.diagnostics, t0),
        "warnings": list(result.diagnostics.warnings),
    }


def profile_blob(result: TripResult) -> bytes:
    p = result.profile
    body = {
        "distance_m": [round(float(x), 3) for x in p.distance_m],
        "elevation_m": [_num(x, 5) for x in p.elevation_m],
        "lat": [_num(x, 8) for x in p.lat],
        "lon": [_num(x, 8) for x in p.lon],
    }
    return zlib.compress(json.dumps(body, separators=(",", ":")).encode(), 6)


def load_recording(session: Session, trip: Trip | None) -> Recording:
    """Import the stored upload again and give it the vehicle's prior (VehicleHints).
    A trip deleted meanwhile, or whose upload was dropped after its retention, cannot be
    processed (RecordingError: the attempt ends, and stores nothing on a deleted trip)."""
    if trip is None:
        raise RecordingError("The trip was deleted.", "trip_id")
    upload = session.get(TripUpload, trip.id)
    if upload is not None and upload.dropped_at is not None:
        raise RecordingError(
            "The trip's raw upload was dropped after its retention "
            "(PAVETRACE_RAW_UPLOAD_RETENTION_DAYS), so it cannot be processed again; its "
            "result is kept.", "body")
    if upload is None:
        raise RecordingError("The trip's upload is missing.", "body")
    try:
        decoded = decode_upload(gzip.decompress(upload.data), content_type=upload.content_type,
                                filename=upload.filename,
                                received_at=as_utc(trip.uploaded_at).timestamp())
    except ServiceError as exc:
        raise RecordingError(exc.detail, exc.field) from None
    rec = decoded.recording
    vehicle = session.get(Vehicle, trip.vehicle_id) if trip.vehicle_id is not None else None
    prior = vehicles_service.prior_hints(vehicle, wheelbase_m=trip.wheelbase_m)
    own = rec.vehicle
    hints = replace(
        own,
        wheelbase_m=own.wheelbase_m if own.wheelbase_m is not None else prior.wheelbase_m,
        natural_frequency_hz=own.natural_frequency_hz if own.natural_frequency_hz is not None
        else prior.natural_frequency_hz,
        damping_ratio=own.damping_ratio if own.damping_ratio is not None
        else prior.damping_ratio,
    )
    return replace(rec, vehicle=hints)


def _start_time(trip: Trip, rec: Recording) -> tuple[datetime, float]:
    t0 = float(rec.accelerometer.t[0])
    if trip.start_time_known and t0 > _UNIX_EPOCH_FLOOR:
        return datetime.fromtimestamp(t0, UTC), t0
    return as_utc(trip.uploaded_at), t0


def store_result(
    *, session: Session, settings: Settings, trip_id: str, claim: int | None,
    recording: Recording, result: TripResult,
) -> bool:
    """Store a trip's result in one transaction: its JSON and profile, the vehicle's estimate,
    and its detections merged into the anomalies. With a ``claim`` (the attempt number of
    the worker's lease) the transaction starts with the UPDATE that holds the lease (see
    :func:`app.trips.jobs.hold_for_result`): False, and nothing written, when the claim no
    longer holds it (the sweep took the trip back, or another worker has it)."""
    if claim is not None and not hold_for_result(session, trip_id, claim):
        return False
    trip = repository.lock(session, trip_id)
    if trip is None:
        return False
    start_time, t0 = _start_time(trip, recording)
    sightings = anomalies_service.sightings_from_result(
        result, settings=settings, start_time=start_time, t0=t0)
    anomalies_service.merge_trip_detections(session=session, trip_id=trip.id,
                                            device_id=trip.device_id, sightings=sightings,
                                            settings=settings)
    if trip.vehicle_id is not None:
        vehicles_service.record_estimate(session=session, vehicle_id=trip.vehicle_id,
                                         trip_id=trip.id, parameters=result.vehicle)
    trip.result = result_json(result, {s.seq for s in sightings}, t0)
    trip.anomaly_count = len(trip.result["anomalies"])
    profile = session.get(TripProfile, trip.id)
    if profile is None:
        session.add(TripProfile(trip_id=trip.id, data=profile_blob(result)))
    else:
        profile.data = profile_blob(result)
    trip.distance_m = float(result.distance_m)
    trip.duration_s = float(result.duration_s)
    trip.status = TripStatus.done
    trip.error = None
    trip.finished_at = utcnow()
    return True
