"""Trips: stored whole before the job is sent, processed once, failed with a sentence when
the engine refuses the recording (claims, leases, retries and the sweep: test_jobs.py)."""

from __future__ import annotations

import json

import pytest
from sqlalchemy import func, select
from sqlalchemy.orm import sessionmaker

from app.core.config import Settings
from app.core.db import make_engine
from app.core.errors import Conflict
from app.core.jobs import PROCESS_TRIP, Job, commit_and_dispatch, rollback_and_drop
from app.core.runtime import EmbeddedWorker
from app.importers.native import from_recording
from app.run import job_runners
from app.simulator import paper_recording, paper_road
from app.trips import repository
from app.trips.decoding import read_upload
from app.trips.jobs import run_trip_job
from app.trips.models import Trip, TripUpload
from app.trips.service import create_trip, read_trip

from .builders import parked_recording


def _upload(rec, client_trip_id="trip-1", vehicle_id=None):
    body = json.dumps(from_recording(rec, client_trip_id=client_trip_id,
                                     vehicle_id=vehicle_id)).encode()
    return read_upload(body, content_type="application/json", filename=None,
                       client_trip_id=None, vehicle_id=None, wheelbase_m=None,
                       received_at=1.8e9)


@pytest.fixture
def factory(session):
    """Sessions of the code under test, inside the test's outer transaction."""
    return sessionmaker(bind=session.connection(), join_transaction_mode="create_savepoint",
                        expire_on_commit=False)


def test_the_same_client_trip_id_is_stored_once(session, device_factory):
    d = device_factory()
    up = _upload(parked_recording())
    first, created = create_trip(session=session, device=d, upload=up)
    again, created_again = create_trip(session=session, device=d, upload=up)
    assert (created, created_again) == (True, False)
    assert again.id == first.id
    n = session.scalar(select(func.count()).select_from(TripUpload)
                       .where(TripUpload.trip_id == first.id))
    assert n == 1
    other, created_other = create_trip(session=session, device=device_factory(), upload=up)
    assert created_other
    assert other.id != first.id


def test_the_same_client_trip_id_with_another_body_is_a_conflict(session, device_factory):
    d = device_factory()
    first, _ = create_trip(session=session, device=d, upload=_upload(parked_recording(seed=1)))
    other = _upload(parked_recording(seed=2))  # the same client_trip_id, another recording
    assert other.client_trip_id == first.client_trip_id
    with pytest.raises(Conflict, match="different trip") as info:
        create_trip(session=session, device=d, upload=other)
    assert (info.value.status_code, info.value.field) == (409, "client_trip_id")
    assert session.scalar(select(func.count()).select_from(Trip)
                          .where(Trip.device_id == d.id)) == 1


def test_two_uploads_racing_for_one_key_give_one_trip_or_a_conflict(session, device_factory,
                                                                    monkeypatch):
    """The insert that loses the race (its unique key taken meanwhile) compares bodies too."""
    d = device_factory()
    body = _upload(parked_recording(seed=1))
    first, _ = create_trip(session=session, device=d, upload=body)
    real = repository.find_by_client_id
    calls = []

    def blind_first_look(*args):  # the other upload committed just after this look
        calls.append(args)
        return None if len(calls) == 1 else real(*args)

    monkeypatch.setattr(repository, "find_by_client_id", blind_first_look)
    again, created = create_trip(session=session, device=d, upload=body)
    assert (again.id, created) == (first.id, False)
    calls.clear()
    with pytest.raises(Conflict):
        create_trip(session=session, device=d, upload=_upload(parked_recording(seed=2)))
    assert len(calls) == 2  # it went through the insert that failed, then looked again


def test_a_recording_the_engine_refuses_fails_with_its_sentence_once(session, factory,
                                                                     device_factory, settings):
    d = device_factory()
    trip, _ = create_trip(session=session, device=d, upload=_upload(parked_recording()))
    session.commit()
    assert run_trip_job(session_factory=factory, settings=settings, trip_id=trip.id) == "failed"
    session.refresh(trip)
    assert trip.status == "failed"
    assert "moved only" in trip.error
    assert trip.error.endswith(".")
    # not retried: a second job (a duplicate, the sweep) does nothing
    assert run_trip_job(session_factory=factory, settings=settings, trip_id=trip.id) == "skipped"
    session.refresh(trip)
    assert (trip.status, trip.attempts) == ("failed", 1)


def test_a_trip_is_processed_once_and_its_vehicle_learns(session, factory, device_factory,
                                                         settings):
    d = device_factory()
    run = paper_recording(paper_road(), with_hints=False, noise_sigma_mps2=0.01)
    trip, _ = create_trip(session=session, device=d,
                          upload=_upload(run.recording, vehicle_id="car"))
    session.commit()
    assert run_trip_job(session_factory=factory, settings=settings, trip_id=trip.id) == "done"
    assert run_trip_job(session_factory=factory, settings=settings, trip_id=trip.id) == "skipped"
    session.refresh(trip)
    assert trip.status == "done"
    assert trip.error is None
    assert trip.result["vehicle"]["source"] in ("trip", "default")
    assert trip.distance_m > 0
    # the paper road is 37 m long: every detection is within 200 m of an end, so private
    assert all(not a["public"] for a in trip.result["anomalies"])
    # the engine's own diagnostics come through, with no NaN (strict JSON) and in the schema
    json.dumps(trip.result, allow_nan=False)
    out = read_trip(session=session, device=d, trip_id=trip.id)
    assert out.diagnostics is not None
    assert out.diagnostics.parts == 1  # a phone that stays in its holder


def test_jobs_are_sent_after_the_commit_and_dropped_on_rollback(sqlite_url):
    engine = make_engine(sqlite_url)
    factory = sessionmaker(bind=engine, expire_on_commit=False)
    settings = Settings(database_url=sqlite_url)
    seen_committed = []
    sent: list[tuple[str, tuple]] = []

    class CheckingDispatcher(EmbeddedWorker):
        def dispatch(self, job: Job) -> None:
            with factory() as other:  # another connection sees the row: it was committed
                seen_committed.append(other.get(Trip, job.args[0]) is not None)
            sent.append((job.name, tuple(job.args)))
            super().dispatch(job)

    worker = CheckingDispatcher(settings=settings, session_factory=factory,
                                jobs=job_runners())
    from app.devices.service import create_device

    with factory() as s:
        device, _ = create_device(session=s, label="jobs")
        trip, _ = create_trip(session=s, device=device, upload=_upload(parked_recording(), "j1"))
        assert worker.queue.empty()  # buffered, not sent
        commit_and_dispatch(s, worker)
    assert worker.queue.get_nowait() == trip.id
    assert seen_committed == [True]
    assert sent == [(PROCESS_TRIP, (trip.id,))]
    with factory() as s:
        device = s.merge(device)
        create_trip(session=s, device=device, upload=_upload(parked_recording(), "j2"))
        rollback_and_drop(s)
        commit_and_dispatch(s, worker)
    assert worker.queue.empty()
    assert len(sent) == 1  # nothing was sent for the rolled-back trip
    engine.dispose()


def test_the_job_the_api_sends_is_a_task_the_celery_worker_runs():
    import workers.tasks  # noqa: F401  (registers the tasks)
    from workers.celery_app import celery_app

    assert celery_app.tasks[PROCESS_TRIP].name == PROCESS_TRIP
    assert celery_app.tasks[PROCESS_TRIP].acks_late
