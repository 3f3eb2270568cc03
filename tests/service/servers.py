"""A throwaway PostgreSQL (with PostGIS) and a throwaway Redis for one test run.

Each is started the first time a test asks for it, on a free port of 127.0.0.1, with
its data in a new temporary folder, and stopped (the folder deleted) when the run ends:
the machine's own servers, if it has any, are never touched. The processes are run by
pytest-postgresql's ``pg_ctl`` executor and pytest-redis's ``redis-server`` executor.

PostgreSQL's ``initdb`` and ``postgres`` refuse to run as root; under root (as CI runs)
``pg_ctl`` is run as the unprivileged ``postgres`` user (or ``nobody``), through
``runuser``, and the temporary folder is handed to that user.

``pg_ctl`` is found at ``PAVETRACE_TEST_PG_CTL`` if set, else beside ``pg_config
--bindir``, in Debian's ``/usr/lib/postgresql/<version>/bin`` (newest first) or on
``PATH``; a server whose share folder holds PostGIS is preferred. ``redis-server`` is
found on ``PATH``.
"""

from __future__ import annotations

import atexit
import os
import pwd
import re
import shlex
import shutil
import subprocess
import tempfile
from pathlib import Path

import port_for
from sqlalchemy import create_engine, text
from sqlalchemy.engine import URL

#: Host the throwaway servers listen on (loopback only).
HOST = "127.0.0.1"
#: Ports never taken for a throwaway server: the standard ones of PostgreSQL and Redis,
#: where a machine's own servers listen.
STANDARD_PORTS = (5432, 6379)
#: Seconds a server may take to start or to stop (pytest-postgresql's and mirakuru's default).
START_TIMEOUT_S = 60
#: The cluster's superuser (``initdb --username``), trusted on loopback (``--auth=trust``).
PG_SUPERUSER = "postgres"
#: Database that is always there in a new cluster, from which the tests create theirs.
PG_MAINTENANCE_DB = "postgres"
#: Database with PostGIS from which the tests' databases are copied (CREATE DATABASE ...
#: TEMPLATE), so that PostGIS is created once per run rather than once per database.
PG_TEMPLATE_DB = "pavetrace_template"
#: Durability traded for speed: the cluster lives for one run and is deleted after it
#: (PostgreSQL's documentation, "Non-Durable Settings").
PG_NON_DURABLE = "-c fsync=off -c synchronous_commit=off -c full_page_writes=off"
#: Users that run ``pg_ctl`` when the tests run as root, the first that exists.
UNPRIVILEGED_USERS = ("postgres", "nobody")
#: Redis databases of the throwaway server (redis-server's default) and the one used.
REDIS_DATABASES = 16
REDIS_DB = 0
#: Seconds before Redis closes an idle client: 0, never (redis-server's default), since the
#: worker's broker connections may sit idle between tests.
REDIS_IDLE_TIMEOUT_S = 0


class ServerUnavailable(RuntimeError):
    """A throwaway server could not be started; the message says what is missing."""


def _version_key(path: Path) -> tuple[int, ...]:
    """``/usr/lib/postgresql/15/bin/pg_ctl`` -> (15,), for newest-first ordering."""
    return tuple(int(n) for n in re.findall(r"\d+", path.parent.parent.name)) or (0,)


def _pg_ctl_candidates() -> list[Path]:
    found: list[Path] = []
    pg_config = shutil.which("pg_config")
    if pg_config:
        try:
            bindir = subprocess.run([pg_config, "--bindir"], capture_output=True, text=True,
                                    check=True).stdout.strip()
            found.append(Path(bindir) / "pg_ctl")
        except (OSError, subprocess.CalledProcessError):
            pass
    found += sorted(Path("/usr/lib/postgresql").glob("*/bin/pg_ctl"), key=_version_key,
                    reverse=True)
    on_path = shutil.which("pg_ctl")
    if on_path:
        found.append(Path(on_path).resolve())
    unique: list[Path] = []
    for path in found:
        if path.is_file() and (path.parent / "postgres").is_file() and path not in unique:
            unique.append(path)
    return unique


def _has_postgis(pg_ctl: Path) -> bool:
    """Whether the server beside ``pg_ctl`` has PostGIS in its extension folder."""
    own_config = pg_ctl.parent / "pg_config"
    if not own_config.is_file():
        return False
    try:
        sharedir = subprocess.run([str(own_config), "--sharedir"], capture_output=True,
                                  text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return False
    return (Path(sharedir) / "extension" / "postgis.control").is_file()


def find_pg_ctl() -> Path:
    """The ``pg_ctl`` of the PostgreSQL server the tests start (see the module's docstring)."""
    chosen = os.environ.get("PAVETRACE_TEST_PG_CTL")
    if chosen:
        if not Path(chosen).is_file():
            raise ServerUnavailable(f"PAVETRACE_TEST_PG_CTL={chosen} is not a file.")
        return Path(chosen)
    candidates = _pg_ctl_candidates()
    if not candidates:
        raise ServerUnavailable(
            "No PostgreSQL server binaries (pg_ctl beside postgres) were found beside "
            "pg_config --bindir, in /usr/lib/postgresql/*/bin or on PATH: install them "
            "(Debian: postgresql, with postgresql-<version>-postgis-3) or set "
            "PAVETRACE_TEST_PG_CTL to a pg_ctl.")
    with_postgis = [c for c in candidates if _has_postgis(c)]
    return (with_postgis or candidates)[0]


def _unprivileged_user() -> pwd.struct_passwd | None:
    """The user that runs PostgreSQL when the tests run as root, else None."""
    if os.geteuid() != 0:
        return None
    for name in UNPRIVILEGED_USERS:
        try:
            return pwd.getpwnam(name)
        except KeyError:
            continue
    raise ServerUnavailable(
        "The tests run as root, which PostgreSQL refuses, and there is no user "
        f"{' or '.join(UNPRIVILEGED_USERS)} to run it as.")


def _free_port() -> int:
    return port_for.select_random(exclude_ports=STANDARD_PORTS)


class _Servers:
    """The run's servers, each started at most once (a failure is remembered and repeated)."""

    def __init__(self) -> None:
        self._folders: list[Path] = []
        self._executors: list = []
        self._pg_url: str | None = None
        self._redis_url: str | None = None
        self._failures: dict[str, str] = {}

    def _folder(self, prefix: str, owner: pwd.struct_passwd | None = None) -> Path:
        folder = Path(tempfile.mkdtemp(prefix=prefix))
        self._folders.append(folder)
        if owner is not None:
            os.chown(folder, owner.pw_uid, owner.pw_gid)
        return folder

    def _once(self, what: str, start) -> str:
        if what in self._failures:
            raise ServerUnavailable(self._failures[what])
        try:
            return start()
        except ServerUnavailable as exc:
            self._failures[what] = str(exc)
            raise
        except Exception as exc:
            self._failures[what] = f"The throwaway {what} did not start: {exc}"
            raise ServerUnavailable(self._failures[what]) from exc

    # -- PostgreSQL ------------------------------------------------------------------------

    def postgres_admin_url(self) -> str:
        if self._pg_url is None:
            self._pg_url = self._once("PostgreSQL", self._start_postgres)
        return self._pg_url

    def _start_postgres(self) -> str:
        from pytest_postgresql.executors import PostgreSQLExecutor

        pg_ctl = find_pg_ctl()
        runner = _unprivileged_user()
        folder = self._folder("pavetrace-test-pg-", owner=runner)
        executable = str(pg_ctl)
        if runner is not None:
            if shutil.which("runuser") is None:
                raise ServerUnavailable(
                    "The tests run as root, which PostgreSQL refuses, and runuser (util-linux) "
                    "is not there to run it as another user.")
            wrapper = folder / "pg_ctl"
            wrapper.write_text("#!/bin/sh\n"
                               f"exec runuser -u {shlex.quote(runner.pw_name)} -- "
                               f"{shlex.quote(str(pg_ctl))} \"$@\"\n")
            wrapper.chmod(0o755)
            executable = str(wrapper)
        port = _free_port()
        executor = PostgreSQLExecutor(
            executable=executable, host=HOST, port=port, datadir=str(folder / "data"),
            unixsocketdir=str(folder), logfile=str(folder / "postgresql.log"),
            startparams="-w", dbname=PG_MAINTENANCE_DB, timeout=START_TIMEOUT_S,
            user=PG_SUPERUSER, postgres_options=f"-c listen_addresses={HOST} {PG_NON_DURABLE}")
        self._executors.append(executor)
        try:
            executor.start()
        except Exception as exc:
            log = folder / "postgresql.log"
            tail = log.read_text(errors="replace")[-1500:] if log.is_file() else ""
            raise ServerUnavailable(
                f"The throwaway PostgreSQL ({pg_ctl}) did not start: {exc}\n{tail}") from exc
        admin = URL.create("postgresql+psycopg", username=PG_SUPERUSER, host=HOST, port=port,
                           database=PG_MAINTENANCE_DB)
        self._make_template(admin, pg_ctl)
        return admin.render_as_string(hide_password=False)

    @staticmethod
    def _make_template(admin: URL, pg_ctl: Path) -> None:
        engine = create_engine(admin, isolation_level="AUTOCOMMIT")
        try:
            with engine.connect() as conn:
                conn.execute(text(f'CREATE DATABASE "{PG_TEMPLATE_DB}"'))
        finally:
            engine.dispose()
        engine = create_engine(admin.set(database=PG_TEMPLATE_DB), isolation_level="AUTOCOMMIT")
        try:
            with engine.connect() as conn:
                conn.execute(text("CREATE EXTENSION postgis"))
        except Exception as exc:
            raise ServerUnavailable(
                f"PostGIS is not installed for the PostgreSQL server at {pg_ctl.parent} "
                f"(Debian: postgresql-<version>-postgis-3): {exc.__class__.__name__}") from exc
        finally:
            engine.dispose()

    # -- Redis -----------------------------------------------------------------------------

    def redis_url(self) -> str:
        if self._redis_url is None:
            self._redis_url = self._once("Redis", self._start_redis)
        return self._redis_url

    def _start_redis(self) -> str:
        from pytest_redis.executor import RedisExecutor

        executable = shutil.which("redis-server")
        if executable is None:
            raise ServerUnavailable(
                "redis-server is not on PATH: install it (Debian: redis-server; the tests "
                "start their own, no running service is needed).")
        port = _free_port()
        executor = RedisExecutor(
            executable=executable, databases=REDIS_DATABASES, redis_timeout=REDIS_IDLE_TIMEOUT_S,
            loglevel="notice", host=HOST, port=port, startup_timeout=START_TIMEOUT_S,
            datadir=self._folder("pavetrace-test-redis-"))
        self._executors.append(executor)
        executor.start()
        return f"redis://{HOST}:{port}/{REDIS_DB}"

    # -- the end of the run ----------------------------------------------------------------

    def stop(self) -> None:
        """Stop every server started and delete its folder (twice is harmless)."""
        while self._executors:
            executor = self._executors.pop()
            try:
                executor.stop()
            except Exception as exc:  # the folder goes all the same
                print(f"stopping {executor!r} failed: {exc}")
        while self._folders:
            shutil.rmtree(self._folders.pop(), ignore_errors=True)
        self._pg_url = self._redis_url = None
        self._failures.clear()


SERVERS = _Servers()
atexit.register(SERVERS.stop)
