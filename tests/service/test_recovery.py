"""Faults recovered within a minute: real processes killed with SIGKILL while they process a
trip, and a trip that crashes every time.

- A ``pavetrace worker`` (Celery on Redis, PostgreSQL) killed mid-trip: another worker's
  sweep takes the lapsed lease back and the trip is done within 90 s, its detections
  stored once.
- The pool process alone killed: Celery puts its message back at once, and that
  redelivered message is dropped while the lease lives (not run twice); the sweep takes
  the trip back once the lease lapses.
- ``pavetrace serve`` (the embedded worker, SQLite) killed mid-trip and started again: the
  trip is taken back and done.
- A trip whose processing crashes every time ends failed with a sentence after
  ``max_attempts``, its retries waiting their backoff.

The workers here run the default lease (``lease_s`` 30 s renewed every ``heartbeat_s`` 5 s);
``pavetrace serve`` and the crash run small settings to stay short.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, func, select, text
from sqlalchemy.orm import sessionmaker

from app.anomalies.models import Anomaly, Detection
from app.core.config import Settings
from app.devices.service import create_device
from app.fleet.phone import Phone
from app.importers.native import from_recording
from app.main import create_app
from app.run import migrate
from app.simulator.halfcar import random_car
from app.simulator.road import make_road
from app.simulator.trip import simulate_trip
from app.trips.decoding import read_upload
from app.trips.models import Trip, TripUpload
from app.trips.service import create_trip

from .builders import parked_recording
from .conftest import wait_until

ROOT = Path(__file__).resolve().parents[2]
#: The issue's bound: a trip whose worker was killed is done again within this (s).
RECOVERED_WITHIN_S = 90.0
#: Long enough to start a process, or to process the long drive below (s).
PROCESS_START_S = 60.0


@pytest.fixture(scope="module")
def long_drive():
    """20 km at 7 m/s (about 57 minutes, 100 Hz): processing it takes a few seconds, long
    enough to kill the process in the middle."""
    road = make_road(21, length_m=20000.0, n_bumps=40, n_potholes=25, margin_m=240.0,
                     bump_length_m=(0.5, 1.0), bump_height_m=(0.05, 0.09),
                     pothole_depth_m=(0.04, 0.07), pothole_length_m=(0.6, 1.2))
    return simulate_trip(road, random_car(np.random.default_rng(7)), seed=3,
                         cruise_speed_mps=7.0).recording


def _claimed_upload(client, factory, drive, label: str, who: str = "a worker"):
    """A phone uploads ``drive`` as ``label``; once a worker claimed it: the phone, the trip's
    id and the claim's owner (host:pid)."""
    phone = Phone(client, label.replace("-", " "))
    r = phone.upload(drive, label, vehicle_id="car")
    assert r.status_code == 202, r.text
    trip_id = r.json()["trip_id"]
    owner = wait_until(lambda: _processing_owner(factory, trip_id), PROCESS_START_S,
                       f"{who} to claim the trip")
    return phone, trip_id, owner


def _trip_row(factory, trip_id: str) -> Trip:
    with factory() as s:
        return s.get(Trip, trip_id)


def _processing_owner(factory, trip_id: str) -> str | None:
    row = _trip_row(factory, trip_id)
    if row.status in ("done", "failed"):
        raise AssertionError(f"the trip was {row.status} before any process could be killed")
    return row.lease_owner if row.status == "processing" else None


def _pid_of(owner: str) -> int:
    host, pid = owner.rsplit(":", 1)
    assert host == socket.gethostname()
    return int(pid)


def _parent_worker(pid: int, database_url: str) -> int:
    """The ``pavetrace worker`` main process of pool process ``pid``, checked to be one of
    this test's workers (its environment names this test's database)."""
    stat = Path(f"/proc/{pid}/stat").read_text()
    ppid = int(stat.rsplit(")", 1)[1].split()[1])
    environ = Path(f"/proc/{ppid}/environ").read_bytes().split(b"\0")
    assert f"PAVETRACE_DATABASE_URL={database_url}".encode() in environ, \
        "the lease holder is not a worker of this test"
    return ppid


def _kill(pid: int) -> float:
    os.kill(pid, signal.SIGKILL)
    return time.monotonic()


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    # a killed child of pytest stays a zombie until reaped: that is gone too
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"


def _stored_once(factory, trip_id: str, result: dict) -> int:
    """The trip's detections: one for each of its public anomalies, each counted once by
    the anomaly it merged into. Returns their number."""
    public = sum(1 for a in result["anomalies"] if a["public"])
    with factory() as s:
        seqs = list(s.scalars(select(Detection.seq).where(Detection.trip_id == trip_id)))
        observations = s.scalar(select(func.coalesce(func.sum(Anomaly.observations), 0)))
    assert len(seqs) == len(set(seqs)) == public
    assert observations == public  # the only trip of its database
    return public


# -- Celery workers on Redis and PostgreSQL --------------------------------------------------

def _messages_of(broker, trip_id: str) -> int:
    """The trip's messages in Redis: waiting in Celery's queue, or delivered and not yet
    acknowledged (kombu's Redis transport keeps those in the hash ``unacked``)."""
    import base64

    def of_trip(raw: bytes) -> bool:
        message = json.loads(raw)
        if isinstance(message, list):  # unacked: [message, exchange, routing key]
            message = message[0]
        return trip_id in base64.b64decode(message["body"]).decode()

    waiting = broker.lrange("celery", 0, -1)
    delivered = broker.hvals("unacked")
    return sum(map(of_trip, waiting)) + sum(map(of_trip, delivered))


def _start_worker(settings: Settings, log_path: Path) -> subprocess.Popen:
    env = {**os.environ, "PAVETRACE_DATABASE_URL": settings.database_url,
           "PAVETRACE_BROKER_URL": settings.broker_url,
           "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    for name in ("LEASE_S", "HEARTBEAT_S", "SWEEP_INTERVAL_S", "MAX_ATTEMPTS"):
        env.pop(f"PAVETRACE_{name}", None)  # the defaults
    with open(log_path, "w") as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "worker", "--concurrency", "1", "--loglevel",
             "info"], cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT,
            start_new_session=True)
    wait_until(lambda: proc.poll() is not None or "ready." in log_path.read_text(),
               PROCESS_START_S, "the second worker to start", interval=0.2)
    if proc.poll() is not None:
        raise AssertionError(f"the worker exited: {log_path.read_text()[-2000:]}")
    return proc


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
    proc.wait(10)


@pytest.fixture
def stack(production_settings, tmp_path) -> Iterator[tuple]:
    """The production stack (its worker) with a second ``pavetrace worker`` beside it, an
    API on them, and sessions on the stack's database."""
    worker = _start_worker(production_settings, tmp_path / "second-worker.log")
    engine = create_engine(production_settings.database_url)
    factory = sessionmaker(bind=engine, expire_on_commit=False)
    with factory() as s:  # every test of this module starts from an empty map
        s.execute(text("TRUNCATE trips, devices, anomalies, detections, vehicles CASCADE"))
        s.commit()
    try:
        with TestClient(create_app(production_settings)) as client:
            yield client, factory
    finally:
        _stop(worker)
        engine.dispose()


@pytest.mark.postgres
def test_a_worker_killed_mid_trip_is_done_by_another_within_90_s(stack, production_settings,
                                                                 long_drive):
    client, factory = stack
    phone, trip_id, owner = _claimed_upload(client, factory, long_drive, "killed-worker")
    worker = _parent_worker(_pid_of(owner), production_settings.database_url)
    killed_at = _kill(worker)  # the whole worker: its pool process dies with it
    wait_until(lambda: _gone(_pid_of(owner)), 10, "the killed worker's pool process to die")
    row = _trip_row(factory, trip_id)
    assert (row.status, row.attempts) == ("processing", 1), "killed after the trip was done"

    done = phone.wait(trip_id, timeout=RECOVERED_WITHIN_S)
    recovered_s = time.monotonic() - killed_at
    assert done["status"] == "done", done["error"]
    assert recovered_s <= RECOVERED_WITHIN_S
    row = _trip_row(factory, trip_id)
    assert row.attempts == 2  # once by the killed worker, once by the other
    assert row.lease_owner != owner
    assert _stored_once(factory, trip_id, done) > 0
    print(f"\nkilled worker: the trip was done {recovered_s:.1f} s after the SIGKILL")


@pytest.mark.postgres
def test_the_redelivered_message_of_a_killed_pool_process_is_dropped(
        stack, production_settings, long_drive):
    """The pool process alone is killed (as the kernel's OOM killer would): Celery puts
    its message back at once and a worker receives it while the lease still lives, so it
    must drop it; the sweep takes the trip back once the lease lapsed."""
    import redis

    client, factory = stack
    phone, trip_id, owner = _claimed_upload(client, factory, long_drive, "killed-pool-process")
    killed_at = _kill(_pid_of(owner))
    broker = redis.Redis.from_url(production_settings.broker_url)
    try:
        # the message went back to the queue, was received again and acknowledged: none of
        # this trip waits or is being worked on, now or a second later
        def drained() -> bool:
            return _messages_of(broker, trip_id) == 0

        wait_until(drained, 30, "the redelivered message to be received and acknowledged",
                   interval=0.1)
        time.sleep(1.0)
        assert drained()
    finally:
        broker.close()
    row = _trip_row(factory, trip_id)
    assert time.monotonic() - killed_at < production_settings.lease_s
    assert (row.status, row.attempts, row.lease_owner) == ("processing", 1, owner), \
        "the redelivered message ran while the killed attempt's lease was live"

    done = phone.wait(trip_id, timeout=RECOVERED_WITHIN_S)
    recovered_s = time.monotonic() - killed_at
    assert done["status"] == "done", done["error"]
    assert _trip_row(factory, trip_id).attempts == 2
    assert _stored_once(factory, trip_id, done) > 0
    print(f"\nkilled pool process: the trip was done {recovered_s:.1f} s after the SIGKILL")


# -- pavetrace serve, the embedded worker on SQLite ------------------------------------------

#: ``pavetrace serve`` here: a short lease, so that the test is short (the defaults are
#: those of the workers above).
SERVE_ENV = {"PAVETRACE_LEASE_S": "4", "PAVETRACE_HEARTBEAT_S": "1",
             "PAVETRACE_SWEEP_INTERVAL_S": "1"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _serve(database_url: str, port: int, log_path: Path) -> subprocess.Popen:
    env = {**os.environ, "PAVETRACE_DATABASE_URL": database_url, **SERVE_ENV,
           "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    env.pop("PAVETRACE_BROKER_URL", None)
    with open(log_path, "a") as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--host", "127.0.0.1", "--port",
             str(port)], cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT,
            start_new_session=True)

    def up() -> bool:
        if proc.poll() is not None:
            raise AssertionError(f"pavetrace serve exited: {log_path.read_text()[-2000:]}")
        try:
            return httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=1).status_code == 200
        except httpx.HTTPError:
            return False

    wait_until(up, PROCESS_START_S, "pavetrace serve to answer", interval=0.2)
    return proc


def test_pavetrace_serve_killed_mid_trip_takes_it_back_when_started_again(tmp_path,
                                                                          long_drive):
    url = f"sqlite:///{tmp_path / 'pavetrace.sqlite3'}"
    port = _free_port()
    log_path = tmp_path / "serve.log"
    engine = create_engine(url)
    factory = sessionmaker(bind=engine, expire_on_commit=False)
    proc = _serve(url, port, log_path)
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=60) as http:
            phone, trip_id, owner = _claimed_upload(http, factory, long_drive, "killed-serve",
                                                    "the embedded worker")
            assert _pid_of(owner) == proc.pid
            killed_at = _kill(proc.pid)
            proc.wait(10)
            row = _trip_row(factory, trip_id)
            assert (row.status, row.attempts) == ("processing", 1), \
                "killed after the trip was done"
            proc = _serve(url, port, log_path)
            done = phone.wait(trip_id, timeout=RECOVERED_WITHIN_S)
            recovered_s = time.monotonic() - killed_at
        assert done["status"] == "done", done["error"]
        row = _trip_row(factory, trip_id)
        assert (row.attempts, _pid_of(row.lease_owner)) == (2, proc.pid)
        assert _stored_once(factory, trip_id, done) > 0
        print(f"\nkilled serve: the trip was done {recovered_s:.1f} s after the SIGKILL "
              "(the restart included)")
    finally:
        _stop(proc)
        engine.dispose()


# -- a repeatable crash ----------------------------------------------------------------------

def test_a_trip_that_always_crashes_ends_failed_after_max_attempts(tmp_path):
    """Its stored upload cannot be read (not a RecordingError): every attempt crashes. With
    three attempts and backoffs of 0.5 s and 1.5 s it ends failed within seconds, having
    waited both backoffs."""
    url = f"sqlite:///{tmp_path / 'crash.sqlite3'}"
    settings = Settings(database_url=url, max_attempts=3, retry_backoff_s=0.5,
                        retry_backoff_factor=3, sweep_interval_s=0.1, heartbeat_s=0.2,
                        lease_s=2)
    migrate(url=url)
    engine = create_engine(url)
    factory = sessionmaker(bind=engine, expire_on_commit=False)
    body = json.dumps(from_recording(parked_recording(), client_trip_id="always-crashes"))
    upload = read_upload(body.encode(), content_type="application/json", filename=None,
                         client_trip_id=None, vehicle_id=None, wheelbase_m=None,
                         received_at=time.time())
    with factory() as s:
        device, _ = create_device(session=s, label="crash")
        trip, _ = create_trip(session=s, device=device, upload=upload)
        s.flush()
        s.get(TripUpload, trip.id).data = b"not gzip at all"  # damaged: read fails each time
        s.commit()
        trip_id = trip.id
    try:
        started = time.monotonic()
        with TestClient(create_app(settings)):  # its sweep sends the queued trip on start
            row = wait_until(lambda: (t := _trip_row(factory, trip_id)).status == "failed" and t,
                             30, "the trip to fail")
            failed_s = time.monotonic() - started
        assert row.attempts == 3
        assert row.error == ("The trip could not be processed after 3 attempts (an internal "
                             "error, which has been logged).")
        assert failed_s >= 0.5 + 1.5  # both backoffs were waited
        assert failed_s < 15
    finally:
        engine.dispose()
