"""Benchmark of the web service: uploads per second, upload-to-done time, bounding-box latency.

    python benchmarks/api.py                 # SQLite (embedded) and PostgreSQL + Redis
    python benchmarks/api.py --backend sqlite --anomalies 100000
    python benchmarks/api.py --bbox-only     # only the bbox latency of both layers

For each backend it starts the real server (``python -m app.cli serve``) on a fresh
database, and measures

1. the time from upload to ``done`` of a one-minute trip, one at a time, with one
   worker (the embedded thread, or one ``pavetrace worker`` process);
2. the latency (median, 95th percentile) of ``GET /v1/anomalies?bbox=...`` for a city
   block (200 m x 200 m) and a whole city (20 km x 20 km) over 10^6 anomalies inserted
   directly into the database (uniform over 200 km x 200 km, about 25 per km^2, each a
   segment of 0.8 m); with ``--bbox-only`` that alone, and the same for
   ``GET /v1/roughness?bbox=...`` over 10^5 stretches of 100 m;
3. uploads of one-minute trips accepted (202) per second with 1, 8 and 32 concurrent
   clients (on PostgreSQL with no worker running, so that only the API is measured;
   on SQLite the embedded worker keeps processing in the same process, as it would).

With ``--push`` it measures Sensor Logger's HTTP Push instead (``app/push/``), on one API
process: ``--phones`` simulated phones (100) each pushing a drive of ``--push-seconds``
(30) as the app does, one message a second of 100 Hz readings (accelerometer, gravity,
total acceleration and gyroscope at 100 Hz, location at 1 Hz), all at once and as fast as
the service answers, which gives the messages accepted per second and their latency; then
the time from each session's last message to its trip being done (``--push-quiet``, 10 s,
is the quiet period the server runs with, included in that time; one worker).

PostgreSQL and Redis are found at ``PAVETRACE_TEST_POSTGRES_URL`` and
``PAVETRACE_TEST_REDIS_URL`` (default: the machine's own, on 5432 and 6379; the
benchmark creates and drops databases there), or, with ``--start-servers``, started for the
run as the test suite starts its own (``tests/service/servers.py``: a throwaway PostgreSQL
with PostGIS and a Redis on free ports, deleted at the end; that PostgreSQL runs with fsync
off, as the tests' does). Prints one table.
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from datetime import UTC, datetime
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.importers.native import from_recording  # noqa: E402
from app.run import migrate  # noqa: E402

PG_ADMIN_URL = os.environ.get(
    "PAVETRACE_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@localhost:5432/postgres")
REDIS_URL = os.environ.get("PAVETRACE_TEST_REDIS_URL", "redis://localhost:6379/12")
def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


#: The servers' port: PAVETRACE_BENCH_PORT, else a free one (another server may hold 8765).
PORT = int(os.environ.get("PAVETRACE_BENCH_PORT", "0")) or _free_port()
CENTRE = (45.07, 7.68)  # lat, lon of the synthetic anomalies' region
M_PER_DEG = 111_195.0


def machine() -> str:
    model = "unknown CPU"
    try:
        for line in subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines():
            if line.startswith("Model name:"):
                model = line.split(":", 1)[1].strip()
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} cores, Python {platform.python_version()}"


def one_minute_trip():
    """A simulated one-minute trip (100 Hz, GPS at 1 Hz) as the project's JSON."""
    from app.simulator.halfcar import random_car
    from app.simulator.road import make_road
    from app.simulator.trip import simulate_trip

    road = make_road(5, length_m=380.0, n_bumps=2, n_potholes=1, margin_m=100.0)
    sim = simulate_trip(road, random_car(np.random.default_rng(5)), seed=5,
                        cruise_speed_mps=8.0)
    return sim.recording, from_recording(sim.recording, client_trip_id="@@ID@@",
                                         vehicle_id="bench-car")


class Server:
    def __init__(self, env: dict, workers: int, log_path: Path) -> None:
        self.log = open(log_path, "w")  # noqa: SIM115
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--port", str(PORT), "--workers",
             str(workers)], cwd=ROOT, env=env, stdout=self.log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                break
            try:
                if httpx.get(f"http://127.0.0.1:{PORT}/healthz", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                time.sleep(0.3)
        raise RuntimeError(f"the server did not start; see {log_path}")

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(30)
        self.log.close()


class Worker:
    def __init__(self, env: dict, log_path: Path) -> None:
        self.log = open(log_path, "w")  # noqa: SIM115
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "worker", "--concurrency", "1"], cwd=ROOT, env=env,
            stdout=self.log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 60
        while "ready." not in log_path.read_text():
            if time.monotonic() > deadline or self.proc.poll() is not None:
                raise RuntimeError(f"the worker did not start; see {log_path}")
            time.sleep(0.3)

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(60)
        self.log.close()


def register(client: httpx.Client) -> dict:
    token = client.post("/v1/devices", json={"label": "bench"}).json()["token"]
    return {"Authorization": f"Bearer {token}", "Content-Type": "application/json",
            "Content-Encoding": "gzip"}


def bodies(template: str, prefix: str, n: int) -> list[bytes]:
    return [gzip.compress(template.replace("@@ID@@", f"{prefix}-{i}").encode(), 6)
            for i in range(n)]


def upload_to_done(base: str, template: str, n: int) -> list[float]:
    out = []
    with httpx.Client(base_url=base, timeout=120) as c:
        headers = register(c)
        auth = {"Authorization": headers["Authorization"]}
        for body in bodies(template, "latency", n):
            t0 = time.perf_counter()
            r = c.post("/v1/trips", content=body, headers=headers)
            assert r.status_code == 202, r.text
            trip_id = r.json()["trip_id"]
            while True:
                r = c.get(f"/v1/trips/{trip_id}", headers=auth)
                if r.status_code != 200:
                    raise RuntimeError(f"GET /v1/trips/{trip_id}: {r.status_code} {r.text}")
                status = r.json()["status"]
                if status in ("done", "failed"):
                    break
                time.sleep(0.02)
            assert status == "done", status
            out.append(time.perf_counter() - t0)
    return out


def upload_rate(base: str, template: str, clients: int, per_client: int) -> float:
    work = [bodies(template, f"c{clients}-{k}", per_client) for k in range(clients)]
    heads = []
    with httpx.Client(base_url=base, timeout=120) as c:
        heads = [register(c) for _ in range(clients)]
    barrier = threading.Barrier(clients + 1)
    errors = []

    def run(k: int) -> None:
        with httpx.Client(base_url=base, timeout=120) as c:
            barrier.wait()
            for body in work[k]:
                r = c.post("/v1/trips", content=body, headers=heads[k])
                if r.status_code != 202:
                    errors.append(r.status_code)

    with ThreadPoolExecutor(clients) as pool:
        futures = [pool.submit(run, k) for k in range(clients)]
        barrier.wait()
        t0 = time.perf_counter()
        for f in futures:
            f.result()
        elapsed = time.perf_counter() - t0
    if errors:
        raise RuntimeError(f"{len(errors)} uploads failed: {sorted(set(errors))}")
    return clients * per_client / elapsed


def _segments(rng, lat, lon, length_m):
    """Start and end (lat, lon) of segments of ``length_m`` centred on (lat, lon), along
    random headings."""
    heading = rng.uniform(0, 2 * np.pi, lat.size)
    dn = 0.5 * length_m * np.cos(heading) / M_PER_DEG
    de = 0.5 * length_m * np.sin(heading) / (M_PER_DEG * np.cos(np.radians(CENTRE[0])))
    return lat - dn, lon - de, lat + dn, lon + de, np.degrees(heading)


def push_drive(seconds: float):
    """A simulated drive of about ``seconds`` as the app's push messages (Android: its
    accelerometer, gravity, total acceleration and gyroscope at 100 Hz, location at 1 Hz),
    each serialized with a placeholder for the session id."""
    from app.simulator.halfcar import random_car
    from app.simulator.phone import GyroscopeModel
    from app.simulator.push import sensorlogger_push_messages
    from app.simulator.road import make_road
    from app.simulator.trip import simulate_trip

    length = max(200.0, 8.0 * seconds)  # 8 m/s, with room for three features
    road = make_road(5, length_m=length, n_bumps=2, n_potholes=1, margin_m=length / 5)
    sim = simulate_trip(road, random_car(np.random.default_rng(5)), seed=5,
                        cruise_speed_mps=8.0, gyroscope=GyroscopeModel(rate_hz=100.0))
    messages = sensorlogger_push_messages(sim.recording, session_id="@@SESSION@@")
    return sim.recording, [json.dumps(m) for m in messages]


def cpu_s(pid: int) -> float:
    """The CPU time (user and system, s) a process has used so far (Linux' /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class RawPoster:
    """One phone's keep-alive HTTP/1.1 connection, POSTing prepared JSON bodies on asyncio's
    streams: the load generator shares the CPU with the server, and httpx's AsyncClient took
    more of it per message than the server did (5 ms against 4 ms, measured here), so that
    the benchmark measured its client. This takes a fraction of a millisecond."""

    def __init__(self, host: str, port: int) -> None:
        self.host, self.port = host, port
        self.reader = self.writer = None

    async def post(self, path: str, body: bytes) -> tuple[int, bytes]:
        import asyncio

        if self.writer is None:
            self.reader, self.writer = await asyncio.open_connection(self.host, self.port)
        try:
            self.writer.write(f"POST {path} HTTP/1.1\r\nHost: {self.host}:{self.port}\r\n"
                              f"Content-Type: application/json\r\n"
                              f"Content-Length: {len(body)}\r\n\r\n".encode() + body)
            await self.writer.drain()
            head = (await self.reader.readuntil(b"\r\n\r\n")).decode("latin-1")
            lines = head.split("\r\n")
            status = int(lines[0].split(" ", 2)[1])
            fields = dict(line.split(":", 1) for line in lines[1:] if ":" in line)
            fields = {k.strip().lower(): v.strip() for k, v in fields.items()}
            data = await self.reader.readexactly(int(fields.get("content-length", "0")))
        except (OSError, asyncio.IncompleteReadError, ValueError) as exc:
            self.close()
            raise ConnectionError(f"push connection: {exc!r}") from exc
        if fields.get("connection", "").lower() == "close":
            self.close()
        return status, data

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
        self.reader = self.writer = None


def push_phones(base: str, templates: list[str], phones: int, server_pid: int | None = None
                ) -> dict:
    """``phones`` phones push their sessions at once, each as fast as it is answered (as a
    phone whose batches queued up behind a tunnel would); then each session's time from its
    last message to its trip being done. With ``server_pid``, also the CPU time the server
    and this load generator spent on a message while pushing."""
    import asyncio

    async def run() -> dict:
        limits = httpx.Limits(max_connections=phones, max_keepalive_connections=phones)
        async with httpx.AsyncClient(base_url=base, timeout=120, limits=limits) as c:
            paths, heads = [], []
            for k in range(phones):
                r = await c.post("/v1/devices", json={"label": f"pusher {k}"})
                head = {"Authorization": f"Bearer {r.json()['token']}"}
                r = await c.post("/v1/devices/me/push-url", headers=head)
                paths.append(r.json()["path"])
                heads.append(head)
            latencies: list[float] = []
            resent: list[int] = []
            parts: list[int] = []  # trips each session made (more than one: it fell quiet)
            failed: list[str] = []
            last: dict[int, tuple[float, str]] = {}

            url = httpx.URL(base)
            encoded = [t.encode() for t in templates]

            async def phone(k: int) -> None:
                trip = ""
                trips = set()
                poster = RawPoster(url.host, url.port)
                session = f"bench-{k}".encode()
                await start.wait()
                for template in encoded:
                    body = template.replace(b"@@SESSION@@", session)
                    t0 = time.perf_counter()
                    for attempt in range(3):  # a connection the server closed: sent again
                        try:
                            status, answer = await poster.post(paths[k], body)
                            break
                        except ConnectionError:
                            if attempt == 2:
                                raise
                            resent.append(k)
                    latencies.append(time.perf_counter() - t0)
                    if status != 200:
                        raise RuntimeError(f"push: {status} {answer[:200]!r}")
                    trip = json.loads(answer)["trip_id"]
                    trips.add(trip)
                last[k] = (time.perf_counter(), trip)
                parts.append(len(trips))
                poster.close()

            start = asyncio.Event()
            tasks = [asyncio.ensure_future(phone(k)) for k in range(phones)]
            t0 = time.perf_counter()
            cpu0 = (time.process_time(), cpu_s(server_pid) if server_pid else 0.0)
            start.set()
            await asyncio.gather(*tasks)
            elapsed = time.perf_counter() - t0
            cpu = (time.process_time() - cpu0[0],
                   cpu_s(server_pid) - cpu0[1] if server_pid else float("nan"))
            done: dict[int, float] = {}
            deadline = time.perf_counter() + 1800
            while len(done) < phones and time.perf_counter() < deadline:
                for k in range(phones):
                    if k in done:
                        continue
                    r = await c.get(f"/v1/trips/{last[k][1]}", headers=heads[k])
                    status = r.json()["status"]
                    if status in ("done", "failed"):
                        if status != "done":
                            failed.append(r.json()["error"])
                        done[k] = time.perf_counter() - last[k][0]
                await asyncio.sleep(0.5)
        ms = np.array(latencies) * 1000
        to_done = np.array(list(done.values()))
        if failed:
            print(f"{len(failed)} last trips failed: {sorted(set(failed))}", file=sys.stderr)
        return {"messages": len(latencies), "resent": len(resent),
                "trips": sum(parts), "failed": len(failed),
                "rate": len(latencies) / elapsed,
                "cpu_ms": (1000 * cpu[1] / len(latencies), 1000 * cpu[0] / len(latencies)),
                "latency_ms": (float(np.median(ms)), float(np.percentile(ms, 95))),
                "to_done_s": (float(np.min(to_done)), float(np.median(to_done)),
                              float(np.max(to_done)))}

    try:  # the load generator's loop: uvloop's where installed (less of the shared CPU)
        import uvloop
        loop_factory = uvloop.new_event_loop
    except ImportError:
        loop_factory = None
    with asyncio.Runner(loop_factory=loop_factory) as runner:
        return runner.run(run())


def run_push(kind: str, args, templates: list[str], tmp: Path, logs: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PAVETRACE_REGISTRATION_RATE_LIMIT": "",
           "PAVETRACE_UPLOAD_RATE_LIMIT": "", "PAVETRACE_PUSH_QUIET_S": str(args.push_quiet)}
    if kind == "sqlite":
        url = f"sqlite:///{tmp / 'push.sqlite3'}"
        env.update(PAVETRACE_DATABASE_URL=url)
        env.pop("PAVETRACE_BROKER_URL", None)
    else:
        import redis

        redis.Redis.from_url(REDIS_URL).flushdb()
        url = fresh_postgres("pavetrace_bench_push")
        env.update(PAVETRACE_DATABASE_URL=url, PAVETRACE_BROKER_URL=REDIS_URL)
    migrate(url=url)
    server = Server(env, 1, logs / f"{kind}-push-server.log")
    try:
        worker = Worker(env, logs / f"{kind}-push-worker.log") if kind == "postgres" else None
        try:
            push_phones(f"http://127.0.0.1:{PORT}", templates, 2)  # warm up
            out = push_phones(f"http://127.0.0.1:{PORT}", templates, args.phones,
                              server.proc.pid)
        finally:
            if worker:
                worker.stop()
    finally:
        server.stop()
        if kind == "postgres":
            drop_postgres("pavetrace_bench_push")
    return {"backend": kind, **out}


def push_main(args) -> None:
    rec, templates = push_drive(args.push_seconds)
    logs = Path(tempfile.gettempdir()) / "pavetrace-bench"
    logs.mkdir(exist_ok=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for kind in (["sqlite", "postgres"] if args.backend == "both" else [args.backend]):
            print(f"pushing on {kind} (logs in {logs}) ...", file=sys.stderr, flush=True)
            rows.append(run_push(kind, args, templates, Path(tmp), logs))
            print(rows[-1], file=sys.stderr, flush=True)
    size = np.mean([len(t) for t in templates])
    print(f"\nMachine: {machine()}")
    print(f"{args.phones} phones at once, each a {rec.duration_s:.0f} s drive in {len(templates)} "
          f"messages (1 s of 100 Hz readings, {size / 1e3:.0f} kB of JSON each); one API "
          f"process; quiet period {args.push_quiet:g} s, sweep every 5 s, one worker\n")
    names = {"sqlite": "SQLite, embedded worker", "postgres": "PostgreSQL+PostGIS, Redis"}
    print("| backend | messages (sent again) | accepted/s | latency median / p95 "
          "| CPU a message: API / load generator "
          "| trips (last ones failed) | last message to done: min / median / max |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        lat, done, cpu = r["latency_ms"], r["to_done_s"], r["cpu_ms"]
        print(f"| {names[r['backend']]} | {r['messages']} ({r['resent']}) | {r['rate']:.0f} "
              f"| {lat[0]:.0f} ms / {lat[1]:.0f} ms | {cpu[0]:.2f} ms / {cpu[1]:.2f} ms "
              f"| {r['trips']} ({r['failed']}) "
              f"| {done[0]:.1f} s / {done[1]:.1f} s / {done[2]:.1f} s |")


def insert_anomalies(url: str, n: int, seed: int = 1) -> None:
    """Insert ``n`` anomalies uniformly over 200 km x 200 km around CENTRE, directly: segments
    of 0.8 m along random headings."""
    from app.anomalies.models import Anomaly
    from app.core.db import make_engine

    rng = np.random.default_rng(seed)
    half = 100_000.0
    lat = CENTRE[0] + rng.uniform(-half, half, n) / M_PER_DEG
    lon = CENTRE[1] + rng.uniform(-half, half, n) / (M_PER_DEG * np.cos(np.radians(CENTRE[0])))
    slat, slon, elat, elon, heading = _segments(rng, lat, lon, 0.8)
    kind = np.where(rng.random(n) < 0.5, "speed_bump", "pothole")
    height = np.where(kind == "speed_bump", 1, -1) * rng.uniform(0.02, 0.1, n)
    obs = rng.integers(1, 20, n)
    now = datetime.now(UTC)
    engine = make_engine(url)
    cols = ("type", "lat", "lon", "start_lat", "start_lon", "end_lat", "end_lon", "heading_deg",
            "accuracy_m", "detection_accuracy_m", "height_m", "length_m", "confidence",
            "observations", "devices", "first_seen", "last_seen", "updated_at")

    def values(i: int) -> tuple:
        return (str(kind[i]), float(lat[i]), float(lon[i]), float(slat[i]), float(slon[i]),
                float(elat[i]), float(elon[i]), float(heading[i]), 3.0, 5.0, float(height[i]),
                0.8, 0.9, int(obs[i]), max(1, int(obs[i]) // 2), now, now, now)

    _insert(engine, url, "anomalies", Anomaly, cols, values, n)
    engine.dispose()


def insert_stretches(url: str, n: int, seed: int = 3) -> None:
    """Insert ``n`` roughness stretches of 100 m uniformly over the same region, directly."""
    from app.core.db import make_engine
    from app.roughness.models import RoughnessStretch

    rng = np.random.default_rng(seed)
    half = 100_000.0
    lat = CENTRE[0] + rng.uniform(-half, half, n) / M_PER_DEG
    lon = CENTRE[1] + rng.uniform(-half, half, n) / (M_PER_DEG * np.cos(np.radians(CENTRE[0])))
    slat, slon, elat, elon, heading = _segments(rng, lat, lon, 100.0)
    iri = rng.uniform(1.0, 8.0, n)
    obs = rng.integers(1, 20, n)
    now = datetime.now(UTC)
    engine = make_engine(url)
    cols = ("lat", "lon", "start_lat", "start_lon", "end_lat", "end_lon", "heading_deg",
            "length_m", "iri_m_per_km", "spread_m_per_km", "observations", "devices",
            "first_seen", "last_seen", "updated_at")

    def values(i: int) -> tuple:
        return (float(lat[i]), float(lon[i]), float(slat[i]), float(slon[i]), float(elat[i]),
                float(elon[i]), float(heading[i]), 100.0, float(iri[i]), 0.4, int(obs[i]),
                max(1, int(obs[i]) // 2), now, now, now)

    _insert(engine, url, "roughness_stretches", RoughnessStretch, cols, values, n)
    engine.dispose()


def _insert(engine, url: str, table: str, model, cols: tuple, values, n: int) -> None:
    """Rows ``values(i)`` for i < n into ``table``: COPY on PostgreSQL, batches on SQLite."""
    from sqlalchemy import insert

    if url.startswith("postgresql"):
        raw = engine.raw_connection()
        try:
            cur = raw.cursor()
            with cur.copy(f"COPY {table} ({', '.join(cols)}) FROM STDIN") as copy:
                for i in range(n):
                    copy.write_row(values(i))
            cur.execute(f"ANALYZE {table}")
            raw.commit()
        finally:
            raw.close()
    else:
        with engine.begin() as conn:
            step = 50_000
            for i0 in range(0, n, step):
                conn.execute(insert(model), [dict(zip(cols, values(i), strict=True))
                                             for i in range(i0, min(n, i0 + step))])
            conn.exec_driver_sql("ANALYZE")


def bbox_latency(base: str, size_m: float, n: int, seed: int = 2, path: str = "/v1/anomalies"
                 ) -> tuple[float, float, float]:
    rng = np.random.default_rng(seed)
    coslat = np.cos(np.radians(CENTRE[0]))
    times, matched = [], []
    with httpx.Client(base_url=base, timeout=60) as c:
        for _ in range(n):
            # anywhere inside the populated region
            dn, de = rng.uniform(-90_000 + size_m / 2, 90_000 - size_m / 2, 2)
            lat = CENTRE[0] + dn / M_PER_DEG
            lon = CENTRE[1] + de / (M_PER_DEG * coslat)
            h_lat = size_m / 2 / M_PER_DEG
            h_lon = size_m / 2 / (M_PER_DEG * coslat)
            bbox = f"{lon - h_lon:.6f},{lat - h_lat:.6f},{lon + h_lon:.6f},{lat + h_lat:.6f}"
            t0 = time.perf_counter()
            r = c.get(path, params={"bbox": bbox})
            times.append(time.perf_counter() - t0)
            assert r.status_code == 200, r.text
            matched.append(r.json()["numberMatched"])
    ms = np.array(times) * 1000
    return float(np.median(ms)), float(np.percentile(ms, 95)), float(np.mean(matched))


def cluster(url: str) -> None:
    """Rewrite the anomalies in the order of their GiST index (the maintenance step)."""
    from sqlalchemy import create_engine, text

    engine = create_engine(url, isolation_level="AUTOCOMMIT")
    with engine.connect() as conn:
        conn.execute(text("CLUSTER anomalies USING ix_anomalies_geom"))
        conn.execute(text("ANALYZE anomalies"))
    engine.dispose()


def fresh_postgres(name: str) -> str:
    from sqlalchemy import create_engine, text
    from sqlalchemy.engine import make_url

    admin = create_engine(PG_ADMIN_URL, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        conn.execute(text(f'CREATE DATABASE "{name}"'))
    admin.dispose()
    return make_url(PG_ADMIN_URL).set(database=name).render_as_string(hide_password=False)


def drop_postgres(name: str) -> None:
    from sqlalchemy import create_engine, text

    admin = create_engine(PG_ADMIN_URL, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
    admin.dispose()


def run_backend(kind: str, args, template: str, tmp: Path, logs: Path) -> dict:
    # no rate limits: one client registers dozens of devices and uploads hundreds of trips
    # a minute from each, which is the load measured here
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PAVETRACE_REGISTRATION_RATE_LIMIT": "",
           "PAVETRACE_UPLOAD_RATE_LIMIT": ""}
    if kind == "sqlite":
        url = f"sqlite:///{tmp / 'bench.sqlite3'}"
        env.update(PAVETRACE_DATABASE_URL=url)
        env.pop("PAVETRACE_BROKER_URL", None)
        api_workers = 1
    else:
        import redis

        redis.Redis.from_url(REDIS_URL).flushdb()
        url = fresh_postgres("pavetrace_bench")
        env.update(PAVETRACE_DATABASE_URL=url, PAVETRACE_BROKER_URL=REDIS_URL)
        api_workers = 2
    migrate(url=url)
    base = f"http://127.0.0.1:{PORT}"
    out: dict = {"backend": kind, "api_processes": api_workers}
    server = Server(env, api_workers, logs / f"{kind}-server.log")
    try:
        worker = Worker(env, logs / f"{kind}-worker.log") if kind == "postgres" else None
        try:
            upload_to_done(base, template, 2)  # warm up (imports, caches)
            lat = upload_to_done(base, template, args.latency_trips)
        finally:
            if worker:
                worker.stop()
        out["done_median_s"], out["done_p95_s"] = np.median(lat), np.percentile(lat, 95)
        # the queries before the upload test: on SQLite the embedded worker would still be
        # working through the uploads' backlog
        t0 = time.perf_counter()
        insert_anomalies(url, args.anomalies)
        out["insert_s"] = time.perf_counter() - t0
        for name, size in (("block", 200.0), ("city", 20_000.0)):
            bbox_latency(base, size, 5)  # warm up
            out[name] = bbox_latency(base, size, args.queries)
        if kind == "postgres":
            # inserted in random order, a city's anomalies lie on as many table pages as
            # there are anomalies; CLUSTER puts neighbours on the same pages
            t0 = time.perf_counter()
            cluster(url)
            out["cluster_s"] = time.perf_counter() - t0
            for name, size in (("block", 200.0), ("city", 20_000.0)):
                bbox_latency(base, size, 5)
                out[f"{name}_clustered"] = bbox_latency(base, size, args.queries)
        for clients in (1, 8, 32):
            per_client = max(4, args.uploads // clients)
            out[f"rate_{clients}"] = upload_rate(base, template, clients, per_client)
    finally:
        server.stop()
        if kind == "postgres":
            drop_postgres("pavetrace_bench")
    return out


def bbox_only(kind: str, args, tmp: Path, logs: Path) -> dict:
    """Only the bounding-box latencies, of the anomalies and of the roughness layer, over
    ``args.anomalies`` anomalies and ``args.stretches`` stretches (no uploads, no worker)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("PAVETRACE_BROKER_URL", None)
    name = f"pavetrace_bench_bbox_{os.getpid()}"
    url = f"sqlite:///{tmp / 'bbox.sqlite3'}" if kind == "sqlite" else fresh_postgres(name)
    env.update(PAVETRACE_DATABASE_URL=url)
    migrate(url=url)
    out: dict = {"backend": kind}
    try:
        t0 = time.perf_counter()
        insert_anomalies(url, args.anomalies)
        insert_stretches(url, args.stretches)
        out["insert_s"] = time.perf_counter() - t0
        server = Server(env, 1, logs / f"{kind}-bbox-server.log")
        try:
            for layer in ("anomalies", "roughness"):
                for size_name, size in (("block", 200.0), ("city", 20_000.0)):
                    bbox_latency(base_url(), size, 5, path=f"/v1/{layer}")  # warm up
                    out[f"{layer}_{size_name}"] = bbox_latency(base_url(), size, args.queries,
                                                               path=f"/v1/{layer}")
        finally:
            server.stop()
    finally:
        if kind == "postgres":
            drop_postgres(name)
    return out


def base_url() -> str:
    return f"http://127.0.0.1:{PORT}"


def merge_radius_study(n_cars: int = 4, trips_per_car: int = 4) -> None:
    """How far apart two trips place the same feature, against their GPS accuracies: the
    measurement behind the merge radius 2 sqrt(acc_a^2 + acc_b^2) (clipped to 5..25 m)."""
    import itertools

    from app.anomalies.geo import distance_m
    from app.core.config import Settings
    from app.engine import process_recording
    from app.simulator.halfcar import random_car
    from app.simulator.road import feature_positions, make_road
    from app.simulator.trip import simulate_trip

    settings = Settings()
    road = make_road(11, length_m=1000.0, n_bumps=3, n_potholes=2, margin_m=240.0,
                     bump_length_m=(0.5, 1.0), bump_height_m=(0.05, 0.09),
                     pothole_depth_m=(0.04, 0.07), pothole_length_m=(0.6, 1.2))
    truth = feature_positions(road)
    seen: dict[int, list] = {i: [] for i in range(len(truth))}
    errors, unmatched = [], 0
    for k in range(n_cars):
        car = random_car(np.random.default_rng(100 + k))
        for j in range(trips_per_car):
            res = process_recording(simulate_trip(road, car, seed=1000 * k + j,
                                                  cruise_speed_mps=7.0).recording)
            for a in res.anomalies:
                d, i = min((distance_m(a.lat, a.lon, la, lo), i)
                           for i, (f, la, lo) in enumerate(truth) if f.type == a.type)
                if d < 15.0:
                    seen[i].append((a.lat, a.lon, a.position_accuracy_m))
                    errors.append(d / a.position_accuracy_m)
                else:
                    unmatched += 1
    ratio, inside = [], []
    for sightings in seen.values():
        for (la1, lo1, a1), (la2, lo2, a2) in itertools.combinations(sightings, 2):
            d = distance_m(la1, lo1, la2, lo2)
            ratio.append(d / np.hypot(a1, a2))
            r = min(settings.merge_radius_max_m,
                    max(settings.merge_radius_min_m, 2 * np.hypot(a1, a2)))
            inside.append(d <= r)
    q = np.percentile(ratio, [50, 95, 99])
    e = np.percentile(errors, [50, 95])
    print(f"{n_cars * trips_per_car} simulated trips over one road with {len(truth)} features "
          f"(GPS error 3 m per axis, accuracy field 3 to 8 m)")
    print("| pairs of sightings of one feature | distance / sqrt(acc_a^2 + acc_b^2): median "
          "| p95 | p99 | within the merge radius | sighting to truth / acc: median | p95 "
          "| sightings 15 m from any feature |")
    print("|---|---|---|---|---|---|---|---|")
    print(f"| {len(ratio)} | {q[0]:.2f} | {q[1]:.2f} | {q[2]:.2f} | {100 * np.mean(inside):.1f} % "
          f"| {e[0]:.2f} | {e[1]:.2f} | {unmatched} |")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--backend", choices=["sqlite", "postgres", "both"], default="both")
    p.add_argument("--anomalies", type=int, default=1_000_000)
    p.add_argument("--uploads", type=int, default=320, help="uploads per concurrency level")
    p.add_argument("--latency-trips", type=int, default=10)
    p.add_argument("--queries", type=int, default=200)
    p.add_argument("--merge-radius", action="store_true",
                   help="only the measurement behind the merge radius (no server)")
    p.add_argument("--bbox-only", action="store_true",
                   help="only the bounding-box latencies of /v1/anomalies and /v1/roughness")
    p.add_argument("--stretches", type=int, default=100_000,
                   help="roughness stretches inserted for --bbox-only")
    p.add_argument("--port", type=int, default=PORT, help="the server's port")
    p.add_argument("--start-servers", action="store_true",
                   help="start a throwaway PostgreSQL (PostGIS) and Redis for the run, as the "
                   "tests do, instead of PAVETRACE_TEST_POSTGRES_URL and _REDIS_URL")
    p.add_argument("--push", action="store_true",
                   help="only Sensor Logger's HTTP Push: messages per second, time to done")
    p.add_argument("--phones", type=int, default=100)
    p.add_argument("--push-seconds", type=float, default=30.0,
                   help="each phone's drive (s): as many 1 s messages")
    p.add_argument("--push-quiet", type=float, default=10.0,
                   help="PAVETRACE_PUSH_QUIET_S of the server (s)")
    args = p.parse_args()
    globals()["PORT"] = args.port
    if args.start_servers and args.backend != "sqlite":
        from tests.service.servers import SERVERS  # stopped (and deleted) at exit

        globals()["PG_ADMIN_URL"] = SERVERS.postgres_admin_url()
        globals()["REDIS_URL"] = SERVERS.redis_url()
    if args.merge_radius:
        merge_radius_study()
        return
    if args.bbox_only:
        print_bbox_only(args)
        return
    if args.push:
        push_main(args)
        return
    rec, body = one_minute_trip()
    template = json.dumps(body)
    size = len(gzip.compress(template.encode(), 6))
    rows = []
    logs = Path(tempfile.gettempdir()) / "pavetrace-bench"
    logs.mkdir(exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        for kind in (["sqlite", "postgres"] if args.backend == "both" else [args.backend]):
            print(f"running {kind} (server and worker logs in {logs}) ...", file=sys.stderr,
                  flush=True)
            rows.append(run_backend(kind, args, template, Path(tmp), logs))
            print(rows[-1], file=sys.stderr, flush=True)
    print(f"\nMachine: {machine()}")
    print(f"Trip: {rec.duration_s:.0f} s at 100 Hz, {len(template) / 1e3:.0f} kB of JSON, "
          f"{size / 1e3:.0f} kB gzipped; {args.anomalies:,} anomalies over 200 km x 200 km\n")
    names = {"sqlite": "SQLite, embedded worker", "postgres": "PostgreSQL+PostGIS, Redis"}
    head = ("| backend | API processes | uploads/s, 1 client | 8 clients | 32 clients "
            "| upload to done (median / p95) | bbox block: median / p95 (matched) "
            "| bbox city: median / p95 (matched) |")
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for r in rows:
        b, c = r["block"], r["city"]
        print(f"| {names[r['backend']]} | {r['api_processes']} | {r['rate_1']:.0f} "
              f"| {r['rate_8']:.0f} | {r['rate_32']:.0f} "
              f"| {r['done_median_s']:.2f} s / {r['done_p95_s']:.2f} s "
              f"| {b[0]:.1f} ms / {b[1]:.1f} ms ({b[2]:.0f}) "
              f"| {c[0]:.1f} ms / {c[1]:.1f} ms ({c[2]:.0f}) |")
        if "city_clustered" in r:
            b, c = r["block_clustered"], r["city_clustered"]
            print(f"| {names[r['backend']]}, after CLUSTER ({r['cluster_s']:.0f} s) | | | | | "
                  f"| {b[0]:.1f} ms / {b[1]:.1f} ms ({b[2]:.0f}) "
                  f"| {c[0]:.1f} ms / {c[1]:.1f} ms ({c[2]:.0f}) |")
    inserted = ", ".join(f"{r['insert_s']:.0f} s" for r in rows)
    print("\n(bbox: the first page of 100 features and numberMatched, over HTTP, one client; "
          f"the anomalies were inserted in {inserted})")


def print_bbox_only(args) -> None:
    logs = Path(tempfile.gettempdir()) / "pavetrace-bench"
    logs.mkdir(exist_ok=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for kind in (["sqlite", "postgres"] if args.backend == "both" else [args.backend]):
            print(f"running {kind} ...", file=sys.stderr, flush=True)
            rows.append(bbox_only(kind, args, Path(tmp), logs))
            print(rows[-1], file=sys.stderr, flush=True)
    print(f"\nMachine: {machine()}")
    print(f"{args.anomalies:,} anomalies (0.8 m segments) and {args.stretches:,} roughness "
          "stretches (100 m) over 200 km x 200 km; the first page of 100 features and "
          "numberMatched, over HTTP, one client, one API process\n")
    head = ("| backend | layer | block 200 m: median / p95 (matched) "
            "| city 20 km: median / p95 (matched) |")
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for r in rows:
        for layer in ("anomalies", "roughness"):
            b, c = r[f"{layer}_block"], r[f"{layer}_city"]
            print(f"| {r['backend']} | {layer} | {b[0]:.1f} ms / {b[1]:.1f} ms ({b[2]:.0f}) "
                  f"| {c[0]:.1f} ms / {c[1]:.1f} ms ({c[2]:.0f}) |")


if __name__ == "__main__":
    main()
