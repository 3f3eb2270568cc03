"""How the service is started: ``pavetrace serve``, ``worker`` and ``migrate``, and what runs
its jobs.

The ``pavetrace`` command (``app/cli.py``) calls :func:`serve`, :func:`run_worker` and
:func:`migrate`; the API (``app/main.py``) migrates with :func:`migrate` and gives its
runtime :func:`job_runners`. This module is where the layers are put together: the core
(``app/core``) imports neither the domains nor the workers, and gets from here what runs a
trip's job (``app.trips.jobs``) and the Celery application jobs are sent with
(``workers.celery_app``).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from app.core.config import Settings, get_settings
from app.core.jobs import TaskSender
from app.core.runtime import JobRunners, Sweep

log = logging.getLogger(__name__)

MIGRATIONS = Path(__file__).resolve().parents[1] / "migrations"


def alembic_config(url: str):
    """The Alembic configuration of ``migrations/`` for the database at ``url``."""
    from alembic.config import Config

    config = Config(str(MIGRATIONS / "alembic.ini"))
    config.set_main_option("script_location", str(MIGRATIONS))
    config.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    return config


def migrate(*, url: str | None = None) -> None:
    """Upgrade the configured database (or ``url``) to the newest schema (alembic upgrade head)."""
    from alembic import command

    command.upgrade(alembic_config(url or get_settings().database_url), "head")


def _run_trip(**kwargs) -> str:
    from app.trips.jobs import run_trip_job

    return run_trip_job(**kwargs)


def sweep_steps() -> tuple:
    """The steps every sweep runs besides its own: the push sessions that fell quiet become
    trips (``app.push.service.close_due_sessions``)."""
    from app.push.service import close_due_sessions

    return (close_due_sessions,)


def _sweeper(**kwargs) -> Sweep:
    from app.trips.jobs import Sweeper

    return Sweeper(**kwargs, steps=sweep_steps())


def _celery(settings: Settings) -> TaskSender:
    from workers.celery_app import create_celery

    return create_celery(settings)


def job_runners() -> JobRunners:
    """The trips' job and sweep (``app/trips/jobs.py``) for the embedded worker, and the
    Celery application for a broker (``workers/celery_app.py``), imported when first used."""
    return JobRunners(run_trip=_run_trip, sweeper=_sweeper, celery=_celery)


#: Addresses only the machine itself reaches: ``pavetrace serve`` bound to one of them builds
#: its links under ``http://HOST:PORT`` when PAVETRACE_PUBLIC_BASE_URL is not set.
LOOPBACK_HOSTS = frozenset({"127.0.0.1", "localhost", "::1"})


def loopback_base_url(host: str, port: int) -> str:
    """``http://127.0.0.1:8000``, ``http://[::1]:8000``: the URL of a loopback bind."""
    return f"http://[{host}]:{port}" if ":" in host else f"http://{host}:{port}"


def serve(*, host: str = "127.0.0.1", port: int = 8000, workers: int = 1) -> None:
    """Run the API with uvicorn (the embedded worker too, when no broker is configured)."""
    import uvicorn

    settings = get_settings()
    if settings.public_base_url is None and host in LOOPBACK_HOSTS:
        # Only this machine reaches a loopback address, by this host and port: links built
        # under them are right for every client (GIS tools resolve relative links wrongly).
        os.environ["PAVETRACE_PUBLIC_BASE_URL"] = loopback_base_url(host, port)
        get_settings.cache_clear()
        settings = get_settings()
        log.info("links are built under %s (PAVETRACE_PUBLIC_BASE_URL)",
                 settings.public_base_url)
    if settings.should_migrate_on_start:
        migrate()
    if workers > 1 and not settings.broker_url:
        log.warning("several API processes without a broker: each runs its own embedded worker")
    # proxy_headers off: uvicorn would take the client address from X-Forwarded-For of any
    # request from 127.0.0.1; the service reads that header only as PAVETRACE_TRUSTED_PROXY_HOPS
    # says (app/core/ratelimit.py)
    uvicorn.run("app.main:create_app", factory=True, host=host, port=port, workers=workers,
                log_level="info", proxy_headers=False)


def run_worker(*, concurrency: int = 1, loglevel: str = "info") -> None:
    """Run a Celery worker on the configured broker, with the sweep (``app/trips/jobs.py``)."""
    settings = get_settings()
    if not settings.broker_url:
        raise SystemExit(
            "pavetrace worker needs PAVETRACE_BROKER_URL (for example redis://localhost:6379/0); "
            "without it, pavetrace serve processes trips itself."
        )
    import workers.tasks  # noqa: F401  (registers the task and the sweep)
    from workers.celery_app import celery_app

    celery_app.worker_main(
        ["worker", f"--concurrency={concurrency}", f"--loglevel={loglevel}", "--pool=prefork",
         "--without-gossip", "--without-mingle"]
    )
