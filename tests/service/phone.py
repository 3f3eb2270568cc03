"""A simulated phone client of the HTTP API (what a contributor's app does)."""

from __future__ import annotations

import gzip
import json
import time

from app.importers.native import from_recording


class Phone:
    """Registers once, uploads trips, polls them, reads its vehicles."""

    def __init__(self, client, label: str = "test phone") -> None:
        self.client = client
        r = client.post("/v1/devices", json={"label": label})
        assert r.status_code == 201, r.text
        self.device_id = r.json()["device_id"]
        self.token = r.json()["token"]
        self.headers = {"Authorization": f"Bearer {self.token}"}

    def upload(self, recording, client_trip_id: str, vehicle_id: str | None = None,
               compress: bool = True):
        body = json.dumps(from_recording(recording, client_trip_id=client_trip_id,
                                         vehicle_id=vehicle_id)).encode()
        headers = {**self.headers, "Content-Type": "application/json"}
        if compress:
            body = gzip.compress(body, 5)
            headers["Content-Encoding"] = "gzip"
        return self.client.post("/v1/trips", content=body, headers=headers)

    def trip(self, trip_id: str):
        return self.client.get(f"/v1/trips/{trip_id}", headers=self.headers)

    def wait(self, trip_id: str, timeout: float = 180.0) -> dict:
        deadline = time.monotonic() + timeout
        while True:
            r = self.trip(trip_id)
            assert r.status_code == 200, r.text
            body = r.json()
            if body["status"] in ("done", "failed"):
                return body
            if time.monotonic() > deadline:
                raise AssertionError(f"trip {trip_id} still {body['status']} after {timeout} s")
            time.sleep(0.3)


def unreliable_delivery(messages: list[dict], rng, *, lost: float = 0.05,
                        duplicated: float = 0.05, reordered: float = 0.05,
                        ) -> tuple[list[dict], set[int]]:
    """The messages in the order a phone's network delivers them when each is sent at most
    once: ``lost`` of them never arrive, ``duplicated`` arrive twice (the second copy a few
    messages later), ``reordered`` arrive a few messages late. Returns the deliveries and
    the messageIds lost. At least one of each happens (when the fraction is not 0)."""
    n = len(messages)

    def pick(fraction: float, among: list[int]) -> set[int]:
        if fraction <= 0:
            return set()
        k = max(1, int(round(fraction * n)))
        return set(rng.choice(among, size=min(k, len(among)), replace=False).tolist())

    inner = list(range(1, n - 1))  # the first and last arrive: the trip's span is the drive's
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

    def push_url(self) -> str:
        r = self.client.post("/v1/devices/me/push-url", headers=self.headers)
        assert r.status_code == 201, r.text
        self.push_path = r.json()["path"]
        return self.push_path

    def push(self, message: dict, client=None):
        """One message, as the app posts it (no Authorization header, JSON)."""
        return (client or self.client).post(
            self.push_path, content=json.dumps(message).encode(),
            headers={"Content-Type": "application/json"})

    def push_all(self, messages: list[dict], client=None) -> list[dict]:
        """Post every message; each must be answered 200. Returns the answers."""
        answers = []
        for m in messages:
            r = self.push(m, client)
            assert r.status_code == 200, r.text
            answers.append(r.json())
        return answers
