"""A device's life, on the embedded default and on the production stack (PostgreSQL with
PostGIS, Redis, a real worker): it lists its trips, deletes one (its detections leave the
map, the anomalies they fed are recomputed, one left with none disappears, also while a
worker is storing the trip's result), rotates or revokes its token; registrations and
uploads are rate-limited (counted in Redis on the production stack, by every API process
alike); raw uploads are dropped after their retention, the results kept."""

from __future__ import annotations

import itertools
import json
import threading
import time
from datetime import UTC, datetime, timedelta

import pytest
from alembic import command
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, func, select, text, update

from app.anomalies.models import Anomaly, Detection
from app.core.config import Settings
from app.devices.models import Device
from app.engine.recording import RecordingError
from app.fleet.phone import Phone
from app.importers.native import from_recording
from app.main import create_app
from app.run import alembic_config
from app.trips import jobs
from app.trips.decoding import read_upload
from app.trips.jobs import load_recording, store_result
from app.trips.models import Trip, TripProfile, TripUpload
from app.trips.service import create_trip

from .builders import anomaly, parked_recording, trip_result
from .conftest import TEST_RATE_LIMITS, wait_until

#: Far from the other tests' roads (Reykjavik), so that only these trips' anomalies are here;
#: each test drives a road of its own, PLACE_STEP_DEG further north.
ORIGIN = (64.10, -21.90)
PLACE_STEP_DEG = 0.02
_PLACES = itertools.count()


@pytest.fixture
def place() -> tuple[float, float]:
    """The start of this test's road."""
    return (ORIGIN[0] + next(_PLACES) * PLACE_STEP_DEG, ORIGIN[1])


def _box(place) -> str:
    """A bounding box around the 1 km road that starts at ``place``."""
    lat, lon = place
    return f"{lon - 0.01},{lat - 0.002},{lon + 0.01},{lat + 0.012}"


@pytest.fixture(scope="module")
def client(stack_client):
    return stack_client


def _body(client_trip_id: str, vehicle_id: str | None = None, seed: int = 0) -> bytes:
    return json.dumps(from_recording(parked_recording(seed=seed), client_trip_id=client_trip_id,
                                     vehicle_id=vehicle_id)).encode()


def _stored_trip(client, phone: Phone, client_trip_id: str, vehicle_id: str | None = None,
                 seed: int = 0) -> tuple[str, object]:
    """A trip stored as the upload stores it, its job not sent (the test plays the worker)."""
    runtime = client.app.state.runtime
    upload = read_upload(_body(client_trip_id, vehicle_id, seed), content_type="application/json",
                         filename=None, client_trip_id=None, vehicle_id=None, wheelbase_m=None,
                         received_at=time.time())
    with runtime.session_factory() as s:
        trip, created = create_trip(session=s, device=s.get(Device, phone.device_id),
                                    upload=upload)
        s.commit()
    assert created
    return trip.id, upload.decoded.recording


def _done_trip(client, phone: Phone, client_trip_id: str, found: list, *,
               vehicle_id: str | None = None, origin=ORIGIN) -> str:
    """A trip done with the detections ``found`` merged, stored as a worker stores it."""
    runtime = client.app.state.runtime
    trip_id, recording = _stored_trip(client, phone, client_trip_id, vehicle_id)
    with runtime.session_factory() as s:
        attempt = jobs.claim(s, trip_id, settings=runtime.settings)
        s.commit()
        assert attempt is not None
        assert store_result(session=s, settings=runtime.settings, trip_id=trip_id, claim=attempt,
                            recording=recording, result=trip_result(found, origin=origin))
        s.commit()
    return trip_id


def _bump(origin, at_m: float = 400.0):
    return anomaly("speed_bump", at_m, height_m=0.06, origin=origin)


def _pothole(origin, at_m: float = 600.0):
    return anomaly("pothole", at_m, height_m=-0.05, origin=origin)


def _db(client):
    return client.app.state.runtime.session_factory()


def _anomalies_of(client, trip_id: str) -> set[int]:
    with _db(client) as s:
        return set(s.scalars(select(Detection.anomaly_id).where(Detection.trip_id == trip_id)))


# -- GET /v1/trips -----------------------------------------------------------------------------

def test_a_device_lists_its_own_trips_newest_first_in_pages(client, place):
    phone, other = Phone(client, "lister"), Phone(client, "someone else")
    first = _done_trip(client, phone, "list-1", [_bump(place), _pothole(place)], origin=place)
    second, _ = _stored_trip(client, phone, "list-2", seed=1)
    third, _ = _stored_trip(client, phone, "list-3", seed=2)
    _stored_trip(client, other, "list-other")

    page = client.get("/v1/trips?limit=2", headers=phone.headers)
    assert page.status_code == 200, page.text
    body = page.json()
    assert [t["trip_id"] for t in body["trips"]] == [third, second]
    assert (body["numberMatched"], body["numberReturned"]) == (3, 2)
    links = {link["rel"]: link["href"] for link in body["links"]}
    assert links == {"self": "/v1/trips?limit=2", "next": "/v1/trips?offset=2&limit=2"}
    rest = client.get(links["next"], headers=phone.headers).json()
    assert [t["trip_id"] for t in rest["trips"]] == [first]
    assert (rest["numberMatched"], rest["numberReturned"]) == (3, 1)
    assert [link["rel"] for link in rest["links"]] == ["self"]

    done = rest["trips"][0]
    assert done["status"] == "done"
    assert (done["anomalies"], done["anomalies_published"]) == (2, 2)
    assert done["distance_m"] == pytest.approx(1000.0)
    assert done["duration_s"] == pytest.approx(200.0)
    assert done["source"] == "pavetrace-json"
    assert done["upload_kept"] is True
    assert done["uploaded_at"]
    assert done["finished_at"]
    queued = body["trips"][0]
    assert (queued["anomalies"], queued["anomalies_published"], queued["finished_at"]) == (
        None, 0, None)
    assert queued["duration_s"] == pytest.approx(20.0)

    assert client.get("/v1/trips").status_code == 401
    assert client.get("/v1/trips?limit=0", headers=phone.headers).status_code == 422
    assert client.get("/v1/trips?offset=-1", headers=phone.headers).status_code == 422
    mine = client.get("/v1/trips", headers=other.headers).json()
    assert mine["numberMatched"] == 1


def test_links_start_with_the_public_base_url(tmp_path):
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'links.sqlite3'}",
                        public_base_url="https://pavetrace.example.org/api")
    with TestClient(create_app(settings)) as c:
        phone = Phone(c)
        for i in range(2):
            assert phone.upload(parked_recording(seed=i), f"link-{i}").status_code == 202
        links = c.get("/v1/trips?limit=1", headers=phone.headers).json()["links"]
    assert {link["rel"]: link["href"] for link in links} == {
        "self": "https://pavetrace.example.org/api/v1/trips?limit=1",
        "next": "https://pavetrace.example.org/api/v1/trips?offset=1&limit=1"}


# -- DELETE /v1/trips/{id} ----------------------------------------------------------------------

def test_deleting_a_trip_takes_its_detections_off_the_map(client, place):
    owner, other = Phone(client, "deleter"), Phone(client, "shares a bump")
    mine = _done_trip(client, owner, "delete-mine", [_bump(place), _pothole(place)],
                      vehicle_id="car-d", origin=place)
    theirs = _done_trip(client, other, "delete-theirs", [_bump(place)], origin=place)
    bump, = _anomalies_of(client, theirs)
    pothole, = _anomalies_of(client, mine) - {bump}
    with _db(client) as s:
        assert s.get(Anomaly, bump).devices == 2
    assert client.get(f"/v1/anomalies/{bump}").status_code == 200
    assert client.get("/v1/vehicles/car-d", headers=owner.headers).json()["identified_trips"] == 1

    # someone else's trip is not there for them: 404, as a trip that does not exist
    for r in (client.delete(f"/v1/trips/{mine}", headers=other.headers),
              client.delete("/v1/trips/no-such-trip", headers=owner.headers)):
        assert r.status_code == 404, r.text
        assert r.json()["detail"].startswith("This device has no trip")
    assert client.delete(f"/v1/trips/{mine}").status_code == 401
    assert client.delete("/v1/trips/" + "x" * 65, headers=owner.headers).status_code == 422
    assert owner.trip(mine).status_code == 200

    r = client.delete(f"/v1/trips/{mine}", headers=owner.headers)
    assert (r.status_code, r.content) == (204, b"")
    assert owner.trip(mine).status_code == 404
    assert client.get(f"/v1/trips/{mine}/profile", headers=owner.headers).status_code == 404
    assert client.delete(f"/v1/trips/{mine}", headers=owner.headers).status_code == 404
    assert mine not in [t["trip_id"] for t in client.get("/v1/trips", headers=owner.headers)
                        .json()["trips"]]
    with _db(client) as s:
        assert s.get(Trip, mine) is None
        assert s.get(TripUpload, mine) is None
        assert s.get(TripProfile, mine) is None
        assert s.scalar(select(func.count()).select_from(Detection)
                        .where(Detection.trip_id == mine)) == 0
        # the pothole only this trip saw is gone; the shared bump is recomputed without it
        assert s.get(Anomaly, pothole) is None
        left = s.get(Anomaly, bump)
        assert (left.observations, left.devices) == (1, 1)
    assert client.get(f"/v1/anomalies/{pothole}").status_code == 404
    # the vehicle's median no longer rests on the deleted trip
    assert client.get("/v1/vehicles/car-d", headers=owner.headers).json()["identified_trips"] == 0

    # the last trip that saw the bump deleted: the bump leaves the public map
    assert client.delete(f"/v1/trips/{theirs}", headers=other.headers).status_code == 204
    assert client.get(f"/v1/anomalies/{bump}").status_code == 404
    public = client.get(f"/v1/anomalies?bbox={_box(place)}").json()
    assert public["numberMatched"] == 0, public


def test_a_worker_that_stores_after_the_delete_stores_nothing(client, place):
    """Deleted while processing: the result's first UPDATE finds no row under the claim."""
    runtime = client.app.state.runtime
    phone = Phone(client, "deleted mid-trip")
    trip_id, recording = _stored_trip(client, phone, "mid-trip")
    with runtime.session_factory() as s:
        attempt = jobs.claim(s, trip_id, settings=runtime.settings)
        s.commit()
    assert attempt == 1
    assert phone.trip(trip_id).json()["status"] == "processing"

    assert client.delete(f"/v1/trips/{trip_id}", headers=phone.headers).status_code == 204

    with runtime.session_factory() as s:
        assert not jobs.renew(s, trip_id, attempt, settings=runtime.settings)
        stored = store_result(session=s, settings=runtime.settings, trip_id=trip_id,
                              claim=attempt, recording=recording,
                              result=trip_result([_bump(place, 450), _pothole(place, 650)],
                                                 origin=place))
        s.commit()
    assert stored is False
    with _db(client) as s:
        assert s.get(Trip, trip_id) is None
        assert s.scalar(select(func.count()).select_from(Detection)
                        .where(Detection.trip_id == trip_id)) == 0
        assert s.scalar(select(func.count()).select_from(TripProfile)
                        .where(TripProfile.trip_id == trip_id)) == 0
    assert client.get(f"/v1/anomalies?bbox={_box(place)}").json()["numberMatched"] == 0
    # the job the broker may still deliver finds nothing to claim, and the attempt's
    # recording cannot be read again
    with runtime.session_factory() as s:
        assert jobs.claim(s, trip_id, settings=runtime.settings) is None
        with pytest.raises(RecordingError, match="deleted"):
            load_recording(s, s.get(Trip, trip_id))


def test_a_delete_waits_for_a_result_being_stored_and_then_takes_it_out(client, place):
    """Deleted while the worker's transaction that stores the result is open: the delete
    waits for the trip's row (locked by that transaction's first UPDATE), then takes out
    what the worker stored."""
    runtime = client.app.state.runtime
    phone = Phone(client, "deleted while stored")
    trip_id, recording = _stored_trip(client, phone, "while-stored")
    worker = runtime.session_factory()
    try:
        attempt = jobs.claim(worker, trip_id, settings=runtime.settings)
        worker.commit()
        assert store_result(session=worker, settings=runtime.settings, trip_id=trip_id,
                            claim=attempt, recording=recording,
                            result=trip_result([_bump(place, 420), _pothole(place, 620)],
                                               origin=place))
        worker.flush()
        answers = []
        deleting = threading.Thread(target=lambda: answers.append(
            client.delete(f"/v1/trips/{trip_id}", headers=phone.headers)))
        deleting.start()
        deleting.join(1.0)
        assert deleting.is_alive(), "the delete did not wait for the worker's transaction"
        stored = set(worker.scalars(select(Detection.anomaly_id)
                                    .where(Detection.trip_id == trip_id)))
        assert len(stored) == 2
        worker.commit()
    finally:
        worker.close()
    deleting.join(30)
    assert answers[0].status_code == 204, answers[0].text
    with _db(client) as s:
        assert s.get(Trip, trip_id) is None
        assert s.scalar(select(func.count()).select_from(Detection)
                        .where(Detection.trip_id == trip_id)) == 0
        assert [a for a in stored if s.get(Anomaly, a) is not None] == []


# -- the token ----------------------------------------------------------------------------------

def test_a_rotated_token_replaces_the_old_one_at_once(client, place):
    phone = Phone(client, "rotates")
    trip = _done_trip(client, phone, "rotated", [_bump(place, 430)], origin=place)
    old = phone.headers
    r = client.post("/v1/devices/me/token", headers=old)
    assert r.status_code == 200, r.text
    assert r.json()["device_id"] == phone.device_id
    new = {"Authorization": f"Bearer {r.json()['token']}"}
    assert r.json()["token"] != phone.token
    for answer in (client.get("/v1/trips", headers=old),
                   client.get(f"/v1/trips/{trip}", headers=old),
                   client.post("/v1/devices/me/token", headers=old)):
        assert answer.status_code == 401, answer.text
        assert answer.headers["WWW-Authenticate"] == "Bearer"
    # the device keeps its trips under its new token
    assert [t["trip_id"] for t in client.get("/v1/trips", headers=new).json()["trips"]] == [trip]
    assert client.get(f"/v1/trips/{trip}", headers=new).status_code == 200
    assert client.post("/v1/devices/me/token").status_code == 401
    assert client.delete(f"/v1/trips/{trip}", headers=new).status_code == 204


def test_a_revoked_device_keeps_its_published_detections(client, place):
    phone, other = Phone(client, "revoked"), Phone(client, "still here")
    trip = _done_trip(client, phone, "revoked-trip", [_bump(place, 480)], origin=place)
    fed = _anomalies_of(client, trip)
    assert len(fed) == 1
    r = client.delete("/v1/devices/me", headers=phone.headers)
    assert (r.status_code, r.content) == (204, b"")
    for answer in (client.get("/v1/trips", headers=phone.headers),
                   client.post("/v1/trips", content=_body("after"),
                               headers={**phone.headers, "Content-Type": "application/json"}),
                   client.post("/v1/devices/me/token", headers=phone.headers),
                   client.delete("/v1/devices/me", headers=phone.headers)):
        assert answer.status_code == 401, answer.text
    assert client.delete("/v1/devices/me").status_code == 401
    # its trip and the anomaly it fed stay as they were
    assert _anomalies_of(client, trip) == fed
    with _db(client) as s:
        assert s.get(Trip, trip).status == "done"
        assert s.get(Device, phone.device_id).revoked_at is not None
    assert client.get("/v1/trips", headers=other.headers).status_code == 200
    assert client.delete(f"/v1/trips/{trip}", headers=other.headers).status_code == 404


# -- rate limits --------------------------------------------------------------------------------

@pytest.fixture
def limited(client, tmp_path):
    """Apps with the default rate limits: on the stack's database, broker and Redis (the
    production stack), or each on a SQLite file of its own (the embedded default)."""
    base = client.app.state.runtime.settings
    opened = []

    def make(**overrides) -> TestClient:
        values = {key: Settings.model_fields[key].default for key in TEST_RATE_LIMITS}
        values.update(overrides)
        if base.broker_url is None:
            values["database_url"] = f"sqlite:///{tmp_path / f'limited{len(opened)}.sqlite3'}"
        settings = Settings(**{**base.model_dump(), **values})
        c = TestClient(create_app(settings), client=(_address(), 50000))
        opened.append(c.__enter__())
        return c

    yield make
    for c in opened:
        c.__exit__(None, None, None)


def _register(c, **kwargs):
    return c.post("/v1/devices", json={"label": "limited"}, **kwargs)


_ADDRESSES = itertools.count(1)


def _address() -> str:
    """An address no other test of the run registered from (the counts in Redis outlive an
    app)."""
    n = next(_ADDRESSES)
    return f"198.51.{100 + n // 250}.{n % 250 + 1}"


def test_the_eleventh_registration_from_one_address_is_429(limited):
    c = limited()
    assert c.app.state.runtime.settings.registration_rate_limit == "10/hour"
    forwarded = {"X-Forwarded-For": "203.0.113.99"}
    for _ in range(10):
        assert _register(c).status_code == 201
    # X-Forwarded-For is not trusted by default: writing another address changes nothing
    r = _register(c, headers=forwarded)
    assert r.status_code == 429, r.text
    assert 3500 <= int(r.headers["Retry-After"]) <= 3600
    assert set(r.json()) == {"detail"}
    assert r.json()["detail"].startswith("Too many devices were registered from this address "
                                         "(at most 10 an hour)")
    assert _register(c).status_code == 429  # refused ones are not counted, still refused
    # another address is counted for itself
    with TestClient(c.app, client=(_address(), 50000)) as elsewhere:
        assert _register(elsewhere).status_code == 201


def test_behind_a_trusted_proxy_the_forwarded_address_counts(limited):
    c = limited(trusted_proxy_hops=1, registration_rate_limit="2/hour")
    client_a, client_b = _address(), _address()
    # the proxy appends the address it saw; what a client wrote itself stands to the left
    spoofing = {"X-Forwarded-For": f"{_address()}, {client_a}"}
    assert _register(c, headers={"X-Forwarded-For": client_a}).status_code == 201
    assert _register(c, headers=spoofing).status_code == 201
    assert _register(c, headers={"X-Forwarded-For": client_a}).status_code == 429
    assert _register(c, headers={"X-Forwarded-For": client_b}).status_code == 201


def test_only_new_trips_count_against_the_upload_limit(limited):
    """A retry of a stored trip (200) and a body refused (422) cost nothing of the limit:
    a phone that sends again what it was told to send again is not locked out."""
    c = limited(upload_rate_limit="2/hour")
    phone = Phone(c, "retries")
    assert phone.upload(parked_recording(seed=1), "count-1").status_code == 202
    for _ in range(3):
        assert phone.upload(parked_recording(seed=1), "count-1").status_code == 200
    bad = c.post("/v1/trips", content=b'{"client_trip_id": "bad"}',
                 headers={**phone.headers, "Content-Type": "application/json"})
    assert bad.status_code == 422, bad.text
    assert phone.upload(parked_recording(seed=2), "count-2").status_code == 202
    assert phone.upload(parked_recording(seed=3), "count-3").status_code == 429


def test_a_forwarded_header_shorter_than_the_trusted_hops_is_the_clients_own(limited):
    """Two trusted proxies append two entries; a request with one entry came around them,
    and that entry is whatever its sender wrote: the peer's address counts, not it."""
    c = limited(trusted_proxy_hops=2, registration_rate_limit="2/hour")
    for _ in range(2):
        assert _register(c, headers={"X-Forwarded-For": _address()}).status_code == 201
    assert _register(c, headers={"X-Forwarded-For": _address()}).status_code == 429


def test_uploads_beyond_the_limit_are_429_for_that_device_only(limited):
    c = limited(upload_rate_limit="3/hour")
    phone, other = Phone(c, "uploads a lot"), Phone(c, "uploads once")
    for i in range(3):
        assert phone.upload(parked_recording(seed=i), f"limited-{i}").status_code == 202
    r = phone.upload(parked_recording(seed=9), "limited-9")
    assert r.status_code == 429, r.text
    assert 3500 <= int(r.headers["Retry-After"]) <= 3600
    assert r.json()["detail"].startswith("This device sent more uploads than it may (at most "
                                         "3 an hour)")
    # nothing was stored
    assert c.get("/v1/trips", headers=phone.headers).json()["numberMatched"] == 3
    assert other.upload(parked_recording(seed=9), "limited-9").status_code == 202
    # a new token does not start a new count: the count is the device's
    token = c.post("/v1/devices/me/token", headers=phone.headers).json()["token"]
    phone.headers = {"Authorization": f"Bearer {token}"}
    assert phone.upload(parked_recording(seed=9), "limited-9").status_code == 429


@pytest.mark.postgres
def test_every_api_process_sees_the_same_counts_in_redis(production_settings):
    """Two API processes of the production stack (two apps on one Redis) share one count."""
    settings = Settings(**{**production_settings.model_dump(), "trusted_proxy_hops": 1,
                           **{key: Settings.model_fields[key].default
                              for key in TEST_RATE_LIMITS}})
    address = {"X-Forwarded-For": _address()}
    with TestClient(create_app(settings)) as first, TestClient(create_app(settings)) as second:
        for c in (first, second) * 5:
            assert _register(c, headers=address).status_code == 201
        assert _register(first, headers=address).status_code == 429
        assert _register(second, headers=address).status_code == 429


def test_a_rate_that_is_no_rate_is_refused():
    with pytest.raises(ValueError, match="PAVETRACE_UPLOAD_RATE_LIMIT is 'lots'"):
        Settings(upload_rate_limit="lots")
    assert Settings(registration_rate_limit="").registration_rate_limit == ""


# -- raw upload retention -----------------------------------------------------------------------

def _age(client, trip_id: str, days: float) -> None:
    with _db(client) as s:
        s.execute(update(Trip).where(Trip.id == trip_id).values(
            uploaded_at=datetime.now(UTC) - timedelta(days=days)))
        s.commit()


def test_uploads_past_their_retention_are_dropped_and_the_results_kept(client, place):
    runtime = client.app.state.runtime
    settings = Settings(**{**runtime.settings.model_dump(), "raw_upload_retention_batch": 1})
    sweeper = jobs.Sweeper(session_factory=runtime.session_factory, settings=settings,
                           send=lambda _trip_id: None)
    phone = Phone(client, "retention")
    old = _done_trip(client, phone, "old", [_bump(place, 440)], origin=place)
    young = _done_trip(client, phone, "young", [_bump(place, 460)], origin=place)
    waiting, _ = _stored_trip(client, phone, "old but queued", seed=3)
    _age(client, old, 31)
    _age(client, young, 29)
    _age(client, waiting, 40)
    now = datetime.now(UTC)

    dropped = []
    while n := sweeper.drop_expired_uploads(now=now):  # one upload a batch
        assert n == 1
        dropped.append(n)
    assert len(dropped) >= 1
    out = {t: phone.trip(t).json() for t in (old, young, waiting)}
    assert out[old]["upload_kept"] is False
    assert out[old]["upload_dropped_at"] is not None
    assert out[young]["upload_kept"] is True
    assert out[young]["upload_dropped_at"] is None
    assert out[waiting]["upload_kept"] is True  # not processed yet: it still needs it
    # the result stays: anomalies, profile, detections on the map
    assert out[old]["status"] == "done"
    assert len(out[old]["anomalies"]) == 1
    assert client.get(f"/v1/trips/{old}/profile", headers=phone.headers).status_code == 200
    assert _anomalies_of(client, old)
    listed = {t["trip_id"]: t for t in client.get("/v1/trips", headers=phone.headers)
              .json()["trips"]}
    assert (listed[old]["upload_kept"], listed[young]["upload_kept"]) == (False, True)
    with _db(client) as s:
        row = s.get(TripUpload, old)
        assert (row.data, row.sha256 is not None) == (b"", True)
        # it can never be processed again, and says why
        with pytest.raises(RecordingError, match="dropped after its retention"):
            load_recording(s, s.get(Trip, old))
    # the same body again is still a retry (its hash is kept), another body still a conflict
    headers = {**phone.headers, "Content-Type": "application/json"}
    again = client.post("/v1/trips", content=_body("old"), headers=headers)
    assert (again.status_code, again.json()["trip_id"]) == (200, old)
    assert client.post("/v1/trips", content=_body("old", seed=5),
                       headers=headers).status_code == 409
    # two days on, the young one is past its 30 days too
    assert sweeper.drop_expired_uploads(now=now + timedelta(days=2)) == 1
    assert phone.trip(young).json()["upload_kept"] is False
    # a retention of 0 keeps every upload for ever
    keep = jobs.Sweeper(session_factory=runtime.session_factory, send=lambda _t: None,
                        settings=Settings(**{**settings.model_dump(),
                                             "raw_upload_retention_days": 0}))
    _age(client, waiting, 400)
    assert keep.drop_expired_uploads(now=now) == 0


def test_the_embedded_sweep_drops_old_uploads_by_itself(tmp_path):
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'retention.sqlite3'}",
                        sweep_interval_s=0.2, raw_upload_retention_interval_s=0.5)
    with TestClient(create_app(settings)) as c:
        phone = Phone(c, "sweep")
        trip_id = phone.upload(parked_recording(), "swept").json()["trip_id"]
        assert phone.wait(trip_id, timeout=60)["status"] in ("done", "failed")
        _age(c, trip_id, 31)
        wait_until(lambda: phone.trip(trip_id).json()["upload_kept"] is False, 20,
                   "the sweep to drop the upload")


# -- the migration --------------------------------------------------------------------------

def _counts_filled_by_the_migration(url: str) -> None:
    config = alembic_config(url)
    command.upgrade(config, "0004")
    engine = create_engine(url)
    now = datetime(2026, 6, 1, tzinfo=UTC)
    result = json.dumps({"anomalies": [{"type": "pothole"}, {"type": "speed_bump"},
                                       {"type": "pothole"}], "roughness": []})
    with engine.begin() as conn:
        conn.execute(text("INSERT INTO devices (id, token_hash, created_at) VALUES "
                          "('d', 'h', :now)"), {"now": now})
        for trip_id, value in (("done", result), ("failed", None)):
            conn.execute(text(
                "INSERT INTO trips (id, device_id, client_trip_id, status, source, notes, "
                "start_time_known, uploaded_at, enqueued_at, attempts, result) VALUES (:id, "
                "'d', :id, 'done', 'native', '[]', :yes, :now, :now, 1, :result)"),
                {"id": trip_id, "now": now, "yes": True, "result": value})
    engine.dispose()
    command.upgrade(config, "0005")
    engine = create_engine(url)
    with engine.connect() as conn:
        counts = dict(conn.execute(text("SELECT id, anomaly_count FROM trips")).all())
    engine.dispose()
    assert counts == {"done": 3, "failed": None}
    command.downgrade(config, "0004")
    command.upgrade(config, "head")


def test_sqlite_migration_counts_the_anomalies_of_stored_results(tmp_path):
    _counts_filled_by_the_migration(f"sqlite:///{tmp_path / 'm5.sqlite3'}")


@pytest.mark.postgres
def test_postgres_migration_counts_the_anomalies_of_stored_results():
    from .conftest import drop_postgres_database, fresh_postgres_database

    name = "pavetrace_test_migration_0005"
    url = fresh_postgres_database(name)
    try:
        _counts_filled_by_the_migration(url)
    finally:
        drop_postgres_database(name)
