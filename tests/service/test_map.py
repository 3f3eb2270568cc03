"""The map page, its files and its pictures, through the whole embedded service: a short
fleet (two phones over two streets of the simulated town) fills it."""

from __future__ import annotations

import html
import io
import json
import re
from dataclasses import replace

import matplotlib.image
import pytest
from fastapi.testclient import TestClient

from app.core.config import Settings
from app.fleet.phone import Phone
from app.fleet.run import run_fleet
from app.main import create_app
from app.plotting import PROFILE_PICTURE_DPI, PROFILE_PICTURE_SIZE_IN
from app.simulator.town import drive, phone_car, town

from .conftest import TEST_RATE_LIMITS

#: The short town of the tests: two streets of 600 m, each driven by both phones.
SHORT_TOWN = {"phones": 2, "trips": 2, "streets": 2, "street_m": 600.0}


@pytest.fixture(scope="module")
def filled(tmp_path_factory):
    path = tmp_path_factory.mktemp("map") / "map.sqlite3"
    settings = Settings(database_url=f"sqlite:///{path}", map_tile_url="",
                        **TEST_RATE_LIMITS)
    lines: list[str] = []
    with TestClient(create_app(settings)) as client:
        report = run_fleet(client, seed=3, say=lines.append, **SHORT_TOWN)
        yield client, report, lines


def _png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    image = matplotlib.image.imread(io.BytesIO(data), format="png")
    return image.shape[1], image.shape[0]


def test_the_fleet_says_what_it_does_and_publishes(filled):
    client, report, lines = filled
    assert report.done == report.trips == 4
    assert report.failed == 0
    assert any("2 phones registered" in line for line in lines)
    assert sum("uploaded" in line for line in lines) == 4
    truth = sum(len(s.road.features) for s in report.streets)
    assert 0.5 * truth <= report.anomalies_published <= truth + 2, lines[-1]
    assert f"{report.anomalies_published} anomalies published" in lines[-1]


def test_the_page_names_its_files_and_settings_and_they_are_served(filled):
    client, _, _ = filled
    r = client.get("/")
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/html")
    config = json.loads(html.unescape(re.search(r'data-config="([^"]*)"', r.text)[1]))
    assert config["tileUrl"] == ""  # this app's setting: no background tiles
    assert config["iriClasses"][-1][0] is None  # JSON has no infinity
    for src in re.findall(r'(?:src|href)="([^"]+)"', r.text):
        assert not src.startswith(("http:", "https:", "//")), src  # nothing from outside
        got = client.get("/" + src)
        assert got.status_code == 200, src
        assert len(got.content) > 100, src
    assert client.get("/map/leaflet/images/marker-icon.png").status_code == 200


def test_the_default_tiles_are_openstreetmaps_with_their_attribution():
    s = Settings()
    assert s.map_tile_url == "https://tile.openstreetmap.org/{z}/{x}/{y}.png"
    assert "OpenStreetMap" in s.map_tile_attribution


def test_an_anomalys_profile_picture_is_a_small_png_for_published_ones(filled):
    client, report, _ = filled
    features = client.get("/v1/anomalies", params={"bbox": report.bbox}).json()["features"]
    assert features
    for f in features:
        r = client.get(f"/v1/anomalies/{f['id']}/profile.png")
        assert r.status_code == 200, r.text
        assert r.headers["content-type"] == "image/png"
        w, h = PROFILE_PICTURE_SIZE_IN
        assert _png_size(r.content) == (round(w * PROFILE_PICTURE_DPI),
                                        round(h * PROFILE_PICTURE_DPI))


def test_an_unpublished_anomalys_picture_only_for_its_device_and_agencies(filled):
    client, report, _ = filled
    lone = Phone(client, "alone on a far road")
    street = report.streets[0]
    # the same street, moved far away: only this device ever saw its anomalies
    far = replace(street, road=replace(street.road, route=replace(
        street.road.route, origin_lat=street.road.route.origin_lat + 0.5)))
    trip = drive(far, phone_car(3, 9), seed=99, start_unix_s=1.77e9)
    r = lone.upload(trip.recording, "far-away")
    assert r.status_code == 202, r.text
    assert lone.wait(r.json()["trip_id"])["status"] == "done"
    mine = client.get("/v1/anomalies", headers=lone.headers,
                      params={"bbox": "-80.5,37.6,-80.3,37.9", "mine": "true"}).json()["features"]
    assert mine
    url = f"/v1/anomalies/{mine[0]['id']}/profile.png"
    assert client.get(url).status_code == 404
    assert client.get(url).json()["field"] == "anomaly_id"
    assert client.get(url, headers=lone.headers).status_code == 200
    assert client.get(url, headers={"X-API-Key": "not a key"}).status_code == 401
    assert client.get("/v1/anomalies/0/profile.png").status_code == 422


def test_a_trips_figure_is_its_owners(filled):
    client, _, _ = filled
    owner, other = Phone(client, "figure owner"), Phone(client, "figure other")
    street = town(3, streets=1, length_m=600.0)[0]
    trip = drive(street, phone_car(3, 5), seed=5, start_unix_s=1.77e9)
    trip_id = owner.upload(trip.recording, "figure").json()["trip_id"]
    url = f"/v1/trips/{trip_id}/profile.png"
    early = client.get(url, headers=owner.headers)
    assert early.status_code in (200, 409)  # 409 while it is queued or processing
    assert owner.wait(trip_id)["status"] == "done"
    r = client.get(url, headers=owner.headers)
    assert r.status_code == 200
    assert r.headers["content-type"] == "image/png"
    assert _png_size(r.content) == (1430, 1320)
    assert client.get(url, headers=other.headers).status_code == 404
    assert client.get(url).status_code == 401
