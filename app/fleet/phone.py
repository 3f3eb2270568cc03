"""A phone client of the HTTP API: what a contributor's app does."""

from __future__ import annotations

import gzip
import json
import time

import httpx

from app.engine.recording import Recording
from app.importers.native import from_recording

#: How often :meth:`Phone.wait` asks for a trip's status (s).
POLL_INTERVAL_S = 0.3


class PhoneError(Exception):
    """The service refused what a phone asked, or did not answer in time."""


def _refusal(what: str, r: httpx.Response) -> PhoneError:
    try:
        why = r.json().get("detail", r.text)
    except ValueError:
        why = r.text
    return PhoneError(f"{what}: the service answered {r.status_code}: {why}")


class Phone:
    """Registers once, uploads trips, polls them. ``client`` is an ``httpx.Client`` with the
    service's base URL (a ``fastapi.testclient.TestClient`` is one)."""

    def __init__(self, client: httpx.Client, label: str = "test phone") -> None:
        self.client = client
        r = client.post("/v1/devices", json={"label": label})
        if r.status_code != 201:
            raise _refusal(f"registering the phone {label!r}", r)
        self.device_id = r.json()["device_id"]
        self.token = r.json()["token"]
        self.headers = {"Authorization": f"Bearer {self.token}"}

    def upload(self, recording: Recording, client_trip_id: str, vehicle_id: str | None = None,
               compress: bool = True) -> httpx.Response:
        """POST the recording in the project's JSON (gzip-compressed unless told not to)."""
        body = json.dumps(from_recording(recording, client_trip_id=client_trip_id,
                                         vehicle_id=vehicle_id)).encode()
        headers = {**self.headers, "Content-Type": "application/json"}
        if compress:
            body = gzip.compress(body, 5)
            headers["Content-Encoding"] = "gzip"
        return self.client.post("/v1/trips", content=body, headers=headers)

    def trip(self, trip_id: str) -> httpx.Response:
        return self.client.get(f"/v1/trips/{trip_id}", headers=self.headers)

    def wait(self, trip_id: str, timeout: float = 180.0) -> dict:
        """The trip once it is done or failed."""
        deadline = time.monotonic() + timeout
        while True:
            r = self.trip(trip_id)
            if r.status_code != 200:
                raise _refusal(f"reading the trip {trip_id}", r)
            body = r.json()
            if body["status"] in ("done", "failed"):
                return body
            if time.monotonic() > deadline:
                raise PhoneError(f"trip {trip_id} still {body['status']} after {timeout} s")
            time.sleep(POLL_INTERVAL_S)


def unreliable_delivery(messages: list[dict], rng, *, lost: float = 0.05,
                        duplicated: float = 0.05, reordered: float = 0.05,
                        ) -> tuple[list[dict], set[int]]:
    """The messages in the order a phone's network delivers them when each is sent at most
    once: ``lost`` of them never arrive, ``duplicated`` arrive twice (the second copy a few
    messages later), ``reordered`` arrive a few messages late. Returns the deliveries and
    the messageIds lost. At least one of each happens (when the fraction is not 0); the
    first and the last message always arrive, so the trip spans the whole drive."""
    n = len(messages)

    def pick(fraction: float, among: list[int]) -> set[int]:
        if fraction <= 0:
            return set()
        k = max(1, int(round(fraction * n)))
        return set(rng.choice(among, size=min(k, len(among)), replace=False).tolist())

    inner = list(range(1, n - 1))
    gone = pick(lost, inner)
    kept = [i for i in inner if i not in gone]
    twice = pick(duplicated, kept)
    late = pick(reordered, [i for i in kept if i not in twice])
    slots: list[tuple[float, int]] = []
    for i in range(n):
        if i in gone:
            continue
        delay = float(rng.integers(2, 5)) if i in late else 0.0
        slots.append((i + delay + 0.5 * (delay > 0), i))
        if i in twice:
            slots.append((i + float(rng.integers(1, 4)) + 0.25, i))
    slots.sort()
    return [messages[i] for _, i in slots], {messages[i]["messageId"] for i in gone}


class PushingPhone(Phone):
    """A phone with Sensor Logger set to HTTP Push to its pavetrace push URL."""

    push_path: str

    def push_url(self) -> str:
        """Ask for the device's push URL; returns its path."""
        r = self.client.post("/v1/devices/me/push-url", headers=self.headers)
        if r.status_code != 201:
            raise _refusal("asking for a push URL", r)
        self.push_path = r.json()["path"]
        return self.push_path

    def push(self, message: dict, client: httpx.Client | None = None) -> httpx.Response:
        """One message, as the app posts it (no Authorization header, JSON)."""
        return (client or self.client).post(
            self.push_path, content=json.dumps(message).encode(),
            headers={"Content-Type": "application/json"})

    def push_all(self, messages: list[dict], client: httpx.Client | None = None) -> list[dict]:
        """Post every message; each must be answered 200. Returns the answers."""
        answers = []
        for m in messages:
            r = self.push(m, client)
            if r.status_code != 200:
                raise _refusal(f"pushing message {m.get('messageId')}", r)
            answers.append(r.json())
        return answers
