"""How one process of the service runs: its runtime (settings, engine, sessions, job
dispatcher), its decoding slots, and the embedded worker.

Two ways to run, one HTTP contract:

- embedded default (no broker): SQLite, migrated on start, and an
  :class:`EmbeddedWorker` thread in the API process that takes the trips the
  API enqueues (after the commit), and runs the sweep;
- production (``PAVETRACE_BROKER_URL``): jobs go to Celery on Redis, and
  ``pavetrace worker`` processes run them; each worker also runs the sweep
  (one of them per interval, elected by a Redis lock).

Both run the same jobs, leases and sweep: ``app/trips/jobs.py``. The core imports neither
the domains nor the workers: what runs the jobs (:class:`JobRunners`) is given to
:meth:`Runtime.create` by the entry points (``app.run.job_runners``), which also hold
``pavetrace serve``, ``worker`` and ``migrate`` (``app/run.py``).
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from dataclasses import dataclass, field
from typing import Protocol

import anyio
from sqlalchemy import Engine
from sqlalchemy.orm import Session, sessionmaker

from app.core.config import Settings
from app.core.db import make_engine, make_session_factory, read_only
from app.core.errors import ServiceUnavailable
from app.core.jobs import PROCESS_TRIP, CeleryDispatcher, Dispatcher, Job, TaskSender

log = logging.getLogger(__name__)


class Sweep(Protocol):
    """A sweep that runs in a thread of its own (``app.trips.jobs.Sweeper``)."""

    def start(self, *, include_fresh_first: bool = False) -> None: ...

    def stop(self, timeout: float | None = None) -> None: ...


@dataclass(frozen=True)
class JobRunners:
    """What runs the jobs the API sends, given to :meth:`Runtime.create` by the entry points
    (``app.run.job_runners``), so that the core imports neither the domains nor the workers."""

    #: Runs one ``PROCESS_TRIP`` job in the embedded worker:
    #: ``run_trip(session_factory=, settings=, trip_id=)``.
    run_trip: Callable[..., object]
    #: The embedded worker's sweep, which sends the trips it finds with ``send(trip_id)``:
    #: ``sweeper(session_factory=, settings=, send=)``.
    sweeper: Callable[..., Sweep]
    #: The Celery application jobs are sent with when the settings name a broker.
    celery: Callable[[Settings], TaskSender]


class DecodeSlots:
    """At most ``max_concurrent_decodes`` uploads of this process decoded at once.

    An upload waits for a slot (without blocking the event loop) up to ``decode_wait_s``;
    after that it is refused with 503 and ``Retry-After: decode_retry_after_s``.
    """

    def __init__(self, settings: Settings) -> None:
        self.limit = settings.max_concurrent_decodes
        self.wait_s = settings.decode_wait_s
        self.retry_after_s = settings.decode_retry_after_s
        self._slots = anyio.Semaphore(self.limit)

    @asynccontextmanager
    async def slot(self) -> AsyncIterator[None]:
        acquired = True
        try:
            self._slots.acquire_nowait()
        except anyio.WouldBlock:
            acquired = False
            with anyio.move_on_after(self.wait_s):
                await self._slots.acquire()
                acquired = True
        if not acquired:
            raise ServiceUnavailable(
                f"The service is decoding {self.limit} uploads already, its limit "
                f"(PAVETRACE_MAX_CONCURRENT_DECODES); send this one again in "
                f"{self.retry_after_s} s.", retry_after_s=self.retry_after_s)
        try:
            yield
        finally:
            self._slots.release()


@dataclass
class Runtime:
    """Everything one process of the service holds: settings, engine, sessions, job dispatcher."""

    settings: Settings
    engine: Engine
    session_factory: sessionmaker[Session]
    #: Sessions of requests that only read (GET): on SQLite they never wait for a writer.
    read_session_factory: sessionmaker[Session] | None = None
    dispatcher: Dispatcher | None = None
    embedded: EmbeddedWorker | None = field(default=None, repr=False)
    decode_slots: DecodeSlots | None = field(default=None, repr=False)

    @classmethod
    def create(cls, settings: Settings, jobs: JobRunners) -> Runtime:
        engine = make_engine(settings.database_url)
        factory = make_session_factory(engine)
        rt = cls(settings=settings, engine=engine, session_factory=factory,
                 read_session_factory=make_session_factory(read_only(engine)),
                 decode_slots=DecodeSlots(settings))
        if settings.broker_url:
            rt.dispatcher = CeleryDispatcher(jobs.celery(settings))
        else:
            rt.embedded = EmbeddedWorker(settings=settings, session_factory=factory, jobs=jobs)
            rt.dispatcher = rt.embedded
        return rt

    def start(self) -> None:
        if self.embedded is not None:
            self.embedded.start()

    def stop(self) -> None:
        if self.embedded is not None:
            self.embedded.stop()
        self.engine.dispose()


class EmbeddedWorker:
    """Threads in the API process that process queued trips, as a Celery worker would.

    It is also a :class:`~app.core.jobs.Dispatcher`: the API hands it the jobs after each
    commit. Its sweep (``jobs.sweeper``, a :class:`~app.trips.jobs.Sweeper`) runs on start
    (every queued trip: the queue in memory was lost with the process) and every
    ``sweep_interval_s``: it takes back the trips whose lease lapsed (a process killed while
    it processed them) and queues the jobs that are due (retries after a crash's backoff,
    lost jobs). Each trip is processed by ``jobs.run_trip``
    (:func:`~app.trips.jobs.run_trip_job`).
    """

    def __init__(self, *, settings: Settings, session_factory: sessionmaker[Session],
                 jobs: JobRunners) -> None:
        self.settings = settings
        self.session_factory = session_factory
        self.run_trip = jobs.run_trip
        self.queue: queue.Queue[str | None] = queue.Queue()
        self.sweeper = jobs.sweeper(session_factory=session_factory, settings=settings,
                                    send=self.queue.put)
        self._threads: list[threading.Thread] = []
        self._stop = threading.Event()

    def dispatch(self, job: Job) -> None:
        if job.name != PROCESS_TRIP:
            raise ValueError(f"the embedded worker has no task {job.name!r}")
        self.queue.put(str(job.args[0]))

    def start(self) -> None:
        if self._threads:
            return
        self._stop.clear()
        for i in range(self.settings.embedded_workers):
            t = threading.Thread(target=self._work, name=f"pavetrace-worker-{i}", daemon=True)
            t.start()
            self._threads.append(t)
        self.sweeper.start(include_fresh_first=True)

    def stop(self, timeout: float = 30.0) -> None:
        self._stop.set()
        self.sweeper.stop(timeout)
        for _ in self._threads:
            self.queue.put(None)
        for t in self._threads:
            t.join(timeout)
        self._threads.clear()

    def _work(self) -> None:
        while not self._stop.is_set():
            trip_id = self.queue.get()
            if trip_id is None:
                return
            try:
                self.run_trip(session_factory=self.session_factory, settings=self.settings,
                              trip_id=trip_id)
            except Exception:  # the database is away: the lease lapses, the sweep retries
                log.exception("trip %s: processing failed; the sweep will retry it", trip_id)
