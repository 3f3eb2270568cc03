"""Celery tasks: ``pavetrace.process_trip`` and the periodic sweep for stuck trips.

The sweep runs in a thread of every ``pavetrace worker`` main process, and each
interval a Redis lock (``SET NX EX``) lets only one of them act; a beat process
is not needed, and a duplicate sweep would be harmless anyway (a trip is
claimed before it is processed, so a job sent twice is processed once).
"""

from __future__ import annotations

import logging
import threading
from functools import lru_cache

from celery.signals import worker_process_init, worker_ready, worker_shutdown
from sqlalchemy.exc import DBAPIError, OperationalError

from app.core.config import get_settings
from app.core.db import make_engine, make_session_factory
from app.core.jobs import PROCESS_TRIP
from workers.celery_app import celery_app

log = logging.getLogger(__name__)


@lru_cache
def _session_factory():
    return make_session_factory(make_engine(get_settings().database_url))


@worker_process_init.connect
def _fresh_engine(**_kwargs) -> None:
    """A forked pool process must not share its parent's database connections."""
    if _session_factory.cache_info().currsize:
        _session_factory().kw["bind"].dispose(close=False)


class TransientError(Exception):
    """Raised for errors worth retrying that are not database errors."""


@celery_app.task(
    name=PROCESS_TRIP,
    acks_late=True,
    autoretry_for=(OperationalError, DBAPIError, TransientError, ConnectionError),
    retry_backoff=2,
    retry_backoff_max=300,
    retry_jitter=True,
    max_retries=5,
)
def process_trip(trip_id: str) -> str:
    """Process one trip by id (see app.trips.service.run_trip_job)."""
    from app.trips.service import run_trip_job

    return run_trip_job(session_factory=_session_factory(), settings=get_settings(),
                        trip_id=str(trip_id))


def sweep_once() -> list[str]:
    """Find stuck trips and enqueue them again; returns their ids."""
    from app.trips.service import sweep_stuck_trips

    settings = get_settings()
    with _session_factory()() as session:
        ids = sweep_stuck_trips(session=session, settings=settings)
        session.commit()
    for trip_id in ids:
        process_trip.apply_async(args=[trip_id])
    if ids:
        log.info("sweep: enqueued %d stuck trips again", len(ids))
    return ids


_stop = threading.Event()


def _take_sweep_turn(interval: float) -> bool:
    url = get_settings().broker_url or ""
    if not url.startswith(("redis://", "rediss://")):
        return True
    import redis

    client = redis.Redis.from_url(url)
    try:
        return bool(client.set("pavetrace:sweep", "1", nx=True, ex=max(1, int(interval))))
    finally:
        client.close()


def _sweep_loop() -> None:
    interval = get_settings().sweep_interval_s
    while not _stop.wait(interval):
        try:
            if _take_sweep_turn(interval):
                sweep_once()
        except Exception:
            log.exception("the sweep for stuck trips failed")


@worker_ready.connect
def _start_sweep(**_kwargs) -> None:
    _stop.clear()
    threading.Thread(target=_sweep_loop, name="pavetrace-sweep", daemon=True).start()


@worker_shutdown.connect
def _stop_sweep(**_kwargs) -> None:
    _stop.set()
