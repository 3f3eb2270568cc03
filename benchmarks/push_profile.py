"""Where one Sensor Logger push message's time goes in the API process, in-process (no HTTP).

    python benchmarks/push_profile.py                 # SQLite file, 20 phones x 30 messages
    python benchmarks/push_profile.py --at-once 20    # 20 phones posting at the same time
    python benchmarks/push_profile.py --postgres URL  # a PostgreSQL database (migrated here)
    python benchmarks/push_profile.py --cprofile 25   # also the 25 heaviest functions

The app (``app.main.create_app``, its lifespan run, the embedded worker off so that only the
route is measured) is called as an ASGI application with the messages of
``benchmarks/api.py``'s simulated drive, one after the other (or ``--at-once`` together, so
that the push threads store them in batches). It prints the wall and CPU time per message
and how it splits: the statements of the common case on their DBAPI cursor
(``app.push.repository.FastLane``), those of the slow path (SQLAlchemy's cursor events) and
the commits, reading the message (``app.push.service.read_message``: the JSON, its checks,
the columns), and the rest (the HTTP framework, the hand-off to the push thread, the slow
path's ORM). HTTP itself (uvicorn's parser, the client) is not in it:
``benchmarks/api.py --push`` measures the whole.
"""

from __future__ import annotations

import argparse
import asyncio
import cProfile
import pstats
import re
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sqlalchemy import event  # noqa: E402

from benchmarks.api import push_drive  # noqa: E402


def _kind(statement: str) -> str:
    s = " ".join(statement.split())[:200].upper()
    m = re.match(r"(SELECT|INSERT INTO|UPDATE|DELETE FROM|SAVEPOINT|RELEASE SAVEPOINT|"
                 r"ROLLBACK TO SAVEPOINT|BEGIN|WITH)\s*(\w+)?", s)
    if not m:
        return s[:40]
    verb, table = m.group(1), m.group(2) or ""
    if verb == "SELECT":
        table = re.search(r"FROM (\w+)", s).group(1) if " FROM " in s else ""
    if "SAVEPOINT" in verb:
        table = ""
    return f"{verb} {table.lower()}".strip()


async def _post(app, path: str, body: bytes) -> tuple[int, bytes]:
    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1",
             "method": "POST", "scheme": "http", "path": path, "raw_path": path.encode(),
             "query_string": b"", "root_path": "",
             "headers": [(b"host", b"bench"), (b"content-type", b"application/json"),
                         (b"content-length", str(len(body)).encode())],
             "client": ("127.0.0.1", 1), "server": ("bench", 80)}
    sent = False
    out: dict = {"body": b""}

    async def receive():
        nonlocal sent
        if not sent:
            sent = True
            return {"type": "http.request", "body": body, "more_body": False}
        await asyncio.sleep(3600)
        return {"type": "http.disconnect"}

    async def send(message):
        if message["type"] == "http.response.start":
            out["status"] = message["status"]
        elif message["type"] == "http.response.body":
            out["body"] += message.get("body", b"")

    await app(scope, receive, send)
    return out["status"], out["body"]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--phones", type=int, default=20)
    p.add_argument("--seconds", type=float, default=30.0)
    p.add_argument("--postgres", help="a PostgreSQL URL (its database is migrated)")
    p.add_argument("--at-once", type=int, default=1,
                   help="phones posting at the same time (their messages are then stored "
                   "in batches: the batch sizes are printed)")
    p.add_argument("--cprofile", type=int, default=0,
                   help="print the N heaviest functions (the route's thread hand-off is then "
                   "made a direct call, so that the profile sees what the thread does)")
    args = p.parse_args()

    import os

    tmp = tempfile.mkdtemp()
    url = args.postgres or f"sqlite:///{tmp}/profile.sqlite3"
    os.environ.update(PAVETRACE_DATABASE_URL=url, PAVETRACE_REGISTRATION_RATE_LIMIT="",
                      PAVETRACE_UPLOAD_RATE_LIMIT="", PAVETRACE_PUSH_QUIET_S="3600",
                      PAVETRACE_SWEEP_INTERVAL_S="3600")
    os.environ.pop("PAVETRACE_BROKER_URL", None)
    from fastapi.testclient import TestClient

    from app.core.config import get_settings
    from app.main import create_app
    from app.run import migrate

    migrate(url=url)
    get_settings.cache_clear() if hasattr(get_settings, "cache_clear") else None
    _, templates = push_drive(args.seconds)
    app = create_app()
    with TestClient(app) as client:  # runs the lifespan (the runtime), registers the phones
        paths = []
        for k in range(args.phones):
            token = client.post("/v1/devices", json={"label": f"p{k}"}).json()["token"]
            paths.append(client.post("/v1/devices/me/push-url", headers={
                "Authorization": f"Bearer {token}"}).json()["path"])
        engine = app.state.runtime.engine
        sql: dict[str, list[float]] = defaultdict(list)
        started: dict[int, float] = {}

        @event.listens_for(engine, "before_cursor_execute")
        def _before(conn, cursor, statement, params, context, executemany):
            started[id(cursor)] = time.perf_counter()

        @event.listens_for(engine, "after_cursor_execute")
        def _after(conn, cursor, statement, params, context, executemany):
            sql[_kind(statement)].append(time.perf_counter() - started.pop(id(cursor)))

        commits: list[float] = []
        original_commit = engine.dialect.do_commit

        def timed_commit(dbapi_connection):
            t = time.perf_counter()
            original_commit(dbapi_connection)
            commits.append(time.perf_counter() - t)

        engine.dialect.do_commit = timed_commit

        # the common case's statements, on the lane's DBAPI cursor (no SQLAlchemy events)
        import app.push.repository as push_repository
        import app.push.service as push_service

        lane = push_repository.FastLane
        originals = {name: getattr(lane, name) for name in ("__init__", "_run", "commit")}

        def timed(key, f):
            def wrapper(*a, **kw):
                t = time.perf_counter()
                try:
                    return f(*a, **kw)
                finally:
                    sql[key(*a)].append(time.perf_counter() - t)
            return wrapper

        lane.__init__ = timed(lambda *a: "lane: pool checkout and BEGIN", originals["__init__"])
        lane._run = timed(lambda self, name, values: f"lane: {name}", originals["_run"])
        lane.commit = timed(lambda *a: "lane: COMMIT", originals["commit"])
        batches: list[int] = []
        real_batch = push_service.push_batch

        def counted_batch(**kw):
            batches.append(len(kw["messages"]))
            return real_batch(**kw)

        push_service.push_batch = counted_batch
        real_read = push_service.read_message
        push_service.read_message = timed(lambda *a: "read", real_read)
        bodies = [[t.replace("@@SESSION@@", f"profile-{k}").encode() for t in templates]
                  for k in range(args.phones)]

        async def one(k: int, i: int) -> None:
            status, text = await _post(app, paths[k], bodies[k][i])
            if status != 200:
                raise RuntimeError(f"{status} {text[:200]!r}")

        async def push_all() -> int:
            n = 0
            for i in range(len(templates)):
                for k0 in range(0, args.phones, args.at_once):
                    ks = range(k0, min(args.phones, k0 + args.at_once))
                    await asyncio.gather(*(one(k, i) for k in ks))
                    n += len(ks)
            return n

        profiler = cProfile.Profile() if args.cprofile else None
        if profiler:  # the push thread's work inline, so that the profile sees it
            import app.push.endpoints as push_endpoints
            from app.push.writer import PushWriter

            inline = object.__new__(PushWriter)
            inline.runtime = app.state.runtime

            class Inline:
                async def store(self, secret, body, encoding):
                    answer = inline._store([(secret, body, encoding, None, None)])[0]
                    if isinstance(answer, Exception):
                        raise answer
                    return answer

            push_endpoints.writer_of = lambda runtime: Inline()
        t0, cpu0 = time.perf_counter(), time.process_time()
        if profiler:
            profiler.enable()
        n = asyncio.run(push_all())
        if profiler:
            profiler.disable()
        wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
        engine.dialect.do_commit = original_commit
        for name, f in originals.items():
            setattr(lane, name, f)
        push_service.push_batch, push_service.read_message = real_batch, real_read
        reading = sql.pop("read", [])  # read_message: a row of its own

    backend = "PostgreSQL" if args.postgres else "SQLite"
    print(f"{n} messages ({args.phones} phones x {len(templates)}), {backend}, in-process: "
          f"{1000 * wall / n:.2f} ms a message ({n / wall:.0f} a second, one thread), "
          f"{1000 * cpu / n:.2f} ms of CPU (what other work on the machine does not inflate)\n")
    print("| part | ms a message | calls a message |")
    print("|---|---|---|")
    accounted = 0.0
    for kind, times in sorted(sql.items(), key=lambda kv: -sum(kv[1])):
        accounted += sum(times)
        print(f"| SQL {kind} | {1000 * sum(times) / n:.3f} | {len(times) / n:.2f} |")
    accounted += sum(commits)
    print(f"| COMMIT | {1000 * sum(commits) / n:.3f} | {len(commits) / n:.2f} |")
    accounted += sum(reading)
    print(f"| reading the message (JSON, checks, columns) | {1000 * sum(reading) / n:.3f} "
          f"| {len(reading) / n:.2f} |")
    print(f"| the rest (HTTP framework, hand-off, the slow path's ORM) | "
          f"{1000 * (wall - accounted) / n:.3f} | |")
    print(f"| total | {1000 * wall / n:.3f} | |")
    if batches:
        print(f"\nBatches: {len(batches)}, {n / len(batches):.1f} messages each on average, "
              f"{max(batches)} at most")
    if profiler:
        print()
        stats = pstats.Stats(profiler)
        stats.sort_stats("cumulative").print_stats(args.cprofile)
        stats.sort_stats("tottime").print_stats(args.cprofile)


if __name__ == "__main__":
    main()
