"""Celery tasks: ``pavetrace.process_trip``, and the sweep of ``app/trips/jobs.py`` (with its
push step: quiet push sessions become trips, ``app/push/service.py``).

The task runs :func:`app.trips.jobs.run_trip_job` (claim under a lease, heartbeat,
result stored under the lease, retries after a crash with a backoff). The sweep runs in a
thread of every ``pavetrace worker`` main process, and each interval a Redis lock
(``SET NX EX``) lets only one of them act; a beat process is not needed, and two sweeps at
once would be harmless anyway (the sweep locks the rows it changes, and a job sent twice is
claimed once).
"""

from __future__ import annotations

import logging
from functools import lru_cache

from celery.signals import worker_process_init, worker_ready, worker_shutdown
from sqlalchemy.exc import DBAPIError, OperationalError

from app.core.config import get_settings
from app.core.db import make_engine, make_session_factory
from app.core.jobs import PROCESS_TRIP
from app.push.service import close_due_sessions
from app.trips.jobs import Sweeper
from workers.celery_app import celery_app

log = logging.getLogger(__name__)

#: Retries of a task that could not reach the database (a restart, a failover): waits of
#: 2, 4, 8... s with jitter, at most this long, far below the broker's visibility timeout
#: (a countdown longer than it would be delivered twice: Celery's documentation, "Redis:
#: Visibility timeout"). A crash of the engine is not retried here: ``run_trip_job``
#: queues the trip again with its own backoff, and the sweep sends it.
DB_RETRY_BACKOFF_MAX_S = 60
DB_RETRIES = 5


@lru_cache
def _session_factory():
    return make_session_factory(make_engine(get_settings().database_url))


@worker_process_init.connect
def _fresh_engine(**_kwargs) -> None:
    """A forked pool process must not share its parent's database connections."""
    if _session_factory.cache_info().currsize:
        _session_factory().kw["bind"].dispose(close=False)


@celery_app.task(
    name=PROCESS_TRIP,
    acks_late=True,
    autoretry_for=(OperationalError, DBAPIError, ConnectionError),
    retry_backoff=2,
    retry_backoff_max=DB_RETRY_BACKOFF_MAX_S,
    retry_jitter=True,
    max_retries=DB_RETRIES,
)
def process_trip(trip_id: str) -> str:
    """Process one trip by id (see app.trips.jobs.run_trip_job)."""
    from app.trips.jobs import run_trip_job

    return run_trip_job(session_factory=_session_factory(), settings=get_settings(),
                        trip_id=str(trip_id))


def _take_sweep_turn() -> bool:
    settings = get_settings()
    url = settings.broker_url or ""
    if not url.startswith(("redis://", "rediss://")):
        return True
    import redis

    client = redis.Redis.from_url(url)
    try:
        return bool(client.set("pavetrace:sweep", "1", nx=True,
                               px=max(1, int(1000 * settings.sweep_interval_s))))
    finally:
        client.close()


def _send(trip_id: str) -> None:
    process_trip.apply_async(args=[trip_id])


_sweeper: Sweeper | None = None


def sweeper() -> Sweeper:
    """This worker's sweeper (takes back lapsed leases, sends the jobs that are due)."""
    global _sweeper
    if _sweeper is None:
        _sweeper = Sweeper(session_factory=_session_factory(), settings=get_settings(),
                           send=_send, take_turn=_take_sweep_turn,
                           steps=(close_due_sessions,))
    return _sweeper


@worker_ready.connect
def _start_sweep(**_kwargs) -> None:
    sweeper().start()


@worker_shutdown.connect
def _stop_sweep(**_kwargs) -> None:
    sweeper().stop(timeout=10)
