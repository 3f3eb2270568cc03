"""Sensor Logger's HTTP Push through the whole service, on the embedded default (SQLite, the
in-process worker, and ``pavetrace serve`` killed between messages) and on the production
stack (PostgreSQL with PostGIS, Redis, a real ``pavetrace worker``).

A simulated drive is written as the app's push messages (``app.simulator.push``) and
posted with 5 % of them duplicated and 5 % reordered, and 5 % lost: the trip it makes is
``recording`` from the first message, then, once the session is quiet, gives the anomalies
of the same drive uploaded as the app's export (within 5 cm and 1 mm when no message was
lost; when some were, no anomaly where a loss left a gap)."""

from __future__ import annotations

import gzip
import hashlib
import json
import os
import signal
import zlib

import httpx
import numpy as np
import orjson
import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sqlalchemy import func, select, update

from app.anomalies.geo import distance_m
from app.fleet.phone import PushingPhone, unreliable_delivery
from app.importers.sensorlogger import PUSH_SENSORS
from app.main import create_app
from app.push import repository, service
from app.push.endpoints import PushLane
from app.push.models import PushMessage, PushSecret, PushSession
from app.push.schemas import PushAccepted
from app.simulator.export import sensorlogger_zip
from app.simulator.halfcar import random_car
from app.simulator.push import sensorlogger_push_messages
from app.simulator.road import make_road
from app.simulator.trip import simulate_trip
from app.trips.models import TripUpload

from .test_recovery import _free_port, _serve

#: The issue's tolerances between a pushed drive and the same drive uploaded as one file.
SAME_POSITION_M = 0.05
SAME_HEIGHT_M = 0.001
#: With messages lost, the car is identified from less driving and the GPS has gaps: an
#: anomaly away from the gaps is still the file's, within these (measured: 0.47 m and 4 mm
#: at most over four delivery seeds of this drive).
NEAR_POSITION_M = 1.0
NEAR_HEIGHT_M = 0.01


@pytest.fixture(scope="module")
def drive():
    """About 90 s over 500 m at up to 8 m/s, three bumps and two potholes."""
    road = make_road(11, length_m=500.0, n_bumps=3, n_potholes=2, margin_m=100.0,
                     bump_length_m=(0.5, 1.0), bump_height_m=(0.05, 0.09),
                     pothole_depth_m=(0.04, 0.07), pothole_length_m=(0.6, 1.2))
    return simulate_trip(road, random_car(np.random.default_rng(3)), seed=5,
                         cruise_speed_mps=8.0)


@pytest.fixture(scope="module")
def stack(stack_client):
    """The whole app on the embedded default, then on the production stack (conftest's)."""
    settings = stack_client.app.state.runtime.settings
    return ("production" if settings.broker_url else "embedded"), settings, stack_client


@pytest.fixture(scope="module")
def uploaded(stack, drive) -> dict:
    """The same drive uploaded as the app's zipped CSV export, processed."""
    _kind, _settings, client = stack
    phone = PushingPhone(client, "uploads its export")
    r = client.post("/v1/trips", content=sensorlogger_zip(drive.recording),
                    headers={**phone.headers, "Content-Type": "application/zip"})
    assert r.status_code == 202, r.text
    done = phone.wait(r.json()["trip_id"])
    assert done["status"] == "done", done["error"]
    assert len(done["anomalies"]) >= 3
    return done


def _match(found: list[dict], reference: list[dict], *, position_m: float,
           height_m: float) -> None:
    """Every anomaly found is one of the reference's: the same type, within the bounds."""
    for a in found:
        best = min(reference, key=lambda b: distance_m(a["lat"], a["lon"], b["lat"], b["lon"]))
        off = distance_m(a["lat"], a["lon"], best["lat"], best["lon"])
        assert (a["type"], off <= position_m, abs(a["height_m"] - best["height_m"]) <= height_m
                ) == (best["type"], True, True), (a, best, off)


def _rows(client, model, **where) -> int:
    with client.app.state.runtime.session_factory() as s:
        return s.scalar(select(func.count()).select_from(model).filter_by(**where))


def test_a_pushed_drive_records_then_gives_the_anomalies_of_its_export(stack, drive, uploaded):
    kind, _settings, client = stack
    phone = PushingPhone(client, "pushes")
    phone.push_url()
    messages = sensorlogger_push_messages(drive.recording, session_id=f"clean-{kind}")
    sent, lost = unreliable_delivery(messages, np.random.default_rng(1), lost=0.0)
    assert not lost
    assert len(sent) > len(messages)
    half = len(sent) // 2
    answers = phone.push_all(sent[:half])
    trip_id = answers[0]["trip_id"]

    # the trip exists from the first message: recording, with its duration and samples so far
    live = phone.trip(trip_id).json()
    assert (live["status"], live["source"]) == ("recording", "sensorlogger-push")
    assert 0 < live["duration_s"] < drive.recording.duration_s
    assert 0 < live["samples"] < drive.recording.accelerometer.t.size
    listed = client.get("/v1/trips", headers=phone.headers).json()["trips"]
    assert [(t["trip_id"], t["status"]) for t in listed] == [(trip_id, "recording")]

    answers += phone.push_all(sent[half:])
    assert {a["trip_id"] for a in answers} == {trip_id}
    outcomes = [a["outcome"] for a in answers]
    assert (outcomes.count("stored"), outcomes.count("repeat")) == (
        len(messages), len(sent) - len(messages))
    assert phone.trip(trip_id).json()["samples"] == drive.recording.accelerometer.t.size

    done = phone.wait(trip_id)
    assert done["status"] == "done", done["error"]
    assert done["samples"] == drive.recording.accelerometer.t.size
    assert any("more than once" in n for n in done["notes"])
    assert len(done["anomalies"]) == len(uploaded["anomalies"])
    _match(done["anomalies"], uploaded["anomalies"], position_m=SAME_POSITION_M,
           height_m=SAME_HEIGHT_M)
    # the messages went once the trip was stored; its raw upload is the app's export
    assert _rows(client, PushMessage, device_id=phone.device_id) == 0
    assert _rows(client, TripUpload, trip_id=trip_id) == 1


def _road_distance(road, lat: float, lon: float) -> float:
    """Where on the road (m) a position lies: the nearest point of its route."""
    s = np.arange(0.0, road.length_m, 0.05)
    points = np.array([road.route.position(x) for x in s])
    return float(s[np.argmin(np.hypot(points[:, 0] - lat, (points[:, 1] - lon)
                                      * np.cos(np.radians(lat))))])


def _gaps(drive, messages: list[dict], lost: set[int]) -> list[tuple[float, float]]:
    """The stretches of road (m, front wheel) with no reading because a message was lost,
    widened by the wheelbase behind (the rear axle crosses them later)."""
    truth = drive.truth
    out = []
    for i, m in enumerate(messages):
        if m["messageId"] not in lost:
            continue
        before = max(r["time"] for r in messages[i - 1]["payload"]) / 1e9
        after = min(r["time"] for r in messages[i + 1]["payload"]) / 1e9
        s0, s1 = np.interp([before, after], truth.t_s, truth.front_distance_m) + truth.start_m
        out.append((float(s0) - truth.wheelbase_m, float(s1)))
    return out


def test_lost_messages_leave_gaps_without_anomalies(stack, drive, uploaded):
    kind, _settings, client = stack
    phone = PushingPhone(client, "loses messages")
    phone.push_url()
    messages = sensorlogger_push_messages(drive.recording, session_id=f"lossy-{kind}")
    sent, lost = unreliable_delivery(messages, np.random.default_rng(0))
    assert len(lost) == round(0.05 * len(messages))
    answers = phone.push_all(sent)
    done = phone.wait(answers[0]["trip_id"])
    assert done["status"] == "done", done["error"]
    assert any(f"{len(lost)} messages between those never arrived" in n for n in done["notes"])
    assert done["diagnostics"]["parts"] > 1  # cut at the gaps
    assert done["samples"] < drive.recording.accelerometer.t.size
    assert done["anomalies"]
    gaps = _gaps(drive, messages, lost)
    for a in done["anomalies"]:
        at = _road_distance(drive.truth.road, a["lat"], a["lon"])
        assert not any(s0 <= at <= s1 for s0, s1 in gaps), (a, at, gaps)
    _match(done["anomalies"], uploaded["anomalies"], position_m=NEAR_POSITION_M,
           height_m=NEAR_HEIGHT_M)


def test_an_api_restart_between_messages_loses_nothing(stack, drive, uploaded):
    """Half the messages to one API process, which stops; the rest, with repeats of the
    first half, to a new one (on the production stack: any number of API processes behind
    one URL, the store being the database)."""
    kind, settings, client = stack
    phone = PushingPhone(client, "api restarted")
    phone.push_url()
    messages = sensorlogger_push_messages(drive.recording, session_id=f"restart-{kind}")
    half = len(messages) // 2
    phone.push_all(messages[:half])
    if kind == "production":
        with TestClient(create_app(settings)) as other:
            answers = phone.push_all(messages[half:] + messages[:5], client=other)
    else:  # one SQLite file, one embedded worker at a time: the same app again
        answers = phone.push_all(messages[half:] + messages[:5])
    assert [a["outcome"] for a in answers[-5:]] == ["repeat"] * 5
    done = phone.wait(answers[0]["trip_id"])
    assert done["status"] == "done", done["error"]
    assert done["samples"] == drive.recording.accelerometer.t.size
    _match(done["anomalies"], uploaded["anomalies"], position_m=SAME_POSITION_M,
           height_m=SAME_HEIGHT_M)


# -- the push URL, the messages' checks and the session's rules (embedded) ----------------

@pytest.fixture(scope="module")
def embedded(embedded_settings):
    with TestClient(create_app(embedded_settings)) as client:
        yield client


def test_the_push_url_is_a_hashed_secret_that_can_be_revoked(embedded, drive):
    phone = PushingPhone(embedded, "secret")
    r = embedded.post("/v1/devices/me/push-url", headers=phone.headers)
    assert r.status_code == 201, r.text
    url, path = r.json()["url"], r.json()["path"]
    assert url == "http://testserver" + path
    assert path.startswith("/v1/push/sensorlogger/")
    secret = path.rsplit("/", 1)[1]
    assert len(secret) >= 43
    with embedded.app.state.runtime.session_factory() as s:
        rows = list(s.scalars(select(PushSecret).where(PushSecret.device_id == phone.device_id)))
    assert [row.secret_hash for row in rows] == [hashlib.sha256(secret.encode()).hexdigest()]
    phone.push_path = path
    first = sensorlogger_push_messages(drive.recording, session_id="secret")[0]
    assert phone.push(first).status_code == 200
    assert embedded.post("/v1/devices/me/push-url").status_code == 401

    newer = phone.push_url()  # a new URL: the one before stops working
    phone.push_path = path
    gone = phone.push(first)
    assert gone.status_code == 404
    assert "not valid" in gone.json()["detail"]
    phone.push_path = newer
    assert phone.push(first).json()["outcome"] == "repeat"
    assert embedded.delete("/v1/devices/me/push-url", headers=phone.headers).status_code == 204
    assert phone.push(first).status_code == 404
    phone.push_url()
    assert embedded.delete("/v1/devices/me", headers=phone.headers).status_code == 204
    assert phone.push(first).status_code == 404  # a revoked device's URL stops too


def test_messages_that_are_not_the_apps_are_refused_with_a_sentence(embedded):
    phone = PushingPhone(embedded, "bad messages")
    path = phone.push_url()
    good = {"messageId": 0, "sessionId": "s", "deviceId": "d", "payload": [
        {"name": "accelerometer", "time": 1_767_225_600_000_000_000,
         "values": {"x": 0.1, "y": 0.2, "z": 9.8}}]}
    reading = good["payload"][0]
    cases = {
        b"not json": ("body", "not valid JSON"),
        b"[1, 2]": ("body", "not a JSON object"),
        json.dumps({**good, "messageId": -1}).encode(): ("messageId", "whole number"),
        json.dumps({**good, "sessionId": ""}).encode(): ("sessionId", "sessionId"),
        json.dumps({k: v for k, v in good.items() if k != "payload"}).encode():
            ("payload", "missing"),
        json.dumps({**good, "payload": {"x": 1}}).encode(): ("payload", "not a list"),
        json.dumps({**good, "payload": [{**reading, "values": {"x": 1, "y": 2}}]}).encode():
            ("payload[0].z", "no number for 'z'"),
        json.dumps({**good, "payload": [{**reading, "time": "yesterday"}]}).encode():
            ("payload[0].time", "epoch nanoseconds"),
        json.dumps({**good, "payload": [{**reading, "values": {"x": "a", "y": 0, "z": 0}}]}
                   ).encode(): ("payload[0].x", "not a number"),
        # a list where a number belongs: refused now, or it would break the session's close
        json.dumps({**good, "payload": [{**reading, "values": {"x": [1], "y": 0, "z": 0}}]}
                   ).encode(): ("payload[0].x", "not a number"),
    }
    for body, (field, words) in cases.items():
        r = embedded.post(path, content=body, headers={"Content-Type": "application/json"})
        assert r.status_code == 422, (body, r.text)
        assert (r.json()["field"], words in r.json()["detail"]) == (field, True), r.json()
    limit = embedded.app.state.runtime.settings.push_max_message_bytes
    big = embedded.post(path, content=b" " * (limit + 1))
    assert big.status_code == 413
    assert "PUSH_MAX_MESSAGE_BYTES" in big.json()["detail"]
    bomb = embedded.post(path, content=gzip.compress(b" " * (limit + 1)),
                         headers={"Content-Encoding": "gzip"})
    assert bomb.status_code == 413
    assert embedded.post(path, content=gzip.compress(json.dumps(good).encode()),
                         headers={"Content-Encoding": "gzip"}).json()["outcome"] == "stored"
    # the app's test push, and readings of sensors pavetrace does not use, make no trip
    other = {**good, "sessionId": "other", "payload": [
        {"name": "battery", "time": 1, "values": {"batteryLevel": 0.5}}]}
    for body in ({**good, "sessionId": "test", "payload": []}, other):
        r = embedded.post(path, json=body)
        assert r.json() == {"outcome": "empty", "trip_id": None, "message_id": 0}
    assert _rows(embedded, PushSession, device_id=phone.device_id) == 1


def test_messages_that_come_at_once_are_stored_in_one_transaction_each_answered(embedded,
                                                                               drive):
    """What the push threads do with the messages waiting when one is free: one transaction,
    and for each message the answer it would have had alone."""
    phone = PushingPhone(embedded, "at once")
    secret = phone.push_url().rsplit("/", 1)[1]
    messages = sensorlogger_push_messages(drive.recording, session_id="at once")
    trip_id = phone.push(messages[0]).json()["trip_id"]
    runtime = embedded.app.state.runtime
    body = [json.dumps(m).encode() for m in messages]
    answers = service.push_batch(
        engine=runtime.engine, session_factory=runtime.session_factory, messages=[
            (secret, body[2]), (secret, body[1]), (secret, body[2]),  # late, and twice
            ("no-such-secret", body[3]), (secret, b"not json"),
            (secret, json.dumps({**messages[3], "sessionId": "another"}).encode())])
    said = [(a.outcome, a.trip_id == trip_id) if isinstance(a, PushAccepted)
            else (a.status_code, a.field) for a in answers]
    assert said == [("stored", True), ("stored", True), ("repeat", True), (404, "secret"),
                    (422, "body"), ("stored", False)]  # a new session: its own trip
    assert _rows(embedded, PushMessage, device_id=phone.device_id) == 4
    with runtime.session_factory() as s:
        part = s.scalar(select(PushSession).where(PushSession.trip_id == trip_id))
    assert (part.messages, part.repeats, part.max_message_id) == (3, 1, 2)


def test_a_message_whose_part_closed_under_it_leaves_no_row_in_its_batch(embedded, drive):
    """On PostgreSQL the sweep may close a part between the look-up and the update of a
    message's transaction: the message is taken back there and then (the others of its batch
    stay), so that the slow path places it, rather than leaving it in the closed part."""
    phone = PushingPhone(embedded, "closed under it")
    secret = phone.push_url().rsplit("/", 1)[1]
    messages = sensorlogger_push_messages(drive.recording, session_id="closed under it")
    phone.push(messages[0])
    msg = service.read_message(json.dumps(messages[1]).encode())
    with repository.FastLane(embedded.app.state.runtime.engine) as lane:
        found = lane.placement(hashlib.sha256(secret.encode()).hexdigest(), msg.session_key)
        lane._cursor.execute("UPDATE push_sessions SET status = 'closed' WHERE id = ?",
                             (found.part_id,))  # the other transaction's close, here
        assert service._fast(lane, found, msg) is None
        assert lane.message_exists(found.device_id, msg.session_key, msg.message_id) is None


def test_messages_stored_by_the_version_before_are_still_read():
    """A session recording when the service is upgraded closes with the messages it stored
    before: zlib-compressed JSON columns, nulls for a location's values not known."""
    t0 = 1_767_225_600_000_000_000
    stored = zlib.compress(orjson.dumps({
        "accelerometer": {"time": [t0, t0 + 10**7], "x": [0.1, 0.2], "y": [0.3, 0.4],
                          "z": [9.8, 9.7]},
        "location": {"time": [t0], **{f: [None if f == "speed" else 1.5]
                                      for f in PUSH_SENSORS["location"][1]}}}), 1)
    columns = service.read_blob(stored)
    np.testing.assert_array_equal(columns["accelerometer"].time, [t0, t0 + 10**7])
    np.testing.assert_array_equal(columns["accelerometer"].values,
                                  [[0.1, 0.3, 9.8], [0.2, 0.4, 9.7]])
    speed = PUSH_SENSORS["location"][1].index("speed")
    assert np.isnan(columns["location"].values[0, speed])
    assert np.nansum(columns["location"].values) == 1.5 * 8
    again = service.read_blob(service.message_blob(columns))
    for key in columns:
        np.testing.assert_array_equal(again[key].values, columns[key].values)


def test_the_documented_route_answers_as_the_lane_does(embedded_settings, drive):
    """The lane answers the phones' messages before every route; the documented route stays,
    sharing its code, and answers an app without the lane the same way."""
    app = create_app(embedded_settings)
    lane = app.router.routes.pop(0)
    assert isinstance(lane.endpoint, PushLane)
    with TestClient(app) as client:
        phone = PushingPhone(client, "documented route")
        path = phone.push_url()
        message = sensorlogger_push_messages(drive.recording, session_id="route")[0]
        assert [phone.push(message).json()["outcome"] for _ in range(2)] == ["stored", "repeat"]
        bad = client.post(path, content=b"not json")
        assert (bad.status_code, bad.json()["field"]) == (422, "body")
        gone = client.post(path.rsplit("/", 1)[0] + "/not-a-secret", content=b"{}")
        assert gone.status_code == 404


_JSON = st.recursive(
    st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner,
                                                                 max_size=4), max_leaves=12)
_READING = st.fixed_dictionaries({"name": st.sampled_from(
    ["accelerometer", "location", "gravity", "Gyroscope", "camera", ""]) | _JSON,
    "time": st.integers(0, 2**64) | st.floats() | _JSON}, optional={
    "values": st.dictionaries(st.sampled_from(["x", "y", "z", "latitude", "speed"]), _JSON),
    "x": _JSON, "accuracy": _JSON})
_MESSAGE = st.fixed_dictionaries({}, optional={
    "messageId": st.integers(-5, 2**64) | _JSON, "sessionId": st.text(max_size=120) | _JSON,
    "deviceId": st.text(max_size=120) | _JSON, "payload": st.lists(_READING, max_size=4) | _JSON})


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(body=_MESSAGE | _JSON)
def test_no_message_is_answered_500(embedded, body):
    path = getattr(embedded, "push_path", None)
    if path is None:
        embedded.push_path = path = PushingPhone(embedded, "fuzzed").push_url()
    r = embedded.post(path, content=json.dumps(body).encode(),
                      headers={"Content-Type": "application/json"})
    assert r.status_code in (200, 422), r.text
    assert r.json()["detail" if r.status_code == 422 else "outcome"]


def test_a_session_after_its_trip_and_one_longer_than_the_longest_trip(embedded, drive):
    phone = PushingPhone(embedded, "session rules")
    phone.push_url()
    messages = sensorlogger_push_messages(drive.recording, session_id="comes back",
                                          nested=False, platform="ios")  # fields beside name
    first = phone.push_all(messages[:-1])
    trip_id = first[0]["trip_id"]
    done = phone.wait(trip_id)
    assert done["status"] == "done", done["error"]
    assert done["anomalies"]
    # a repeat of a message of the closed trip is late: not used, no new trip
    late = phone.push(messages[3]).json()
    assert (late["outcome"], late["trip_id"]) == ("late", trip_id)
    # the session comes back (its next message, later): it goes on as a new trip
    back = phone.push(messages[-1]).json()
    assert back["outcome"] == "stored"
    assert back["trip_id"] != trip_id
    assert phone.trip(back["trip_id"]).json()["status"] == "recording"
    # and one of the first trip's messages, coming now, is still late (not in the new trip)
    assert phone.push(messages[5]).json() == {"outcome": "late", "trip_id": trip_id,
                                              "message_id": messages[5]["messageId"]}

    # readings four hours and a second apart: the session is closed and goes on as another
    t0 = 1_767_225_600_000_000_000
    far = [{"messageId": i, "sessionId": "too long", "payload": [
        {"name": "accelerometer", "time": t0 + i * (4 * 3600 + 1) * 10**9,
         "values": {"x": 0.0, "y": 0.0, "z": 9.8}}]} for i in range(2)]
    a, b = phone.push_all(far)
    assert a["trip_id"] != b["trip_id"]
    failed = phone.wait(a["trip_id"], timeout=60)
    assert failed["status"] == "failed"  # one reading: the sentence says what is missing
    assert any("longer than the longest trip" in n for n in failed["notes"])
    assert failed["error"]


def test_a_trip_deleted_while_recording_takes_its_messages(embedded, drive):
    phone = PushingPhone(embedded, "deletes")
    phone.push_url()
    messages = sensorlogger_push_messages(drive.recording, session_id="deleted")
    trip_id = phone.push_all(messages[:10])[0]["trip_id"]
    assert phone.trip(trip_id).json()["upload_kept"] is True  # nothing dropped
    assert embedded.delete(f"/v1/trips/{trip_id}", headers=phone.headers).status_code == 204
    assert _rows(embedded, PushMessage, device_id=phone.device_id) == 0
    assert _rows(embedded, PushSession, device_id=phone.device_id) == 0
    again = phone.push(messages[10]).json()  # the phone goes on: a new trip, recording
    assert again["outcome"] == "stored"
    assert again["trip_id"] != trip_id
    assert phone.trip(again["trip_id"]).json()["status"] == "recording"


# -- pavetrace serve killed between messages ------------------------------------------------

#: The quiet period of ``pavetrace serve`` here (s): longer than its restart takes on a busy
#: machine, so that the session is still recording when the phone pushes again.
SERVE_PUSH_QUIET_S = 15.0


def test_pavetrace_serve_killed_between_messages_loses_nothing(tmp_path, drive, monkeypatch):
    monkeypatch.setenv("PAVETRACE_PUSH_QUIET_S", str(SERVE_PUSH_QUIET_S))
    url = f"sqlite:///{tmp_path / 'pavetrace.sqlite3'}"
    port = _free_port()
    log_path = tmp_path / "serve.log"
    messages = sensorlogger_push_messages(drive.recording, session_id="killed serve")
    half = len(messages) // 2
    proc = _serve(url, port, log_path)
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=60) as http:
            phone = PushingPhone(http, "serve killed")
            phone.push_url()
            phone.push_all(messages[:half])
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(10)
            proc = _serve(url, port, log_path)
            answers = phone.push_all(messages[half:] + messages[half - 3:half])
            assert [a["outcome"] for a in answers[-3:]] == ["repeat"] * 3
            done = phone.wait(answers[0]["trip_id"])
            trips = http.get("/v1/trips", headers=phone.headers).json()["trips"]
        assert done["status"] == "done", done["error"]
        assert done["samples"] == drive.recording.accelerometer.t.size
        assert [t["trip_id"] for t in trips] == [answers[0]["trip_id"]]
        assert len(done["anomalies"]) >= 3
        log = log_path.read_text()
        secret = phone.push_path.rsplit("/", 1)[1]
        assert "/v1/push/sensorlogger/{secret}" in log  # the access log's lines, hidden
        assert secret not in log
    finally:
        if proc.poll() is None:
            proc.terminate()
            proc.wait(30)


def test_a_session_whose_messages_cannot_be_assembled_fails_and_closes(embedded):
    """Messages are checked as they come, so none should fail to assemble; one that does (a
    stored blob broken here by hand) fails its trip with a sentence and closes its session,
    rather than holding it, and the sessions behind it, open at every sweep."""
    phone = PushingPhone(embedded, "broken store")
    phone.push_url()
    t0 = 1_767_225_600_000_000_000
    message = {"messageId": 0, "sessionId": "broken", "payload": [
        {"name": "accelerometer", "time": t0, "values": {"x": 0.0, "y": 0.0, "z": 9.8}}]}
    trip_id = phone.push(message).json()["trip_id"]
    factory = embedded.app.state.runtime.session_factory
    with factory() as s:  # before the quiet period ends
        part = s.scalar(select(PushSession.id).where(PushSession.trip_id == trip_id))
        s.execute(update(PushMessage).where(PushMessage.push_session_id == part)
                  .values(data=b"not zlib"))
        s.commit()
    failed = phone.wait(trip_id, timeout=60)
    assert failed["status"] == "failed"
    assert "could not be put together" in failed["error"]
    assert _rows(embedded, PushMessage, push_session_id=part) == 0
    # the next session of the phone goes on as usual, into a trip of its own
    again = phone.push({**message, "sessionId": "after"}).json()
    assert again["outcome"] == "stored"
    assert again["trip_id"] != trip_id
