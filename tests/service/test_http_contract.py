"""The HTTP contract on the embedded default: every bad input is a 4xx with a sentence that
names the field, never a 500, and nothing of it is stored."""

from __future__ import annotations

import copy
import gzip
import json

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select

from app.core.config import Settings
from app.fleet.phone import Phone
from app.importers.native import from_recording
from app.main import create_app
from app.simulator.export import phyphox_zip, sensorlogger_json, sensorlogger_zip
from app.trips.models import Trip

from .builders import parked_recording


@pytest.fixture(scope="module")
def client(embedded_settings):
    with TestClient(create_app(embedded_settings)) as c:
        yield c


@pytest.fixture(scope="module")
def phone(client):
    return Phone(client, "contract")


@pytest.fixture(scope="module")
def valid_body() -> dict:
    return from_recording(parked_recording(seconds=15.0), client_trip_id="valid",
                          vehicle_id="car")


def _stored_trips(client, device_id) -> int:
    with client.app.state.runtime.session_factory() as s:
        return s.scalar(select(func.count()).select_from(Trip).where(Trip.device_id == device_id))


def _post(client, phone, body: bytes, content_type="application/json", **headers):
    return client.post("/v1/trips", content=body,
                       headers={**phone.headers, "Content-Type": content_type, **headers})


def test_health_and_openapi(client):
    assert client.get("/healthz").json() == {"status": "ok"}
    spec = client.get("/openapi.json").json()
    assert {"/v1/devices", "/v1/trips", "/v1/trips/{trip_id}", "/v1/trips/{trip_id}/profile",
            "/v1/vehicles/{vehicle_id}", "/v1/anomalies", "/v1/anomalies/{anomaly_id}"} <= set(
        spec["paths"])
    assert "NativeTrip" in spec["components"]["schemas"]
    assert client.get("/docs").status_code == 200


def test_tokens_are_long_random_and_required(client, phone):
    assert len(phone.token) >= 43  # 32 random bytes in URL-safe base64
    assert Phone(client).token != phone.token
    for headers in ({}, {"Authorization": "Bearer wrong"}, {"Authorization": "Basic abc"},
                    {"Authorization": "Bearer " + "x" * 5000}):
        r = client.post("/v1/trips", content=b"{}", headers={**headers,
                                                            "Content-Type": "application/json"})
        assert r.status_code == 401, r.text
        assert r.headers["www-authenticate"] == "Bearer"
        assert "token" in r.json()["detail"]


def _mutate(body: dict, path: str, value) -> bytes:
    b = copy.deepcopy(body)
    keys = path.split(".")
    target = b
    for k in keys[:-1]:
        target = target[k]
    if callable(value):
        target[keys[-1]] = value(target[keys[-1]])
    else:
        target[keys[-1]] = value
    return json.dumps(b).encode()


def _backwards(t):
    t = list(t)
    t[10], t[11] = t[11], t[10]
    return t


def _stretch(factor):
    return lambda t: [t[0] + (x - t[0]) * factor for x in t]


BAD_BODIES = [
    ("malformed JSON", lambda b: b'{"client_trip_id": "x", ', "not valid JSON", "body"),
    ("a JSON string", lambda b: b'"hello"', "expected an object", ""),
    ("an empty body", lambda b: b"", "empty", "body"),
    ("arrays of different lengths", lambda b: _mutate(b, "accelerometer.x", b["accelerometer"]
                                                      ["x"][:-3]), "values", "accelerometer"),
    ("NaN", lambda b: _mutate(b, "accelerometer.z", lambda z: [*z[:5], float("nan"), *z[6:]]),
     "finite", "accelerometer"),
    ("infinity", lambda b: _mutate(b, "location.lat", lambda v: [float("inf"), *v[1:]]),
     "finite", "location.lat"),
    ("time going backwards", lambda b: _mutate(b, "accelerometer.t", _backwards), "backwards",
     "accelerometer.t"),
    ("latitude outside -90..90", lambda b: _mutate(b, "location.lat", lambda v: [95.0, *v[1:]]),
     "-90..90", "location.lat"),
    ("a sample rate under 40 Hz", lambda b: _mutate(b, "accelerometer.t", _stretch(3.0)),
     "samples per second", "accelerometer.t"),
    ("a trip over 4 hours", lambda b: _mutate(b, "accelerometer.t", _stretch(1300.0)),
     "too long", "accelerometer.t"),
    ("text in a number", lambda b: _mutate(b, "accelerometer.x", lambda v: ["abc", *v[1:]]),
     "number", "accelerometer.x"),
    ("an unknown field", lambda b: _mutate(b, "colour", "red"), "not permitted", "colour"),
    ("a negative accuracy", lambda b: _mutate(b, "location.accuracy", lambda v: [-1, *v[1:]]),
     ">= 0", "location"),
    ("no client_trip_id", lambda b: _mutate(b, "client_trip_id", ""), "client_trip_id",
     "client_trip_id"),
    ("a wheelbase of 20 m", lambda b: _mutate(b, "vehicle", {"id": "car", "wheelbase_m": 20}),
     "less than or equal", "vehicle.wheelbase_m"),
]


@pytest.mark.parametrize(("what", "make", "words", "field"), BAD_BODIES,
                         ids=[b[0] for b in BAD_BODIES])
def test_bad_uploads_are_422_naming_the_field_and_store_nothing(client, what, make, words,
                                                                field, valid_body):
    phone = Phone(client, what)
    r = _post(client, phone, make(valid_body))
    assert r.status_code == 422, r.text
    body = r.json()
    assert words in body["detail"], body
    assert body.get("field", "").startswith(field) or field in body["detail"], body
    assert _stored_trips(client, phone.device_id) == 0


@pytest.mark.parametrize(("content_type", "body", "status"), [
    ("text/plain", b"hello", 415),
    ("image/png", b"\x89PNG....", 415),
    ("application/zip", b"PK\x03\x04 this is no zip", 422),
    ("application/zip", b"", 422),
    ("application/json", b"[]", 422),
    ("application/json", b'[{"no": "sensor"}]', 422),
])
def test_other_kinds_of_files_get_415_or_422(client, phone, content_type, body, status):
    r = _post(client, phone, body, content_type)
    assert r.status_code == status, r.text
    assert r.json()["detail"].endswith((".", ")"))


def test_gzip_is_accepted_and_checked(client, valid_body):
    phone = Phone(client, "gzip")
    raw = json.dumps({**valid_body, "client_trip_id": "gz"}).encode()
    r = _post(client, phone, gzip.compress(raw), **{"Content-Encoding": "gzip"})
    assert r.status_code == 202, r.text
    for bad in (b"not gzip", gzip.compress(raw)[:-20], gzip.compress(raw) + b"trailing"):
        r = _post(client, phone, bad, **{"Content-Encoding": "gzip"})
        assert r.status_code == 422, r.text
        assert "gzip" in r.json()["detail"]
    r = _post(client, phone, raw, **{"Content-Encoding": "br"})
    assert r.status_code == 415
    assert _stored_trips(client, phone.device_id) == 1


def test_body_size_limit_is_413_also_after_gzip(tmp_path, valid_body):
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'small.sqlite3'}",
                        max_body_bytes=300_000)
    with TestClient(create_app(settings)) as c:
        phone = Phone(c)
        big = b'{"client_trip_id": "' + b"x" * 400_000 + b'"}'
        r = _post(c, phone, big)
        assert r.status_code == 413, r.text
        assert "300000 bytes" in r.json()["detail"]
        bomb = gzip.compress(b" " * 5_000_000)  # 5 kB that expand to 5 MB
        r = _post(c, phone, bomb, **{"Content-Encoding": "gzip"})
        assert r.status_code == 413, r.text

        def chunks():  # no Content-Length: counted while it streams
            for _ in range(40):
                yield b" " * 10_000

        r = c.post("/v1/trips", content=chunks(),
                   headers={**phone.headers, "Content-Type": "application/json"})
        assert r.status_code == 413, r.text
        assert _stored_trips(c, phone.device_id) == 0


def test_the_same_client_trip_id_gives_the_same_trip(client, valid_body):
    phone = Phone(client, "retry")
    raw = json.dumps({**valid_body, "client_trip_id": "once"}).encode()
    first = _post(client, phone, raw)
    again = _post(client, phone, raw)
    assert (first.status_code, again.status_code) == (202, 200)
    assert first.json()["trip_id"] == again.json()["trip_id"]
    assert first.headers["location"] == f"/v1/trips/{first.json()['trip_id']}"
    assert again.headers["location"] == first.headers["location"]
    assert _stored_trips(client, phone.device_id) == 1


EXPORTS = {
    "sensorlogger-csv-zip": (lambda rec: sensorlogger_zip(rec, platform="ios"), "application/zip"),
    "sensorlogger-json": (sensorlogger_json, "application/json"),
    "phyphox-zip": (lambda rec: phyphox_zip(rec, time_meta=False, column_style="simple"),
                    "application/zip"),
}


@pytest.mark.parametrize("source", list(EXPORTS))
def test_phone_app_exports_are_stored_once_by_their_hash(client, source):
    phone = Phone(client, source)
    export, content_type = EXPORTS[source]
    data = export(parked_recording(seconds=15.0, seed=3))
    url = "/v1/trips?vehicle_id=my-car&wheelbase_m=2.6"
    h = {**phone.headers, "Content-Type": content_type}
    first = client.post(url, content=data, headers=h)
    again = client.post(url, content=data, headers=h)
    assert (first.status_code, again.status_code) == (202, 200), first.text
    assert first.json()["trip_id"] == again.json()["trip_id"]
    trip = phone.wait(first.json()["trip_id"], timeout=60)
    assert trip["source"] == source
    assert trip["notes"]  # which files and columns were used
    assert trip["client_trip_id"].startswith("sha256-")
    assert trip["status"] == "failed"  # parked: the engine says why, once it re-imported it
    assert "moved only" in trip["error"]
    r = client.post("/v1/trips?wheelbase_m=30", content=data, headers=h)
    assert r.status_code == 422
    assert r.json()["field"] == "wheelbase_m"
    assert _stored_trips(client, phone.device_id) == 1


def test_others_see_404_and_anonymous_401(client, valid_body):
    owner, other = Phone(client, "owner"), Phone(client, "other")
    r = _post(client, owner, json.dumps({**valid_body, "client_trip_id": "mine"}).encode())
    trip_id = r.json()["trip_id"]
    owner.wait(trip_id, timeout=60)
    for path in (f"/v1/trips/{trip_id}", f"/v1/trips/{trip_id}/profile", "/v1/vehicles/car"):
        assert client.get(path, headers=other.headers).status_code == 404
        assert client.get(path).status_code == 401
    assert client.get("/v1/vehicles/car", headers=owner.headers).status_code == 200
    assert client.get("/v1/trips/nope", headers=owner.headers).status_code == 404
    # the parked trip failed: it has no profile, and says so
    r = client.get(f"/v1/trips/{trip_id}/profile", headers=owner.headers)
    assert r.status_code == 409
    assert "failed" in r.json()["detail"]


@pytest.mark.parametrize("query", [
    "", "bbox=", "bbox=1,2,3", "bbox=7,45,6,46", "bbox=0,0,50,50", "bbox=7,45,8,46&limit=0",
    "bbox=7,45,8,46&limit=10001", "bbox=7,45,8,46&offset=-1", "bbox=7,45,8,46&type=crater",
    "bbox=7,45,8,46&min_observations=0", "bbox=7,45,nan,46", "bbox=" + "9" * 300,
])
def test_bad_anomaly_queries_are_422(client, query):
    r = client.get(f"/v1/anomalies?{query}")
    assert r.status_code == 422, r.text
    assert isinstance(r.json()["detail"], str)


def test_anomaly_by_id(client):
    assert client.get("/v1/anomalies/abc").status_code == 422
    assert client.get("/v1/anomalies/0").status_code == 422
    r = client.get("/v1/anomalies/987654")
    assert r.status_code == 404
    assert "987654" in r.json()["detail"]


def test_random_bytes_never_give_a_500(client, phone):
    rng = np.random.default_rng(7)
    for i in range(30):
        data = rng.bytes(int(rng.integers(0, 2000)))
        for ct in ("application/json", "application/zip", "application/octet-stream"):
            r = _post(client, phone, data, ct)
            assert 400 <= r.status_code < 500, (i, ct, r.status_code, r.text)


def test_the_trip_is_committed_before_the_answer_starts(tmp_path, valid_body):
    """At the moment the 202 starts to go out, another connection already sees the trip."""
    import sqlite3

    path = tmp_path / "order.sqlite3"
    seen: list[int] = []

    class CheckAtResponseStart:
        def __init__(self, app) -> None:
            self.app = app

        async def __call__(self, scope, receive, send):
            async def checking_send(message):
                if (message["type"] == "http.response.start" and scope["type"] == "http"
                        and scope["method"] == "POST" and scope["path"] == "/v1/trips"):
                    with sqlite3.connect(path) as other:  # a reader: committed rows only
                        seen.append(other.execute("SELECT count(*) FROM trips").fetchone()[0])
                await send(message)

            await self.app(scope, receive, checking_send)

    app = create_app(Settings(database_url=f"sqlite:///{path}"))
    app.add_middleware(CheckAtResponseStart)
    with TestClient(app) as c:
        phone = Phone(c)
        r = _post(c, phone, json.dumps({**valid_body, "client_trip_id": "order"}).encode())
        assert r.status_code == 202
    assert seen == [1]
