"""Fixtures of the service's tests: databases built by the migrations, sessions inside one
outer transaction rolled back after each test, the embedded app, and the production stack
(PostgreSQL with PostGIS, Redis and a real ``pavetrace worker`` process).

PostgreSQL and Redis are found at ``PAVETRACE_TEST_POSTGRES_URL`` (a maintenance
database of a server where the tests may create databases; default the local
server as ``postgres``) and ``PAVETRACE_TEST_REDIS_URL``. Without them the
``postgres`` tests are skipped, unless ``PAVETRACE_TEST_REQUIRE_POSTGRES=1``
(as ``.ci/run`` sets), which makes their absence a failure.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session

from app.core.config import Settings
from app.core.db import make_engine
from app.core.runtime import migrate
from app.devices.service import create_device

ROOT = Path(__file__).resolve().parents[2]
PG_ADMIN_URL = os.environ.get(
    "PAVETRACE_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@localhost:5432/postgres"
)
REDIS_URL = os.environ.get("PAVETRACE_TEST_REDIS_URL", "redis://localhost:6379/13")
REQUIRE_PG = os.environ.get("PAVETRACE_TEST_REQUIRE_POSTGRES") == "1"


def _unavailable(reason: str):
    if REQUIRE_PG:
        pytest.fail(f"{reason} (PAVETRACE_TEST_REQUIRE_POSTGRES=1)")
    pytest.skip(reason)


def fresh_postgres_database(name: str) -> str:
    """Drop and create database ``name`` on the test server, with PostGIS; returns its URL."""
    admin = create_engine(PG_ADMIN_URL, isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
            conn.execute(text(f'CREATE DATABASE "{name}"'))
    except Exception as exc:  # no server: skip (or fail in CI)
        _unavailable(f"PostgreSQL is not available at {PG_ADMIN_URL}: {exc.__class__.__name__}")
    finally:
        admin.dispose()
    url = make_url(PG_ADMIN_URL).set(database=name).render_as_string(hide_password=False)
    eng = create_engine(url, isolation_level="AUTOCOMMIT")
    try:
        with eng.connect() as conn:
            conn.execute(text("CREATE EXTENSION IF NOT EXISTS postgis"))
    except Exception as exc:
        _unavailable(f"PostGIS cannot be enabled on {name}: {exc}")
    finally:
        eng.dispose()
    return url


def drop_postgres_database(name: str) -> None:
    admin = create_engine(PG_ADMIN_URL, isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
    finally:
        admin.dispose()


def redis_available() -> None:
    import redis

    try:
        client = redis.Redis.from_url(REDIS_URL, socket_connect_timeout=2)
        client.ping()
        client.flushdb()
        client.close()
    except Exception as exc:
        _unavailable(f"Redis is not available at {REDIS_URL}: {exc.__class__.__name__}")


# -- databases for unit tests -------------------------------------------------------------

@pytest.fixture(scope="session")
def sqlite_url(tmp_path_factory) -> str:
    url = f"sqlite:///{tmp_path_factory.mktemp('db') / 'unit.sqlite3'}"
    migrate(url=url)
    return url


@pytest.fixture(scope="session")
def postgres_url() -> Iterator[str]:
    name = f"pavetrace_test_unit_{os.getpid()}"
    url = fresh_postgres_database(name)
    migrate(url=url)
    yield url
    drop_postgres_database(name)


@pytest.fixture(scope="session")
def _engines() -> Iterator[dict]:
    engines: dict = {}
    yield engines
    for e in engines.values():
        e.dispose()


@pytest.fixture(params=["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)])
def db_url(request) -> str:
    return request.getfixturevalue("sqlite_url" if request.param == "sqlite" else "postgres_url")


@pytest.fixture
def engine(db_url, _engines):
    if db_url not in _engines:
        _engines[db_url] = make_engine(db_url)
    return _engines[db_url]


@pytest.fixture
def session(engine) -> Iterator[Session]:
    """A session in one outer transaction that is rolled back after the test; the code
    under test may commit (it releases a savepoint)."""
    conn = engine.connect()
    outer = conn.begin()
    s = Session(bind=conn, join_transaction_mode="create_savepoint", expire_on_commit=False)
    try:
        yield s
    finally:
        s.close()
        outer.rollback()
        conn.close()


@pytest.fixture
def settings(db_url) -> Settings:
    return Settings(database_url=db_url)


@pytest.fixture
def device_factory(session):
    def make(label: str | None = None):
        device, _token = create_device(session=session, label=label)
        return device

    return make


# -- the two ways to run ------------------------------------------------------------------

def wait_until(predicate, timeout: float, what: str, interval: float = 0.2):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


@pytest.fixture(scope="module")
def embedded_settings(tmp_path_factory) -> Settings:
    """The embedded default: SQLite migrated on start, the in-process worker."""
    path = tmp_path_factory.mktemp("embedded") / "pavetrace.sqlite3"
    return Settings(database_url=f"sqlite:///{path}", sweep_interval_s=1.0)


def worker_command() -> list[str]:
    """``pavetrace worker`` (the console script when installed, else the same module)."""
    exe = shutil.which("pavetrace")
    if exe:
        return [exe, "worker", "--concurrency", "1", "--loglevel", "info"]
    return [sys.executable, "-m", "app.cli", "worker", "--concurrency", "1", "--loglevel", "info"]


@pytest.fixture(scope="module")
def production_settings(tmp_path_factory) -> Iterator[Settings]:
    """PostgreSQL with PostGIS (a fresh database), Redis, and a real worker process."""
    redis_available()
    name = f"pavetrace_test_stack_{os.getpid()}"
    url = fresh_postgres_database(name)
    migrate(url=url)
    settings = Settings(database_url=url, broker_url=REDIS_URL, migrate_on_start=False,
                        sweep_interval_s=2.0, stuck_after_s=20.0)
    env = {**os.environ, "PAVETRACE_DATABASE_URL": url, "PAVETRACE_BROKER_URL": REDIS_URL,
           "PAVETRACE_SWEEP_INTERVAL_S": "2", "PAVETRACE_STUCK_AFTER_S": "20",
           "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    log_path = tmp_path_factory.mktemp("worker") / "worker.log"
    with open(log_path, "w") as log:
        proc = subprocess.Popen(worker_command(), cwd=ROOT, env=env, stdout=log,
                                stderr=subprocess.STDOUT)
    try:
        wait_until(lambda: proc.poll() is not None or "ready." in log_path.read_text(), 60,
                   "the Celery worker to start")
        if proc.poll() is not None:
            raise AssertionError(f"the worker exited: {log_path.read_text()[-2000:]}")
        yield settings
    finally:
        proc.terminate()
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)
        drop_postgres_database(name)
