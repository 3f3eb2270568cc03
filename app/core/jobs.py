"""Background jobs: buffered on the session during a transaction, sent only after its commit.

A job is a task name and JSON arguments. :func:`enqueue` appends to the session's
buffer; :func:`commit_and_dispatch` commits and then hands the buffered jobs to
the dispatcher (Celery, or the embedded worker's queue); :func:`rollback_and_drop`
rolls back and forgets them, so no worker ever sees a row that was never committed.

What a worker does with a trip's job (the claim, its lease and heartbeat, retries, the
sweep that repairs lost jobs and dead workers) is in ``app/trips/jobs.py``.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from typing import Protocol

from sqlalchemy.orm import Session

log = logging.getLogger(__name__)

PROCESS_TRIP = "pavetrace.process_trip"
_KEY = "pavetrace_jobs"


@dataclass(frozen=True)
class Job:
    name: str
    args: tuple


class Dispatcher(Protocol):
    def dispatch(self, job: Job) -> None: ...


def enqueue(session: Session, name: str, *args) -> None:
    """Buffer a job on the session; it is sent after the session commits."""
    json.dumps(args)  # tasks take JSON only: fail here, not in the broker
    session.info.setdefault(_KEY, []).append(Job(name, tuple(args)))


def pending(session: Session) -> list[Job]:
    return list(session.info.get(_KEY, []))


def commit_and_dispatch(session: Session, dispatcher: Dispatcher | None) -> None:
    """Commit, then send the buffered jobs (a lost send is repaired by the sweep)."""
    session.commit()
    jobs = session.info.pop(_KEY, [])
    if dispatcher is None:
        return
    for job in jobs:
        try:
            dispatcher.dispatch(job)
        except Exception:  # the broker is down: the row is committed, the sweep resends
            log.exception("could not enqueue %s%s; the sweep will retry", job.name, job.args)


def rollback_and_drop(session: Session) -> None:
    session.info.pop(_KEY, None)
    session.rollback()


class TaskSender(Protocol):
    """What sends a task by name: a Celery application (``workers.celery_app.create_celery``)."""

    def send_task(self, name: str, args: list | None = None) -> object: ...


class CeleryDispatcher:
    """Sends jobs to Celery by task name (JSON arguments), with the Celery application the
    entry points made (``app.run.job_runners``: the core does not import the workers)."""

    def __init__(self, celery: TaskSender) -> None:
        self.celery = celery

    def dispatch(self, job: Job) -> None:
        self.celery.send_task(job.name, args=list(job.args))
