"""The Celery application: JSON only, late acknowledgement, one task at a time per process."""

from __future__ import annotations

from celery import Celery

from app.core.config import get_settings


def create_celery(broker_url: str | None) -> Celery:
    """A Celery app on ``broker_url`` (no result backend: results live in the database)."""
    app = Celery("pavetrace", broker=broker_url or "memory://", include=["workers.tasks"])
    app.conf.update(
        task_serializer="json",
        accept_content=["json"],
        result_serializer="json",
        task_ignore_result=True,
        task_acks_late=True,
        task_reject_on_worker_lost=True,
        worker_prefetch_multiplier=1,
        broker_connection_retry_on_startup=True,
        broker_transport_options={"visibility_timeout": 3600},
        worker_hijack_root_logger=False,
        enable_utc=True,
    )
    return app


celery_app = create_celery(get_settings().broker_url)
