"""The map page in a real browser: Debian's chromium driven by Playwright, on a real server
(uvicorn, the embedded default) that two simulated phones filled over two streets of the
simulated town. The background tiles' URL cannot be reached, as on a closed network.

Screenshots are kept as artifacts: in ``PAVETRACE_ARTIFACTS`` when it is set, else in the
run's temporary folder (the test prints where). The README's picture is taken the same way
from a served map that ``pavetrace fleet`` filled::

    python -m tests.service.test_map_browser 'http://127.0.0.1:8000/#16/37.228/-80.413' \
        docs/img/map.png
"""

from __future__ import annotations

import io
import math
import os
import socket
from contextlib import redirect_stdout
from pathlib import Path
from types import SimpleNamespace

import httpx
import numpy as np
import pytest
from playwright.sync_api import Page, sync_playwright
from sqlalchemy import text

from app.anomalies.geo import distance_m
from app.cli import main
from app.core.config import Settings
from app.core.db import make_engine
from app.fleet.run import town_bbox
from app.plotting import iri_colour
from app.simulator.town import town

from .conftest import TEST_RATE_LIMITS, live_server
from .test_map import SHORT_TOWN

#: ``pavetrace fleet``'s arguments for the short town.
FLEET_ARGS = ["--phones", str(SHORT_TOWN["phones"]), "--trips", str(SHORT_TOWN["trips"]),
              "--streets", str(SHORT_TOWN["streets"]),
              "--street-length", str(SHORT_TOWN["street_m"])]

#: Debian's chromium (apt-get install chromium; .ci/run installs it), never a browser
#: downloaded by ``playwright install``.
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu",
                  "--disable-background-networking"]
SEED = 5
VIEWPORT = {"width": 1200, "height": 900}
#: A published anomaly lies this close to the true feature it is (m): the simulated GPS's
#: error (3 m, correlated over a minute) merged over the trips, with room to spare.
TRUE_POSITION_M = 12.0


def _closed_port() -> int:
    """A port of 127.0.0.1 where nothing listens."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def artifacts(tmp_path_factory) -> Path:
    where = os.environ.get("PAVETRACE_ARTIFACTS")
    path = Path(where) if where else tmp_path_factory.mktemp("artifacts")
    path.mkdir(parents=True, exist_ok=True)
    return path


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """The server's URL, a client of it, and the town that ``pavetrace fleet`` drove over it
(its streets and their bounding box); the map opens on the town's first street."""
    street = town(SEED, streets=SHORT_TOWN["streets"], length_m=SHORT_TOWN["street_m"])[0]
    lat, lon = street.road.route.position(SHORT_TOWN["street_m"] / 2)
    path = tmp_path_factory.mktemp("browser") / "map.sqlite3"
    settings = Settings(
        database_url=f"sqlite:///{path}", **TEST_RATE_LIMITS,
        map_tile_url=f"http://127.0.0.1:{_closed_port()}/{{z}}/{{x}}/{{y}}.png",
        map_center_lat=float(lat), map_center_lon=float(lon), map_zoom=16)
    with live_server(settings) as base, httpx.Client(base_url=base, timeout=60) as client:
        printed = io.StringIO()
        with redirect_stdout(printed):  # the command itself, as a newcomer runs it
            assert main(["fleet", "--server", base, "--seed", str(SEED), *FLEET_ARGS]) == 0
        assert "4 trips processed (0 failed)" in printed.getvalue()
        streets = town(SEED, streets=SHORT_TOWN["streets"], length_m=SHORT_TOWN["street_m"])
        yield base, client, SimpleNamespace(streets=streets, bbox=town_bbox(streets),
                                            database_url=settings.database_url)


@pytest.fixture(scope="module")
def browser():
    if not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} is missing: apt-get install chromium (.ci/run does)",
                    pytrace=False)
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)
        yield b
        b.close()


def _open(browser, base: str, view: str = "") -> tuple[Page, dict]:
    """The page, once its first load is over, and what went wrong on the way."""
    page = browser.new_page(viewport=VIEWPORT)
    seen = {"errors": [], "failed": [], "refused": []}
    page.on("pageerror", lambda e: seen["errors"].append(str(e)))
    page.on("requestfailed", lambda r: seen["failed"].append(r.url))
    page.on("response", lambda r: r.status >= 400 and seen["refused"].append((r.status, r.url)))
    page.goto(base + "/" + view)
    page.wait_for_function("document.body.dataset.state === 'ready'", timeout=30_000)
    return page, seen


MARKERS = """() => {
  const out = [];
  window.pavetrace.anomalies.eachLayer((layer) => {
    if (layer.getLatLng) {
      const at = layer.getLatLng();
      out.push({id: layer.feature.id, type: layer.feature.properties.type,
                lat: at.lat, lon: at.lng});
    }
  });
  return out;
}"""


def test_the_markers_are_where_the_bumps_and_potholes_are(served, browser, artifacts):
    base, client, report = served
    page, seen = _open(browser, base)
    page.screenshot(path=str(artifacts / "map.png"))
    print(f"screenshots in {artifacts}")

    markers = page.evaluate(MARKERS)
    features = client.get("/v1/anomalies", params={"bbox": report.bbox}).json()["features"]
    assert features
    # each published anomaly is one marker, at its centre, of its type
    assert sorted(m["id"] for m in markers) == sorted(f["id"] for f in features)
    by_id = {m["id"]: m for m in markers}
    for f in features:
        m = by_id[f["id"]]
        coordinates = f["geometry"]["coordinates"]
        lon, lat = coordinates if f["geometry"]["type"] == "Point" else [
            (a + b) / 2 for a, b in zip(coordinates[0], coordinates[-1], strict=True)]
        assert m["type"] == f["properties"]["type"]
        assert math.isclose(m["lat"], lat, abs_tol=1e-6)
        assert math.isclose(m["lon"], lon, abs_tol=1e-6)
    # and the markers are where the town's true bumps and potholes are
    truth = [(f.type, *s.road.route.position(f.centre_m)) for s in report.streets
             for f in s.road.features]
    for m in markers:
        nearest = min(distance_m(m["lat"], m["lon"], float(la), float(lo))
                      for kind, la, lo in truth if kind == m["type"])
        assert nearest < TRUE_POSITION_M, m
    found = sum(any(distance_m(m["lat"], m["lon"], float(la), float(lo)) < TRUE_POSITION_M
                    for m in markers if m["type"] == kind) for kind, la, lo in truth)
    assert found >= 0.6 * len(truth), (found, len(truth))

    # the count, the legend and the scale are shown; nothing failed but the tiles
    stretches = client.get("/v1/roughness", params={"bbox": report.bbox}).json()["features"]
    assert page.locator(".pt-count").inner_text() == (
        f"{len(features)} anomalies, {len(stretches)} stretches of road shown")
    legend = page.locator(".pt-legend").inner_text()
    assert "speed bumps" in legend
    assert "Roughness, IRI (m/km)" in legend
    assert page.locator(".leaflet-control-scale-line").inner_text().endswith(("m", "km"))
    assert seen["errors"] == []
    assert seen["failed"], "the tiles were asked for"
    assert all(url.endswith(".png") and "/map/" not in url for url in seen["failed"])
    assert seen["refused"] == []
    page.close()


STRETCHES = """() => {
  const out = [];
  window.pavetrace.roughness.eachLayer((group) => group.eachLayer((line) => out.push({
    id: line.feature.id, colour: line.options.color,
    points: line.getLatLngs().map((p) => [p.lat, p.lng])})));
  return out;
}"""


#: The screen point of a line from a to b (its points) farthest from every marker.
CLEAR_POINT = """([a, b]) => {
  const map = window.pavetrace.map;
  const markers = [];
  window.pavetrace.anomalies.eachLayer((l) => l.getLatLng && markers.push(
    map.latLngToContainerPoint(l.getLatLng())));
  let best = null, room = -1;
  for (let f = 0.1; f <= 0.9; f += 0.05) {
    const p = map.latLngToContainerPoint([a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]);
    const clear = Math.min(Infinity, ...markers.map((m) => m.distanceTo(p)));
    if (clear > room) { best = p; room = clear; }
  }
  return [best.x, best.y];
}"""


def _off_street_m(street, lat: float, lon: float) -> float:
    """How far the point is from the street's centre line (m)."""
    route = street.road.route
    la, lo = route.position(route.distance_m)
    return min(distance_m(lat, lon, float(a), float(b)) for a, b in zip(la, lo, strict=True))


def test_the_roughness_of_the_streets_is_drawn_along_them_in_its_colours(served, browser):
    base, client, report = served
    page, _ = _open(browser, base)
    lines = page.evaluate(STRETCHES)
    stretches = client.get("/v1/roughness", params={"bbox": report.bbox}).json()["features"]
    assert stretches, "the fleet's trips published no stretch"
    assert sorted(line["id"] for line in lines) == sorted(f["id"] for f in stretches)
    by_id = {line["id"]: line for line in lines}
    for f in stretches:
        line = by_id[f["id"]]
        assert line["colour"] == iri_colour(f["properties"]["iri_m_per_km"])
        points = [[lat, lon] for lon, lat in f["geometry"]["coordinates"]]
        assert np.allclose(points, line["points"], rtol=0, atol=1e-7)
        for lat, lon in line["points"]:  # along one of the town's streets
            assert min(_off_street_m(s, lat, lon) for s in report.streets) < TRUE_POSITION_M
    # a real click on the first stretch, where no marker covers it
    x, y = page.evaluate(CLEAR_POINT, lines[0]["points"])
    page.mouse.click(x, y)
    popup = page.locator(".leaflet-popup-content")
    popup.wait_for()
    assert "IRI" in popup.inner_text()
    assert "m/km" in popup.inner_text()
    page.close()


def test_a_click_shows_the_anomalys_properties_and_its_profile(served, browser, artifacts):
    base, client, report = served
    page, _ = _open(browser, base)
    feature = client.get("/v1/anomalies", params={"bbox": report.bbox,
                                                  "type": "speed_bump"}).json()["features"][0]
    page.locator(f'.pt-symbol[data-id="{feature["id"]}"]').click()
    popup = page.locator(".leaflet-popup-content")
    popup.wait_for()
    text = popup.inner_text()
    assert f"speed bump {feature['id']}" in text
    assert f"{100 * feature['properties']['height_m']:.1f} cm" in text
    image = popup.locator("img.pt-profile")
    page.wait_for_function("(img) => img.complete && img.naturalWidth > 0",
                           arg=image.element_handle())
    assert image.evaluate("(img) => [img.naturalWidth, img.naturalHeight]") == [420, 230]
    page.wait_for_function("getComputedStyle(document.querySelector('.leaflet-popup'))"
                           ".opacity === '1'")  # the popup's fade-in is over
    page.screenshot(path=str(artifacts / "map-details.png"))
    # the map moves (and loads its view again): the details stay open
    loads = page.evaluate("window.pavetrace.loads")
    page.evaluate("window.pavetrace.map.panBy([80, 40], {animate: false})")
    page.wait_for_function(f"window.pavetrace.loads > {loads}")
    assert popup.is_visible()
    assert f"speed bump {feature['id']}" in popup.inner_text()
    page.close()


def test_the_page_reads_every_page_of_the_answer(served, browser):
    """Pages of one feature each (the page's requests rewritten to limit=1): the page
    follows the next links to the last, and shows every anomaly."""
    base, client, town_ = served
    page = browser.new_page(viewport=VIEWPORT)
    asked = []

    def one_a_page(route):
        url = route.request.url.replace("limit=500", "limit=1")
        asked.append(url)
        route.continue_(url=url)

    page.route("**/v1/anomalies?*", one_a_page)
    page.goto(base + "/")
    page.wait_for_function("document.body.dataset.state === 'ready'")
    n = client.get("/v1/anomalies", params={"bbox": town_.bbox}).json()["numberMatched"]
    assert n >= 2
    assert len(asked) == n
    assert len(page.evaluate(MARKERS)) == n
    assert page.locator(".pt-count").inner_text().startswith(f"{n} anomalies")
    page.close()


def test_without_a_roughness_route_the_layer_is_simply_absent(served, browser):
    """A service without /v1/roughness (404): the anomalies alone, no error shown."""
    base, client, town_ = served
    page = browser.new_page(viewport=VIEWPORT)
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.route("**/v1/roughness?*", lambda route: route.fulfill(
        status=404, content_type="application/json", body='{"detail": "Not Found"}'))
    page.goto(base + "/")
    page.wait_for_function("document.body.dataset.state === 'ready'")
    n = client.get("/v1/anomalies", params={"bbox": town_.bbox}).json()["numberMatched"]
    assert page.locator(".pt-count").inner_text() == f"{n} anomalies shown"
    assert page.locator(".pt-count.pt-warn").count() == 0
    assert "Roughness" not in page.locator(".pt-legend").inner_text()
    assert page.evaluate("window.pavetrace.roughness.getLayers().length") == 0
    assert errors == []
    page.close()


def test_a_possibly_repaired_anomaly_is_drawn_faded(served, browser):
    base, client, town_ = served
    first = client.get("/v1/anomalies", params={"bbox": town_.bbox}).json()["features"][0]
    engine = make_engine(town_.database_url)
    status = text("UPDATE anomalies SET status = :status WHERE id = :id")
    try:
        with engine.begin() as conn:
            conn.execute(status, {"status": "possibly_repaired", "id": first["id"]})
        page, _ = _open(browser, base)
        faded = page.locator(".pt-symbol.pt-faded[data-id]")
        assert [e.get_attribute("data-id") for e in faded.all()] == [str(first["id"])]
        assert "possibly repaired" in page.locator(".pt-legend").inner_text()
        page.locator(f'.pt-symbol[data-id="{first["id"]}"]').click()
        assert "possibly repaired" in page.locator(".leaflet-popup-content").inner_text()
        page.close()
    finally:
        with engine.begin() as conn:
            conn.execute(status, {"status": "active", "id": first["id"]})
        engine.dispose()


def test_a_link_keeps_the_view_and_zoomed_out_too_far_the_count_says_why(served, browser):
    base, _, _ = served
    page, seen = _open(browser, base, "#5/37.2/-80.4")
    assert page.evaluate("window.pavetrace.map.getZoom()") == 5
    count = page.locator(".pt-count.pt-warn")
    count.wait_for()
    assert count.inner_text().startswith("Zoom in to see the features. bbox covers")
    page.evaluate("window.pavetrace.map.setView([37.23, -80.41], 17)")
    page.wait_for_function("location.hash === '#17/37.23000/-80.41000'")
    assert seen["errors"] == []
    page.close()


def screenshot(url: str, path: str) -> None:
    """A screenshot of the map page at ``url``, once its features are loaded."""
    base, _, view = url.partition("#")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)
        page, _ = _open(b, base.rstrip("/"), f"#{view}" if view else "")
        page.wait_for_timeout(500)  # the last tiles, when there are any
        page.screenshot(path=path)
        b.close()


if __name__ == "__main__":
    import sys

    screenshot(sys.argv[1], sys.argv[2])
