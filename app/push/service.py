"""Sensor Logger's HTTP Push into trips.

- **A push URL per device** (:func:`create_push_url`): ``/v1/push/sensorlogger/{secret}``, its
  secret 32 random bytes kept only as its SHA-256 hash (``app.devices.service``'s tokens), so
  that the app, which cannot be relied on to send an ``Authorization`` header, needs only the
  URL. A new URL revokes the one before; the device's revocation stops its URLs too. The
  secret is never logged (``app.push.endpoints.hide_push_secrets``).
- **Every message stored before its 200** (:func:`receive`), keyed by device, ``sessionId``
  and ``messageId``: the app sends each at most once (PUSHING.md: quality of service 0), so
  some are lost, some come late, some twice; a repeat is answered 200 and stored once, a late
  one takes its place by the time of its readings when the session is assembled. What is
  stored are the readings pavetrace uses (``app.importers.sensorlogger.read_push_message``),
  as arrays of numbers (:func:`message_blob`).
- **A session's first message makes its trip**, ``recording``, listed by ``GET /v1/trips``,
  with its duration and samples so far. A session longer than the longest recording the
  engine accepts (``MAX_DURATION_S``) is closed and goes on as the next part, a trip of its
  own; a session that comes back after it was closed goes on the same way.
- **Quiet sessions become trips** (:func:`close_due_sessions`, a step of the one sweep of
  ``app.trips.jobs``): once no message came for ``push_quiet_s``, the session's messages are
  written, in time order, as the zipped CSV export the app would have written
  (``app.importers.sensorlogger.push_export_zip``; a lost message leaves a gap, which the
  engine cuts at), stored as the trip's raw upload, and the trip is queued exactly like an
  upload, with ``source`` ``sensorlogger-push``; its messages are dropped in the same
  transaction. The database is the only store: any number of API processes may take a
  session's messages, and nothing is lost or counted twice across a restart.
"""

from __future__ import annotations

import gzip
import hashlib
import logging
import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import timedelta

import numpy as np
import orjson
from sqlalchemy import Engine
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from app.core.config import Settings
from app.core.db import as_utc, database_now, utcnow
from app.core.errors import Conflict, InvalidInput, NotFound
from app.devices.models import Device
from app.devices.service import hash_token, new_token
from app.engine.recording import MAX_DURATION_S
from app.importers import UploadError
from app.importers.sensorlogger import (
    PUSH_SENSORS,
    PushColumn,
    PushColumns,
    push_export_zip,
    push_readings,
    push_span,
    read_push_message,
)
from app.push import repository
from app.push.models import PushMessage, PushSecret, PushSession, SessionStatus
from app.push.schemas import PushAccepted
from app.trips import repository as trips_repository
from app.trips.models import Trip, TripStatus, TripUpload

log = logging.getLogger(__name__)

#: Where the app pushes: this, then the secret.
PUSH_PATH = "/v1/push/sensorlogger/"
#: The ``source`` of a trip made of pushed messages.
SOURCE = "sensorlogger-push"
#: Sessions closed by one sweep at most (each in a transaction of its own); more wait for
#: the next sweep, so that the sweep's other steps are never held up for long.
CLOSE_BATCH = 20
#: The longest ``sessionId`` and ``deviceId`` kept (the app's are UUIDs, 36 characters).
MAX_ID_CHARS = 100
#: Attempts at placing a message when another process created or closed its session at the
#: same moment (each attempt sees what the other committed).
PLACE_ATTEMPTS = 3


# -- push URLs ------------------------------------------------------------------------------

def create_push_url(*, session: Session, device: Device) -> tuple[PushSecret, str]:
    """A new push secret for the device (the ones before stop working); returns the row and
    the URL's path, which holds the secret (shown this once)."""
    now = utcnow()
    repository.revoke_secrets(session, device.id, now)
    secret = new_token()
    row = PushSecret(device_id=device.id, secret_hash=hash_token(secret), created_at=now)
    session.add(row)
    session.flush()
    return row, PUSH_PATH + secret


def revoke_push_url(*, session: Session, device: Device) -> int:
    return repository.revoke_secrets(session, device.id, utcnow())


# -- one message ------------------------------------------------------------------------------

@dataclass(frozen=True)
class Incoming:
    """One push message, checked: its ids and the readings pavetrace uses."""

    message_id: int
    session_key: str
    app_device_id: str | None
    columns: PushColumns
    readings: int
    samples: int
    first_ns: int
    last_ns: int


def _text_id(value, name: str, *, required: bool) -> str | None:
    if value is None and not required:
        return None
    if isinstance(value, int) and not isinstance(value, bool):
        value = str(value)
    if not isinstance(value, str) or not value.strip():
        raise InvalidInput(f"{name} is missing or not a string; Sensor Logger sends the same "
                           f"{name} with every message of a recording.", field=name)
    if len(value) > MAX_ID_CHARS:
        raise InvalidInput(f"{name} is longer than {MAX_ID_CHARS} characters.", field=name)
    if not value.isprintable():
        raise InvalidInput(f"{name} holds control characters.", field=name)
    return value


def _message_id(value) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value < 2**62:
        raise InvalidInput("messageId is missing or not a whole number of 0 or more.",
                           field="messageId")
    return value


def read_message(data: bytes) -> Incoming:
    """A push message's body, checked (422 with a sentence for what is wrong): as the app
    sends it, by the compiled schema (``app.importers.sensorlogger.read_push_message``);
    anything else value by value, which says what is wrong where."""
    plain = read_push_message(data)
    if plain is not None:
        message_id = _message_id(plain.message_id)
        session_key = _text_id(plain.session_id, "sessionId", required=True)
        app_device = _text_id(plain.device_id, "deviceId", required=False)
        columns, samples = plain.columns, plain.samples
    else:
        try:
            body = orjson.loads(data)
        except orjson.JSONDecodeError as exc:
            raise InvalidInput(f"The body is not valid JSON: {exc}.", field="body") from None
        if not isinstance(body, dict):
            raise InvalidInput("The body is not a JSON object; Sensor Logger pushes "
                               '{"messageId", "sessionId", "deviceId", "payload"}.',
                               field="body")
        message_id = _message_id(body.get("messageId"))
        session_key = _text_id(body.get("sessionId"), "sessionId", required=True)
        app_device = _text_id(body.get("deviceId"), "deviceId", required=False)
        if "payload" not in body:
            raise InvalidInput("payload is missing; it holds the message's readings.",
                               field="payload")
        try:
            columns, samples = push_readings(body["payload"])
        except UploadError as exc:
            raise InvalidInput(exc.message, field=exc.field) from None
    span = push_span(columns)
    first_ns, last_ns = span if span is not None else (0, 0)
    return Incoming(message_id=message_id, session_key=session_key, app_device_id=app_device,
                    columns=columns, readings=sum(len(c.time) for c in columns.values()),
                    samples=samples, first_ns=first_ns, last_ns=last_ns)


#: The start of a message's readings as stored (:func:`message_blob`); what was stored
#: before it (zlib-compressed JSON columns) is still read.
BLOB_MAGIC = b"PTPUSH1\n"
_BLOB_SENSORS = tuple(PUSH_SENSORS)
#: Per sensor: its index in PUSH_SENSORS and its count of readings (little-endian).
_BLOB_HEAD = struct.Struct("<BI")


def message_blob(columns: PushColumns) -> bytes:
    """The readings as stored: per sensor its readings' count, then their times (int64) and
    values (float64, a row a reading), little-endian, as numpy holds them: numbers exactly as
    pushed, no per-value work (about 13 kB for a second at 100 Hz of four motion sensors)."""
    parts = [BLOB_MAGIC]
    for key, column in columns.items():
        parts.append(_BLOB_HEAD.pack(_BLOB_SENSORS.index(key), len(column.time)))
        parts.append(column.time.astype("<i8", copy=False).tobytes())
        parts.append(column.values.astype("<f8", copy=False).tobytes())
    return b"".join(parts)


def read_blob(data: bytes) -> PushColumns:
    """The readings of :func:`message_blob` (ValueError when they are not)."""
    if not data.startswith(BLOB_MAGIC):
        return _read_json_blob(data)
    view, at, columns = memoryview(data), len(BLOB_MAGIC), {}
    while at < len(data):
        index, n = _BLOB_HEAD.unpack_from(view, at)
        at += _BLOB_HEAD.size
        key = _BLOB_SENSORS[index]
        width = len(PUSH_SENSORS[key][1])
        time = np.frombuffer(view, "<i8", n, at)
        at += 8 * n
        values = np.frombuffer(view, "<f8", n * width, at).reshape(n, width)
        at += 8 * n * width
        columns[key] = PushColumn(time, values)
    return columns


def _read_json_blob(data: bytes) -> PushColumns:
    """Readings stored as zlib-compressed JSON columns by the version before (messages that
    were waiting for their session's close when the service was upgraded)."""
    stored = orjson.loads(zlib.decompress(data))
    return {key: PushColumn(np.asarray(column["time"], dtype=np.int64), np.array(
        [[np.nan if v is None else v for v in column[f]] for f in PUSH_SENSORS[key][1]],
        dtype=np.float64).T)
        for key, column in stored.items()}


def _new_part(session: Session, device: Device, msg: Incoming, part: int, now) -> PushSession:
    """A session part and its trip, recording, from its first message."""
    trip = Trip(
        device_id=device.id, client_trip_id=f"sensorlogger-push:{msg.session_key}:{part}",
        status=TripStatus.recording, source=SOURCE, notes=[], start_time_known=True,
        uploaded_at=now, enqueued_at=now, attempts=0,
        duration_s=(msg.last_ns - msg.first_ns) / 1e9, samples=msg.samples)
    session.add(trip)
    session.flush()
    row = PushSession(
        device_id=device.id, session_key=msg.session_key, part=part,
        app_device_id=msg.app_device_id, trip_id=trip.id, status=SessionStatus.recording,
        first_message_at=now, last_message_at=now, first_time_ns=msg.first_ns,
        last_time_ns=msg.last_ns, messages=1, repeats=0, max_message_id=msg.message_id,
        samples=msg.samples)
    session.add(row)
    session.flush()
    return row


def _store(session: Session, device: Device, msg: Incoming, push_session_id: str, now) -> None:
    session.add(PushMessage(
        device_id=device.id, session_key=msg.session_key, message_id=msg.message_id,
        push_session_id=push_session_id, first_time_ns=msg.first_ns, last_time_ns=msg.last_ns,
        readings=msg.readings, received_at=now, data=message_blob(msg.columns)))
    session.flush()


def _too_long(first_ns: int, last_ns: int) -> bool:
    return (last_ns - first_ns) / 1e9 > MAX_DURATION_S


def _place(session: Session, device: Device, msg: Incoming) -> PushAccepted | None:
    """One attempt at storing the message in its session's open part (made when need be);
    None when another transaction got in the way (the caller tries again). A message
    stored before raises IntegrityError (its key), with nothing of this attempt kept."""
    accepted = PushAccepted(outcome="stored", trip_id=None, message_id=msg.message_id)
    latest = repository.latest_part(session, device.id, msg.session_key)
    if latest is not None and latest.status != SessionStatus.recording \
            and msg.message_id <= latest.max_message_id:
        # a message of a part already closed (or being closed): too late to be used
        return accepted.model_copy(update={"outcome": "late", "trip_id": latest.trip_id})
    if latest is not None and latest.part > 0:
        before = repository.earlier_part_holding(session, device.id, msg.session_key,
                                                 latest.part, msg.message_id)
        if before is not None:  # it belonged to an earlier part, closed since
            return accepted.model_copy(update={"outcome": "late", "trip_id": before})
    if latest is not None and latest.status == SessionStatus.recording:
        if _too_long(min(latest.first_time_ns, msg.first_ns),
                     max(latest.last_time_ns, msg.last_ns)):
            repository.mark_full(session, latest.id)
            log.info("push session part %s reached the longest trip (%g s): closed, the "
                     "session goes on as part %d", latest.id, MAX_DURATION_S, latest.part + 1)
        else:
            now = repository.now(session)
            with session.begin_nested():
                span = repository.extend(session, latest.id, now=now, first_ns=msg.first_ns,
                                         last_ns=msg.last_ns, message_id=msg.message_id,
                                         samples=msg.samples)
                if span is None:  # closed meanwhile: it goes to the next part
                    return None
                _store(session, device, msg, latest.id, now)
            first, last, samples = span
            trips_repository.set_progress(session, latest.trip_id,
                                          duration_s=(last - first) / 1e9, samples=samples)
            return accepted.model_copy(update={"trip_id": latest.trip_id})
    part = 0 if latest is None else latest.part + 1
    now = database_now(session)
    with session.begin_nested():
        row = _new_part(session, device, msg, part, now)
        _store(session, device, msg, row.id, now)
    return accepted.model_copy(update={"trip_id": row.trip_id})


def receive(*, session: Session, device: Device, msg: Incoming) -> PushAccepted:
    """Store one message in its session (its first makes the trip); a repeat of a stored
    message is counted and not stored again. Runs in the request's transaction: the 200 goes
    out after its commit."""
    if msg.readings == 0:
        return PushAccepted(outcome="empty", trip_id=None, message_id=msg.message_id)
    for _ in range(PLACE_ATTEMPTS):
        try:
            accepted = _place(session, device, msg)
        except IntegrityError:  # stored before (a repeat), or the session's new part made at once
            stored_in = repository.message_exists(session, device.id, msg.session_key,
                                                  msg.message_id)
            if stored_in is not None:
                repository.count_repeat(session, stored_in)
                row = session.get(PushSession, stored_in)
                return PushAccepted(outcome="repeat", trip_id=row.trip_id if row else None,
                                    message_id=msg.message_id)
            accepted = None
        if accepted is not None:
            return accepted
    raise Conflict("The message's session changed under it several times at once; send it "
                   "again.", field="sessionId")


def _fast(lane: repository.FastLane, found: repository.Placement,
          msg: Incoming) -> PushAccepted | None:
    """The common case, in a few statements compiled once, on the lane's cursor (no
    session, no ORM object): the message of a part still recording, not one that would make
    it too long, nor one of an earlier part. Stored (INSERT ... ON CONFLICT DO NOTHING), the
    part extended, its trip's progress set; a repeat counted. None, with nothing of it
    written, when it is not the common case, or when the part was closed meanwhile:
    :func:`receive` places it (the transaction holds other messages too)."""
    if found.part_id is None or found.status != SessionStatus.recording \
            or (found.earlier_max_message_id is not None
                and msg.message_id <= found.earlier_max_message_id) \
            or _too_long(min(found.first_time_ns, msg.first_ns),
                         max(found.last_time_ns, msg.last_ns)):
        return None
    now = utcnow()
    if not lane.insert_message({
            "device_id": found.device_id, "session_key": msg.session_key,
            "message_id": msg.message_id, "push_session_id": found.part_id,
            "first_time_ns": msg.first_ns, "last_time_ns": msg.last_ns,
            "readings": msg.readings, "received_at": now, "data": message_blob(msg.columns)}):
        stored_in = lane.message_exists(found.device_id, msg.session_key, msg.message_id)
        if stored_in != found.part_id:  # stored in another part, or dropped meanwhile
            return None
        lane.count_repeat(stored_in)
        return PushAccepted(outcome="repeat", trip_id=found.trip_id, message_id=msg.message_id)
    span = lane.extend_part(found.part_id, now=now, first_ns=msg.first_ns,
                            last_ns=msg.last_ns, message_id=msg.message_id,
                            samples=msg.samples)
    if span is None:  # closed since the look-up: the message goes, as if never tried
        lane.delete_message(found.device_id, msg.session_key, msg.message_id)
        return None
    first, last, samples = span
    lane.set_progress(found.trip_id, duration_s=(last - first) / 1e9, samples=samples)
    return PushAccepted(outcome="stored", trip_id=found.trip_id, message_id=msg.message_id)


#: The answer to a push URL that holds no live secret.
_NO_SUCH_URL = ("This push URL is not valid (revoked, replaced by a newer one, or never "
                "issued); get one from POST /v1/devices/me/push-url.")


def push(*, engine: Engine, session_factory: sessionmaker[Session], secret: str,
         data: bytes) -> PushAccepted:
    """One pushed message (its body, decoded): :func:`push_batch` of one, its error raised."""
    answer = push_batch(engine=engine, session_factory=session_factory,
                        messages=[(secret, data)])[0]
    if isinstance(answer, BaseException):
        raise answer
    return answer


#: What :func:`push_batch` answers for a message: what it became, or why not.
Answer = PushAccepted | Exception


def push_batch(*, engine: Engine, session_factory: sessionmaker[Session],
               messages: Sequence[tuple[str, bytes]]) -> list[Answer]:
    """Pushed messages (the secret of each one's URL and its body, decoded), each to its
    answer, all committed before it returns, in one transaction for their common case (one
    commit for all the messages that came at once; the rule is the same as one at a time:
    every message is stored before its 200): 404 for a secret that is not live (before any
    word on the body), 422 for a body that is not the app's, an answer each (never raised).
    The device and the session's latest part come in one query, and the common case is
    stored by :func:`_fast` on a DBAPI connection (``repository.FastLane``); anything else by
    :func:`receive`, in a session of its own, after that commit. Should the transaction fail,
    each message is tried again alone."""
    answers: list[Answer | None] = [None] * len(messages)
    read: list[tuple[int, str, Incoming | InvalidInput]] = []
    for i, (secret, data) in enumerate(messages):
        if len(secret) > 200:
            answers[i] = NotFound(_NO_SUCH_URL, field="secret")
            continue
        try:
            read.append((i, hash_token(secret), read_message(data)))
        except InvalidInput as exc:
            read.append((i, hash_token(secret), exc))
    # the parts' rows are locked in one order by every batch (a device's sessions in turn),
    # so that two batches never wait on each other; a session's messages keep theirs
    read.sort(key=lambda r: (r[1], getattr(r[2], "session_key", "")))
    later: list[tuple[int, repository.Placement, Incoming]] = []
    if read:
        try:
            with repository.FastLane(engine) as lane:
                for i, secret_hash, msg in read:
                    answers[i], slow = _in_lane(lane, secret_hash, msg)
                    if slow is not None:
                        later.append((i, slow, msg))
                lane.commit()
        except Exception:
            if len(messages) == 1:
                raise
            log.exception("%d push messages could not be stored at once; each is tried "
                          "alone", len(messages))
            return [_alone(engine, session_factory, secret, data)
                    for secret, data in messages]
    for i, found, msg in later:
        try:
            with session_factory() as session:
                answers[i] = receive(session=session,
                                     device=session.get(Device, found.device_id), msg=msg)
                session.commit()  # no job: a trip is queued by the sweep's close
        except Exception as exc:
            if len(messages) == 1:
                raise
            answers[i] = exc
    return answers


def _in_lane(lane: repository.FastLane, secret_hash: str, msg: Incoming | InvalidInput
             ) -> tuple[Answer | None, repository.Placement | None]:
    """One message in the batch's transaction: its answer, or the placement that
    :func:`receive` needs to place it after the commit."""
    if isinstance(msg, InvalidInput):
        if lane.placement(secret_hash, "") is None:
            return NotFound(_NO_SUCH_URL, field="secret"), None
        return msg, None
    found = lane.placement(secret_hash, msg.session_key)
    if found is None:
        return NotFound(_NO_SUCH_URL, field="secret"), None
    if msg.readings == 0:
        return PushAccepted(outcome="empty", trip_id=None, message_id=msg.message_id), None
    accepted = _fast(lane, found, msg)
    return (accepted, None) if accepted is not None else (None, found)


def _alone(engine: Engine, session_factory: sessionmaker[Session], secret: str,
           data: bytes) -> Answer:
    try:
        return push(engine=engine, session_factory=session_factory, secret=secret, data=data)
    except Exception as exc:
        return exc


# -- closing sessions (a step of the sweep) ------------------------------------------------

def _notes(row: PushSession, messages: list[PushMessage]) -> list[str]:
    ids = [m.message_id for m in messages]
    span = max(ids) - min(ids) + 1
    missing = span - len(ids)
    notes = [f"Pushed live by Sensor Logger (HTTP Push): {len(ids)} messages, messageId "
             f"{min(ids)} to {max(ids)}" + (f", part {row.part + 1} of the session" if row.part
                                           else "") + "."]
    if missing:
        notes.append(f"{missing} messages between those never arrived; their readings are "
                     "gaps, where the recording is cut.")
    if row.repeats:
        notes.append(f"{row.repeats} messages arrived more than once and were used once.")
    if row.status == SessionStatus.full:
        notes.append(f"The session was longer than the longest trip accepted "
                     f"({MAX_DURATION_S / 3600:g} h): it goes on as another trip.")
    return notes


def close_session(*, session: Session, push_session_id: str, settings: Settings) -> str | None:
    """Make the session's trip, if it is due (quiet for ``push_quiet_s``, or full) and no
    other process is closing it: its messages assembled in time order into the export the app
    would have written, stored as the trip's raw upload, the trip queued, the messages
    dropped. Returns the trip's id (its job to send once this commits), or None."""
    row = repository.lock_open(session, push_session_id)
    if row is None:
        return None
    now = database_now(session)
    quiet_before = now - timedelta(seconds=settings.push_quiet_s)
    if row.status == SessionStatus.recording and as_utc(row.last_message_at) >= quiet_before:
        return None  # a message came meanwhile
    trip = trips_repository.lock(session, row.trip_id)
    messages = repository.messages_of(session, row.id)
    if trip is None or trip.status != TripStatus.recording or not messages:
        row.status, row.closed_at = SessionStatus.closed, now
        repository.drop_messages(session, row.id)
        return None
    try:
        export = push_export_zip([read_blob(m.data) for m in messages])
    except (ValueError, TypeError, KeyError, IndexError, struct.error, zlib.error,
            orjson.JSONDecodeError) as exc:
        # stored messages that cannot be put together (none should be: each was checked as
        # it came); retrying at every sweep would hold this session, and the ones behind it,
        # open for ever: the trip fails with a sentence and the session closes
        trip.status, trip.error = TripStatus.failed, (
            f"The pushed messages could not be put together into a recording ({exc}).")
        repository.drop_messages(session, row.id)
        row.status, row.closed_at = SessionStatus.closed, now
        log.error("push session part %s: its messages could not be assembled: %s", row.id, exc)
        return None
    session.add(TripUpload(
        trip_id=trip.id, content_type="application/zip",
        filename=f"sensorlogger-push-{row.session_key[:60]}-{row.part}.zip",
        size_bytes=len(export), sha256=hashlib.sha256(export).hexdigest(),
        data=gzip.compress(export, 1, mtime=0)))
    trip.status, trip.enqueued_at, trip.retry_at = TripStatus.queued, now, None
    trip.notes = _notes(row, messages)
    trip.duration_s = (row.last_time_ns - row.first_time_ns) / 1e9
    trip.samples = row.samples
    dropped = repository.drop_messages(session, row.id)
    row.status, row.closed_at = SessionStatus.closed, now
    log.info("push session part %s closed: trip %s queued from %d messages", row.id, trip.id,
             dropped)
    return trip.id


def close_due_sessions(*, session_factory: sessionmaker[Session], settings: Settings,
                       limit: int = CLOSE_BATCH) -> list[str]:
    """The sweep's push step: close the sessions that are due, each in its own transaction;
    returns the ids of the trips whose jobs to send."""
    with session_factory() as session:
        now = database_now(session)
        ids = repository.due(session, quiet_before=now - timedelta(
            seconds=settings.push_quiet_s), limit=limit)
        session.rollback()
    queued = []
    for push_session_id in ids:
        with session_factory() as session:
            try:
                trip_id = close_session(session=session, push_session_id=push_session_id,
                                        settings=settings)
                session.commit()
            except Exception:
                session.rollback()
                log.exception("push session part %s could not be closed; the next sweep "
                              "tries again", push_session_id)
                continue
        if trip_id is not None:
            queued.append(trip_id)
    return queued
