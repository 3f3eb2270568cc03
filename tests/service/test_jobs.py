"""Trips as jobs (app/trips/jobs.py), on SQLite and on PostgreSQL: claims exclude each
other while a lease lives, a lapsed lease is taken back by the sweep, a worker that lost
its lease stores nothing, a crash is retried after a growing backoff and ends failed with
a sentence after ``max_attempts``. (Real killed processes: test_recovery.py.)"""

from __future__ import annotations

import json
import time
from datetime import timedelta

import pytest
from pydantic import ValidationError
from sqlalchemy import func, select
from sqlalchemy.orm import sessionmaker

from app.anomalies.models import Detection
from app.core.config import Settings
from app.core.db import as_utc, utcnow
from app.importers.native import from_recording
from app.trips import jobs
from app.trips.decoding import read_upload
from app.trips.jobs import store_result
from app.trips.models import Trip, TripUpload
from app.trips.service import create_trip

from .builders import anomaly, parked_recording, trip_result


def _upload(client_trip_id: str = "job-1"):
    body = json.dumps(from_recording(parked_recording(), client_trip_id=client_trip_id))
    return read_upload(body.encode(), content_type="application/json", filename=None,
                       client_trip_id=None, vehicle_id=None, wheelbase_m=None,
                       received_at=1.8e9)


@pytest.fixture
def trip_factory(session, device_factory):
    device = device_factory()

    def make(client_trip_id: str = "job-1") -> Trip:
        trip, _ = create_trip(session=session, device=device, upload=_upload(client_trip_id))
        session.flush()
        return trip

    return make


@pytest.fixture
def factory(session):
    """Sessions of the code under test, inside the test's outer transaction."""
    return sessionmaker(bind=session.connection(), join_transaction_mode="create_savepoint",
                        expire_on_commit=False)


def _row(session, trip_id: str) -> Trip:
    session.expire_all()
    return session.get(Trip, trip_id)


def test_a_live_lease_excludes_every_other_claim_until_it_lapses(session, trip_factory,
                                                                 settings):
    trip = trip_factory()
    now = utcnow()
    assert jobs.claim(session, trip.id, settings=settings, now=now, owner="a:1") == 1
    row = _row(session, trip.id)
    assert (row.status, row.attempts, row.lease_owner) == ("processing", 1, "a:1")
    assert as_utc(row.lease_expires_at) == now + timedelta(seconds=settings.lease_s)
    # a job delivered again (by the broker, or sent twice) while the lease lives is dropped
    almost = now + timedelta(seconds=settings.lease_s - 1)
    assert jobs.claim(session, trip.id, settings=settings, now=almost, owner="b:2") is None
    # the heartbeat keeps it: renewed, the lease outlives its first term
    assert jobs.renew(session, trip.id, 1, settings=settings, now=almost)
    later = now + timedelta(seconds=settings.lease_s + 1)
    assert jobs.claim(session, trip.id, settings=settings, now=later, owner="b:2") is None
    # lapsed (no heartbeat for lease_s): another worker may take it
    lapsed = almost + timedelta(seconds=settings.lease_s + 1)
    assert jobs.claim(session, trip.id, settings=settings, now=lapsed, owner="b:2") == 2
    assert _row(session, trip.id).lease_owner == "b:2"
    # the first worker's heartbeat now finds its lease gone
    assert not jobs.renew(session, trip.id, 1, settings=settings, now=lapsed)


def test_a_worker_that_lost_its_lease_stores_nothing(session, trip_factory, settings):
    trip = trip_factory()
    now = utcnow()
    assert jobs.claim(session, trip.id, settings=settings, now=now, owner="zombie:1") == 1
    later = now + timedelta(seconds=settings.lease_s + 1)
    assert jobs.claim(session, trip.id, settings=settings, now=later, owner="b:2") == 2
    # far from the trip's ends (the privacy margin): both detections are stored
    result = trip_result([anomaly("speed_bump", 400, height_m=0.06),
                          anomaly("pothole", 600, height_m=-0.05)])
    recording = parked_recording()
    # the zombie (attempt 1) wakes up with its result: refused, nothing written
    assert not store_result(session=session, settings=settings, trip_id=trip.id, claim=1,
                            recording=recording, result=result)
    n = select(func.count()).select_from(Detection).where(Detection.trip_id == trip.id)
    assert session.scalar(n) == 0
    assert _row(session, trip.id).status == "processing"
    # the holder (attempt 2) stores them once
    assert store_result(session=session, settings=settings, trip_id=trip.id, claim=2,
                        recording=recording, result=result)
    session.flush()
    assert session.scalar(n) == 2
    row = _row(session, trip.id)
    assert (row.status, row.lease_expires_at) == ("done", None)
    # and the zombie again, after it: still refused, still two detections
    assert not store_result(session=session, settings=settings, trip_id=trip.id, claim=1,
                            recording=recording, result=result)
    assert session.scalar(n) == 2
    assert jobs.claim(session, trip.id, settings=settings, now=later) is None  # done


def test_a_crash_waits_a_growing_backoff_and_ends_failed_after_max_attempts(
        session, trip_factory, db_url):
    settings = Settings(database_url=db_url, max_attempts=3, retry_backoff_s=5,
                        retry_backoff_factor=3)
    trip = trip_factory()
    now = utcnow()
    waits = []
    for attempt in (1, 2):
        assert jobs.claim(session, trip.id, settings=settings, now=now) == attempt
        assert jobs.after_crash(session, trip.id, attempt, settings=settings,
                                now=now) == "retrying"
        row = _row(session, trip.id)
        assert row.status == "queued"
        waits.append((as_utc(row.retry_at) - now).total_seconds())
        # not claimed before its backoff is over, whoever sends the job
        assert jobs.claim(session, trip.id, settings=settings,
                          now=now + timedelta(seconds=waits[-1] - 1)) is None
        now = now + timedelta(seconds=waits[-1])
    assert waits == [5.0, 15.0]
    assert jobs.claim(session, trip.id, settings=settings, now=now) == 3
    assert jobs.after_crash(session, trip.id, 3, settings=settings, now=now) == "failed"
    row = _row(session, trip.id)
    assert row.status == "failed"
    assert row.error == ("The trip could not be processed after 3 attempts (an internal "
                         "error, which has been logged).")
    assert jobs.claim(session, trip.id, settings=settings, now=now) is None


def test_the_backoff_is_capped():
    settings = Settings(retry_backoff_s=5, retry_backoff_factor=3, retry_backoff_max_s=100)
    assert [jobs.backoff_s(a, settings) for a in (1, 2, 3, 4, 5)] == [5, 15, 45, 100, 100]


def test_a_damaged_upload_is_a_crash_retried_then_failed(session, factory, trip_factory,
                                                         db_url):
    """The whole attempt, by the function both workers run: a stored upload that cannot be
    read (not a RecordingError) crashes every time."""
    settings = Settings(database_url=db_url, max_attempts=2, retry_backoff_s=0.01)
    trip = trip_factory()
    session.get(TripUpload, trip.id).data = b"not gzip at all"
    session.commit()
    assert jobs.run_trip_job(session_factory=factory, settings=settings,
                             trip_id=trip.id) == "retrying"
    assert _row(session, trip.id).status == "queued"
    time.sleep((as_utc(_row(session, trip.id).retry_at) - utcnow()).total_seconds() + 0.01)
    assert jobs.run_trip_job(session_factory=factory, settings=settings,
                             trip_id=trip.id) == "failed"
    row = _row(session, trip.id)
    assert (row.status, row.attempts) == ("failed", 2)
    assert "after 2 attempts" in row.error


def test_the_sweep_takes_back_lapsed_leases_and_sends_what_is_due(session, trip_factory,
                                                                   db_url):
    # a backoff that ends after the first lease lapsed, before the second one does
    settings = Settings(database_url=db_url, lease_s=30, retry_backoff_s=40)
    now = utcnow()
    killed, last, crashed, lost, fresh, live = (
        trip_factory(name) for name in ("killed", "last", "crashed", "lost", "fresh", "live"))
    for t in (killed, last, live):
        assert jobs.claim(session, t.id, settings=settings, now=now, owner="dead:1")
    last.attempts = settings.max_attempts
    assert jobs.claim(session, crashed.id, settings=settings, now=now) == 1
    assert jobs.after_crash(session, crashed.id, 1, settings=settings, now=now) == "retrying"
    lost.enqueued_at = now - timedelta(seconds=settings.stuck_after_s + 1)
    session.flush()
    live_until = now + timedelta(seconds=settings.lease_s + 1)
    assert jobs.renew(session, live.id, 1, settings=settings, now=live_until)

    after = now + timedelta(seconds=settings.lease_s + 1)  # the lease of "killed" lapsed
    assert set(jobs.sweep(session=session, settings=settings, now=after)) == {killed.id,
                                                                               lost.id}
    row = _row(session, killed.id)
    assert (row.status, row.attempts, row.lease_expires_at) == ("queued", 1, None)
    row = _row(session, last.id)
    assert row.status == "failed"
    assert row.error.startswith(f"The trip could not be processed after "
                                f"{settings.max_attempts} attempts: the worker")
    assert _row(session, live.id).status == "processing"
    assert _row(session, crashed.id).status == "queued"  # its backoff is not over
    assert _row(session, fresh.id).status == "queued"  # its job was just sent
    # what was sent is not sent again at the next sweep, but the claim takes it
    assert jobs.sweep(session=session, settings=settings, now=after) == []
    assert jobs.claim(session, killed.id, settings=settings, now=after) == 2
    # the crash's backoff over: sent
    retry = now + timedelta(seconds=jobs.backoff_s(1, settings))
    assert jobs.sweep(session=session, settings=settings, now=retry) == [crashed.id]
    # on start the embedded worker sends every queued trip, however fresh
    assert fresh.id in jobs.sweep(session=session, settings=settings, now=retry,
                                  include_fresh=True)


def test_a_lease_shorter_than_two_heartbeats_is_refused():
    with pytest.raises(ValidationError, match="at least twice PAVETRACE_HEARTBEAT_S"):
        Settings(lease_s=8, heartbeat_s=5)


@pytest.mark.parametrize("db_url", [pytest.param("postgresql", marks=pytest.mark.postgres)],
                         indirect=True)
def test_leases_are_kept_by_the_databases_clock(session, trip_factory, settings, monkeypatch):
    """A worker whose own clock runs an hour slow still sets a lease that lives lease_s
    from the database's now, so the other hosts see it live (and one an hour fast would
    not see theirs lapsed)."""
    trip = trip_factory()
    slow = utcnow() - timedelta(hours=1)
    import app.core.db as db

    monkeypatch.setattr(db, "utcnow", lambda: slow)
    monkeypatch.setattr(jobs, "utcnow", lambda: slow, raising=False)
    assert jobs.claim(session, trip.id, settings=settings, owner="slow:1") == 1
    server_now = as_utc(session.scalar(select(func.clock_timestamp())))
    lease = as_utc(_row(session, trip.id).lease_expires_at)
    assert abs((lease - server_now).total_seconds() - settings.lease_s) < 5
    # another worker (no clock injected) finds it held
    assert jobs.claim(session, trip.id, settings=settings, owner="other:2") is None
