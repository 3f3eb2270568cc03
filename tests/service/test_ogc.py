"""OGC API Features under /ogc (Part 1: Core, GeoJSON), on both databases: the landing page
and its links, conformance, the collections with their extent, items by bbox, datetime,
limit and offset with numberMatched and next/prev links, one item by id, the publishing rule
of /v1/anomalies, and OGC exceptions for what is wrong (GDAL's own reading of it is
test_ogc_gdal.py)."""

from __future__ import annotations

import tempfile
from datetime import UTC, datetime
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.anomalies.models import Anomaly
from app.core.config import Settings
from app.core.errors import InvalidInput
from app.main import create_app
from app.ogc.service import (
    DEFAULT_LIMIT,
    MAX_LIMIT,
    parse_bbox,
    parse_datetime,
    public_interval,
)
from app.roughness.models import RoughnessStretch

from .builders import agency_key_header, replace_rows

CONF = "http://www.opengis.net/spec/ogcapi-features-1/1.0/conf/"
#: Nairobi: far from the other tests' roads.
LAT, LON = -1.2921, 36.8219


def _at(day: int, hour: int = 12) -> datetime:
    return datetime(2026, 2, day, hour, 17, 3, tzinfo=UTC)


# -- the parameters, read on their own ------------------------------------------------------

@pytest.mark.parametrize(("text", "start", "end"), [
    ("2026-02-03T04:05:06Z", datetime(2026, 2, 3, 4, 5, 6, tzinfo=UTC),
     datetime(2026, 2, 3, 4, 5, 6, tzinfo=UTC)),
    ("2026-02-03T04:05:06+02:00", datetime(2026, 2, 3, 2, 5, 6, tzinfo=UTC),
     datetime(2026, 2, 3, 2, 5, 6, tzinfo=UTC)),
    ("2026-02-03", datetime(2026, 2, 3, tzinfo=UTC),
     datetime(2026, 2, 3, 23, 59, 59, 999999, tzinfo=UTC)),
    ("2026-02-01T00:00:00Z/2026-02-05T00:00:00Z", datetime(2026, 2, 1, tzinfo=UTC),
     datetime(2026, 2, 5, tzinfo=UTC)),
    ("../2026-02-05T00:00:00Z", None, datetime(2026, 2, 5, tzinfo=UTC)),
    ("2026-02-01T00:00:00z/..", datetime(2026, 2, 1, tzinfo=UTC), None),
    ("2026-02-01/", datetime(2026, 2, 1, tzinfo=UTC), None),
])
def test_datetime_instants_and_intervals(text, start, end):
    assert parse_datetime(text) == (start, end)


@pytest.mark.parametrize(("text", "words"), [
    ("2026-02-03T04:05:06", "time zone"),
    ("yesterday", "RFC 3339"),
    ("2026-02-30", "no date of the calendar"),
    ("../..", "open at both ends"),
    ("..", "give an instant"),
    ("2026-02-05/2026-02-01", "ends before it starts"),
    ("2026-02-01/2026-02-02/2026-02-03", "interval of two"),
])
def test_bad_datetimes_say_what_is_wrong(text, words):
    with pytest.raises(InvalidInput, match=words) as info:
        parse_datetime(text)
    assert info.value.field == "datetime"


def test_public_times_are_days_so_the_interval_is_widened_to_whole_days():
    start, end = public_interval(datetime(2026, 2, 3, 13, 0, tzinfo=UTC),
                                 datetime(2026, 2, 4, 1, 0, tzinfo=UTC))
    assert start == datetime(2026, 2, 3, tzinfo=UTC)
    assert end == datetime(2026, 2, 4, 23, 59, 59, 999999, tzinfo=UTC)
    assert public_interval(None, None) == (None, None)


def test_bbox_of_four_or_six_numbers_of_any_size():
    assert parse_bbox("-10,-20,30,40") == (-10.0, -20.0, 30.0, 40.0)
    assert parse_bbox("-10,-20,0,30,40,100") == (-10.0, -20.0, 30.0, 40.0)
    assert parse_bbox("-180,-90,180,90") == (-180.0, -90.0, 180.0, 90.0)
    with pytest.raises(InvalidInput, match="four numbers"):
        parse_bbox("1,2,3,4,5")


# -- the routes, on both databases ----------------------------------------------------------

@pytest.fixture(scope="module")
def client(stack_client):
    return stack_client


@pytest.fixture(scope="module")
def rows(client) -> list[dict]:
    """Eight anomalies in a row going east, seen on different days; the one with index 3 by
    one device alone (not published), the last one repaired (left out unless asked for)."""
    wanted = []
    for i in range(8):
        wanted.append({
            "type": "pothole" if i % 2 else "speed_bump", "lat": LAT, "lon": LON + i * 1e-3,
            "accuracy_m": 3.0, "detection_accuracy_m": 3.0, "height_m": 0.05, "length_m": 0.8,
            "confidence": 0.9, "observations": 2, "devices": 1 if i == 3 else 2,
            "first_seen": _at(1 + i), "last_seen": _at(2 + i, hour=23),
            "status": "repaired" if i == 7 else "active"})
    replace_rows(client, Anomaly, wanted)
    return wanted


@pytest.fixture(scope="module")
def stretches(client) -> list[dict]:
    """Three 100 m stretches of road going north, one after the other, seen on February 10;
    the last one by one device alone (not published)."""
    step = 100 / 111_195.0  # 100 m of latitude (degrees)
    wanted = []
    for i in range(3):
        lat0 = LAT + 0.01 + i * step
        wanted.append({
            "lat": lat0 + step / 2, "lon": LON, "start_lat": lat0, "start_lon": LON,
            "end_lat": lat0 + step, "end_lon": LON, "heading_deg": 0.0, "length_m": 100.0,
            "iri_m_per_km": 2.0 + i, "spread_m_per_km": 0.25, "observations": 3,
            "devices": 1 if i == 2 else 2, "first_seen": _at(10), "last_seen": _at(10)})
    replace_rows(client, RoughnessStretch, wanted)
    return wanted


@pytest.fixture(scope="module")
def agency(client) -> dict[str, str]:
    return agency_key_header(client, "ogc agency")


def _current(rows) -> list[dict]:
    """The rows shown by default: all but the repaired."""
    return [r for r in rows if r["status"] != "repaired"]


def _published(rows) -> list[dict]:
    return [r for r in _current(rows) if r["devices"] >= 2]


def _items(client, url: str, headers=None) -> tuple[list[dict], list[dict]]:
    """Every feature, page after page by the next links, and every page."""
    features, pages = [], []
    while url:
        r = client.get(url, headers=headers)
        assert r.status_code == 200, r.text
        assert r.headers["content-type"] == "application/geo+json"
        page = r.json()
        assert page["type"] == "FeatureCollection"
        assert page["numberReturned"] == len(page["features"])
        assert page["timeStamp"].endswith("Z")
        pages.append(page)
        features += page["features"]
        nxt = [link["href"] for link in page["links"] if link["rel"] == "next"]
        url = nxt[0] if nxt else None
    assert all(p["numberMatched"] == len(features) for p in pages)
    return features, pages


def _rels(doc: dict) -> dict[str, dict]:
    return {link["rel"]: link for link in doc["links"]}


def test_the_landing_page_links_to_the_definition_conformance_and_data(client):
    r = client.get("/ogc")
    assert r.status_code == 200
    assert r.headers["content-type"] == "application/json"
    links = _rels(r.json())
    assert links["self"]["href"] == "/ogc"
    assert links["conformance"]["href"] == "/ogc/conformance"
    assert links["data"]["href"] == "/ogc/collections"
    assert links["service-desc"]["type"].startswith("application/vnd.oai.openapi+json")
    assert client.get(links["service-desc"]["href"]).json()["paths"]["/ogc/collections"]
    assert client.get(links["service-doc"]["href"]).status_code == 200
    assert client.get("/ogc?f=json").json() == r.json()


def test_conformance_names_core_and_geojson_not_the_openapi_3_0_it_is_not(client):
    assert client.get("/ogc/conformance").json()["conformsTo"] == [
        CONF + "core", CONF + "geojson"]


def test_the_collection_s_extent_is_that_of_what_the_reader_may_see(client, rows, agency):
    listed = client.get("/ogc/collections").json()
    assert [c["id"] for c in listed["collections"]] == ["anomalies", "roughness"]
    one = client.get("/ogc/collections/anomalies").json()
    assert one == listed["collections"][0]
    assert one["itemType"] == "feature"
    assert one["crs"] == ["http://www.opengis.net/def/crs/OGC/1.3/CRS84"]
    assert _rels(one)["items"]["href"] == "/ogc/collections/anomalies/items"
    assert _rels(one)["items"]["type"] == "application/geo+json"
    shown = _published(rows)  # centres, starts and ends are one here
    assert one["extent"]["spatial"]["bbox"][0] == pytest.approx(
        [min(r["lon"] for r in shown), LAT, max(r["lon"] for r in shown), LAT])
    # public times are days: from the first day's midnight to the last day's end
    assert one["extent"]["temporal"]["interval"] == [["2026-02-01T00:00:00Z",
                                                      "2026-02-08T23:59:59Z"]]
    every = client.get("/ogc/collections/anomalies", headers=agency).json()
    assert every["extent"]["spatial"]["bbox"] == one["extent"]["spatial"]["bbox"]  # 3 inside
    assert every["extent"]["temporal"] == one["extent"]["temporal"]


def test_items_page_by_next_and_prev_links_in_id_order(client, rows):
    features, pages = _items(client, "/ogc/collections/anomalies/items?limit=2")
    assert [f["id"] for f in features] == [r["id"] for r in _published(rows)]
    assert len(pages) == 3
    assert [p["numberReturned"] for p in pages] == [2, 2, 2]
    assert "prev" not in _rels(pages[0])
    second = _rels(pages[1])
    assert "offset=2" in second["self"]["href"]
    assert "offset=0" in second["prev"]["href"]
    assert "next" not in _rels(pages[2])
    assert _rels(pages[0])["collection"]["href"] == "/ogc/collections/anomalies"
    # what /v1/anomalies shows, the same features
    v1 = client.get(f"/v1/anomalies?bbox={LON - 0.01},{LAT - 0.01},{LON + 0.01},{LAT + 0.01}"
                    ).json()["features"]
    assert features == v1
    default, _ = _items(client, "/ogc/collections/anomalies/items")
    assert len(default) == len(features) <= DEFAULT_LIMIT


def test_bbox_gives_the_features_inside_it(client, rows):
    box = f"{LON + 0.5e-3},{LAT - 1e-4},{LON + 4.5e-3},{LAT + 1e-4}"
    features, _ = _items(client, f"/ogc/collections/anomalies/items?bbox={box}")
    assert [f["id"] for f in features] == [rows[i]["id"] for i in (1, 2, 4)]  # 3 unpublished
    far, _ = _items(client, "/ogc/collections/anomalies/items?bbox=0,0,1,1")
    assert far == []


@pytest.mark.parametrize(("when", "indexes"), [
    # row i is seen from day 1 + i to day 2 + i (February)
    ("2026-02-01", [0]),
    ("2026-02-02T00:00:01Z", [0, 1]),
    # any time of a day is all of the day: 05:00 finds what was seen at 12:17 that day
    ("2026-02-06T05:00:00Z", [4, 5]),
    ("2026-02-04T00:00:00Z/2026-02-05T00:00:00Z", [2, 4]),
    ("../2026-02-02T10:00:00Z", [0, 1]),
    ("2026-02-07T00:00:00Z/..", [5, 6]),
    ("2026-03-01/..", []),
])
def test_datetime_gives_the_features_seen_then(client, rows, when, indexes):
    features, _ = _items(client, f"/ogc/collections/anomalies/items?datetime={when}&limit=100")
    assert [f["id"] for f in features] == [rows[i]["id"] for i in indexes]


def test_an_agency_key_sees_the_unpublished_too(client, rows, agency):
    features, _ = _items(client, "/ogc/collections/anomalies/items?limit=3", headers=agency)
    assert [f["id"] for f in features] == [r["id"] for r in _current(rows)]
    lone = rows[3]["id"]
    r = client.get(f"/ogc/collections/anomalies/items/{lone}", headers=agency)
    assert r.status_code == 200
    assert r.json()["properties"]["devices"] == 1


def test_the_repaired_are_left_out_unless_status_asks_for_them(client, rows):
    repaired = rows[7]["id"]
    shown, _ = _items(client, "/ogc/collections/anomalies/items?limit=100")
    assert repaired not in [f["id"] for f in shown]
    every, _ = _items(client, "/ogc/collections/anomalies/items?status=all&limit=100")
    assert [f["id"] for f in every] == [r["id"] for r in rows if r["devices"] >= 2]
    only, _ = _items(client, "/ogc/collections/anomalies/items?status=repaired")
    assert [(f["id"], f["properties"]["status"]) for f in only] == [(repaired, "repaired")]
    # as /v1/anomalies shows them
    box = f"{LON - 0.01},{LAT - 0.01},{LON + 0.01},{LAT + 0.01}"
    v1 = client.get(f"/v1/anomalies?bbox={box}&status=all").json()["features"]
    assert every == v1
    r = client.get("/ogc/collections/roughness/items?status=all")
    assert r.status_code == 400
    assert "have no status" in r.json()["description"]


def test_one_item_by_id(client, rows):
    row = rows[0]
    r = client.get(f"/ogc/collections/anomalies/items/{row['id']}?f=json")
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "application/geo+json"
    body = r.json()
    assert body["id"] == row["id"]
    assert body["type"] == "Feature"
    # a segment of road from start to end (these rows have no extent: both are the centre)
    centre = [row["lon"], row["lat"]]
    assert body["geometry"] == {"type": "LineString", "coordinates": [centre, centre]}
    point = client.get(f"/ogc/collections/anomalies/items/{row['id']}?geometry=point").json()
    assert point["geometry"] == {"type": "Point", "coordinates": centre}
    assert body["properties"]["first_seen"] == "2026-02-01"
    links = _rels(body)
    assert links["self"]["href"] == f"/ogc/collections/anomalies/items/{row['id']}"
    assert links["collection"]["href"] == "/ogc/collections/anomalies"
    assert {k: v for k, v in body.items() if k != "links"} == client.get(
        f"/v1/anomalies/{row['id']}").json()


@pytest.mark.parametrize(("url", "status", "code", "words"), [
    ("/ogc/collections/roads", 404, "NotFound", "no collection 'roads'"),
    ("/ogc/collections/roads/items", 404, "NotFound",
     "the collections are anomalies, roughness"),
    ("/ogc/collections/anomalies/items/987654321", 404, "NotFound", "no feature '987654321'"),
    ("/ogc/collections/anomalies/items/abc", 404, "NotFound", "no feature 'abc'"),
    # a digit that is no ASCII digit (str.isdigit says yes, int() refuses)
    ("/ogc/collections/anomalies/items/%C2%B2", 404, "NotFound", "no feature"),
    ("/ogc/collections/anomalies/items/" + "9" * 30, 404, "NotFound", "no feature"),
    ("/ogc/collections/anomalies/items?bbox=1,2,3", 400, "InvalidParameterValue",
     "four numbers"),
    ("/ogc/collections/anomalies/items?bbox=7,45,6,46", 400, "InvalidParameterValue",
     "inverted"),
    ("/ogc/collections/anomalies/items?limit=0", 400, "InvalidParameterValue", "limit"),
    (f"/ogc/collections/anomalies/items?limit={MAX_LIMIT + 1}", 400, "InvalidParameterValue",
     "limit"),
    ("/ogc/collections/anomalies/items?offset=-1", 400, "InvalidParameterValue", "offset"),
    ("/ogc/collections/anomalies/items?datetime=soon", 400, "InvalidParameterValue",
     "RFC 3339"),
    ("/ogc/collections/anomalies/items?type=pothole", 400, "InvalidParameterValue",
     "Unknown query parameter 'type'"),
    ("/ogc/collections?f=html", 400, "InvalidParameterValue", "f"),
])
def test_what_is_wrong_is_an_ogc_exception_with_a_sentence(client, rows, url, status, code,
                                                           words):
    r = client.get(url)
    assert r.status_code == status, r.text
    assert r.headers["content-type"] == "application/json"
    body = r.json()
    assert body["code"] == code
    assert words in body["description"]
    assert body["detail"] == body["description"]


def test_an_unpublished_feature_is_not_found_as_one_that_does_not_exist(client, rows):
    r = client.get(f"/ogc/collections/anomalies/items/{rows[3]['id']}")
    assert r.status_code == 404
    assert r.json()["code"] == "NotFound"


def test_a_wrong_agency_key_is_refused(client):
    r = client.get("/ogc/collections", headers={"X-API-Key": "not-a-key"})
    assert r.status_code == 401
    assert r.json()["code"] == "Unauthorized"
    assert r.headers["www-authenticate"].startswith("ApiKey")


def test_links_start_with_the_public_base_url_never_the_host_header():
    with tempfile.TemporaryDirectory() as folder:
        settings = Settings(database_url=f"sqlite:///{Path(folder) / 'ogc.sqlite3'}",
                            public_base_url="https://roads.example.org/pavetrace")
        with TestClient(create_app(settings), base_url="http://elsewhere.example") as c:
            hrefs = [link["href"] for link in c.get("/ogc").json()["links"]]
            hrefs += [link["href"] for link in c.get("/ogc/collections").json()["links"]]
            page = c.get("/ogc/collections/anomalies/items?limit=1",
                         headers={"Host": "attacker.example"}).json()
            hrefs += [link["href"] for link in page["links"]]
    assert all(h.startswith("https://roads.example.org/pavetrace/") for h in hrefs), hrefs
    assert "https://roads.example.org/pavetrace/ogc/collections/anomalies/items?limit=1" in hrefs


def test_the_roughness_collection_serves_the_published_stretches(client, stretches, agency):
    one = client.get("/ogc/collections/roughness").json()
    assert one["id"] == "roughness"
    assert one["extent"]["spatial"]["bbox"][0] == pytest.approx(
        [LON, stretches[0]["start_lat"], LON, stretches[1]["end_lat"]])
    assert one["extent"]["temporal"]["interval"] == [["2026-02-10T00:00:00Z",
                                                      "2026-02-10T23:59:59Z"]]
    features, _ = _items(client, "/ogc/collections/roughness/items?limit=1")
    assert [f["id"] for f in features] == [r["id"] for r in stretches[:2]]
    first = features[0]
    assert first["geometry"]["type"] == "LineString"
    (lon0, lat0), (lon1, lat1) = first["geometry"]["coordinates"]
    assert [lon0, lat0, lon1, lat1] == pytest.approx(
        [LON, stretches[0]["start_lat"], LON, stretches[0]["end_lat"]], abs=1e-8)
    assert first["properties"]["iri_m_per_km"] == 2.0
    assert first == client.get(f"/v1/roughness/{first['id']}").json()
    # a box that meets the second stretch's segment only
    mid = (stretches[1]["start_lat"] + stretches[1]["end_lat"]) / 2
    box = f"{LON - 1e-4},{mid - 1e-5},{LON + 1e-4},{mid + 1e-5}"
    inside, _ = _items(client, f"/ogc/collections/roughness/items?bbox={box}")
    assert [f["id"] for f in inside] == [stretches[1]["id"]]
    seen, _ = _items(client, "/ogc/collections/roughness/items?datetime=2026-02-11/..")
    assert seen == []
    every, _ = _items(client, "/ogc/collections/roughness/items", headers=agency)
    assert [f["id"] for f in every] == [r["id"] for r in stretches]
    lone = stretches[2]["id"]
    assert client.get(f"/ogc/collections/roughness/items/{lone}").status_code == 404
    assert client.get(f"/ogc/collections/roughness/items/{lone}",
                      headers=agency).status_code == 200
