"""``pavetrace fleet``: simulated phones drive a simulated town and upload their trips.

Each phone registers as a device and rides one car (:func:`app.simulator.town.phone_car`);
phone i's trip j drives street (i + j) modulo their number, so that every street is driven
by several devices and its anomalies are published (seen by at least
PAVETRACE_PUBLISH_MIN_DEVICES devices). The trips are simulated and uploaded one after the
other while the service processes them; then the fleet waits until all are processed.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import httpx

from app.fleet.phone import Phone, PhoneError
from app.simulator.town import Street, drive, phone_car, town

#: How long the fleet waits for the service to answer its health check (s): long enough for
#: ``pavetrace serve`` started at the same moment to migrate its database and start.
STARTUP_WAIT_S = 60.0
#: How long it waits for the last trip to be processed (s).
PROCESSING_WAIT_S = 600.0
#: The simulated trips start at this Unix time (2026-01-05 08:00 UTC), one a minute.
FIRST_TRIP_UNIX_S = 1_767_600_000.0


@dataclass(frozen=True, eq=False)
class FleetReport:
    trips: int
    done: int
    failed: int
    anomalies_published: int
    seconds: float
    #: the town's streets (their roads hold the true features) and their bounding box
    streets: tuple[Street, ...]
    bbox: str


def _wait_for_service(client: httpx.Client, say: Callable[[str], None]) -> None:
    deadline = time.monotonic() + STARTUP_WAIT_S
    said = False
    while True:
        try:
            if client.get("/healthz").status_code == 200:
                return
        except httpx.TransportError:
            pass
        if time.monotonic() > deadline:
            raise PhoneError(f"the service at {client.base_url} did not answer /healthz "
                             f"within {STARTUP_WAIT_S:.0f} s; is pavetrace serve running?")
        if not said:
            say(f"waiting for the service at {client.base_url} ...")
            said = True
        time.sleep(0.5)


def town_bbox(streets) -> str:
    """minLon,minLat,maxLon,maxLat of the streets, with 100 m around."""
    lats, lons = [], []
    for s in streets:
        lat, lon = s.road.route.position(s.road.route.distance_m)
        lats.extend([lat.min(), lat.max()])
        lons.extend([lon.min(), lon.max()])
    pad = 0.001
    box = (min(lons) - pad, min(lats) - pad, max(lons) + pad, max(lats) + pad)
    return ",".join(f"{x:.6f}" for x in box)


def run_fleet(client: httpx.Client, *, phones: int, trips: int, seed: int = 1,
              streets: int = 6, street_m: float | None = None,
              say: Callable[[str], None] = print) -> FleetReport:
    """Drive ``phones`` phones ``trips`` times each over the town and upload the trips."""
    started = time.monotonic()
    _wait_for_service(client, say)
    kwargs = {} if street_m is None else {"length_m": street_m}
    streets_ = town(seed, streets=streets, **kwargs)
    say(f"the town: {', '.join(s.name for s in streets_)} "
        f"({sum(len(s.road.features) for s in streets_)} bumps and potholes)")
    fleet = []
    for i in range(phones):
        try:
            fleet.append(Phone(client, f"fleet phone {i + 1}"))
        except PhoneError as exc:
            if not fleet:
                raise
            say(f"only {len(fleet)} phones could register ({exc}); the others stay home. "
                "PAVETRACE_REGISTRATION_RATE_LIMIT= (empty) on the server lets them all in")
            break
    say(f"{len(fleet)} phones registered")
    pending: list[tuple[Phone, str]] = []
    n = 0
    for j in range(trips):
        for i, phone in enumerate(fleet):
            street = streets_[(i + j) % len(streets_)]
            trip = drive(street, phone_car(seed, i), seed=seed * 100_000 + n,
                         start_unix_s=FIRST_TRIP_UNIX_S + 60.0 * n)
            r = phone.upload(trip.recording, f"fleet-{seed}-{i}-{j}", vehicle_id=f"car-{i}")
            n += 1
            if r.status_code not in (200, 202):
                say(f"  phone {i + 1}, trip {j + 1}: refused ({r.status_code}: {r.text[:200]})")
                continue
            pending.append((phone, r.json()["trip_id"]))
            say(f"  phone {i + 1}, trip {j + 1}: drove {street.name}, "
                f"{trip.recording.duration_s:.0f} s, uploaded ({n}/{len(fleet) * trips})")
    done = failed = 0
    deadline = time.monotonic() + PROCESSING_WAIT_S
    for k, (phone, trip_id) in enumerate(pending, 1):
        body = phone.wait(trip_id, timeout=max(1.0, deadline - time.monotonic()))
        if body["status"] == "done":
            done += 1
        else:
            failed += 1
            say(f"  trip {trip_id} failed: {body.get('error')}")
        if k % 10 == 0 or k == len(pending):
            say(f"processed {k}/{len(pending)}")
    bbox = town_bbox(streets_)
    r = client.get("/v1/anomalies", params={"bbox": bbox, "limit": 1})
    published = r.json().get("numberMatched", 0) if r.status_code == 200 else 0
    report = FleetReport(trips=len(pending), done=done, failed=failed,
                         anomalies_published=published, seconds=time.monotonic() - started,
                         streets=tuple(streets_), bbox=bbox)
    say(f"{done} trips processed ({failed} failed) in {report.seconds:.0f} s; "
        f"{published} anomalies published; the map: {client.base_url}")
    return report
