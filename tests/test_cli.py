"""The ``pavetrace`` command line: simulate, process, and clear errors for bad input."""

import json
import socket
import subprocess
import sys

import pytest

from app.cli import main


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cli")
    path = folder / "trip.json"
    assert main(["simulate", str(path), "--seed", "5", "--road-seed", "6", "--length", "500",
                 "--speed", "5"]) == 0
    return path


def test_simulate_writes_a_recording_and_its_truth(simulated):
    body = json.loads(simulated.read_text())
    truth = json.loads(simulated.with_name("trip.truth.json").read_text())
    assert set(body) >= {"client_trip_id", "accelerometer", "location"}
    assert len(body["accelerometer"]["t"]) > 100 * 60
    assert truth["features"]
    assert truth["car"]["wheelbase_m"] > 2


def test_process_prints_the_car_and_writes_geojson_and_a_plot(simulated, capsys, tmp_path):
    geo, png = tmp_path / "a.geojson", tmp_path / "p.png"
    assert main(["process", str(simulated), "--geojson", str(geo), "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "natural frequency" in out
    assert "rear-axle echo" in out
    fc = json.loads(geo.read_text())
    assert fc["type"] == "FeatureCollection"
    assert fc["features"]
    truth = json.loads(simulated.with_name("trip.truth.json").read_text())
    for f in fc["features"]:
        # the segment of road from the anomaly's start to its end, as the service gives it
        assert f["geometry"]["type"] == "LineString"
        (lon0, lat0), (lon1, lat1) = f["geometry"]["coordinates"]
        p = f["properties"]
        assert (lat0, lon0, lat1, lon1) == (p["start"]["lat"], p["start"]["lon"],
                                            p["end"]["lat"], p["end"]["lon"])
        keys = {"type", "height_m", "length_m", "confidence", "start", "end"}
        assert keys <= set(p)
        # every reported anomaly lies near a true feature (GPS is off by metres)
        lat = p["lat"]
        assert min(abs(lat - t["lat"]) * 111e3 for t in truth["features"]) < 20
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size > 20_000


def _strict(text: str):
    def refuse(name):
        raise AssertionError(f"{name} in the JSON")

    return json.loads(text, parse_constant=refuse)


def test_process_json_writes_the_whole_result(simulated, capsys, tmp_path):
    report_path, geo = tmp_path / "r.json", tmp_path / "a.geojson"
    assert main(["process", str(simulated), "--json", str(report_path),
                 "--geojson", str(geo)]) == 0
    report = _strict(report_path.read_text())
    assert set(report) == {"recording", "vehicle", "diagnostics", "anomalies", "roughness"}
    body = json.loads(simulated.read_text())
    duration = body["accelerometer"]["t"][-1] - body["accelerometer"]["t"][0]
    assert report["recording"]["duration_s"] == pytest.approx(duration, abs=0.01)
    assert report["vehicle"]["source"] in {"recording", "prior", "default"}
    d = report["diagnostics"]
    assert d["parts"] >= 1
    assert d["sample_rate_hz"] == pytest.approx(100.0)
    assert {"cuts", "distance_source", "gps_fixes_used", "warnings", "echo"} <= set(d)
    assert d["gps_fixes_used"] > 0
    # the same anomalies as the GeoJSON, with their place along the trip and in time
    fc = json.loads(geo.read_text())
    assert len(report["anomalies"]) == len(fc["features"]) > 0
    for a, f in zip(report["anomalies"], fc["features"], strict=True):
        assert a["lat"] == f["properties"]["lat"]
        assert a["start_m"] <= a["centre_m"] <= a["end_m"] <= report["recording"]["distance_m"]
        assert 0 <= a["t"] <= duration
        assert {"severity_mps2", "height_resolved", "detected_by"} <= set(a)
    stretches = report["roughness"]
    assert stretches
    assert all(0 < r["coverage"] <= 1 and r["iri_m_per_km"] > 0 for r in stretches)
    ends, starts = [r["end_m"] for r in stretches[:-1]], [r["start_m"] for r in stretches[1:]]
    assert all(e <= s + 1e-6 for e, s in zip(ends, starts, strict=True))


@pytest.mark.parametrize(
    ("change", "words"),
    [
        (lambda b: b["accelerometer"].update({k: v[:400] for k, v in b["accelerometer"].items()}),
         "too short"),
        (lambda b: b["accelerometer"].update({k: v[::4] for k, v in b["accelerometer"].items()}),
         "samples per second"),
        (lambda b: b["accelerometer"]["t"].__setitem__(300, 0.0), "backwards"),
        (lambda b: b["location"].update(t=[], lat=[], lon=[], speed=[], accuracy=[], bearing=[]),
         "no GPS fix"),
    ],
)
def test_bad_recordings_get_a_sentence_and_no_traceback(simulated, tmp_path, change, words):
    body = json.loads(simulated.read_text())
    change(body)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(body))
    run = subprocess.run([sys.executable, "-m", "app.cli", "process", str(bad)],
                         capture_output=True, text=True)
    assert run.returncode == 2
    assert words in run.stderr
    assert "Traceback" not in run.stderr


def test_nan_in_a_file_gets_a_sentence(simulated, tmp_path):
    text = simulated.read_text().replace('"x": [', '"x": [NaN, ', 1)
    body = json.loads(text)
    body["accelerometer"]["x"].pop()
    bad = tmp_path / "nan.json"
    bad.write_text(json.dumps(body))
    run = subprocess.run([sys.executable, "-m", "app.cli", "process", str(bad)],
                         capture_output=True, text=True)
    assert run.returncode == 2
    assert "finite" in run.stderr
    assert "Traceback" not in run.stderr


def test_fleet_refuses_nonsense_and_says_when_no_service_answers(capsys, monkeypatch):
    from app.fleet import run

    assert main(["fleet", "--phones", "0"]) == 2
    assert "at least 1" in capsys.readouterr().err
    monkeypatch.setattr(run, "STARTUP_WAIT_S", 0.5)
    with socket.socket() as s:  # a port where nothing listens
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    assert main(["fleet", "--server", f"http://127.0.0.1:{port}"]) == 2
    err = capsys.readouterr().err
    assert "did not answer /healthz" in err
    assert "is pavetrace serve running?" in err
