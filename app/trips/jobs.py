"""Processing trips as jobs: claims under a lease, heartbeats, retries, the sweep, and what an
attempt reads (:func:`load_recording`) and stores (:func:`store_result`).

Both ways to run use this module alone: the Celery task (``workers/tasks.py``) and the
embedded worker (``app/core/runtime.py``, given them by ``app.run.job_runners``) call
:func:`run_trip_job`, and each runs one :class:`Sweeper`. The ``trips`` table is the task
table; its rows move so:

``queued`` → ``processing``
    A worker *claims* the trip with one conditional UPDATE (:func:`claim`): it adds one
    to ``attempts`` (that number is the worker's claim) and takes a lease until
    ``lease_expires_at``, held by ``lease_owner``. Only a trip that is queued (and past
    its backoff) or whose lease has lapsed can be claimed, so a job delivered twice, or
    redelivered by the broker while the first worker still works, is dropped: a trip is
    never processed twice at once.
while processing
    a :class:`Heartbeat` thread of the working process renews the lease every
    ``heartbeat_s`` (for ``lease_s``).
``processing`` → ``done`` / ``failed``
    The transaction that stores the result starts with an UPDATE that finds the trip
    processing under the same claim (:func:`hold_for_result`), and the row stays locked
    until it commits; a worker that lost its lease (a zombie that wakes up after the
    sweep took its trip back) changes nothing and stores no detection. A recording the
    engine refuses ends failed with its sentence (:func:`fail`).
``processing`` → ``queued`` (a crash)
    Any other exception puts the trip back with a backoff (``retry_backoff_s`` times
    ``retry_backoff_factor`` per attempt) in ``retry_at``; after ``max_attempts`` it ends
    failed with a sentence (:func:`after_crash`).
the sweep, every ``sweep_interval_s`` (:func:`sweep`)
    takes back the trips whose lease lapsed (their worker died: queued again at once, or
    failed after ``max_attempts``), and sends the jobs that are due: retries whose
    backoff is over, and jobs sent more than ``stuck_after_s`` ago that no worker claimed
    (lost with the broker).

A worker killed while it processes a trip thus has it running again at most
``lease_s + sweep_interval_s`` after its last heartbeat (35 s by default).

The sweep also drops raw uploads past their retention (:func:`drop_expired_uploads`):
every ``raw_upload_retention_interval_s``, at most ``raw_upload_retention_batch`` at a time
(again at the next sweep while a batch comes back full), only of trips done or failed.
"""

from __future__ import annotations

import gzip
import logging
import os
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from datetime import UTC, datetime, timedelta

from sqlalchemy import and_, or_, select, update
from sqlalchemy.orm import Session, sessionmaker

from app.anomalies import service as anomalies_service
from app.core.config import Settings
from app.core.db import as_utc, database_now
from app.core.errors import ServiceError
from app.engine.recording import Recording, RecordingError
from app.engine.results import TripResult
from app.roughness import service as roughness_service
from app.trips import repository
from app.trips.decoding import UNIX_EPOCH_FLOOR, decode_upload
from app.trips.models import Trip, TripProfile, TripStatus, TripUpload
from app.trips.schemas import profile_blob, result_json
from app.vehicles import service as vehicles_service
from app.vehicles.models import Vehicle

log = logging.getLogger(__name__)


def owner_id() -> str:
    """This process, as ``lease_owner`` names it: ``host:pid``."""
    return f"{socket.gethostname()}:{os.getpid()}"


def backoff_s(attempt: int, settings: Settings) -> float:
    """The wait before the retry that follows crashed attempt number ``attempt`` (1, 2...)."""
    wait = settings.retry_backoff_s * settings.retry_backoff_factor ** max(0, attempt - 1)
    return min(wait, settings.retry_backoff_max_s)


def crashed_sentence(attempts: int) -> str:
    return (f"The trip could not be processed after {attempts} attempts (an internal error, "
            "which has been logged).")


def lost_sentence(attempts: int) -> str:
    return (f"The trip could not be processed after {attempts} attempts: the worker processing "
            "it stopped before it finished each time (killed, or out of memory).")


def _holds(trip_id: str, claim: int):
    return and_(Trip.id == trip_id, Trip.status == TripStatus.processing,
                Trip.attempts == claim)


def _lapsed(now: datetime):
    return and_(Trip.status == TripStatus.processing,
                or_(Trip.lease_expires_at.is_(None), Trip.lease_expires_at < now))


def _update(session: Session, where, **values) -> int:
    stmt = update(Trip).where(where).values(**values).execution_options(
        synchronize_session=False)
    return session.execute(stmt).rowcount


# -- the lease ------------------------------------------------------------------------------

def claim(session: Session, trip_id: str, *, settings: Settings, now: datetime | None = None,
          owner: str | None = None) -> int | None:
    """Make the trip processing under a new lease if it is queued and past its backoff, or
    processing under a lease that lapsed; returns the attempt number (the claim), or None
    when the trip is not there to take (done, failed, in backoff, or held by a live lease)."""
    now = now or database_now(session)
    ready = and_(Trip.status == TripStatus.queued,
                 or_(Trip.retry_at.is_(None), Trip.retry_at <= now))
    stmt = (
        update(Trip)
        .where(Trip.id == trip_id, or_(ready, _lapsed(now)))
        .values(status=TripStatus.processing, started_at=now, attempts=Trip.attempts + 1,
                lease_expires_at=now + timedelta(seconds=settings.lease_s),
                lease_owner=owner or owner_id(), retry_at=None)
        .returning(Trip.attempts)
        .execution_options(synchronize_session=False)
    )
    return session.execute(stmt).scalar_one_or_none()


def renew(session: Session, trip_id: str, claim: int, *, settings: Settings,
          now: datetime | None = None) -> bool:
    """Extend the lease by ``lease_s`` from now; False when this claim no longer holds it."""
    now = now or database_now(session)
    return _update(session, _holds(trip_id, claim),
                   lease_expires_at=now + timedelta(seconds=settings.lease_s)) == 1


def hold_for_result(session: Session, trip_id: str, claim: int,
                    now: datetime | None = None) -> bool:
    """The first statement of the transaction that stores a result: the trip becomes done
    if, and only if, this claim still holds it (and its row stays locked until the commit).
    False: the sweep or another worker took it; store nothing."""
    return _update(session, _holds(trip_id, claim), status=TripStatus.done, error=None,
                   finished_at=now or database_now(session), lease_expires_at=None) == 1


def fail(session: Session, trip_id: str, claim: int, error: str,
         now: datetime | None = None) -> bool:
    """End the trip failed with ``error`` if this claim still holds it."""
    return _update(session, _holds(trip_id, claim), status=TripStatus.failed, error=error,
                   finished_at=now or database_now(session), lease_expires_at=None) == 1


def after_crash(session: Session, trip_id: str, claim: int, *, settings: Settings,
                now: datetime | None = None) -> str:
    """After an attempt that crashed: "retrying" (queued again, not claimed before its
    backoff is over) or, after ``max_attempts``, "failed" with a sentence. "lost" when this
    claim no longer held the trip."""
    now = now or database_now(session)
    if claim >= settings.max_attempts:
        return "failed" if fail(session, trip_id, claim, crashed_sentence(claim), now) \
            else "lost"
    retry_at = now + timedelta(seconds=backoff_s(claim, settings))
    held = _update(session, _holds(trip_id, claim), status=TripStatus.queued,
                   retry_at=retry_at, lease_expires_at=None) == 1
    return "retrying" if held else "lost"


class Heartbeat:
    """A thread that renews a claim's lease every ``heartbeat_s`` while the block runs.

    ``lost`` is set when the lease was found taken (the process was too slow for its
    lease, or the trip was taken back): the result will not be stored.
    """

    def __init__(self, *, session_factory: sessionmaker[Session], settings: Settings,
                 trip_id: str, claim: int) -> None:
        self.session_factory = session_factory
        self.settings = settings
        self.trip_id = trip_id
        self.claim = claim
        self.lost = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True,
                                        name=f"pavetrace-heartbeat-{trip_id[:8]}")

    def __enter__(self) -> Heartbeat:
        self._thread.start()
        return self

    def __exit__(self, *_exc) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        while not self._stop.wait(self.settings.heartbeat_s):
            try:
                with self.session_factory() as session:
                    held = renew(session, self.trip_id, self.claim, settings=self.settings)
                    session.commit()
            except Exception:  # the database is away for a moment: the lease may still hold
                log.exception("trip %s: could not renew the lease of attempt %d",
                              self.trip_id, self.claim)
                continue
            if not held:
                log.warning("trip %s: attempt %d lost its lease; its result will not be stored",
                            self.trip_id, self.claim)
                self.lost.set()
                return


# -- one attempt ----------------------------------------------------------------------------

def run_trip_job(
    *, session_factory: sessionmaker[Session], settings: Settings, trip_id: str
) -> str:
    """Process one trip by id: claim it, run the engine under a heartbeat, store the result
    under the lease. Returns the outcome: "done"; "failed" (a recording the engine refuses,
    with its sentence, or the last attempt crashed); "retrying" (the attempt crashed, a
    retry follows its backoff); "skipped" (not claimed, or the lease was lost)."""
    from app.engine import process_recording

    with session_factory() as session:
        attempt = claim(session, trip_id, settings=settings)
        session.commit()
    if attempt is None:
        log.info("trip %s: not claimable (done, failed, waiting for a retry, or held by a live "
                 "lease): this job is dropped", trip_id)
        return "skipped"
    if attempt > settings.max_attempts:  # a lapsed lease claimed directly, past the limit
        with session_factory() as session:
            failed = fail(session, trip_id, attempt, lost_sentence(attempt - 1))
            session.commit()
        return "failed" if failed else "skipped"
    try:
        with Heartbeat(session_factory=session_factory, settings=settings, trip_id=trip_id,
                       claim=attempt) as beat:
            with session_factory() as session:
                recording = load_recording(session, session.get(Trip, trip_id))
                session.rollback()
            result = process_recording(recording)
        if beat.lost.is_set():
            return "skipped"
        with session_factory() as session:
            stored = store_result(session=session, settings=settings, trip_id=trip_id,
                                  claim=attempt, recording=recording, result=result)
            session.commit()
        return "done" if stored else "skipped"
    except RecordingError as exc:
        with session_factory() as session:
            failed = fail(session, trip_id, attempt, str(exc))
            session.commit()
        return "failed" if failed else "skipped"
    except Exception:
        log.exception("trip %s: attempt %d of %d crashed", trip_id, attempt,
                      settings.max_attempts)
        with session_factory() as session:
            outcome = after_crash(session, trip_id, attempt, settings=settings)
            session.commit()
        return "skipped" if outcome == "lost" else outcome


# -- the sweep ------------------------------------------------------------------------------

def sweep(*, session: Session, settings: Settings, include_fresh: bool = False,
          limit: int = 1000, now: datetime | None = None) -> list[str]:
    """Take back the trips whose lease lapsed and find the jobs that are due; returns the
    ids whose jobs to send once the session commits. ``include_fresh``: every queued trip
    past its backoff, however recently its job was sent (the embedded worker's queue, in
    memory, is empty after a restart)."""
    now = now or database_now(session)
    lapsed = session.execute(
        select(Trip.id, Trip.attempts, Trip.lease_owner).where(_lapsed(now))
        .order_by(Trip.lease_expires_at).limit(limit).with_for_update(skip_locked=True)
    ).all()
    taken_back = []
    for trip_id, attempts, owner in lapsed:
        if attempts >= settings.max_attempts:
            log.warning("trip %s: its worker %s stopped during attempt %d, the last one; failed",
                        trip_id, owner, attempts)
            _update(session, Trip.id == trip_id, status=TripStatus.failed,
                    error=lost_sentence(attempts), finished_at=now, lease_expires_at=None)
        else:
            log.warning("trip %s: the lease of %s lapsed during attempt %d; taken back",
                        trip_id, owner, attempts)
            taken_back.append(trip_id)
    if taken_back:
        _update(session, Trip.id.in_(taken_back), status=TripStatus.queued, retry_at=now,
                lease_expires_at=None)
    never_claimed = Trip.retry_at.is_(None)
    if not include_fresh:
        never_claimed = and_(never_claimed,
                             Trip.enqueued_at < now - timedelta(seconds=settings.stuck_after_s))
    due = list(session.scalars(
        select(Trip.id).where(Trip.status == TripStatus.queued,
                              or_(Trip.retry_at <= now, never_claimed))
        .order_by(Trip.enqueued_at).limit(limit).with_for_update(skip_locked=True)
    ))
    if due:
        _update(session, Trip.id.in_(due), enqueued_at=now, retry_at=None)
    return due


def drop_expired_uploads(*, session: Session, settings: Settings,
                         now: datetime | None = None) -> list[str]:
    """The retention step: drop the raw bytes of at most ``raw_upload_retention_batch``
    uploads received more than ``raw_upload_retention_days`` before ``now``, of trips done or
    failed (their results stay); returns those trips' ids. Nothing with a retention of 0."""
    if settings.raw_upload_retention_days <= 0:
        return []
    now = now or database_now(session)
    cutoff = now - timedelta(days=settings.raw_upload_retention_days)
    return repository.drop_uploads_before(session, cutoff, now=now,
                                          limit=settings.raw_upload_retention_batch)


class Sweeper:
    """Runs :func:`sweep` every ``sweep_interval_s`` in a thread and sends the jobs it
    finds with ``send`` (after the commit). ``take_turn`` says whether this process sweeps
    this time (several Celery workers share one turn per interval through Redis)."""

    def __init__(self, *, session_factory: sessionmaker[Session], settings: Settings,
                 send: Callable[[str], None],
                 take_turn: Callable[[], bool] | None = None) -> None:
        self.session_factory = session_factory
        self.settings = settings
        self.send = send
        self.take_turn = take_turn or (lambda: True)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        #: When (time.monotonic) the retention step is due next: at the first sweep.
        self._retention_due = 0.0

    def drop_expired_uploads(self, *, now: datetime | None = None) -> int:
        """One batch of the retention step, committed; returns how many uploads it dropped."""
        with self.session_factory() as session:
            ids = drop_expired_uploads(session=session, settings=self.settings, now=now)
            session.commit()
        if ids:
            log.info("sweep: dropped the raw uploads of %d trips past their retention of "
                     "%g days", len(ids), self.settings.raw_upload_retention_days)
        return len(ids)

    def _retention_if_due(self) -> None:
        if time.monotonic() < self._retention_due:
            return
        self._retention_due = time.monotonic() + self.settings.raw_upload_retention_interval_s
        try:
            dropped = self.drop_expired_uploads()
        except Exception:
            log.exception("sweep: the retention step failed; it runs again in %g s",
                          self.settings.raw_upload_retention_interval_s)
            return
        if dropped >= self.settings.raw_upload_retention_batch:  # more wait: next sweep
            self._retention_due = 0.0

    def sweep_once(self, *, include_fresh: bool = False) -> list[str]:
        with self.session_factory() as session:
            ids = sweep(session=session, settings=self.settings, include_fresh=include_fresh)
            session.commit()
        for trip_id in ids:
            try:
                self.send(trip_id)
            except Exception:  # the broker is down: sent again after stuck_after_s
                log.exception("sweep: could not send the job of trip %s", trip_id)
        if ids:
            log.info("sweep: sent the jobs of %d trips", len(ids))
        return ids

    def start(self, *, include_fresh_first: bool = False) -> None:
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, args=(include_fresh_first,),
                                        name="pavetrace-sweep", daemon=True)
        self._thread.start()

    def stop(self, timeout: float | None = None) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None

    def _loop(self, include_fresh: bool) -> None:
        first = include_fresh
        while True:
            try:
                if first or self.take_turn():
                    self.sweep_once(include_fresh=first)
                    self._retention_if_due()
                first = False
            except Exception:
                log.exception("the sweep failed; it runs again in %g s",
                              self.settings.sweep_interval_s)
            if self._stop.wait(self.settings.sweep_interval_s):
                return


# -- what an attempt reads and stores ------------------------------------------------------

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
    if trip.start_time_known and t0 > UNIX_EPOCH_FLOOR:
        return datetime.fromtimestamp(t0, UTC), t0
    return as_utc(trip.uploaded_at), t0


def store_result(
    *, session: Session, settings: Settings, trip_id: str, claim: int,
    recording: Recording, result: TripResult,
) -> bool:
    """Store a trip's result in one transaction: its JSON and profile, the vehicle's estimate,
    its detections merged into the anomalies and its stretches' IRI into the roughness. The
    transaction starts with the UPDATE that holds the lease of ``claim`` (the attempt number
    of the worker's lease) and makes the trip done (see
    :func:`app.trips.jobs.hold_for_result`): False, and nothing written, when the claim no
    longer holds it (the sweep took the trip back, or another worker has it)."""
    if not hold_for_result(session, trip_id, claim):
        return False
    trip = repository.lock(session, trip_id)
    if trip is None:
        return False
    start_time, t0 = _start_time(trip, recording)
    sightings = anomalies_service.merge_trip(
        session=session, trip_id=trip.id, device_id=trip.device_id, result=result,
        settings=settings, start_time=start_time, t0=t0,
        trusted=roughness_service.trusted_spans(result))
    roughness_service.merge_trip_roughness(
        session=session, trip_id=trip.id, device_id=trip.device_id,
        stretches=roughness_service.stretches_from_result(
            result, settings=settings, start_time=start_time, t0=t0))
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
    return True
