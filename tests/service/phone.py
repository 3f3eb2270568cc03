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
