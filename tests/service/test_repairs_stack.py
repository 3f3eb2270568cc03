"""A filled pothole, through the whole service on both stacks (the embedded default, and
PostgreSQL with PostGIS, Redis and a real ``pavetrace worker``): simulated phones of two
cars feel a pothole, which is published; then cars of two other phones drive the same road
with the pothole filled, their phones feel nothing there, and the pothole becomes
possibly_repaired, then repaired, and leaves the public listing (kept with status=all)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from app.anomalies.geo import distance_m
from app.anomalies.repairs import POSSIBLY_REPAIRED_MISSES, REPAIRED_MISSES
from app.fleet.phone import Phone
from app.simulator.halfcar import random_car
from app.simulator.road import feature_positions, make_road
from app.simulator.trip import simulate_trip

#: When the first drive starts (unix s), and the days between drives.
START_UNIX_S = 1.767e9
DAY_S = 86_400.0


@pytest.fixture(scope="module")
def road():
    # 800 m with one pothole near the middle: beyond the 200 m kept private at either end
    return make_road(31, length_m=800.0, n_bumps=0, n_potholes=1, margin_m=350.0,
                     pothole_depth_m=(0.05, 0.07), pothole_length_m=(0.8, 1.2))


def _drive(phone: Phone, road, k: int) -> dict:
    """The k-th drive of the module over ``road``, a day after the one before, done."""
    car = random_car(np.random.default_rng(200 + k))
    rec = simulate_trip(road, car, seed=300 + k, cruise_speed_mps=8.0,
                        start_unix_s=START_UNIX_S + k * DAY_S).recording
    r = phone.upload(rec, f"repair-{k}")
    assert r.status_code == 202, r.text
    trip = phone.wait(r.json()["trip_id"], timeout=240)
    assert trip["status"] == "done", trip["error"]
    return trip


def _box(road) -> str:
    lat, lon = np.array([road.route.position(s) for s in (0.0, road.length_m / 2,
                                                           road.length_m)]).T
    return f"{lon.min() - 0.002},{lat.min() - 0.002},{lon.max() + 0.002},{lat.max() + 0.002}"


def test_a_filled_pothole_becomes_repaired(stack_client, road):
    client = stack_client
    [(pothole, lat, lon)] = feature_positions(road)
    filled = replace(road, elevation_m=road.background_m.copy(), features=())
    felt_by = [Phone(client, "repair felt a"), Phone(client, "repair felt b")]
    missed_by = [Phone(client, "repair missed c"), Phone(client, "repair missed d")]
    box = _box(road)

    def the_pothole(**params) -> dict | None:
        r = client.get("/v1/anomalies", params={"bbox": box, "type": "pothole", **params})
        assert r.status_code == 200, r.text
        near = [f for f in r.json()["features"]
                if distance_m(lat, lon, f["geometry"]["coordinates"][0][1],
                              f["geometry"]["coordinates"][0][0]) < 10.0]
        assert len(near) <= 1
        return near[0]["properties"] if near else None

    for k, phone in enumerate(felt_by):
        _drive(phone, road, k)
    felt = the_pothole()
    assert felt is not None
    assert felt["devices"] == 2, felt
    assert (felt["status"], felt["misses"], felt["last_missed"]) == ("active", 0, None)

    statuses = []
    for k in range(REPAIRED_MISSES):
        trip = _drive(missed_by[k % 2], filled, 2 + k)
        assert not [a for a in trip["anomalies"] if a["type"] == "pothole"
                    and distance_m(lat, lon, a["lat"], a["lon"]) < 10.0]
        seen = the_pothole(status="all")
        statuses.append(seen["status"])
    assert statuses[POSSIBLY_REPAIRED_MISSES - 1] == "possibly_repaired", statuses
    assert statuses[-1] == "repaired", statuses
    repaired = the_pothole(status="all")
    assert repaired["misses"] == REPAIRED_MISSES
    assert repaired["first_seen"] <= repaired["last_seen"] < repaired["last_missed"]
    assert the_pothole() is None  # no longer on the public map
    assert pothole.type == "pothole"
    # the roughness of the road, from the same seven drives of four devices, is published
    r = client.get("/v1/roughness", params={"bbox": box})
    assert r.status_code == 200
    stretches = r.json()["features"]
    assert stretches
    assert all(f["properties"]["devices"] >= 2 for f in stretches)
