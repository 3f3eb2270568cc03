"""A trip's upload turned into a checked :class:`Upload`: the engine's Recording, with what
the file said about itself (client_trip_id, vehicle, wheelbase).

The decoding is the importers': the project's JSON by :func:`app.importers.native.read_json`,
a phone app's export by :func:`app.importers.load_upload`; this module chooses between them by
the media type and says what is wrong in the service's errors (413, 415 or 422)."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, replace

from pydantic import ValidationError

from app.core.errors import InvalidInput, ServiceError
from app.engine.recording import Recording, RecordingError
from app.importers import UploadError, default_client_trip_id, load_upload
from app.importers.native import read_json

JSON_TYPES = {"application/json", "text/json"}
#: Unix times before this are read as times from the start of the recording.
UNIX_EPOCH_FLOOR = 1e8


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
                       start_time_known=float(rec.accelerometer.t[0]) > UNIX_EPOCH_FLOOR,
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
