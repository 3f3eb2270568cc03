"""CSV exports: ``GET /v1/anomalies`` and ``/v1/roughness`` answer text/csv (``f=csv`` or
``Accept: text/csv``), one row a feature with lon and lat columns, the same features, values
and paging as the GeoJSON; parsed back with the csv module. On the embedded app, with real
engine results built by hand (builders.py) stored as processed trips' are."""

from __future__ import annotations

import csv
import io

import pytest
from fastapi.testclient import TestClient

from app.anomalies.listing import prefers_csv
from app.core.config import Settings
from app.devices.service import create_device
from app.main import create_app

from .test_repairs import drive
from .test_roughness import BOX, result_of, store, stretches
from .test_segments import along

QUERY = {"bbox": ",".join(str(v) for v in BOX)}


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    path = tmp_path_factory.mktemp("csv") / "csv.sqlite3"
    settings = Settings(database_url=f"sqlite:///{path}")
    with TestClient(create_app(settings)) as c:
        with c.app.state.runtime.session_factory() as s:
            devices = [create_device(session=s, label=None)[0] for _ in range(2)]
            for d in devices:
                drive(s, settings, d, [along("pothole", 500.0, height_m=-0.05),
                                       along("speed_bump", 600.0, height_m=0.07)])
                store(s, settings, d, result_of(stretches([2.0] * 10)))
            s.commit()
        yield c


def _csv(r) -> list[dict]:
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "text/csv; charset=utf-8"
    return list(csv.DictReader(io.StringIO(r.text)))


def _same(row: dict, feature: dict, point: dict) -> None:
    """A CSV row says what the GeoJSON feature (line and point) says."""
    assert int(row["id"]) == feature["id"]
    (lon0, lat0), (lon1, lat1) = feature["geometry"]["coordinates"]
    lon, lat = point["geometry"]["coordinates"]
    assert [float(row[k]) for k in ("lon", "lat", "start_lon", "start_lat", "end_lon",
                                    "end_lat")] == [lon, lat, lon0, lat0, lon1, lat1]
    for name, value in feature["properties"].items():
        expected = "" if value is None else str(value).lower() if isinstance(
            value, bool) else str(value)
        assert row[name] == expected, (name, row[name], value)


@pytest.mark.parametrize("layer", ["anomalies", "roughness"])
def test_csv_says_what_the_geojson_says_row_by_feature(client, layer):
    lines = client.get(f"/v1/{layer}", params=QUERY).json()["features"]
    points = client.get(f"/v1/{layer}", params={**QUERY, "geometry": "point"}).json()[
        "features"]
    rows = _csv(client.get(f"/v1/{layer}", params={**QUERY, "f": "csv"}))
    assert len(rows) == len(lines) >= 2
    for row, line, point in zip(rows, lines, points, strict=True):
        _same(row, line, point)
    header = next(csv.reader(io.StringIO(client.get(f"/v1/{layer}",
                                                    params={**QUERY, "f": "csv"}).text)))
    assert header[:3] == ["id", "lon", "lat"]


@pytest.mark.parametrize("layer", ["anomalies", "roughness"])
def test_csv_pages_as_the_geojson(client, layer):
    everything = _csv(client.get(f"/v1/{layer}", params={**QUERY, "f": "csv"}))
    r = client.get(f"/v1/{layer}", params={**QUERY, "f": "csv", "limit": 1})
    pages = [_csv(r)]
    assert int(r.headers["X-Total-Count"]) == len(everything)
    while 'rel="next"' in r.headers["Link"]:
        nxt = next(part for part in r.headers["Link"].split(", ") if 'rel="next"' in part)
        r = client.get(nxt.split(">")[0].lstrip("<"))
        pages.append(_csv(r))
    assert [row for page in pages for row in page] == everything
    assert all(len(page) == 1 for page in pages)


def test_accept_asks_for_csv_and_f_overrides_it(client):
    def kind(headers=None, **params) -> str:
        r = client.get("/v1/anomalies", params={**QUERY, **params}, headers=headers or {})
        assert r.status_code == 200
        assert "Accept" in r.headers["vary"].split(", ")
        return r.headers["content-type"].split(";")[0]

    assert kind({"Accept": "text/csv"}) == "text/csv"
    assert kind({"Accept": "text/*"}) == "text/csv"
    assert kind({"Accept": "text/csv;q=0.5, application/geo+json"}) == "application/geo+json"
    assert kind({"Accept": "application/json;q=0.2, text/csv"}) == "text/csv"
    assert kind({"Accept": "*/*"}) == "application/geo+json"
    assert kind() == "application/geo+json"
    assert kind({"Accept": "text/csv"}, f="json") == "application/geo+json"
    assert kind({"Accept": "application/geo+json"}, f="csv") == "text/csv"


def test_errors_stay_json_sentences(client):
    r = client.get("/v1/roughness", params={"bbox": "7,45,6,46", "f": "csv"})
    assert r.status_code == 422
    assert r.headers["content-type"].startswith("application/json")
    assert "inverted" in r.json()["detail"]
    r = client.get("/v1/anomalies", params={**QUERY, "f": "xlsx"})
    assert r.status_code == 422
    assert "f" in r.text


@pytest.mark.parametrize(("accept", "csv_wanted"), [
    ("text/csv", True), ("TEXT/CSV", True), ("text/csv; charset=utf-8", True),
    ("text/csv;q=0", False), ("text/csv;q=bad", False), ("application/*, text/csv", False),
    ("text/html, text/csv;q=0.9, */*;q=0.8", True), ("", False)])
def test_the_accept_header_is_read_as_rfc_9110_says(accept, csv_wanted):
    assert prefers_csv(accept) is csv_wanted
