"""Every app's format of the same simulated drive gives the same anomalies (issue 3's test).

Three short drives (100 s) of the half car over one road with two speed bumps
and two potholes, the same car, driver and noise: the phone tilted in a
windscreen mount, in a cup holder, and in the cup holder but moved (turned over)
in the middle of the trip. Each drive is
written in every format, imported and processed by the engine. Formats that carry
a gravity sensor are given the phone's true gravity (what a phone's fused
gravity sensor reports); the others leave the orientation to the engine.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from app.engine import Accelerometer, process_recording
from app.importers import load_upload
from app.importers.native import from_recording
from app.simulator import export
from app.simulator.halfcar import HalfCar
from app.simulator.road import make_road
from app.simulator.trip import simulate_trip

ZIP, JSON = "application/zip", "application/json"
G0 = 9.80665

#: format -> (writer, content type, carries gravity)
FORMATS = {
    "pavetrace-json": (
        lambda r: json.dumps(from_recording(r, client_trip_id="a")).encode(),
        JSON,
        False,
    ),
    "sensorlogger-zip-android": (lambda r: export.sensorlogger_zip(r, gravity_every=2), ZIP, True),
    "sensorlogger-zip-ios": (lambda r: export.sensorlogger_zip(r, platform="ios"), ZIP, True),
    "sensorlogger-json-ios-standardised": (
        lambda r: export.sensorlogger_json(r, platform="ios", standardised=True),
        JSON,
        True,
    ),
    "phyphox-experiment-columns": (lambda r: export.phyphox_zip(r), ZIP, False),
    "phyphox-simple-columns-gravity": (
        lambda r: export.phyphox_zip(r, column_style="simple", with_gravity=True),
        ZIP,
        True,
    ),
    "phyphox-without-g": (lambda r: export.phyphox_zip(r, gravity_removed=True), ZIP, True),
}

CUP_HOLDER = Rotation.from_euler("xyz", [5, -8, 120], degrees=True)
DRIVES = {
    "windscreen-mount": {"phone_tilt": Rotation.from_euler("xyz", [75, 0, -15], degrees=True)},
    "cup-holder": {"phone_tilt": CUP_HOLDER},
    "cup-holder-moved-mid-trip": {
        "phone_tilt": CUP_HOLDER,
        "orientation_change_at_s": 49.0,  # between the second bump and the first pothole
        "orientation_after": Rotation.from_euler("xyz", [160, 20, -60], degrees=True),
    },
}


def _true_gravity(trip) -> np.ndarray:
    """Gravity in the phone's frame at each sample (the car's pitch left out: a few mrad)."""
    truth = trip.truth
    t_rel = truth.t_s - truth.t_s[0]
    rot0 = Rotation.from_matrix(truth.phone_rotation)
    if truth.orientation_change_at_s is None:
        rot = Rotation.from_quat(np.tile(rot0.as_quat(), (t_rel.size, 1)))
    else:
        key = Slerp(
            [0.0, 1.0],
            Rotation.concatenate([rot0, Rotation.from_matrix(truth.phone_rotation_after)]),
        )
        u = np.clip(t_rel - truth.orientation_change_at_s, 0.0, 1.0)
        rot = key(0.5 * (1 - np.cos(np.pi * u)))
    return rot.inv().apply(np.tile([0.0, 0.0, G0], (t_rel.size, 1)))


@pytest.fixture(scope="module")
def drives():
    """Drive name -> (trip, format -> TripResult)."""
    road = make_road(5, length_m=600.0, n_bumps=2, n_potholes=2)
    out = {}
    for name, phone in DRIVES.items():
        trip = simulate_trip(road, HalfCar(), seed=1, cruise_speed_mps=6.0, **phone)
        rec = trip.recording
        acc = rec.accelerometer
        with_gravity = dataclasses.replace(
            rec, accelerometer=Accelerometer(acc.t, acc.xyz, _true_gravity(trip))
        )
        results = {}
        for fmt, (writer, content_type, carries_gravity) in FORMATS.items():
            imported = load_upload(writer(with_gravity), content_type=content_type)
            assert (imported.recording.accelerometer.gravity is not None) is carries_gravity
            results[fmt] = process_recording(imported.recording)
        out[name] = (trip, results)
    return out


def _match(a, b, *, centre_m, height_m):
    """The anomalies ``a`` are ``b``'s, one for one; nothing to compare is a failure."""
    assert b, "no anomaly to compare with"
    assert [x.type for x in a] == [x.type for x in b]
    np.testing.assert_allclose([x.centre_m for x in a], [x.centre_m for x in b], atol=centre_m)
    np.testing.assert_allclose([x.height_m for x in a], [x.height_m for x in b], atol=height_m)
    np.testing.assert_allclose([x.lat for x in a], [x.lat for x in b], atol=centre_m / 111e3)


@pytest.mark.parametrize("name", list(DRIVES))
def test_formats_with_the_same_information_give_the_same_anomalies(drives, name):
    _, results = drives[name]
    with_g = [f for f, v in FORMATS.items() if v[2]]
    without = [f for f, v in FORMATS.items() if not v[2]]
    for group in (with_g, without):
        first = results[group[0]].anomalies
        assert first
        for fmt in group[1:]:
            # The formats round the samples differently (CSV text against JSON floats);
            # on a 100 s drive the car's damping, weighed against the prior by the
            # spread of only five blocks of windows, moves by up to 0.01 with that
            # rounding (one block's fit takes another pole), its frequency by up to
            # 2 %, and heights by up to 2.1 mm (the cup holder's drive).
            _match(results[fmt].anomalies, first, centre_m=0.05, height_m=2.5e-3)


@pytest.mark.parametrize("name", list(DRIVES))
def test_every_format_finds_the_clear_features_alike(drives, name):
    """With or without a gravity sensor, the features over 2.5 cm agree within 1 m and 1 cm."""
    _, results = drives[name]
    clear = {f: [a for a in r.anomalies if abs(a.height_m) >= 0.025] for f, r in results.items()}
    reference = clear["pavetrace-json"]
    assert len(reference) >= 2
    for anomalies in clear.values():
        _match(anomalies, reference, centre_m=1.0, height_m=0.01)


@pytest.mark.parametrize("fmt", ["pavetrace-json", "sensorlogger-zip-ios"])
def test_the_phone_orientation_does_not_change_the_anomalies(drives, fmt):
    """Same road, car and driver; the phone in a windscreen mount or in a cup holder."""
    mount = drives["windscreen-mount"][1][fmt].anomalies
    cup = drives["cup-holder"][1][fmt].anomalies
    _match(cup, mount, centre_m=1.0, height_m=0.01)


@pytest.mark.parametrize("fmt", ["pavetrace-json", "sensorlogger-zip-ios"])
def test_moving_the_phone_mid_trip_adds_no_anomaly(drives, fmt):
    """The same cup-holder drive, the phone turned over in the middle: no false anomaly,
    and every anomaly more than 5 s from the move is found as before.

    (The engine cuts the recording where the phone moved, as at a pause; a
    feature within a second or two of the move can be lost with the cut.)
    """
    trip, results = drives["cup-holder-moved-mid-trip"]
    still = drives["cup-holder"][1][fmt].anomalies
    moved = results[fmt].anomalies
    t_move = trip.truth.t_s[0] + trip.truth.orientation_change_at_s
    assert moved
    for a in moved:  # nothing new
        assert any(b.type == a.type and abs(b.centre_m - a.centre_m) < 1.0 for b in still), a
    away = [b for b in still if abs(b.t - t_move) > 5.0]
    assert away
    _match([a for a in moved if abs(a.t - t_move) > 5.0], away, centre_m=1.0, height_m=0.01)
