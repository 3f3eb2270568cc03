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
