"""The OpenAPI document tells the truth: every answer of a representative run (the success
and the error answers of every route) is a status the document names for its route, in the
shape, media type and headers it documents there (checked by schemathesis against
``/openapi.json``); the run reaches every status the document names; and ``/docs`` and
``/redoc`` need nothing from outside the service.

The run goes on the embedded default and on the production stack (PostgreSQL with PostGIS,
Redis and a real worker).
"""

from __future__ import annotations

import gzip
import json
import re
from contextlib import ExitStack
from datetime import UTC, datetime, timedelta

import httpx
import pytest
import schemathesis
from fastapi.testclient import TestClient
from schemathesis.checks import (
    content_type_conformance,
    response_headers_conformance,
    response_schema_conformance,
    status_code_conformance,
)
from schemathesis.core.failures import Failure, FailureGroup
from sqlalchemy import delete, insert, select

from app.anomalies.models import Anomaly, Detection
from app.core.config import Settings
from app.fleet.phone import Phone
from app.importers.native import from_recording
from app.main import create_app
from app.roughness.models import RoughnessStretch
from app.simulator import paper_recording, paper_road

from .builders import agency_key_header, parked_recording

#: What the answers are checked for: a status the route documents, its media type, its
#: headers (Location, Retry-After, WWW-Authenticate where documented), its body's schema.
CHECKS = [status_code_conformance, content_type_conformance, response_headers_conformance,
          response_schema_conformance]

#: Documented statuses the run does not provoke on every route, and why: 400 and 413 come
#: from the middleware in front of every route (the run provokes each on one route, with a
#: second app that has a Host list and the smallest body limit), and 500 is a bug.
SAME_ANSWER_EVERY_ROUTE = {"400", "413", "500"}
#: The database not answering (the health check's 503) is not provoked here.
NOT_PROVOKED = {("GET", "/healthz"): {"503"}}

#: Far from the other tests' roads, so that their anomalies never show here.
LIMA = (-12.05, -77.04)
BOX = "-77.05,-12.06,-77.03,-12.04"


@pytest.fixture(scope="module")
def client(stack_client):
    return stack_client


@pytest.fixture(scope="module")
def spec(client) -> dict:
    r = client.get("/openapi.json")
    assert r.status_code == 200
    return r.json()


@pytest.fixture(scope="module")
def schema(spec):
    return schemathesis.openapi.from_dict(spec)


def _anomalies(client) -> tuple[int, int]:
    """In LIMA's box, a published anomaly (seen by two devices) and one seen by one device
    alone (rows as the merge stores them)."""
    seen = datetime(2026, 1, 2, 3, 4, 5, tzinfo=UTC)
    row = {"type": "speed_bump", "lat": LIMA[0], "lon": LIMA[1], "accuracy_m": 3.0,
           "detection_accuracy_m": 3.0, "height_m": 0.06, "length_m": 0.9, "confidence": 0.9,
           "observations": 2, "devices": 2, "first_seen": seen, "last_seen": seen}
    lone = {**row, "lat": LIMA[0] + 1e-3, "observations": 1, "devices": 1}
    with client.app.state.runtime.session_factory() as s:
        s.execute(delete(Anomaly).where(Anomaly.lon == LIMA[1]))
        s.execute(insert(Anomaly), [row, lone])
        ids = list(s.scalars(select(Anomaly.id).where(Anomaly.lon == LIMA[1])
                             .order_by(Anomaly.lat)))
        s.commit()
    return ids[0], ids[1]


def _stretches(client) -> tuple[int, int]:
    """In LIMA's box, a published roughness stretch (two devices) and one seen by one device."""
    seen = datetime(2026, 1, 2, 3, 4, 5, tzinfo=UTC)
    row = {"lat": LIMA[0], "lon": LIMA[1], "start_lat": LIMA[0] - 4.5e-4, "start_lon": LIMA[1],
           "end_lat": LIMA[0] + 4.5e-4, "end_lon": LIMA[1], "heading_deg": 0.0,
           "length_m": 100.0, "iri_m_per_km": 2.5, "spread_m_per_km": 0.3,
           "observations": 2, "devices": 2, "first_seen": seen, "last_seen": seen,
           "updated_at": seen}
    lone = {**row, "lon": LIMA[1] + 1e-3, "start_lon": LIMA[1] + 1e-3,
            "end_lon": LIMA[1] + 1e-3, "observations": 1, "devices": 1}
    with client.app.state.runtime.session_factory() as s:
        s.execute(delete(RoughnessStretch).where(RoughnessStretch.lat == LIMA[0]))
        s.execute(insert(RoughnessStretch), [row, lone])
        ids = list(s.scalars(select(RoughnessStretch.id).where(RoughnessStretch.lat == LIMA[0])
                             .order_by(RoughnessStretch.lon)))
        s.commit()
    return ids[0], ids[1]


def _seen_by(client, anomaly_id: int, trip_id: str, device_id: str) -> None:
    """A detection of the anomaly by the trip, so that the anomaly has a profile to show."""
    seen = datetime(2026, 1, 2, 3, 4, 5, tzinfo=UTC)
    with client.app.state.runtime.session_factory() as s:
        s.execute(insert(Detection), [{
            "trip_id": trip_id, "seq": 1000, "anomaly_id": anomaly_id, "device_id": device_id,
            "type": "speed_bump", "lat": LIMA[0], "lon": LIMA[1], "accuracy_m": 3.0,
            "height_m": 0.06, "length_m": 0.9, "confidence": 0.9, "seen_at": seen}])
        s.commit()


def _an_agency_key(client) -> dict[str, str]:
    """The X-API-Key header of a new agency key."""
    return agency_key_header(client, "openapi agency")


@pytest.fixture(scope="module")
def run(client, tmp_path_factory) -> list[httpx.Response]:
    """Every answer of a representative run: each route's success and its errors."""
    answers: list[httpx.Response] = []

    def call(method: str, url: str, c=client, **kwargs) -> httpx.Response:
        r = c.request(method, url, **kwargs)
        answers.append(r)
        return r

    call("GET", "/healthz")
    # devices: 201 with a label and with no body; 422 for a bad body, one or two fields at fault
    call("POST", "/v1/devices", json={"label": "openapi"})
    call("POST", "/v1/devices")
    call("POST", "/v1/devices", json={"label": "x" * 201})
    call("POST", "/v1/devices", json={"label": 5, "colour": "red"})
    call("POST", "/v1/devices", content=b'{"label": ', headers={"Content-Type": "application/json"})
    call("POST", "/v1/devices", json=["not", "an", "object"])

    phone, other = Phone(client, "openapi"), Phone(client, "openapi other")
    json_headers = {**phone.headers, "Content-Type": "application/json"}
    drive = paper_recording(paper_road(), with_hints=False, noise_sigma_mps2=0.01).recording
    done_body = json.dumps(from_recording(drive, client_trip_id="openapi-done",
                                          vehicle_id="openapi-car")).encode()
    parked_body = json.dumps(from_recording(parked_recording(seconds=15.0),
                                            client_trip_id="openapi-parked")).encode()

    # uploads: 202, 200 (a retry), 409, 401, 413, 415, 422, 503
    done = call("POST", "/v1/trips", content=done_body, headers=json_headers)
    assert done.status_code == 202, done.text
    assert call("POST", "/v1/trips", content=done_body, headers=json_headers).status_code == 200
    parked = call("POST", "/v1/trips", content=gzip.compress(parked_body),
                  headers={**json_headers, "Content-Encoding": "gzip"})
    assert parked.status_code == 202, parked.text
    other_body = parked_body.replace(b"openapi-parked", b"openapi-done")
    call("POST", "/v1/trips", content=other_body, headers=json_headers)
    call("POST", "/v1/trips", content=done_body, headers={"Content-Type": "application/json"})
    call("POST", "/v1/trips", content=done_body,
         headers={"Authorization": "Bearer not-a-token", "Content-Type": "application/json"})
    limit = client.app.state.runtime.settings.max_body_bytes
    call("POST", "/v1/trips", content=gzip.compress(b" " * (limit + 1)),
         headers={**json_headers, "Content-Encoding": "gzip"})
    call("POST", "/v1/trips", content=b"hello", headers={**phone.headers,
                                                          "Content-Type": "text/plain"})
    call("POST", "/v1/trips", content=done_body, headers={**json_headers,
                                                          "Content-Encoding": "br"})
    call("POST", "/v1/trips", content=b'{"client_trip_id": "x", ', headers=json_headers)
    call("POST", "/v1/trips?wheelbase_m=30&vehicle_id=", content=done_body, headers=json_headers)
    slots = client.app.state.runtime.decode_slots
    with ExitStack() as held:  # every decoding slot taken: the next upload waits, then 503
        for _ in range(slots.limit):
            held.enter_context(client.portal.wrap_async_context_manager(slots.slot()))
        busy = call("POST", "/v1/trips", content=done_body, headers=json_headers)
        assert busy.status_code == 503, busy.text

    # trips and profiles: 200 (queued, done, failed), 401, 404, 409, 422
    done_id, parked_id = done.json()["trip_id"], parked.json()["trip_id"]
    for trip_id in (done_id, parked_id):
        call("GET", f"/v1/trips/{trip_id}", headers=phone.headers)
        call("GET", f"/v1/trips/{trip_id}/profile", headers=phone.headers)
        phone.wait(trip_id, timeout=120)
    for trip_id in (done_id, parked_id):
        for path in (f"/v1/trips/{trip_id}", f"/v1/trips/{trip_id}/profile"):
            call("GET", path, headers=phone.headers)
            call("GET", path, headers=other.headers)
            call("GET", path)
    assert answers[-6].status_code == 200, answers[-6].text  # the done trip's profile
    call("GET", "/v1/trips/" + "x" * 65, headers=phone.headers)
    call("GET", "/v1/trips/" + "x" * 65 + "/profile", headers=phone.headers)
    call("GET", "/v1/trips/no-such-trip/profile", headers=phone.headers)
    # the trips' figures: 200 (a PNG), 401, 404, 409 (the parked trip failed), 422
    for trip_id in (done_id, parked_id):
        call("GET", f"/v1/trips/{trip_id}/profile.png", headers=phone.headers)
        call("GET", f"/v1/trips/{trip_id}/profile.png", headers=other.headers)
    assert [r.status_code for r in answers[-4:]] == [200, 404, 409, 404]
    call("GET", f"/v1/trips/{done_id}/profile.png")
    call("GET", "/v1/trips/" + "x" * 65 + "/profile.png", headers=phone.headers)

    # vehicles: 200, 401, 404, 422
    call("GET", "/v1/vehicles/openapi-car", headers=phone.headers)
    call("GET", "/v1/vehicles/openapi-car", headers=other.headers)
    call("GET", "/v1/vehicles/openapi-car",
         headers={"Authorization": "Basic b3BlbmFwaTpvcGVuYXBp"})
    call("GET", "/v1/vehicles/" + "v" * 101, headers=phone.headers)

    # anomalies: 200 (GeoJSON, with a next link; an agency's and a device's own), 401, 404, 422
    anomaly_id, lone_id = _anomalies(client)
    agency = _an_agency_key(client)
    call("GET", f"/v1/anomalies?bbox={BOX}&limit=1&type=speed_bump")
    assert answers[-1].json()["numberMatched"] == 1  # the lone one is not published
    call("GET", f"/v1/anomalies?bbox={BOX}&limit=1&min_observations=1", headers=agency)
    assert answers[-1].json()["numberMatched"] == 2
    call("GET", f"/v1/anomalies?bbox={BOX}&mine=true", headers=phone.headers)
    call("GET", f"/v1/anomalies?bbox={BOX}&mine=true")
    call("GET", f"/v1/anomalies?bbox={BOX}", headers={"X-API-Key": "not-a-key"})
    call("GET", f"/v1/anomalies?bbox={BOX}&mine=true",
         headers={"Authorization": "Bearer not-a-token"})
    call("GET", "/v1/anomalies?bbox=-58.5,-34.7,-58.3,-34.5")
    call("GET", "/v1/anomalies?bbox=7,45,6,46")
    call("GET", "/v1/anomalies")
    call("GET", f"/v1/anomalies?bbox={BOX}&limit=0&offset=-1&mine=maybe")
    call("GET", f"/v1/anomalies/{anomaly_id}")
    call("GET", f"/v1/anomalies/{lone_id}")
    assert answers[-1].status_code == 404
    call("GET", f"/v1/anomalies/{lone_id}", headers=agency)
    call("GET", f"/v1/anomalies/{lone_id}", headers={"X-API-Key": "not-a-key"})
    call("GET", "/v1/anomalies/987654321")
    call("GET", "/v1/anomalies/abc")
    call("GET", f"/v1/anomalies/{anomaly_id}?geometry=point")
    call("GET", f"/v1/anomalies?bbox={BOX}&limit=1&f=csv", headers=agency)
    assert answers[-1].headers["content-type"].startswith("text/csv")
    call("GET", f"/v1/anomalies?bbox={BOX}&status=all", headers={"Accept": "text/csv"})
    call("GET", f"/v1/anomalies?bbox={BOX}&status=fixed&f=pdf")

    # roughness: as the anomalies
    stretch_id, lone_stretch = _stretches(client)
    call("GET", f"/v1/roughness?bbox={BOX}&limit=1")
    assert answers[-1].json()["numberMatched"] == 1  # the lone one is not published
    call("GET", f"/v1/roughness?bbox={BOX}&limit=1&geometry=point", headers=agency)
    assert answers[-1].json()["numberMatched"] == 2
    call("GET", f"/v1/roughness?bbox={BOX}&mine=true", headers=phone.headers)
    call("GET", f"/v1/roughness?bbox={BOX}&mine=true")
    call("GET", f"/v1/roughness?bbox={BOX}", headers={"X-API-Key": "not-a-key"})
    call("GET", "/v1/roughness?bbox=7,45,6,46")
    call("GET", f"/v1/roughness?bbox={BOX}&limit=0&geometry=curve")
    call("GET", f"/v1/roughness/{stretch_id}")
    call("GET", f"/v1/roughness?bbox={BOX}&limit=1&f=csv", headers=agency)
    assert answers[-1].headers["content-type"].startswith("text/csv")
    call("GET", f"/v1/roughness/{lone_stretch}")
    assert answers[-1].status_code == 404
    call("GET", f"/v1/roughness/{lone_stretch}", headers=agency)
    call("GET", f"/v1/roughness/{lone_stretch}", headers={"X-API-Key": "not-a-key"})
    call("GET", "/v1/roughness/abc")

    # the map page and an anomaly's profile picture: 200 (HTML, PNG), 401, 404, 422
    call("GET", "/")
    _seen_by(client, anomaly_id, done_id, phone.device_id)
    call("GET", f"/v1/anomalies/{anomaly_id}/profile.png")
    assert answers[-1].status_code == 200, answers[-1].text
    call("GET", f"/v1/anomalies/{lone_id}/profile.png")
    call("GET", f"/v1/anomalies/{anomaly_id}/profile.png", headers={"X-API-Key": "not-a-key"})
    call("GET", "/v1/anomalies/abc/profile.png")

    # OGC API Features: 200 (the landing page, conformance, collections, items with a next
    # link, an item; anyone's and an agency's), 400 (an OGC exception), 401, 404
    call("GET", "/ogc")
    call("GET", "/ogc?f=xml")
    call("GET", "/ogc/conformance?f=json")
    call("GET", "/ogc/conformance?limit=1")
    call("GET", "/ogc/collections")
    call("GET", "/ogc/collections", headers=agency)
    call("GET", "/ogc/collections", headers={"X-API-Key": "not-a-key"})
    call("GET", "/ogc/collections?bbox=1,2,3,4")
    call("GET", "/ogc/collections/anomalies")
    call("GET", "/ogc/collections/anomalies", headers={"X-API-Key": "not-a-key"})
    call("GET", "/ogc/collections/anomalies?f=html")
    call("GET", "/ogc/collections/roads")
    call("GET", f"/ogc/collections/anomalies/items?bbox={BOX}&limit=1", headers=agency)
    assert [link["rel"] for link in answers[-1].json()["links"]] == ["self", "collection", "next"]
    call("GET", f"/ogc/collections/anomalies/items?bbox={BOX}&limit=1&offset=1&datetime="
         "2026-01-01T00:00:00Z/..", headers=agency)
    call("GET", "/ogc/collections/anomalies/items", headers={"X-API-Key": "not-a-key"})
    call("GET", "/ogc/collections/anomalies/items?bbox=7,45,6,46")
    call("GET", "/ogc/collections/anomalies/items?limit=0&datetime=then")
    call("GET", "/ogc/collections/roads/items")
    call("GET", "/ogc/collections/roughness/items?limit=1&geometry=point")
    call("GET", f"/ogc/collections/anomalies/items/{anomaly_id}")
    call("GET", f"/ogc/collections/anomalies/items/{lone_id}")
    assert answers[-1].status_code == 404
    call("GET", f"/ogc/collections/anomalies/items/{lone_id}", headers=agency)
    call("GET", f"/ogc/collections/anomalies/items/{lone_id}", headers={"X-API-Key": "x"})
    call("GET", f"/ogc/collections/anomalies/items/{anomaly_id}?f=text")
    call("GET", "/ogc/collections/anomalies/items/abc")

    # vector tiles: 200 (a tile with the anomalies, an agency's, an empty one), 401, 404, 422
    call("GET", "/v1/tiles/anomalies/14/4685/8744.pbf")  # LIMA's tile
    assert len(answers[-1].content) > 0
    call("GET", "/v1/tiles/anomalies/14/4685/8744.pbf", headers=agency)
    call("GET", "/v1/tiles/anomalies/14/0/0.pbf")
    assert answers[-1].content == b""
    call("GET", "/v1/tiles/roughness/0/0/0.pbf")
    call("GET", "/v1/tiles/anomalies/0/0/0.pbf", headers={"X-API-Key": "not-a-key"})
    call("GET", "/v1/tiles/anomalies/2/4/0.pbf")
    call("GET", "/v1/tiles/roads/0/0/0.pbf")
    call("GET", "/v1/tiles/anomalies/0/0/zero.pbf")

    # a device's trips: listed (200, with a next link), 401, 422; deleted (204), 401, 404, 422
    call("GET", "/v1/trips?limit=1", headers=phone.headers)
    assert [link["rel"] for link in answers[-1].json()["links"]] == ["self", "next"]
    call("GET", "/v1/trips")
    call("GET", "/v1/trips?limit=0", headers=phone.headers)
    call("DELETE", f"/v1/trips/{parked_id}", headers=other.headers)
    call("DELETE", f"/v1/trips/{parked_id}")
    call("DELETE", "/v1/trips/" + "x" * 65, headers=phone.headers)
    call("DELETE", f"/v1/trips/{parked_id}", headers=phone.headers)
    assert answers[-1].status_code == 204, answers[-1].text

    # a device's token: rotated (200), revoked (204), and with no valid token 401
    leaving = Phone(client, "openapi leaving")
    call("POST", "/v1/devices/me/token", headers=leaving.headers)
    rotated = {"Authorization": f"Bearer {answers[-1].json()['token']}"}
    call("POST", "/v1/devices/me/token", headers=leaving.headers)
    call("DELETE", "/v1/devices/me", headers=rotated)
    call("DELETE", "/v1/devices/me", headers=rotated)

    # Sensor Logger's push: a URL (201, 401), its messages (200 stored and repeated, 404,
    # 413, 415, 422), revoked (204, 401)
    pusher = Phone(client, "openapi pusher")
    call("POST", "/v1/devices/me/push-url")
    push_path = call("POST", "/v1/devices/me/push-url", headers=pusher.headers).json()["path"]
    message = {"messageId": 0, "sessionId": "openapi", "deviceId": "openapi", "payload": [
        {"name": "accelerometer", "time": 1_767_225_600_000_000_000,
         "values": {"x": 0.0, "y": 0.0, "z": 9.8}}]}
    assert call("POST", push_path, json=message).status_code == 200
    call("POST", push_path, json=message)
    call("POST", push_path, content=b'{"messageId": ', headers={"Content-Type": "application/json"})
    call("POST", push_path + "x", json=message)
    call("POST", "/v1/push/sensorlogger/" + "s" * 201, json=message)
    push_limit = client.app.state.runtime.settings.push_max_message_bytes
    call("POST", push_path, content=gzip.compress(b" " * (push_limit + 1)),
         headers={"Content-Encoding": "gzip"})
    call("POST", push_path, json=message, headers={"Content-Encoding": "br"})
    call("DELETE", "/v1/devices/me/push-url")
    assert call("DELETE", "/v1/devices/me/push-url", headers=pusher.headers).status_code == 204
    assert call("POST", push_path, json=message).status_code == 404

    # rate limits: the registration and the upload beyond them (429 with Retry-After)
    path = tmp_path_factory.mktemp("openapi-limited") / "limited.sqlite3"
    limited = Settings(database_url=f"sqlite:///{path}", registration_rate_limit="1/hour",
                       upload_rate_limit="1/hour")
    with TestClient(create_app(limited)) as lc:
        eager = Phone(lc, "openapi eager")
        call("POST", "/v1/devices", c=lc, json={"label": "one too many"})
        upload = {**eager.headers, "Content-Type": "application/json"}
        assert call("POST", "/v1/trips", c=lc, content=parked_body,
                    headers=upload).status_code == 202
        call("POST", "/v1/trips", c=lc, content=done_body, headers=upload)
        assert [r.status_code for r in answers[-3:]] == [429, 202, 429]

    # the middleware in front of every route: an unknown Host (400), a body over the limit (413)
    path = tmp_path_factory.mktemp("openapi-guarded") / "guarded.sqlite3"
    guarded = Settings(database_url=f"sqlite:///{path}", allowed_hosts=["pavetrace.example"],
                       max_body_bytes=1024)
    with TestClient(create_app(guarded), base_url="http://pavetrace.example") as g:
        call("GET", "/healthz", c=g)
        call("GET", "/healthz", c=g, headers={"Host": "elsewhere.example"})
        call("POST", "/v1/devices", c=g, json={"label": "x" * 2000})
    return answers


def _path_parameters(template: str, path: str) -> dict[str, str]:
    """``{"trip_id": "abc"}`` from ``/v1/trips/{trip_id}`` and ``/v1/trips/abc``."""
    pattern = re.sub(r"\\{([^/]+?)\\}", r"(?P<\1>[^/]+)", re.escape(template))
    match = re.fullmatch(pattern, path)
    assert match is not None, (template, path)
    return match.groupdict()


def conformance_failures(schema, answers: list[httpx.Response]) -> list[str]:
    """What is wrong with each answer against the document: a route it does not have, a
    status it does not name for that route, or a media type, header or body other than the
    one it documents for that status."""
    failures = []
    for r in answers:
        method, path = r.request.method, r.request.url.path
        where = f"{method} {r.request.url.raw_path.decode()[:120]} -> {r.status_code}"
        operation = schema.find_operation_by_path(method, path)
        if operation is None:
            failures.append(f"{where}: no such route in the document")
            continue
        documented = set(operation.definition.raw["responses"])
        if str(r.status_code) not in documented:
            failures.append(f"{where}: the route documents only {sorted(documented)}")
        try:
            case = operation.Case(path_parameters=_path_parameters(operation.path, path))
            case.validate_response(r, checks=CHECKS)
        except (Failure, FailureGroup) as exc:  # one failed check, or a group of them
            failures.append(f"{where}: {exc}")
    return failures


def test_every_answer_is_documented_for_its_route_in_its_shape(schema, run):
    failures = conformance_failures(schema, run)
    assert not failures, "\n\n".join(failures)


def test_the_run_reaches_every_status_the_document_names(spec, run):
    seen: dict[tuple[str, str], set[str]] = {}
    for r in run:
        route = r.request.url.path
        for template in spec["paths"]:
            if re.fullmatch(re.sub(r"\{[^/]+\}", "[^/]+", template), route):
                route = template
        seen.setdefault((r.request.method, route), set()).add(str(r.status_code))
    missing = {}
    for template, operations in spec["paths"].items():
        for method, operation in operations.items():
            key = (method.upper(), template)
            unreached = (set(operation["responses"]) - seen.get(key, set())
                         - SAME_ANSWER_EVERY_ROUTE - NOT_PROVOKED.get(key, set()))
            if unreached:
                missing[key] = sorted(unreached)
    assert not missing, missing
    every_status = set().union(*seen.values())
    assert {"400", "413"} <= every_status  # the middleware's answers were checked too
    assert "500" not in every_status


def _answer(status: int, method: str, url: str, body, headers: dict | None = None):
    """An answer the service never gives, as an HTTP client would receive it."""
    answer = httpx.Response(status, json=body, headers=headers,
                            request=httpx.Request(method, f"http://testserver{url}"))
    answer.elapsed = timedelta(0)
    return answer


def test_the_check_fails_on_answers_the_document_does_not_name(schema):
    """The check above is no formality: each of these answers is refused."""
    fastapi_422 = {"detail": [{"loc": ["query", "bbox"], "msg": "Field required",
                               "type": "missing"}]}
    wrong = {  # what: (the answer, what the failure says)
        "FastAPI's own 422 (a list)": (
            _answer(422, "GET", "/v1/anomalies", fastapi_422), 'is not of type "string"'),
        "a status the route does not name": (
            _answer(418, "GET", "/v1/anomalies?bbox=1,2,3,4", {"detail": "I am a teapot."}),
            "the route documents only"),
        "an error with a member ErrorOut lacks": (
            _answer(404, "GET", "/v1/anomalies/5", {"detail": "No anomaly 5.", "code": 7}),
            "'code' was unexpected"),
        "a vehicle under its old names": (_answer(200, "GET", "/v1/vehicles/car", {
            "id": "car", "natural_frequency_hz": 1.3, "damping_ratio": 0.2, "wheelbase_m": None,
            "frequency_spread_hz": None, "damping_spread": None, "trips": 1,
            "updated_at": "2026-01-01T00:00:00Z"}),
            '"identified_frequency_median_hz" is a required property'),
        "503 without Retry-After": (
            _answer(503, "POST", "/v1/trips", {"detail": "Busy."}), "`Retry-After`"),
        "a 202 without Location": (
            _answer(202, "POST", "/v1/trips", {"trip_id": "t", "status": "queued"}),
            "`Location`"),
        "a 401 without WWW-Authenticate": (
            _answer(401, "GET", "/v1/trips/t", {"detail": "The bearer token is not valid."}),
            "`WWW-Authenticate`"),
    }
    for what, (answer, words) in wrong.items():
        failures = conformance_failures(schema, [answer])
        assert any(words in f for f in failures), (what, failures)
    fine = _answer(401, "GET", "/v1/trips/t", {"detail": "The bearer token is not valid."},
                   headers={"WWW-Authenticate": "Bearer"})
    assert conformance_failures(schema, [fine]) == []


def test_the_document_names_the_service_error_model(spec):
    text = json.dumps(spec)
    components = spec["components"]["schemas"]
    assert "HTTPValidationError" not in text
    assert "ValidationError" not in components
    assert components["ErrorOut"]["additionalProperties"] is False
    assert components["ErrorOut"]["properties"]["detail"]["type"] == "string"
    ours, ogc = ({"$ref": f"#/components/schemas/{name}"} for name in ("ErrorOut",
                                                                        "OGCException"))
    for template, operations in spec["paths"].items():
        for method, operation in operations.items():
            answers = operation["responses"]
            for status, answer in answers.items():
                if int(status) < 400:
                    continue
                schema = answer["content"]["application/json"]["schema"]
                assert set(answer["content"]) == {"application/json"}, (template, status)
                if not template.startswith("/ogc") or status in ("413", "500"):
                    assert schema == ours, (method, template, status)
                elif status == "400":  # a bad parameter, or the middleware's unknown Host
                    assert schema["anyOf"] == [ogc, ours], (method, template, status)
                else:  # the OGC API exception of the /ogc routes
                    assert schema == ogc, (method, template, status)
            if template.startswith("/ogc"):  # OGC API: a bad parameter is 400
                assert "422" not in answers, (method, template)
                assert "400" in answers, (method, template)
            elif operation.get("parameters") or operation.get("requestBody"):
                assert "422" in answers, (method, template)
            if operation.get("security"):
                assert "WWW-Authenticate" in answers["401"]["headers"], (method, template)
    upload = spec["paths"]["/v1/trips"]["post"]["responses"]
    assert upload["503"]["headers"]["Retry-After"]["required"] is True
    assert "Location" in upload["202"]["headers"]
    for layer in ("/v1/anomalies", "/v1/roughness"):
        geo = spec["paths"][layer]["get"]["responses"]["200"]["content"]
        assert set(geo) == {"application/geo+json", "text/csv"}


def test_vehicle_and_trip_figures_are_named_for_what_they_are(spec):
    components = spec["components"]["schemas"]
    vehicle = components["VehicleOut"]["properties"]
    assert {"identified_frequency_median_hz", "identified_damping_ratio_median",
            "identified_trips"} <= set(vehicle)
    assert not {"natural_frequency_hz", "damping_ratio", "trips"} & set(vehicle)
    trip = components["TripVehicle"]["properties"]
    assert {"frequency_used_hz", "damping_ratio_used", "identified_frequency_hz"} <= set(trip)
    assert "natural_frequency_hz" not in trip
    assert all(p.get("description") for p in (*vehicle.values(), *trip.values()))


_URL = re.compile(r"""https?://[^\s"'<>)]+""")
_REFERENCED = re.compile(
    r"""(?:src|href|spec-url)\s*=\s*["']([^"']+)["']|url:\s*["']([^"']+)["']""")


@pytest.mark.parametrize(("page", "assets"), [
    ("/docs", {"swagger-ui-bundle.js", "swagger-ui.css"}),
    ("/redoc", {"redoc.standalone.js"}),
])
def test_docs_pages_need_nothing_from_outside_the_service(client, page, assets):
    r = client.get(page)
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/html")
    html = r.text
    assert _URL.findall(html) == []
    referenced = {a or b for a, b in _REFERENCED.findall(html)}
    assert {ref.rsplit("/", 1)[-1] for ref in referenced} >= assets | {"openapi.json"}
    for ref in referenced:
        assert ref.startswith("/"), ref
        got = client.get(ref)
        assert got.status_code == 200, ref
        assert len(got.content) > 0, ref
        if ref.endswith(".js"):
            assert "javascript" in got.headers["content-type"], ref
        elif ref.endswith(".css"):
            assert got.headers["content-type"].startswith("text/css"), ref
    if page == "/docs":  # Swagger UI's online validator would send the document away
        assert "validatorUrl" in html
        assert re.search(r'"validatorUrl":\s*null', html)
