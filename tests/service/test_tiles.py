"""Vector tiles (``GET /v1/tiles/{layer}/{z}/{x}/{y}.pbf``) on both databases: PostGIS's
ST_AsMVT and the mapbox-vector-tile package put each feature in the tile that holds it, at the
pixel Web Mercator says, with the GeoJSON feature's properties; what is not published stays
out of the public tiles; a tile with nothing is a valid empty tile; a tile that does not exist
is 404."""

from __future__ import annotations

import math
from datetime import UTC, datetime

import mapbox_vector_tile
import pytest
from sqlalchemy import insert, select

from app.anomalies.models import Anomaly
from app.roughness.models import RoughnessStretch
from app.tiles.service import MAX_ZOOM, MVT_MEDIA_TYPE, TILE_EXTENT

from .builders import agency_key_header, replace_rows

#: Far from the other tests' roads: Reykjavik, where Web Mercator stretches the most of any
#: test place (65 degrees north), so a wrong projection shows.
PLACE = (64.1466, -21.9426)
SEEN = datetime(2026, 3, 4, 5, 6, 7, tzinfo=UTC)


def tile_xy(lat: float, lon: float, z: int) -> tuple[float, float]:
    """The fractional tile x, y of a position at zoom z: the web maps' formula (the XYZ tile
    names of OpenStreetMap's wiki), written out here apart from app/tiles."""
    n = 2 ** z
    phi = math.radians(lat)
    return ((lon + 180.0) / 360.0 * n,
            (1.0 - math.log(math.tan(phi) + 1.0 / math.cos(phi)) / math.pi) / 2.0 * n)


def where(lat: float, lon: float, z: int) -> tuple[int, int, float, float]:
    """The tile holding the position, and its pixel in that tile (0..4096, y down)."""
    fx, fy = tile_xy(lat, lon, z)
    x, y = math.floor(fx), math.floor(fy)
    return x, y, (fx - x) * TILE_EXTENT, (fy - y) * TILE_EXTENT


@pytest.fixture(scope="module")
def client(stack_client):
    return stack_client


@pytest.fixture(scope="module")
def rows(client) -> dict[str, dict]:
    """Two published anomalies, a few metres apart, one seen by one device alone, and one
    at a known pixel near a tile's east edge (rows as the merge stores them)."""
    lat, lon = PLACE
    base = {"accuracy_m": 3.0, "detection_accuracy_m": 3.0, "length_m": 0.9, "confidence": 0.87,
            "observations": 3, "devices": 2, "first_seen": SEEN, "last_seen": SEEN,
            "height_resolved": True}
    # 10 tile units west of the east edge of its tile at zoom 18
    x, _y, _px, _py = where(lat, lon, 18)
    edge_lon = (x + 1 - 10 / TILE_EXTENT) / 2 ** 18 * 360.0 - 180.0
    wanted = {
        "bump": {**base, "type": "speed_bump", "lat": lat, "lon": lon, "height_m": 0.07,
                 "severity_mps2": 4.25},
        "pothole": {**base, "type": "pothole", "lat": lat + 3e-4, "lon": lon + 2e-4,
                    "height_m": -0.05, "severity_mps2": None, "height_resolved": False},
        "lone": {**base, "type": "pothole", "lat": lat - 2e-4, "lon": lon - 3e-4,
                 "height_m": -0.04, "observations": 1, "devices": 1},
        "edge": {**base, "type": "speed_bump", "lat": lat + 1e-4, "lon": edge_lon,
                 "height_m": 0.06},
        "repaired": {**base, "type": "pothole", "lat": lat + 2e-4, "lon": lon - 1e-4,
                     "height_m": -0.05, "status": "repaired"},
    }
    replace_rows(client, Anomaly, wanted.values())
    return wanted


@pytest.fixture(scope="module")
def agency(client) -> dict[str, str]:
    return agency_key_header(client, "tiles agency")


#: 100 m of latitude (degrees).
STEP_100_M = 100 / 111_195.0


@pytest.fixture(scope="module")
def segments(client, rows) -> dict[str, dict]:
    """A published stretch of road, 100 m north from PLACE + 1 km, and a pothole 20 m long on
    it (rows with their extent, as the merges store them)."""
    lat0, lon = PLACE[0] + 10 * STEP_100_M, PLACE[1]
    seen = {"first_seen": SEEN, "last_seen": SEEN, "observations": 2, "devices": 2}
    stretch = {"lat": lat0 + STEP_100_M / 2, "lon": lon, "start_lat": lat0, "start_lon": lon,
               "end_lat": lat0 + STEP_100_M, "end_lon": lon, "heading_deg": 0.0,
               "length_m": 100.0, "iri_m_per_km": 3.456, "spread_m_per_km": 0.5, **seen}
    replace_rows(client, RoughnessStretch, [stretch])
    long = {"type": "pothole", "lat": lat0 + STEP_100_M / 10, "lon": lon, "start_lat": lat0,
            "start_lon": lon, "end_lat": lat0 + STEP_100_M / 5, "end_lon": lon,
            "heading_deg": 0.0, "accuracy_m": 3.0, "detection_accuracy_m": 3.0,
            "height_m": -0.05, "length_m": 20.0, "confidence": 0.9, **seen}
    with client.app.state.runtime.session_factory() as s:
        long["id"] = s.scalar(insert(Anomaly).values(**long).returning(Anomaly.id))
        s.commit()
    return {"stretch": stretch, "long": long}


def get_tile(client, z: int, x: int, y: int, headers=None, layer: str = "anomalies") -> dict:
    r = client.get(f"/v1/tiles/{layer}/{z}/{x}/{y}.pbf", headers=headers)
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == MVT_MEDIA_TYPE
    decoded = mapbox_vector_tile.decode(r.content, default_options={"y_coord_down": True})
    assert set(decoded) <= {layer}
    return {f["id"]: f for f in decoded.get(layer, {}).get("features", [])}


def _line_in_tile(row: dict, z: int) -> tuple[int, int, list[float]]:
    """The tile holding a row's segment, and its start and end pixels there."""
    x, y, sx, sy = where(row["start_lat"], row["start_lon"], z)
    ex_tile, ey_tile, ex, ey = where(row["end_lat"], row["end_lon"], z)
    assert (ex_tile, ey_tile) == (x, y), "the test's segment crosses a tile's edge"
    return x, y, [sx, sy, ex, ey]


@pytest.mark.parametrize("z", [12, 16, 20])
def test_each_feature_is_in_its_tile_at_its_pixel(client, rows, z):
    for name in ("bump", "pothole"):
        row = rows[name]
        x, y, px, py = where(row["lat"], row["lon"], z)
        features = get_tile(client, z, x, y)
        assert row["id"] in features, (name, z, x, y, features)
        got = features[row["id"]]
        assert got["geometry"]["type"] == "Point"
        assert got["geometry"]["coordinates"] == pytest.approx([px, py], abs=1.0), (name, z)
        assert rows["lone"]["id"] not in features  # published only
        assert rows["repaired"]["id"] not in features  # as /v1/anomalies, not the repaired


def test_the_properties_are_the_geojson_features(client, rows):
    z = 16
    for name in ("bump", "pothole"):
        row = rows[name]
        x, y, _px, _py = where(row["lat"], row["lon"], z)
        got = get_tile(client, z, x, y)[row["id"]]["properties"]
        geojson = client.get(f"/v1/anomalies/{row['id']}").json()["properties"]
        assert got == {k: v for k, v in geojson.items() if v is not None}, name
    assert got["height_resolved"] is False
    assert "severity_mps2" not in got


def test_an_agency_key_sees_the_unpublished_too(client, rows, agency):
    row = rows["lone"]
    x, y, px, py = where(row["lat"], row["lon"], 16)
    assert row["id"] not in get_tile(client, 16, x, y)
    features = get_tile(client, 16, x, y, headers=agency)
    assert rows["repaired"]["id"] not in features
    assert features[row["id"]]["geometry"]["coordinates"] == pytest.approx([px, py], abs=1.0)
    r = client.get(f"/v1/tiles/anomalies/16/{x}/{y}.pbf", headers={"X-API-Key": "not-a-key"})
    assert r.status_code == 401
    assert "X-API-Key" in r.json()["detail"]


def test_a_feature_near_an_edge_is_also_in_the_neighbour_s_buffer(client, rows):
    row = rows["edge"]
    x, y, px, py = where(row["lat"], row["lon"], 18)
    assert px == pytest.approx(TILE_EXTENT - 10, abs=0.5)
    own = get_tile(client, 18, x, y)[row["id"]]["geometry"]["coordinates"]
    beside = get_tile(client, 18, x + 1, y)[row["id"]]["geometry"]["coordinates"]
    assert own == pytest.approx([TILE_EXTENT - 10, py], abs=1.0)
    assert beside == pytest.approx([-10, py], abs=1.0)
    assert row["id"] not in get_tile(client, 18, x + 2, y)  # beyond the buffer


def test_a_tile_with_nothing_is_a_valid_empty_tile(client, rows):
    x, y, _px, _py = where(-PLACE[0], PLACE[1], 10)  # the southern ocean
    r = client.get(f"/v1/tiles/anomalies/10/{x}/{y}.pbf")
    assert r.status_code == 200
    assert r.headers["content-type"] == MVT_MEDIA_TYPE
    assert mapbox_vector_tile.decode(r.content) == {}


def test_a_roughness_stretch_is_its_line_from_start_to_end(client, segments):
    row = segments["stretch"]
    x, y, pixels = _line_in_tile(row, 14)
    got = get_tile(client, 14, x, y, layer="roughness")[row["id"]]
    assert got["geometry"]["type"] == "LineString"
    (sx, sy), (ex, ey) = got["geometry"]["coordinates"]
    assert [sx, sy, ex, ey] == pytest.approx(pixels, abs=1.0)
    assert sy > ey  # drawn northwards: tile y grows southwards
    geojson = client.get(f"/v1/roughness/{row['id']}").json()["properties"]
    assert got["properties"] == geojson
    assert got["properties"]["iri_m_per_km"] == 3.456


def test_a_segment_is_a_line_until_it_is_shorter_than_a_tile_unit(client, segments):
    row = segments["long"]
    x, y, pixels = _line_in_tile(row, 19)
    got = get_tile(client, 19, x, y)[row["id"]]["geometry"]
    assert got["type"] == "LineString"
    (sx, sy), (ex, ey) = got["coordinates"]
    assert [sx, sy, ex, ey] == pytest.approx(pixels, abs=1.0)
    # at zoom 6 a tile unit is about 4 km: the 20 m pothole is a point where it starts
    x, y, pixels = _line_in_tile(row, 6)
    got = get_tile(client, 6, x, y)[row["id"]]["geometry"]
    assert got["type"] == "Point"
    assert got["coordinates"] == pytest.approx(pixels[:2], abs=1.0)


def test_the_world_tile_holds_them_all(client, rows, segments):
    features = get_tile(client, 0, 0, 0)
    assert set(features) == {rows[n]["id"] for n in ("bump", "pothole", "edge")} | {
        segments["long"]["id"]}
    assert set(get_tile(client, 0, 0, 0, layer="roughness")) == {segments["stretch"]["id"]}


@pytest.mark.parametrize(("url", "status", "words"), [
    (f"/v1/tiles/anomalies/{MAX_ZOOM + 1}/0/0.pbf", 404, f"from 0 to {MAX_ZOOM}"),
    ("/v1/tiles/anomalies/2/4/0.pbf", 404, "x and y go from 0 to 3"),
    ("/v1/tiles/anomalies/2/0/4.pbf", 404, "x and y go from 0 to 3"),
    ("/v1/tiles/potholes/2/0/0.pbf", 404, "the layers are anomalies, roughness"),
    ("/v1/tiles/anomalies/-1/0/0.pbf", 422, "z"),
    ("/v1/tiles/anomalies/1/a/0.pbf", 422, "x"),
])
def test_tiles_that_do_not_exist_are_refused_with_a_sentence(client, url, status, words):
    r = client.get(url)
    assert r.status_code == status, r.text
    assert words in r.json()["detail"]


def test_the_rows_are_those_of_the_database(client, rows, segments):
    """The fixture's rows are the database's: nothing else lies in these tiles."""
    with client.app.state.runtime.session_factory() as s:
        ids = set(s.scalars(select(Anomaly.id)))
    assert ids == {r["id"] for r in rows.values()} | {segments["long"]["id"]}
