"""Uploads are recognised by their contents, not by their name or a trusted content type."""

from __future__ import annotations

import json

import pytest
from importer_drive import make_drive

from app.engine import VehicleHints
from app.importers import default_client_trip_id, load_path, load_upload
from app.importers.native import from_recording
from app.simulator import export


@pytest.fixture(scope="module")
def rec():
    return make_drive(seed=5, duration_s=15.0)[0]


@pytest.fixture(scope="module")
def uploads(rec):
    native = from_recording(rec, client_trip_id="trip-42", vehicle_id="van")
    native["vehicle"]["wheelbase_m"] = 3.1
    return {
        "pavetrace-json": json.dumps(native).encode(),
        "sensorlogger-json": export.sensorlogger_json(rec, platform="ios"),
        "sensorlogger-csv-zip": export.sensorlogger_zip(rec),
        "phyphox-zip": export.phyphox_zip(rec, column_style="simple"),
    }


@pytest.mark.parametrize("content_type", [None, "application/octet-stream"])
@pytest.mark.parametrize(
    "source", ["pavetrace-json", "sensorlogger-json", "sensorlogger-csv-zip", "phyphox-zip"]
)
def test_recognised_without_a_content_type(uploads, source, content_type):
    got = load_upload(uploads[source], content_type=content_type, received_at=1.8e9)
    assert got.source == source


def test_content_type_parameters_are_ignored(uploads):
    got = load_upload(uploads["sensorlogger-json"], content_type="application/json; charset=utf-8")
    assert got.source == "sensorlogger-json"


def test_phyphox_files_named_like_sensor_logger_are_phyphox(uploads):
    """phyphox's multi-sensor sets are also called Accelerometer.csv and Location.csv."""
    got = load_upload(uploads["phyphox-zip"], content_type="application/zip")
    assert got.source == "phyphox-zip"
    assert any("'X (m/s^2)'" in n for n in got.notes)


@pytest.mark.parametrize(
    ("source", "filename"),
    [
        ("sensorlogger-csv-zip", "recording.json"),
        ("phyphox-zip", "trip.dat"),
        ("sensorlogger-json", "export.zip"),
        ("pavetrace-json", "upload"),
    ],
)
def test_load_path_reads_contents_not_names(tmp_path, uploads, source, filename):
    path = tmp_path / filename
    path.write_bytes(uploads[source])
    assert load_path(path).source == source


def test_native_trip_carries_its_ids(uploads):
    got = load_upload(uploads["pavetrace-json"], content_type="application/json")
    assert (got.client_trip_id, got.vehicle_id, got.wheelbase_m) == ("trip-42", "van", 3.1)
    assert got.recording.vehicle.wheelbase_m == 3.1
    assert got.start_time_known


def test_app_exports_take_vehicle_hints_from_the_caller(uploads):
    got = load_upload(
        uploads["sensorlogger-csv-zip"],
        content_type="application/zip",
        vehicle=VehicleHints(wheelbase_m=2.7),
    )
    assert got.recording.vehicle.wheelbase_m == 2.7
    assert (got.client_trip_id, got.vehicle_id, got.wheelbase_m) == (None, None, None)


def test_default_client_trip_id_is_a_hash_of_the_file(uploads):
    a = default_client_trip_id(uploads["phyphox-zip"])
    assert a == default_client_trip_id(bytes(uploads["phyphox-zip"]))
    assert a != default_client_trip_id(uploads["sensorlogger-csv-zip"])
