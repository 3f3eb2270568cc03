"""The Celery application: JSON only, late acknowledgement, one task at a time per process."""

from __future__ import annotations

from celery import Celery

from app.core.config import Settings, get_settings


def create_celery(settings: Settings) -> Celery:
    """A Celery app on ``settings.broker_url`` (no result backend: results live in the
    database). Messages are acknowledged after the task (``acks_late``), and put back when
    the pool process running them dies; the broker redelivers one that no worker
    acknowledged within ``broker_visibility_timeout_s``. Either copy of a job whose trip
    is processed under a live lease, or is done, is dropped by the claim
    (``app/trips/jobs.py``)."""
    app = Celery("pavetrace", broker=settings.broker_url or "memory://",
                 include=["workers.tasks"])
    app.conf.update(
        task_serializer="json",
        accept_content=["json"],
        result_serializer="json",
        task_ignore_result=True,
        task_acks_late=True,
        task_reject_on_worker_lost=True,
        worker_prefetch_multiplier=1,
        broker_connection_retry_on_startup=True,
        broker_transport_options={"visibility_timeout": settings.broker_visibility_timeout_s},
        worker_hijack_root_logger=False,
        enable_utc=True,
    )
    return app


celery_app = create_celery(get_settings())
