"""What a public service owes strangers: hostile nesting is a 422 sentence, a client_trip_id
is an idempotency key (same body: the same trip; another body: 409), links never come from
the request's Host header, unknown hosts are refused, decoding never blocks the event loop
and is capped (503 with Retry-After), and public times are days.

The HTTP tests run on the embedded default and on the production stack (PostgreSQL with
PostGIS, Redis and a real worker), except those that do not touch the database's kind.
"""

from __future__ import annotations

import gzip
import io
import json
import socket
import threading
import zipfile
from datetime import UTC, datetime, timedelta

import anyio
import httpx
import pytest
import uvicorn
from fastapi.testclient import TestClient
from sqlalchemy import delete, func, insert, select, text

from app.anomalies.models import Anomaly
from app.anomalies.schemas import feature
from app.core.config import Settings
from app.core.errors import ServiceUnavailable
from app.core.runtime import DecodeSlots
from app.fleet.phone import Phone
from app.importers.native import from_recording
from app.main import create_app
from app.simulator.export import sensorlogger_zip
from app.trips import transport as trips_transport
from app.trips.models import Trip, TripUpload

from .builders import parked_recording
from .conftest import wait_until

#: Far from the other tests' roads (45 N, 7 E), so that their anomalies never show here.
ROME = (41.9, 12.5)
BOX = "12.49,41.89,12.52,41.92"


@pytest.fixture(scope="module")
def client(stack_client):
    return stack_client


@pytest.fixture(scope="module")
def body() -> dict:
    return from_recording(parked_recording(seconds=15.0), client_trip_id="trust")


def _post(client, phone, data: bytes, content_type="application/json", url="/v1/trips",
          **headers):
    return client.post(url, content=data,
                       headers={**phone.headers, "Content-Type": content_type, **headers})


def _count(client, model, **where) -> int:
    with client.app.state.runtime.session_factory() as s:
        q = select(func.count()).select_from(model)
        for k, v in where.items():
            q = q.where(getattr(model, k) == v)
        return s.scalar(q)


def _zip(name: str, data: bytes) -> bytes:
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as z:
        z.writestr(name, data)
    return out.getvalue()


# -- 1. nesting: a 422 sentence from every parser, never a 500 ---------------------------

def _nest(n: int) -> bytes:
    return b"[" * n + b"]" * n


NESTED = {
    "1,000 [ alone": (b"[" * 1000, "application/json"),
    "1,000 [ closed": (_nest(1000), "application/json"),
    "100,000 [ alone": (b"[" * 100_000, "application/json"),
    "1,000 [ sniffed": (_nest(1000), "application/octet-stream"),
    "1,000 { in the project's JSON": (b'{"client_trip_id": "x", "accelerometer": {"t": '
                                      + _nest(1000) + b"}}", "application/json"),
    "1,000 { sniffed as the project's JSON": (b'{"a":' * 1000 + b"1" + b"}" * 1000,
                                              "application/octet-stream"),
    "a Sensor Logger reading's time nested 1,000 deep": (
        b'[{"sensor": "Accelerometer", "time": ' + _nest(1000) + b', "x": 1, "y": 1, "z": 1}]',
        "application/json"),
    "a Sensor Logger reading's extra field nested 990 deep": (
        b'[{"sensor": "Accelerometer", "time": 1, "x": 1, "y": 1, "z": 1, "q": ' + _nest(990)
        + b"}]", "application/json"),
}


@pytest.mark.parametrize("what", list(NESTED))
def test_deep_nesting_is_a_422_sentence_and_stores_nothing(client, what):
    phone = Phone(client, what)
    data, content_type = NESTED[what]
    r = _post(client, phone, data, content_type)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert detail.endswith("."), detail
    assert "nested" in detail or "recursion" in detail, detail
    assert r.json()["field"] == "body"
    assert _count(client, Trip, device_id=phone.device_id) == 0


@pytest.mark.parametrize("member", ["Accelerometer.csv", "export.json", "meta/device.csv"])
def test_deep_nesting_inside_a_zip_is_refused_with_a_sentence(client, member):
    phone = Phone(client, member)
    r = _post(client, phone, _zip(member, _nest(1000)), "application/zip")
    assert 400 <= r.status_code < 500, r.text
    assert r.json()["detail"].endswith((".", ")")), r.text


def test_deep_nesting_in_a_json_route_is_a_422_sentence(client):
    for data in (b"[" * 1000, b'{"label": ' + _nest(1000) + b"}"):
        r = client.post("/v1/devices", content=data, headers={"Content-Type": "application/json"})
        assert r.status_code == 422, r.text
        assert r.json() == {"detail": "The body is not JSON that can be read: its arrays or "
                            "objects are nested too deeply.", "field": "body"}


# -- 2. client_trip_id is an idempotency key ---------------------------------------------

def test_same_key_same_body_is_a_retry_and_another_body_a_conflict(client, body):
    phone = Phone(client, "idempotency")
    first_body = json.dumps({**body, "client_trip_id": "k1"}).encode()
    first = _post(client, phone, first_body)
    assert first.status_code == 202, first.text
    trip_id = first.json()["trip_id"]
    with client.app.state.runtime.session_factory() as s:
        stored_sha = s.get(TripUpload, trip_id).sha256

    retry = _post(client, phone, first_body)
    assert (retry.status_code, retry.json()["trip_id"]) == (200, trip_id)

    gz = _post(client, phone, gzip.compress(first_body), **{"Content-Encoding": "gzip"})
    assert (gz.status_code, gz.json()["trip_id"]) == (200, trip_id)  # the same bytes, zipped

    changed = {**body, "client_trip_id": "k1",
               "location": {**body["location"], "lat": [x + 1e-4 for x in body["location"]
                                                        ["lat"]]}}
    conflict = _post(client, phone, json.dumps(changed).encode())
    assert conflict.status_code == 409, conflict.text
    assert conflict.json()["field"] == "client_trip_id"
    assert "'k1'" in conflict.json()["detail"]
    assert conflict.json()["detail"].endswith(".")
    assert _count(client, Trip, device_id=phone.device_id) == 1
    with client.app.state.runtime.session_factory() as s:
        assert s.get(TripUpload, trip_id).sha256 == stored_sha  # the first trip is untouched
    # another device may use the same key for its own trip
    assert _post(client, Phone(client, "other"), json.dumps(changed).encode()).status_code == 202


def test_an_export_keyed_by_the_query_conflicts_when_the_file_differs(client):
    phone = Phone(client, "export key")
    a = sensorlogger_zip(parked_recording(seconds=15.0, seed=4), platform="ios")
    b = sensorlogger_zip(parked_recording(seconds=15.0, seed=5), platform="ios")
    url = "/v1/trips?client_trip_id=drive-7"
    first = _post(client, phone, a, "application/zip", url=url)
    assert first.status_code == 202, first.text
    assert _post(client, phone, a, "application/zip", url=url).status_code == 200
    r = _post(client, phone, b, "application/zip", url=url)
    assert r.status_code == 409, r.text
    assert "'drive-7'" in r.json()["detail"]
    # without a key, each file is keyed by its own hash: b is a trip of its own
    assert _post(client, phone, b, "application/zip").status_code == 202
    assert _count(client, Trip, device_id=phone.device_id) == 2


# -- 3. links and hosts ------------------------------------------------------------------

def _anomalies(session_factory, n: int, seen: datetime) -> list[int]:
    """``n`` published anomalies (seen by two devices) near ROME, as the merge stores them."""
    rows = [{"type": "pothole", "lat": ROME[0] + i * 1e-4, "lon": ROME[1], "accuracy_m": 3.0,
             "detection_accuracy_m": 3.0, "height_m": -0.04, "length_m": 0.8,
             "confidence": 0.9, "observations": 2, "devices": 2, "first_seen": seen,
             "last_seen": seen + timedelta(hours=30), "updated_at": seen}
            for i in range(n)]
    with session_factory() as s:
        s.execute(delete(Anomaly).where(Anomaly.lon == ROME[1]))
        s.execute(insert(Anomaly), rows)
        ids = list(s.scalars(select(Anomaly.id).where(Anomaly.lon == ROME[1])))
        s.commit()
    return ids


def _links(client, **headers) -> dict:
    r = client.get(f"/v1/anomalies?bbox={BOX}&limit=2", headers=headers)
    assert r.status_code == 200, r.text
    assert r.json()["numberMatched"] == 3
    return {link["rel"]: link["href"] for link in r.json()["links"]}


def test_links_never_come_from_the_host_header(client):
    _anomalies(client.app.state.runtime.session_factory, 3, datetime(2026, 3, 4, tzinfo=UTC))
    links = _links(client, Host="evil.example")
    assert links["self"] == f"/v1/anomalies?bbox={BOX}&limit=2"
    assert links["next"].startswith("/v1/anomalies?")
    assert "offset=2" in links["next"]
    page = client.get(links["next"]).json()  # the relative link works as it is
    assert page["numberReturned"] == 1
    assert "next" not in {x["rel"] for x in page["links"]}


def test_links_use_the_public_base_url(tmp_path):
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'base.sqlite3'}",
                        public_base_url="https://pavetrace.example.org/")
    with TestClient(create_app(settings)) as c:
        _anomalies(c.app.state.runtime.session_factory, 3, datetime(2026, 3, 4, tzinfo=UTC))
        links = _links(c, Host="evil.example")
    assert links["self"] == f"https://pavetrace.example.org/v1/anomalies?bbox={BOX}&limit=2"
    assert links["next"].startswith("https://pavetrace.example.org/v1/anomalies?")


def test_unknown_hosts_are_refused_with_a_sentence(tmp_path):
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'hosts.sqlite3'}",
                        allowed_hosts="api.example.org,*.pavetrace.example")
    with TestClient(create_app(settings), base_url="http://api.example.org") as c:
        for host in ("evil.example", "api.example.org.evil.example", "pavetrace.example", ""):
            r = c.get("/healthz", headers={"Host": host})
            assert r.status_code == 400, (host, r.text)
            assert r.json()["field"] == "Host"
            assert "PAVETRACE_ALLOWED_HOSTS" in r.json()["detail"]
            assert c.post("/v1/devices", json={}, headers={"Host": host}).status_code == 400
        for host in ("api.example.org", "API.example.org:8443", "eu.pavetrace.example"):
            assert c.get("/healthz", headers={"Host": host}).status_code == 200, host
        assert c.post("/v1/devices", json={}).status_code == 201


# -- 4. decoding off the event loop, and capped -------------------------------------------

@pytest.fixture
def server(tmp_path, monkeypatch):
    """A real uvicorn server in a thread, on the embedded default, with one decoding slot,
    and a hook that holds the decoding of an upload until the test lets it go."""
    entered, release = threading.Event(), threading.Event()
    decode = trips_transport.decode_request

    def held_decode(*args, **kwargs):
        entered.set()
        release.wait(60)
        return decode(*args, **kwargs)

    monkeypatch.setattr(trips_transport, "decode_request", held_decode)
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'server.sqlite3'}",
                        max_concurrent_decodes=1, decode_wait_s=0.2, decode_retry_after_s=7)
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    srv = uvicorn.Server(uvicorn.Config(create_app(settings), log_level="warning"))
    thread = threading.Thread(target=srv.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    try:
        wait_until(lambda: srv.started, 60, "the server to start")
        yield f"http://127.0.0.1:{sock.getsockname()[1]}", entered, release
    finally:
        release.set()
        srv.should_exit = True
        thread.join(60)
        sock.close()


def test_the_server_answers_while_an_upload_is_decoded_and_the_cap_gives_503(server, body):
    base, entered, release = server
    token = httpx.post(f"{base}/v1/devices", json={}).json()["token"]
    headers = {"Authorization": f"Bearer {token}", "Content-Type": "application/json"}
    held: dict = {}

    def upload() -> None:
        held["response"] = httpx.post(f"{base}/v1/trips", headers=headers, timeout=120,
                                      content=json.dumps({**body, "client_trip_id": "held"}))

    uploader = threading.Thread(target=upload)
    uploader.start()
    try:
        assert entered.wait(60), "the upload never reached its decoding"
        # the decoding is held: had it run on the event loop, nothing else would answer
        health = httpx.get(f"{base}/healthz", timeout=30)
        assert health.json() == {"status": "ok"}
        busy = httpx.post(f"{base}/v1/trips", headers=headers, timeout=30,
                          content=json.dumps({**body, "client_trip_id": "refused"}))
        assert busy.status_code == 503, busy.text
        assert busy.headers["retry-after"] == "7"
        assert "PAVETRACE_MAX_CONCURRENT_DECODES" in busy.json()["detail"]
    finally:
        release.set()
        uploader.join(120)
    assert held["response"].status_code == 202, held["response"].text
    # the slot is free again
    again = httpx.post(f"{base}/v1/trips", headers=headers, timeout=60,
                       content=json.dumps({**body, "client_trip_id": "refused"}))
    assert again.status_code == 202, again.text


def test_decoding_slots_take_a_free_one_at_once_and_refuse_beyond_the_limit():
    slots = DecodeSlots(Settings(max_concurrent_decodes=2, decode_wait_s=0,
                                 decode_retry_after_s=3))

    async def main() -> list:
        answers = []
        async with slots.slot(), slots.slot():
            try:
                async with slots.slot():
                    answers.append("a third slot")
            except ServiceUnavailable as exc:
                answers.append((exc.status_code, exc.headers))
        async with slots.slot():  # both were given back
            answers.append("free again")
        return answers

    assert anyio.run(main) == [(503, {"Retry-After": "3"}), "free again"]


def test_openapi_lists_the_new_answers(client):
    spec = client.get("/openapi.json").json()
    upload = spec["paths"]["/v1/trips"]["post"]["responses"]
    assert {"200", "202", "401", "409", "413", "415", "422", "503"} <= set(upload)
    assert "Retry-After" in upload["503"]["headers"]
    assert upload["409"]["content"]["application/json"]["schema"]["$ref"].endswith("/ErrorOut")
    assert "409" in spec["paths"]["/v1/trips/{trip_id}/profile"]["get"]["responses"]


# -- 5. public times are days --------------------------------------------------------------

def test_public_times_are_days(client):
    seen = datetime(2026, 3, 4, 23, 59, 59, 654321, tzinfo=UTC)
    ids = _anomalies(client.app.state.runtime.session_factory, 3, seen)
    features = client.get(f"/v1/anomalies?bbox={BOX}").json()["features"]
    one = client.get(f"/v1/anomalies/{ids[0]}").json()
    for f in [*features, one]:
        assert (f["properties"]["first_seen"], f["properties"]["last_seen"]) == (
            "2026-03-04", "2026-03-06"), f


def test_a_day_is_the_utc_day_on_both_databases(session):
    """A second before midnight UTC is that day, also where the database gives the time back
    in another zone (PostgreSQL in Tokyo's, 9 hours ahead, where it is the next morning)."""
    if session.get_bind().dialect.name == "postgresql":
        session.execute(text("SET TIME ZONE 'Asia/Tokyo'"))  # undone with the test's rollback
    seen = datetime(2026, 3, 4, 23, 59, 59, 654321, tzinfo=UTC)
    a = Anomaly(type="pothole", lat=ROME[0], lon=ROME[1], accuracy_m=3.0,
                detection_accuracy_m=3.0, height_m=-0.04, length_m=0.8, confidence=0.9,
                observations=1, devices=1, first_seen=seen, last_seen=seen)
    session.add(a)
    session.flush()
    session.expire(a)
    props = feature(session.get(Anomaly, a.id))["properties"]
    assert (props["first_seen"], props["last_seen"]) == ("2026-03-04", "2026-03-04")
