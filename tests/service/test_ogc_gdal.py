"""GDAL's OGC API Features client (``ogrinfo``, Debian's gdal-bin; .ci/run installs it) reads
the service as it reads any OGC server: a real server on a free port of 127.0.0.1, on the
embedded default and on the production stack, fed by simulated phones' trips. It lists the
collections, counts the published anomalies, and returns for ``-spat`` exactly those in the
box, following the next links page after page."""

from __future__ import annotations

import os
import re
import shutil
import socket
import subprocess
import threading
from datetime import UTC, datetime

import httpx
import numpy as np
import pytest
import uvicorn
from sqlalchemy import insert

from app.agencies.service import create_key
from app.anomalies.models import Anomaly
from app.fleet.phone import Phone
from app.main import create_app
from app.simulator.halfcar import random_car
from app.simulator.road import make_road
from app.simulator.trip import simulate_trip

from .conftest import wait_until

#: How long ogrinfo may take to answer (s): a few requests to a server on this machine.
OGRINFO_TIMEOUT_S = 120


def ogrinfo(*args: str) -> str:
    exe = shutil.which("ogrinfo")
    if exe is None:
        pytest.fail("ogrinfo is missing: install GDAL's command-line tools (Debian: apt-get "
                    "install gdal-bin; .ci/run does)", pytrace=False)
    env = {**os.environ, "NO_PROXY": "127.0.0.1", "no_proxy": "127.0.0.1"}
    done = subprocess.run([exe, "-ro", *args], capture_output=True, text=True, env=env,
                          timeout=OGRINFO_TIMEOUT_S)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    return done.stdout


@pytest.fixture(scope="module")
def road():
    """700 m with two bumps and two potholes between 240 m and 460 m (beyond the 200 m kept
    private at either end)."""
    return make_road(11, length_m=700.0, n_bumps=2, n_potholes=2, margin_m=240.0,
                     bump_length_m=(0.5, 1.0), bump_height_m=(0.05, 0.09),
                     pothole_depth_m=(0.04, 0.07), pothole_length_m=(0.6, 1.2))


@pytest.fixture(scope="module", params=["embedded", pytest.param("production",
                                                                  marks=pytest.mark.postgres)])
def server(request):
    """A real uvicorn server in a thread, its links under its own URL (as
    PAVETRACE_PUBLIC_BASE_URL says where clients reach it)."""
    name = "embedded_settings" if request.param == "embedded" else "production_settings"
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    base = f"http://127.0.0.1:{sock.getsockname()[1]}"
    settings = request.getfixturevalue(name).model_copy(update={"public_base_url": base})
    app = create_app(settings)
    srv = uvicorn.Server(uvicorn.Config(app, log_level="warning"))
    thread = threading.Thread(target=srv.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    try:
        wait_until(lambda: srv.started, 60, "the server to start")
        yield base, app
    finally:
        srv.should_exit = True
        thread.join(60)
        sock.close()


@pytest.fixture(scope="module")
def fed(server, road):
    """Two cars' phones drive the road once each (so what both find is published), and one
    anomaly that one device alone saw lies in the middle of it."""
    base, app = server
    with httpx.Client(base_url=base, timeout=60) as http:
        trips = []
        for k in range(2):
            phone = Phone(http, f"gdal car {k}")
            sim = simulate_trip(road, random_car(np.random.default_rng(200 + k)), seed=77 + k,
                                cruise_speed_mps=8.0)
            r = phone.upload(sim.recording, f"gdal-{k}", vehicle_id=f"gdal-car-{k}")
            assert r.status_code == 202, r.text
            trips.append((phone, r.json()["trip_id"]))
        for phone, trip_id in trips:
            assert phone.wait(trip_id, timeout=240)["status"] == "done"
    lat, lon = road.route.position(road.length_m / 2)
    seen = datetime(2026, 1, 2, tzinfo=UTC)
    with app.state.runtime.session_factory() as s:
        lone = s.scalar(insert(Anomaly).values(
            type="pothole", lat=float(lat), lon=float(lon), accuracy_m=3.0,
            detection_accuracy_m=3.0, height_m=-0.05, length_m=0.8, confidence=0.9,
            observations=1, devices=1, first_seen=seen, last_seen=seen).returning(Anomaly.id))
        _row, key = create_key(session=s, name="gdal agency")
        s.commit()
    return base, lone, key


def _published(base: str, box: tuple[float, float, float, float],
               headers: dict | None = None, layer: str = "anomalies",
               geometry: str = "line") -> list[dict]:
    """What /v1/anomalies (or /v1/roughness) shows in the box (to anyone; with an agency's
    key, everything)."""
    text = ",".join(f"{v:.7f}" for v in box)
    r = httpx.get(f"{base}/v1/{layer}?bbox={text}&limit=10000&geometry={geometry}",
                  headers=headers)
    assert r.status_code == 200, r.text
    return r.json()["features"]


def _road_box(road, pad_deg: float = 0.002) -> tuple[float, float, float, float]:
    lat, lon = np.array([road.route.position(s) for s in np.linspace(0, road.length_m, 15)]).T
    return (float(lon.min() - pad_deg), float(lat.min() - pad_deg),
            float(lon.max() + pad_deg), float(lat.max() + pad_deg))


def _fids(listing: str, layer: str = "anomalies") -> list[int]:
    return [int(n) for n in re.findall(rf"^OGRFeature\({layer}\):(\d+)$", listing, re.M)]


def test_ogrinfo_lists_the_collections(fed):
    base, _lone, _key = fed
    out = ogrinfo("-so", f"OAPIF:{base}/ogc")
    assert re.findall(r"^\d+: (\S+)", out, re.M) == ["anomalies", "roughness"], out
    assert "anomalies (title: Road anomalies) (Line String)" in out
    assert "roughness (title: Road roughness (IRI)) (Line String)" in out


def test_ogrinfo_counts_and_reads_the_published_anomalies(fed, road):
    base, lone, _key = fed
    published = _published(base, _road_box(road))
    assert len(published) >= 2, published  # what the two cars both found
    summary = ogrinfo("-so", f"OAPIF:{base}/ogc", "anomalies")
    assert f"Feature Count: {len(published)}" in summary, summary
    assert "Geometry: Line String" in summary
    for field in ("type: String", "height_m: Real", "observations: Integer",
                  "first_seen: Date"):
        assert field in summary, summary
    # limit 10 a page by default: GDAL follows the next links to the end
    every = _fids(ogrinfo("-q", f"OAPIF:{base}/ogc", "anomalies"))
    assert every == [f["id"] for f in published]
    assert lone not in every


def test_ogrinfo_spat_returns_exactly_the_features_in_the_box(fed, road):
    base, lone, _key = fed
    published = sorted(_published(base, _road_box(road), geometry="point"),
                       key=lambda f: f["geometry"]["coordinates"][1])
    # the box holds the southern half of them (the road goes north), the lone one excluded
    cut = len(published) // 2
    lats = [f["geometry"]["coordinates"][1] for f in published]
    lons = [f["geometry"]["coordinates"][0] for f in published]
    north = (lats[cut - 1] + lats[cut]) / 2
    box = (min(lons) - 1e-3, min(lats) - 1e-3, max(lons) + 1e-3, north)
    inside = {f["id"] for f in _published(base, box)}
    assert inside == {f["id"] for f in published[:cut]}
    out = ogrinfo("-q", f"OAPIF:{base}/ogc", "anomalies", "-spat", *(f"{v:.7f}" for v in box))
    assert sorted(_fids(out)) == sorted(inside), out
    lines = re.findall(r"LINESTRING \(([-\d.]+) ([-\d.]+),([-\d.]+) ([-\d.]+)\)", out)
    assert len(lines) == len(inside)
    for line in lines:  # each segment meets the box
        lon0, lat0, lon1, lat1 = map(float, line)
        assert min(lon0, lon1) <= box[2]
        assert max(lon0, lon1) >= box[0]
        assert min(lat0, lat1) <= box[3]
        assert max(lat0, lat1) >= box[1]
    far = ogrinfo("-q", f"OAPIF:{base}/ogc", "anomalies", "-spat", "10", "10", "10.01", "10.01")
    assert _fids(far) == []


def test_ogrinfo_with_an_agency_key_in_a_header_sees_the_unpublished_too(fed, road):
    base, lone, key = fed
    every = [f["id"] for f in _published(base, _road_box(road), {"X-API-Key": key})]
    assert lone in every
    out = ogrinfo("--config", "GDAL_HTTP_HEADERS", f"X-API-Key: {key}", "-q",
                  f"OAPIF:{base}/ogc", "anomalies")
    assert _fids(out) == every


def test_ogrinfo_reads_the_roughness_of_the_road(fed, road):
    base, _lone, _key = fed
    box = _road_box(road)
    stretches = _published(base, box, layer="roughness")
    assert stretches, "the two cars' trips published no stretch of road"
    out = ogrinfo("-q", f"OAPIF:{base}/ogc", "roughness", "-spat", *(f"{v:.7f}" for v in box))
    assert _fids(out, "roughness") == [f["id"] for f in stretches]
    iri = [float(v) for v in re.findall(r"iri_m_per_km \(Real\) = ([\d.]+)", out)]
    assert iri == [f["properties"]["iri_m_per_km"] for f in stretches]


def test_pavetrace_serve_on_loopback_needs_no_base_url_for_gdal(tmp_path):
    """``pavetrace serve`` on 127.0.0.1 with PAVETRACE_PUBLIC_BASE_URL unset builds its links
    under its own address, so GDAL follows them (with relative links it asks for
    ``/ogc/ogc/...`` and fails)."""
    from .test_recovery import _free_port, _serve

    port = _free_port()
    env_before = os.environ.pop("PAVETRACE_PUBLIC_BASE_URL", None)
    proc = _serve(f"sqlite:///{tmp_path / 'serve.sqlite3'}", port, tmp_path / "serve.log")
    try:
        base = f"http://127.0.0.1:{port}"
        landing = httpx.get(f"{base}/ogc", timeout=10).json()
        assert {link["href"] for link in landing["links"]} >= {
            f"{base}/ogc", f"{base}/ogc/conformance", f"{base}/ogc/collections"}
        out = ogrinfo("-so", f"OAPIF:{base}/ogc")
        assert re.search(r"1: anomalies", out), out
        assert re.search(r"2: roughness", out), out
    finally:
        if env_before is not None:
            os.environ["PAVETRACE_PUBLIC_BASE_URL"] = env_before
        proc.terminate()
        proc.wait(30)
