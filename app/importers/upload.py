"""From an upload (bytes and a content type) or a path to an :class:`ImportedTrip`.

Every kind of file is recognised by its contents: a JSON object is the project's
own trip, a JSON array Sensor Logger's export; a zip (or a folder) with Sensor
Logger's CSV files (``Accelerometer.csv``, ``Location.csv``... with a ``time``
column) is Sensor Logger's, one with phyphox's ``meta/`` files or ``Time (s)``
columns phyphox's. Anything else is an :class:`UploadError` naming what was
found and what was expected.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
import time
from pathlib import Path

from pydantic import ValidationError

from app.engine.recording import RecordingError, VehicleHints
from app.importers import phyphox, sensorlogger
from app.importers.archive import MAX_UPLOAD_BYTES, Members, open_folder, open_zip
from app.importers.base import ImportedTrip, UploadError
from app.importers.native import NativeJson, NativeTrip, from_model, read_plain

_JSON_TYPES = {"application/json", "text/json", "application/x-json"}
_ZIP_TYPES = {
    "application/zip",
    "application/x-zip-compressed",
    "application/x-zip",
    "multipart/x-zip",
}
_SNIFF_TYPES = {"", "application/octet-stream", "binary/octet-stream"}
_ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")


def default_client_trip_id(data: bytes) -> str:
    """A client_trip_id for uploads that carry none: the same file always gives the same id."""
    return "sha256-" + hashlib.sha256(data).hexdigest()[:40]


def _media_type(content_type: str | None) -> str:
    return (content_type or "").split(";", 1)[0].strip().lower()


def _vehicle_merge(body: VehicleHints, extra: VehicleHints | None) -> VehicleHints:
    if extra is None:
        return body
    return VehicleHints(
        wheelbase_m=body.wheelbase_m if body.wheelbase_m is not None else extra.wheelbase_m,
        natural_frequency_hz=(
            body.natural_frequency_hz
            if body.natural_frequency_hz is not None
            else extra.natural_frequency_hz
        ),
        damping_ratio=body.damping_ratio if body.damping_ratio is not None else extra.damping_ratio,
    )


#: A sentence of the checks in :mod:`app.importers.native` begins with the field it is
#: about, such as ``gyroscope.x`` or ``location.bearing[3]``.
_NAMED_FIELD = re.compile(r"^([a-z_]+(?:\.[a-z_]+)+)(?:\[(\d+)\])?")


def _pydantic_error(exc: ValidationError) -> UploadError:
    err = exc.errors()[0]
    loc = ".".join(str(p) for p in err.get("loc", ()))
    msg = err.get("msg", "is not valid")
    msg = msg.removeprefix("Value error, ")
    sentence = f"{loc}: {msg}." if loc else f"{msg}."
    field = loc or None
    named = _NAMED_FIELD.match(msg)
    if named and loc and named.group(1).startswith(loc + "."):
        # a check on the whole object that names the array it is about: point at that
        field = named.group(1) + (f".{named.group(2)}" if named.group(2) else "")
    return UploadError(f"The trip is not valid: {sentence}", status_code=422, field=field)


def _native(obj: dict, vehicle: VehicleHints | None) -> ImportedTrip:
    """The project's own JSON that :func:`app.importers.native.read_plain` left to the
    model, parsed."""
    try:
        native = from_model(NativeTrip.model_validate(obj))
    except ValidationError as exc:
        raise _pydantic_error(exc) from None
    except RecordingError as exc:
        raise UploadError(str(exc), status_code=422, field=exc.field) from None
    return _imported(native, vehicle)


def _imported(native: NativeJson, vehicle: VehicleHints | None) -> ImportedTrip:
    rec = native.recording
    merged = _vehicle_merge(rec.vehicle, vehicle)
    if merged != rec.vehicle:
        rec = dataclasses.replace(rec, vehicle=merged)
    t0 = float(rec.accelerometer.t[0])
    known = t0 > 1e9  # after September 2001: Unix time rather than seconds from the start
    notes = ["The project's own JSON: accelerometer x, y, z and location as given."]
    if rec.gyroscope is not None:
        notes.append("Gyroscope x, y, z in rad/s as given.")
    if not known:
        notes.append(
            f"The times start at {t0:.1f} s, so they look relative to the start, not Unix times."
        )
    v = native.vehicle
    return ImportedTrip(
        recording=rec,
        source="pavetrace-json",
        notes=tuple(notes),
        start_time_known=known,
        client_trip_id=native.client_trip_id,
        vehicle_id=v.id if v is not None else None,
        wheelbase_m=v.wheelbase_m if v is not None else None,
    )


def _loads(data: bytes):
    """A body that :func:`app.importers.native.read_plain` did not read, parsed by the
    standard library: its sentences for invalid JSON, NaN read (refused later, by name
    and index), and nesting past Python's recursion limit a RecursionError (orjson
    reads 1,000 levels and would let such a body through to a vaguer sentence)."""
    return json.loads(data)


def _json(data: bytes, vehicle: VehicleHints | None) -> ImportedTrip:
    if data[:64].lstrip()[:1] == b"{":
        try:
            native = read_plain(data)
        except RecordingError as exc:
            raise UploadError(str(exc), status_code=422, field=exc.field) from None
        if native is not None:
            return _imported(native, vehicle)
    try:
        obj = _loads(data)
    except UnicodeDecodeError:
        raise UploadError(
            "The upload is not UTF-8 text, so it is not JSON; expected a JSON object "
            "(a pavetrace trip) or array (a Sensor Logger export)."
        ) from None
    except json.JSONDecodeError as exc:
        raise UploadError(
            f"The upload is not valid JSON ({exc.msg} at line {exc.lineno}, column {exc.colno}).",
        ) from None
    if isinstance(obj, dict):
        return _native(obj, vehicle)
    if isinstance(obj, list):
        if not obj:
            raise UploadError(
                "The JSON array is empty; a Sensor Logger export holds one object per reading."
            )
        if not isinstance(obj[0], dict) or "sensor" not in obj[0]:
            raise UploadError(
                'The JSON array\'s first element has no "sensor"; expected a Sensor Logger export '
                "(an array of readings) or a pavetrace trip (an object).",
                field="[0].sensor",
            )
        return sensorlogger.read_json_records(obj, vehicle=vehicle)
    raise UploadError(
        f"The JSON holds a {type(obj).__name__}; expected an object (a pavetrace trip) or an array "
        "(a Sensor Logger export).",
    )


def _members(members: Members, vehicle: VehicleHints | None, received_at: float) -> ImportedTrip:
    if not members.names:
        raise UploadError(
            f"The {members.kind} holds no files; expected a Sensor Logger or phyphox export.",
            status_code=422,
            field=members.kind,
        )
    if sensorlogger.looks_like_sensorlogger(members):
        return sensorlogger.read_members(members, vehicle=vehicle)
    if phyphox.looks_like_phyphox(members):
        return phyphox.read_members(members, vehicle=vehicle, received_at=received_at)
    inner = [n for n in members.names if n.lower().endswith(".zip")]
    hint = f" It holds another zip ({inner[0]}): upload that one instead." if inner else ""
    raise UploadError(
        f"The {members.kind} is neither a Sensor Logger export (Accelerometer.csv, Location.csv... "
        f"with a 'time' column) nor a phyphox export (CSV files with a 'Time (s)' column, meta/); "
        f"it holds {members.describe()}.{hint}",
        status_code=415,
        field=members.kind,
    )


def load_upload(
    data: bytes,
    *,
    content_type: str | None,
    filename: str | None = None,
    received_at: float | None = None,
    vehicle: VehicleHints | None = None,
) -> ImportedTrip:
    """Read one upload: the project's JSON, Sensor Logger's JSON or zip, or phyphox's zip.

    Parameters
    ----------
    data : bytes
        The body as received.
    content_type : str or None
        ``application/json`` or ``application/zip`` (parameters such as ``charset``
        are ignored); None or ``application/octet-stream`` to tell by the contents.
    filename : str, optional
        Only used in messages.
    received_at : float, optional
        Unix time of the upload, taken as the start of recordings whose times are
        only relative (phyphox without ``meta/time.csv``); now when not given.
    vehicle : VehicleHints, optional
        What the uploader says of the vehicle (the query string); for the
        project's JSON, what the body says comes first.

    Raises
    ------
    UploadError
        With ``status_code`` 415 for a kind of file pavetrace does not read, 413 when
        too large, 422 when something in it is wrong (including every reason the
        engine refuses a recording: too short, under 40 Hz, no GPS fix..., and JSON
        nested deeper than Python's recursion limit, which no app writes).
    """
    try:
        return _load_upload(data, content_type=content_type, filename=filename,
                            received_at=received_at, vehicle=vehicle)
    except RecursionError:
        raise _too_deep() from None


def _too_deep() -> UploadError:
    """The answer to a body whose nesting exhausts the recursion of a parser or a reader."""
    return UploadError(
        "The upload is nested too deeply to be a trip: a pavetrace trip is an object of arrays "
        "of numbers, a Sensor Logger export an array of flat objects.",
        status_code=422,
        field="body",
    )


def _load_upload(
    data: bytes,
    *,
    content_type: str | None,
    filename: str | None,
    received_at: float | None,
    vehicle: VehicleHints | None,
) -> ImportedTrip:
    received = time.time() if received_at is None else float(received_at)
    what = f"{filename} " if filename else ""
    if data is None or len(data) == 0:
        raise UploadError(
            f"The upload {what}is empty (0 bytes); expected a JSON trip or an app's export.",
            field="body",
        )
    if len(data) > MAX_UPLOAD_BYTES:
        raise UploadError(
            f"The upload is {len(data) / 2**20:.0f} MB; at most {MAX_UPLOAD_BYTES / 2**20:.0f} MB "
            "are accepted.",
            status_code=413,
            field="body",
        )
    media = _media_type(content_type)
    is_zip = data[:4] in _ZIP_MAGIC
    head = data[:64].lstrip()
    looks_json = head.removeprefix(b"\xef\xbb\xbf").lstrip()[:1] in (b"{", b"[")
    if media in _JSON_TYPES:
        if is_zip:
            raise UploadError(
                "The upload is declared application/json but is a zip file; send it "
                "as application/zip.",
                status_code=415,
                field="content_type",
            )
        return _json(data, vehicle)
    if media in _ZIP_TYPES:
        if not is_zip:
            found = "JSON" if looks_json else "not a zip file"
            raise UploadError(
                f"The upload is declared application/zip but is {found}; expected a zip "
                "as Sensor Logger or phyphox export it.",
                status_code=415 if looks_json else 422,
                field="body",
            )
        return _members(open_zip(data), vehicle, received)
    if media in _SNIFF_TYPES:
        if is_zip:
            return _members(open_zip(data), vehicle, received)
        if looks_json:
            return _json(data, vehicle)
        raise UploadError(
            f"The upload {what}is neither JSON nor a zip file; expected a pavetrace trip, "
            "or a Sensor Logger or phyphox export.",
            status_code=415,
            field="body",
        )
    raise UploadError(
        f"Content-Type {media} is not accepted; expected application/json (a pavetrace trip or "
        "a Sensor Logger JSON export) or application/zip (a Sensor Logger or phyphox export).",
        status_code=415,
        field="content_type",
    )


def load_path(
    path: str | Path,
    *,
    received_at: float | None = None,
    vehicle: VehicleHints | None = None,
) -> ImportedTrip:
    """Read a ``.zip``, a ``.json`` or a folder of an unzipped export, recognised by its contents.

    ``received_at`` (Unix time) is the start taken for relative times; by default
    the file's modification time. Raises :class:`UploadError` like :func:`load_upload`
    (a path that does not exist is a 422 naming it).
    """
    p = Path(path)
    if not p.exists():
        raise UploadError(f"{p} does not exist.", status_code=422, field="path")
    if received_at is None:
        received_at = p.stat().st_mtime
    if p.is_dir():
        try:
            return _members(open_folder(p), vehicle, float(received_at))
        except RecursionError:
            raise _too_deep() from None
    size = p.stat().st_size
    if size > MAX_UPLOAD_BYTES:
        raise UploadError(
            f"{p.name} is {size / 2**20:.0f} MB; at most "
            f"{MAX_UPLOAD_BYTES / 2**20:.0f} MB are accepted.",
            status_code=413,
        )
    data = p.read_bytes()
    return load_upload(
        data, content_type=None, filename=p.name, received_at=received_at, vehicle=vehicle
    )
