"""Fixtures of the service's tests: databases built by the migrations, sessions inside one
outer transaction rolled back after each test, the embedded app, and the production stack
(PostgreSQL with PostGIS, Redis and a real ``pavetrace worker`` process).

PostgreSQL and Redis are throwaway servers started for the run on free ports of
127.0.0.1, in a temporary folder, the first time a test needs them, and stopped at its
end (``servers.py``); the machine's own servers are never used. The ``postgres`` tests
are never skipped: without PostgreSQL's server binaries, PostGIS or ``redis-server``
they fail, saying what is missing (``-m "not postgres"`` leaves them out).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session

from app.core.config import Settings
from app.core.db import make_engine
from app.devices.service import create_device
from app.main import create_app
from app.run import migrate

from .servers import PG_TEMPLATE_DB, SERVERS, ServerUnavailable

ROOT = Path(__file__).resolve().parents[2]


def _unavailable(reason: str):
    pytest.fail(reason, pytrace=False)


def pg_admin_url() -> str:
    """The maintenance database of the run's throwaway PostgreSQL (started on first use)."""
    try:
        return SERVERS.postgres_admin_url()
    except ServerUnavailable as exc:
        reason = str(exc)
    _unavailable(reason)  # outside the except: the sentence alone, no traceback


def redis_url() -> str:
    """The database of the run's throwaway Redis (started on first use)."""
    try:
        return SERVERS.redis_url()
    except ServerUnavailable as exc:
        reason = str(exc)
    _unavailable(reason)  # outside the except: the sentence alone, no traceback


def __getattr__(name: str) -> str:
    """``PG_ADMIN_URL`` and ``REDIS_URL``, as this module once had them, are the throwaway
    servers' URLs."""
    if name == "PG_ADMIN_URL":
        return pg_admin_url()
    if name == "REDIS_URL":
        return redis_url()
    raise AttributeError(name)


@pytest.fixture(scope="session", autouse=True)
def _throwaway_servers() -> Iterator[None]:
    """Stops the throwaway servers that the run started, at its end."""
    yield
    SERVERS.stop()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """A ``postgres`` test that skips (for whatever reason) fails instead: they must run."""
    outcome = yield
    report = outcome.get_result()
    if report.skipped and not hasattr(report, "wasxfail") and item.get_closest_marker("postgres"):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else report.longrepr
        report.outcome = "failed"
        report.longrepr = f"a postgres test must run, never be skipped; it skipped: {reason}"


def fresh_postgres_database(name: str) -> str:
    """Drop and create database ``name`` on the test server, with PostGIS; returns its URL."""
    admin_url = pg_admin_url()
    admin = create_engine(admin_url, isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
            conn.execute(text(f'CREATE DATABASE "{name}" TEMPLATE "{PG_TEMPLATE_DB}"'))
    finally:
        admin.dispose()
    return make_url(admin_url).set(database=name).render_as_string(hide_password=False)


def drop_postgres_database(name: str) -> None:
    admin = create_engine(pg_admin_url(), isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
    finally:
        admin.dispose()


def redis_available() -> None:
    """Start the run's Redis if need be, and empty its database."""
    import redis

    client = redis.Redis.from_url(redis_url())
    try:
        client.ping()
        client.flushdb()
    finally:
        client.close()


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


#: Rate limits of the shared test apps, whose modules register far more devices from the test
#: client's one address than the defaults allow (test_device_lifecycle.py tests the limits).
TEST_RATE_LIMITS = {"registration_rate_limit": "10000/hour", "upload_rate_limit": "10000/hour"}
#: The quiet period after which a pushed session becomes a trip in the shared test apps (s):
#: short, so that test_push.py need not wait the default two minutes.
TEST_PUSH_QUIET_S = 3.0


@pytest.fixture(scope="module")
def embedded_settings(tmp_path_factory) -> Settings:
    """The embedded default: SQLite migrated on start, the in-process worker."""
    path = tmp_path_factory.mktemp("embedded") / "pavetrace.sqlite3"
    return Settings(database_url=f"sqlite:///{path}", sweep_interval_s=1.0,
                    push_quiet_s=TEST_PUSH_QUIET_S, **TEST_RATE_LIMITS)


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
    broker = redis_url()
    name = f"pavetrace_test_stack_{os.getpid()}"
    url = fresh_postgres_database(name)
    migrate(url=url)
    settings = Settings(database_url=url, broker_url=broker, migrate_on_start=False,
                        sweep_interval_s=2.0, stuck_after_s=20.0,
                        push_quiet_s=TEST_PUSH_QUIET_S, **TEST_RATE_LIMITS)
    env = {**os.environ, "PAVETRACE_DATABASE_URL": url, "PAVETRACE_BROKER_URL": broker,
           "PAVETRACE_SWEEP_INTERVAL_S": "2", "PAVETRACE_STUCK_AFTER_S": "20",
           "PAVETRACE_PUSH_QUIET_S": str(TEST_PUSH_QUIET_S),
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


@pytest.fixture(scope="module", params=["embedded", pytest.param("production",
                                                                  marks=pytest.mark.postgres)])
def stack_client(request) -> Iterator[TestClient]:
    """A client of the whole app, once on the embedded default and once on the production
    stack (PostgreSQL, Redis, a real worker)."""
    name = "embedded_settings" if request.param == "embedded" else "production_settings"
    with TestClient(create_app(request.getfixturevalue(name))) as c:
        yield c


@contextmanager
def live_server(settings: Settings) -> Iterator[str]:
    """The whole app served by a real uvicorn server in a thread, on a free port of
    127.0.0.1 (what a browser needs); yields its base URL."""
    import socket
    import threading

    import uvicorn

    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    srv = uvicorn.Server(uvicorn.Config(create_app(settings), log_level="warning"))
    thread = threading.Thread(target=srv.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    try:
        wait_until(lambda: srv.started or not thread.is_alive(), 60, "the server to start")
        if not srv.started:
            raise AssertionError("the server did not start")
        yield f"http://127.0.0.1:{sock.getsockname()[1]}"
    finally:
        srv.should_exit = True
        thread.join(60)
        sock.close()
