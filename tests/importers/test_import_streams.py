"""Streams at different rates, gyroscopes and GPS bearings, in every format.

Sensor Logger exports hold several sources of the acceleration (a real Android
export, a Samsung phone with app 1.28.1: Accelerometer and Gravity at 100 Hz,
TotalAcceleration at 59 Hz): the importer must take the best complete one. Both
apps and the project's JSON carry a gyroscope and a GPS bearing; they must arrive
in the phone's frame, in rad/s and degrees, with "not known" as NaN. The real
phyphox export beside the repository is read as it is.
"""

from __future__ import annotations

import dataclasses
import io
import json
import zipfile

import numpy as np
import pytest
from importer_drive import G0, make_drive, phone_rotation_rates, rezip
from scipy import signal
from scipy.spatial.transform import Rotation

from app.engine.recording import Gyroscope
from app.importers import UploadError, load_path, load_upload
from app.importers.native import from_recording
from app.simulator import export
from app.simulator.gps import GpsLog

ZIP, JSON = "application/zip", "application/json"
BEFORE = Rotation.from_euler("xyz", [70.0, 5.0, -20.0], degrees=True)
AFTER = Rotation.from_euler("xyz", [-30.0, 160.0, 45.0], degrees=True)
CHANGE_AT_S = 20.0
#: the gyroscope of these exports runs at its own rate, not the accelerometer's
GYRO_HZ = 50.0


@pytest.fixture(scope="module")
def turning():
    """The 40 s drive whose phone is turned over at 20 s, with what its gyroscope reads."""
    rec, _, g_hat = make_drive(before=BEFORE, after=AFTER, change_at_s=CHANGE_AT_S)
    t0 = float(rec.accelerometer.t[0])
    gyro_t = t0 + 0.013 + np.arange(0.0, 39.9, 1.0 / GYRO_HZ)
    rates = phone_rotation_rates(gyro_t, BEFORE, AFTER, CHANGE_AT_S, t0)
    return dataclasses.replace(rec, gyroscope=Gyroscope(gyro_t, rates)), g_hat


# ----------------------------------------------------------------- helpers


def _keep_rows(files: dict[str, bytes], name: str, keep) -> None:
    """Keep the rows of a Sensor Logger CSV for which ``keep(row_index, unix_s)`` is true."""
    lines = files[name].decode().splitlines()
    rows = [
        line for i, line in enumerate(lines[1:]) if keep(i, int(line.split(",")[0]) / 1e9)
    ]
    files[name] = ("\n".join([lines[0], *rows]) + "\n").encode()


def _every(rate_hz: float, from_hz: float = 100.0):
    """A row filter that keeps a ``from_hz`` stream's rows nearest to a ``rate_hz`` grid."""
    keep: set[int] = set()

    def f(i: int, _t: float) -> bool:
        if not keep:
            keep.update(np.unique(np.round(np.arange(0, 10**6, from_hz / rate_hz))).astype(int))
        return i in keep

    return f


def _sensorlogger_gyroscope_csv(rec) -> bytes:
    """Gyroscope.csv as Sensor Logger writes it: ns times, seconds_elapsed, z, y, x (rad/s)."""
    g = rec.gyroscope
    t0 = float(rec.accelerometer.t[0])
    lines = ["time,seconds_elapsed,z,y,x"] + [
        f"{int(round(t * 1e9))},{t - t0:.9f},{z:.17g},{y:.17g},{x:.17g}"
        for t, (x, y, z) in zip(g.t, g.xyz, strict=True)
    ]
    return ("\n".join(lines) + "\n").encode()


def _with_sensorlogger_gyroscope(rec, data: bytes, content_type: str) -> bytes:
    """The export with the recording's gyroscope added, unchanged on both platforms (the app
    documents the rotation rate the same way on iOS and Android)."""
    if content_type == ZIP:
        return rezip(data, lambda f: f.update({"Gyroscope.csv": _sensorlogger_gyroscope_csv(rec)}))
    records = json.loads(data)
    g = rec.gyroscope
    for t, (x, y, z) in zip(g.t, g.xyz, strict=True):
        records.append(
            {"sensor": "Gyroscope", "time": str(int(round(t * 1e9))), "z": f"{z:.17g}",
             "y": f"{y:.17g}", "x": f"{x:.17g}"}
        )
    return json.dumps(records).encode()


# ----------------------------------------------------------------- Sensor Logger: the source


def _samsung(rec) -> bytes:
    """The real Samsung export's rates: Accelerometer and Gravity 100 Hz, TotalAcceleration 59."""
    return rezip(
        export.sensorlogger_zip(rec, platform="android"),
        lambda f: _keep_rows(f, "TotalAcceleration.csv", _every(59.0)),
    )


def test_accelerometer_plus_gravity_at_100_hz_beats_total_acceleration_at_59_hz(turning):
    rec, _ = turning
    data = _samsung(rec)
    n_total = zipfile.ZipFile(io.BytesIO(data)).read("TotalAcceleration.csv").count(b"\n") - 1
    assert abs(n_total / rec.duration_s - 59.0) < 0.5  # the file really holds 59 Hz
    got = load_upload(data, content_type=ZIP)
    r = got.recording.accelerometer
    # every 100 Hz sample is there, and it is the acceleration with gravity included
    np.testing.assert_allclose(r.t, rec.accelerometer.t, rtol=0, atol=6e-5)
    np.testing.assert_allclose(r.xyz, rec.accelerometer.xyz, rtol=0, atol=2e-4)
    np.testing.assert_allclose(r.gravity, rec.accelerometer.gravity, rtol=0, atol=2e-4)
    note = next(n for n in got.notes if n.startswith("Acceleration from"))
    assert note.startswith("Acceleration from Accelerometer.csv (gravity removed) plus Gravity.csv")
    assert "TotalAcceleration.csv (59 Hz over 100 % of the trip)" in note
    assert "Accelerometer.csv + Gravity.csv (100 Hz over 100 % of the trip)" in note
    assert "it has the highest rate" in note


def test_the_same_export_as_json_gives_the_100_hz_source(turning):
    rec, _ = turning
    records = json.loads(export.sensorlogger_json(rec, platform="android"))
    total = [i for i, x in enumerate(records) if x["sensor"] == "TotalAcceleration"]
    keep = set(np.asarray(total)[np.unique(np.round(np.arange(0, len(total), 100 / 59)))
                                 .astype(int)])
    records = [x for i, x in enumerate(records) if x["sensor"] != "TotalAcceleration" or i in keep]
    got = load_upload(json.dumps(records).encode(), content_type=JSON)
    assert got.recording.accelerometer.t.size == rec.accelerometer.t.size
    np.testing.assert_allclose(
        got.recording.accelerometer.xyz, rec.accelerometer.xyz, rtol=0, atol=2e-4
    )


def test_a_faster_source_that_does_not_cover_the_trip_loses(turning):
    """Gravity stops at 25 s of 40: the 100 Hz sum would lose the rest, so the 59 Hz total wins."""
    rec, _ = turning
    t0 = float(rec.accelerometer.t[0])

    def edit(files):
        _keep_rows(files, "TotalAcceleration.csv", _every(59.0))
        _keep_rows(files, "Gravity.csv", lambda i, t: t < t0 + 25.0)

    got = load_upload(rezip(export.sensorlogger_zip(rec), edit), content_type=ZIP)
    r = got.recording.accelerometer
    assert abs((r.t.size - 1) / (r.t[-1] - r.t[0]) - 59.0) < 0.5
    assert r.t[-1] - r.t[0] > 39.0
    idx = np.searchsorted(rec.accelerometer.t, r.t - 1e-6)
    np.testing.assert_allclose(r.xyz, rec.accelerometer.xyz[idx], rtol=0, atol=2e-4)
    note = next(n for n in got.notes if n.startswith("Acceleration from"))
    assert note.startswith("Acceleration from TotalAcceleration.csv (gravity included)")
    # gravity is held 2 s past its last sample: 27 of the 40 s
    assert "Accelerometer.csv + Gravity.csv (100 Hz over 68 % of the trip)" in note
    assert "it covers the trip" in note


def test_at_the_same_rate_total_acceleration_is_used_as_it_is(turning):
    """Gravity sampled at 25 Hz does not lower the sum's rate; at equal rates the total wins."""
    rec, _ = turning
    got = load_upload(export.sensorlogger_zip(rec, gravity_every=4), content_type=ZIP)
    np.testing.assert_allclose(
        got.recording.accelerometer.xyz, rec.accelerometer.xyz, rtol=0, atol=2e-4
    )
    note = next(n for n in got.notes if n.startswith("Acceleration from"))
    assert note.startswith("Acceleration from TotalAcceleration.csv (gravity included)")
    assert "at the same rate it needs least done to it" in note


def test_ios_raw_accelerometer_in_g_at_100_hz_beats_a_50_hz_sum(turning):
    """iOS, not standardised: Accelerometer and Gravity at 50 Hz, AccelerometerUncalibrated at
    100 Hz in g with the iOS sign. The raw stream is used, converted and mirrored."""
    rec, g_hat = turning
    ios = export.sensorlogger_zip(rec, platform="ios", in_g=True)

    def edit(files):
        lines = files["Accelerometer.csv"].decode().splitlines()
        grav = files["Gravity.csv"].decode().splitlines()
        raw = [lines[0]]
        for a, g in zip(lines[1:], grav[1:], strict=True):
            ca, cg = a.split(","), g.split(",")
            raw.append(",".join(ca[:2] + [repr(float(x) + float(y)) for x, y in
                                          zip(ca[2:], cg[2:], strict=True)]))
        files["AccelerometerUncalibrated.csv"] = ("\n".join(raw) + "\n").encode()
        _keep_rows(files, "Accelerometer.csv", lambda i, t: i % 2 == 0)
        _keep_rows(files, "Gravity.csv", lambda i, t: i % 2 == 0)

    got = load_upload(rezip(ios, edit), content_type=ZIP)
    r = got.recording.accelerometer
    assert r.t.size == rec.accelerometer.t.size
    np.testing.assert_allclose(r.xyz, rec.accelerometer.xyz, rtol=0, atol=1e-6)
    # the vertical acceleration is the drive's: units and sign are right
    up = np.sum(r.xyz * g_hat, axis=1) - G0
    np.testing.assert_allclose(
        up, np.sum(rec.accelerometer.xyz * g_hat, axis=1) - G0, rtol=0, atol=1e-5
    )
    note = next(n for n in got.notes if n.startswith("Acceleration from"))
    assert note.startswith(
        "Acceleration from AccelerometerUncalibrated.csv (raw, gravity included)"
    )
    assert any("AccelerometerUncalibrated.csv was in g" in n for n in got.notes)


# ----------------------------------------------------------------- gyroscopes


@pytest.mark.parametrize("platform", ["android", "ios"])
@pytest.mark.parametrize("content_type", [ZIP, JSON])
def test_sensorlogger_gyroscope_is_read_in_the_phone_frame(turning, platform, content_type):
    """The gyroscope agrees with the imported gravity: d(gravity)/dt = -omega x gravity for a
    vector fixed in the world seen from the turning phone. On iOS the acceleration and
    gravity are mirrored back; the gyroscope, the same on both platforms, must not be."""
    rec, _ = turning
    writer = export.sensorlogger_zip if content_type == ZIP else export.sensorlogger_json
    without = dataclasses.replace(rec, gyroscope=None)
    data = _with_sensorlogger_gyroscope(rec, writer(without, platform=platform), content_type)
    got = load_upload(data, content_type=content_type)
    g = got.recording.gyroscope
    assert g is not None
    np.testing.assert_allclose(g.t, rec.gyroscope.t, rtol=0, atol=1e-6)
    np.testing.assert_allclose(g.xyz, rec.gyroscope.xyz, rtol=0, atol=1e-9)
    acc = got.recording.accelerometer
    t_rel = acc.t - acc.t[0]
    turning_now = (t_rel > CHANGE_AT_S + 0.05) & (t_rel < CHANGE_AT_S + 0.95)
    d_gravity = np.gradient(acc.gravity, acc.t, axis=0)[turning_now]
    omega = np.column_stack([np.interp(acc.t, g.t, g.xyz[:, j]) for j in range(3)])[turning_now]
    expected = -np.cross(omega, acc.gravity[turning_now])
    assert np.abs(expected).max() > 10.0  # m/s^3: the phone really turns
    np.testing.assert_allclose(d_gravity, expected, rtol=0, atol=0.5)
    assert any(n.startswith("Gyroscope from Gyroscope") and "50 Hz" in n for n in got.notes)


def test_sensorlogger_export_without_a_gyroscope_has_none(turning):
    rec, _ = turning
    got = load_upload(
        export.sensorlogger_zip(dataclasses.replace(rec, gyroscope=None)), content_type=ZIP
    )
    assert got.recording.gyroscope is None
    assert not any("Gyroscope" in n for n in got.notes)


def test_sensorlogger_uncalibrated_gyroscope_when_there_is_no_other(turning):
    rec, _ = turning
    data = rezip(
        export.sensorlogger_zip(dataclasses.replace(rec, gyroscope=None)),
        lambda f: f.update({"GyroscopeUncalibrated.csv": _sensorlogger_gyroscope_csv(rec)}),
    )
    got = load_upload(data, content_type=ZIP)
    np.testing.assert_allclose(got.recording.gyroscope.xyz, rec.gyroscope.xyz, rtol=0, atol=1e-9)
    assert any("uncalibrated" in n for n in got.notes)


def test_sensorlogger_gyroscope_with_text_in_a_number_names_the_file_and_column(turning):
    rec, _ = turning

    def spoil(files):
        lines = _sensorlogger_gyroscope_csv(rec).decode().splitlines()
        cells = lines[7].split(",")
        cells[3] = "abc"
        lines[7] = ",".join(cells)
        files["Gyroscope.csv"] = ("\n".join(lines) + "\n").encode()

    with pytest.raises(UploadError) as info:
        load_upload(rezip(export.sensorlogger_zip(rec), spoil), content_type=ZIP)
    assert info.value.status_code == 422
    assert info.value.field == "Gyroscope.csv:y"
    assert "row 8" in str(info.value)


def _phyphox_gyroscope_csv(rec, header: list[str], scale: float) -> bytes:
    g = rec.gyroscope
    first = float(min(rec.accelerometer.t[0], rec.gps.t[0]))  # phyphox's experiment time 0
    lines = [",".join(f'"{h}"' for h in header)]
    for t, w in zip(g.t, g.xyz * scale, strict=True):
        cells = [t - first, *w, np.linalg.norm(w)][: len(header)]
        lines.append(",".join(format(float(c), ".9E") for c in cells))
    return ("\n".join(lines) + "\n").encode()


@pytest.mark.parametrize(
    ("header", "scale"),
    [
        (["Time (s)", "X (rad/s)", "Y (rad/s)", "Z (rad/s)"], 1.0),
        (
            ["Time (s)", "Gyroscope x (rad/s)", "Gyroscope y (rad/s)", "Gyroscope z (rad/s)",
             "Absolute (rad/s)"],
            1.0,
        ),
        (["Time (s)", "X (deg/s)", "Y (deg/s)", "Z (deg/s)"], 180.0 / np.pi),
    ],
    ids=["simple", "experiment", "degrees"],
)
def test_phyphox_gyroscope_is_read_in_rad_per_s(turning, header, scale):
    rec, _ = turning
    data = rezip(
        export.phyphox_zip(dataclasses.replace(rec, gyroscope=None)),
        lambda f: f.update({"Gyroscope.csv": _phyphox_gyroscope_csv(rec, header, scale)}),
    )
    got = load_upload(data, content_type=ZIP)
    g = got.recording.gyroscope
    np.testing.assert_allclose(g.t, rec.gyroscope.t, rtol=0, atol=1e-6)
    np.testing.assert_allclose(g.xyz, rec.gyroscope.xyz, rtol=1e-8, atol=1e-8)
    # the acceleration is still the accelerometer's: the gyroscope is not taken for one
    np.testing.assert_allclose(
        got.recording.accelerometer.xyz, rec.accelerometer.xyz, rtol=0, atol=1e-6
    )
    assert any(n.startswith("Gyroscope from Gyroscope.csv") for n in got.notes)


# ----------------------------------------------------------------- the project's JSON


def test_native_json_with_and_without_gyroscope_and_bearing(turning):
    rec, _ = turning
    bearing = np.linspace(10.0, 350.0, rec.gps.t.size)
    bearing[[2, 7]] = np.nan
    with_all = dataclasses.replace(rec, gps=dataclasses.replace(rec.gps, bearing=bearing))
    body = from_recording(with_all, client_trip_id="g1")
    assert set(body["gyroscope"]) == {"t", "x", "y", "z"}
    assert body["location"]["bearing"][2] is None
    got = load_upload(json.dumps(body).encode(), content_type=JSON)
    g = got.recording.gyroscope
    np.testing.assert_allclose(g.t, rec.gyroscope.t, rtol=0, atol=6e-5)
    np.testing.assert_allclose(g.xyz, rec.gyroscope.xyz, rtol=0, atol=1e-6)
    np.testing.assert_allclose(got.recording.gps.bearing, bearing, rtol=0, atol=1e-3)
    assert any("Gyroscope" in n for n in got.notes)

    plain = from_recording(dataclasses.replace(rec, gyroscope=None), client_trip_id="g2")
    assert "gyroscope" not in plain
    assert "bearing" not in plain["location"]
    got = load_upload(json.dumps(plain).encode(), content_type=JSON)
    assert got.recording.gyroscope is None
    assert got.recording.gps.bearing is None


def _gyro_body(rec) -> dict:
    body = from_recording(rec, client_trip_id="bad")
    body["location"]["bearing"] = [90.0] * len(body["location"]["t"])
    return body


def _backwards(values):
    values[5] = values[2]
    return values


BAD_GYROSCOPES = [
    ("wrong length", lambda g: g.update(y=g["y"][:-3]), "gyroscope.y has", "gyroscope.y"),
    ("NaN", lambda g: g["z"].__setitem__(4, float("nan")), "not a finite number", "gyroscope.z.4"),
    ("infinite time", lambda g: g["t"].__setitem__(9, float("inf")), "not a finite number",
     "gyroscope.t.9"),
    ("backwards times", lambda g: g.update(t=_backwards(g["t"])), "goes backwards or repeats",
     "gyroscope.t"),
    ("an axis missing", lambda g: g.pop("x"), "Field required", "gyroscope.x"),
    ("one sample", lambda g: g.update({k: v[:1] for k, v in g.items()}), "at least 2",
     "gyroscope.t"),
    ("text", lambda g: g["x"].__setitem__(0, "fast"), "valid number", "gyroscope.x.0"),
]


@pytest.mark.parametrize(("what", "spoil", "words", "field"), BAD_GYROSCOPES,
                         ids=[b[0] for b in BAD_GYROSCOPES])
def test_native_json_bad_gyroscope_is_a_422_naming_the_field(turning, what, spoil, words, field):
    rec, _ = turning
    body = _gyro_body(rec)
    spoil(body["gyroscope"])
    with pytest.raises(UploadError) as info:
        load_upload(json.dumps(body).encode(), content_type=JSON)
    err = info.value
    assert err.status_code == 422
    assert err.field == field
    assert words in str(err)
    assert str(err).endswith(".")
    assert "\n" not in str(err)


@pytest.mark.parametrize(
    ("values", "words", "field"),
    [
        (lambda n: [400.0] * n, "from 0 to 360", "location.bearing.0"),
        (lambda n: [-1.0] * n, "from 0 to 360", "location.bearing.0"),
        (lambda n: [1.0] * (n - 1), "values but location.t has", "location.bearing"),
    ],
)
def test_native_json_bad_bearing_is_a_422_naming_the_field(turning, values, words, field):
    rec, _ = turning
    body = _gyro_body(rec)
    body["location"]["bearing"] = values(len(body["location"]["t"]))
    with pytest.raises(UploadError) as info:
        load_upload(json.dumps(body).encode(), content_type=JSON)
    assert (info.value.status_code, info.value.field) == (422, field)
    assert words in str(info.value)


# ----------------------------------------------------------------- GPS bearing


def test_sensorlogger_bearing_unknown_when_negative_or_empty(turning):
    rec, _ = turning

    def edit(files):
        lines = files["Location.csv"].decode().splitlines()
        header = lines[0].split(",")
        i = header.index("bearing")
        for row, value in ((3, "-1"), (4, ""), (5, "360"), (6, "45.5")):
            cells = lines[row + 1].split(",")
            cells[i] = value
            lines[row + 1] = ",".join(cells)
        files["Location.csv"] = ("\n".join(lines) + "\n").encode()

    got = load_upload(rezip(export.sensorlogger_zip(rec), edit), content_type=ZIP)
    b = got.recording.gps.bearing
    assert np.isnan(b[3])
    assert np.isnan(b[4])
    np.testing.assert_allclose(b[[5, 6]], [0.0, 45.5], rtol=0, atol=1e-9)
    assert np.all(np.isfinite(np.delete(b, [3, 4])))
    assert np.all((b[np.isfinite(b)] >= 0) & (b[np.isfinite(b)] < 360))
    assert any("bearing" in n for n in got.notes)


def test_phyphox_direction_is_the_bearing(turning):
    rec, _ = turning
    got = load_upload(export.phyphox_zip(rec, column_style="simple"), content_type=ZIP)
    b = got.recording.gps.bearing
    north = np.diff(rec.gps.lat)
    east = np.diff(rec.gps.lon) * np.cos(np.radians(rec.gps.lat[:-1]))
    course = np.degrees(np.arctan2(east, north)) % 360.0
    np.testing.assert_allclose(b[:-1], course, rtol=0, atol=1e-4)
    assert any("'Direction (°)'" in n for n in got.notes)


# ----------------------------------------------------------------- the real phyphox export


@pytest.fixture(scope="module")
def real(real_city_drive):
    got = load_path(real_city_drive, received_at=1_598_691_947.0)
    with zipfile.ZipFile(real_city_drive) as zf:
        location = np.loadtxt(io.BytesIO(zf.read("Location.csv")), delimiter=",", skiprows=1)
        gyro_rows = np.loadtxt(io.BytesIO(zf.read("Gyroscope.csv")), delimiter=",", skiprows=1)
    return got, location, gyro_rows


def test_real_phyphox_gyroscope_is_read_whole_in_rad_per_s(real):
    got, _, gyro_rows = real
    rec = got.recording
    g = rec.gyroscope
    # every row of Gyroscope.csv (35,553; `wc -l` shows one fewer: the last has no newline)
    assert g.t.size == gyro_rows.shape[0] == 35_553
    np.testing.assert_allclose(g.xyz, gyro_rows[:, 1:], rtol=0, atol=0)
    rate = (g.t.size - 1) / (g.t[-1] - g.t[0])
    assert 99.0 < rate < 100.0
    # on the accelerometer's clock: it starts with the linear accelerometer, 0.15 s in
    np.testing.assert_allclose(g.t[0] - rec.accelerometer.t[0], 0.1536, rtol=0, atol=1e-3)
    np.testing.assert_allclose(g.t[-1], rec.accelerometer.t[-1], rtol=0, atol=0.02)
    # rad/s, not deg/s: a car's rotation, a small bias
    w = np.linalg.norm(g.xyz, axis=1)
    assert 0.02 < np.median(w) < 0.2
    assert w.max() < 1.5
    assert np.all(np.abs(g.xyz.mean(axis=0)) < 0.02)


def test_real_phyphox_gyroscope_turns_about_the_vertical_with_the_gps_bearing(real):
    """In the phone's frame and right-handed: the rotation about gravity's reaction (up) is a
    turn of the car, at most about 55 degrees in 2 s, opposite in sign to the change of the
    GPS bearing (clockwise from north) over the same turns."""
    got, _, _ = real
    rec = got.recording
    acc, g, gps = rec.accelerometer, rec.gyroscope, rec.gps
    sos = signal.butter(2, 0.2, fs=100.0, output="sos")
    low = signal.sosfiltfilt(sos, acc.xyz, axis=0)
    up = low / np.linalg.norm(low, axis=1, keepdims=True)
    up_g = np.column_stack([np.interp(g.t, acc.t, up[:, j]) for j in range(3)])
    yaw_rate = np.sum(g.xyz * up_g, axis=1)
    yaw = np.concatenate([[0.0], np.cumsum(0.5 * (yaw_rate[1:] + yaw_rate[:-1]) * np.diff(g.t))])
    whole = np.concatenate([[0.0], np.cumsum(np.linalg.norm(g.xyz, axis=1)[1:] * np.diff(g.t))])
    n2 = int(round(2.0 * 99.4))
    turn = yaw[n2:] - yaw[:-n2]
    i = int(np.argmax(np.abs(turn)))
    assert 45.0 < np.degrees(abs(turn[i])) < 65.0
    assert abs(turn[i]) > 0.85 * (whole[i + n2] - whole[i])  # nearly all of it about the vertical

    good = np.isfinite(gps.bearing) & (np.nan_to_num(gps.speed) > 3.0) & (
        np.nan_to_num(gps.accuracy, nan=1e9) < 20.0)
    bt, bearing = gps.t[good], np.unwrap(np.radians(gps.bearing[good]))
    ratios = []
    for start in np.arange(acc.t[0] + 20.0, acc.t[-1] - 10.0, 10.0):
        i0, i1 = np.searchsorted(bt, [start, start + 10.0])
        if i1 >= bt.size or i0 == i1:
            continue
        by_gps = bearing[i1] - bearing[i0]
        by_gyro = np.interp(bt[i1], g.t, yaw) - np.interp(bt[i0], g.t, yaw)
        if min(abs(by_gps), abs(by_gyro)) > np.radians(30.0):
            ratios.append(by_gyro / by_gps)
    assert len(ratios) >= 4
    assert -1.3 < np.median(ratios) < -0.7


def test_real_phyphox_unknown_velocity_and_direction_are_nan(real):
    got, location, _ = real
    gps = got.recording.gps
    # the first row of every repeated time is kept, in time order
    order = np.argsort(location[:, 0], kind="stable")
    rows = location[order]
    first = np.concatenate([[True], np.diff(rows[:, 0]) > 0])
    rows = rows[first]
    np.testing.assert_allclose(gps.t - gps.t[0], rows[:, 0] - rows[0, 0], rtol=0, atol=1e-6)
    velocity, direction = rows[:, 4], rows[:, 5]
    assert (velocity == -1).sum() >= 5
    assert (direction == -1).sum() >= 30
    np.testing.assert_array_equal(np.isnan(gps.speed), velocity == -1)
    np.testing.assert_array_equal(np.isnan(gps.bearing), direction == -1)
    known = velocity != -1
    np.testing.assert_allclose(gps.speed[known], velocity[known], rtol=0, atol=0)
    np.testing.assert_allclose(gps.bearing[direction != -1], direction[direction != -1], atol=0)


# ----------------------------------------------------------------- the simulator's writers

#: every writer of the simulator, as a function of the recording, and its content type
WRITERS = {
    "sensorlogger-zip-android": (lambda r: export.sensorlogger_zip(r, platform="android"), ZIP),
    "sensorlogger-zip-ios": (lambda r: export.sensorlogger_zip(r, platform="ios"), ZIP),
    "sensorlogger-zip-ios-standardised": (
        lambda r: export.sensorlogger_zip(r, platform="ios", standardised=True),
        ZIP,
    ),
    "sensorlogger-json-android": (lambda r: export.sensorlogger_json(r), JSON),
    "sensorlogger-json-ios-in-g": (
        lambda r: export.sensorlogger_json(r, platform="ios", in_g=True),
        JSON,
    ),
    "phyphox-experiment-columns": (lambda r: export.phyphox_zip(r), ZIP),
    "phyphox-simple-columns": (lambda r: export.phyphox_zip(r, column_style="simple"), ZIP),
    "phyphox-one-set-semicolon-decimal-comma": (
        lambda r: export.phyphox_zip(r, single_set=True, delimiter=";", decimal_comma=True),
        ZIP,
    ),
    "pavetrace-json": (lambda r: json.dumps(from_recording(r, client_trip_id="w")).encode(), JSON),
}


@pytest.mark.parametrize("fmt", list(WRITERS))
def test_every_writer_carries_the_gyroscope_and_the_bearing_back(turning, fmt):
    rec, _ = turning
    bearing = np.linspace(5.0, 355.0, rec.gps.t.size)
    bearing[[1, 6]] = np.nan  # fixes without a bearing: the apps write -1
    rec = dataclasses.replace(rec, gps=dataclasses.replace(rec.gps, bearing=bearing))
    writer, content_type = WRITERS[fmt]
    got = load_upload(writer(rec), content_type=content_type)
    g = got.recording.gyroscope
    assert g is not None
    np.testing.assert_allclose(g.t, rec.gyroscope.t, rtol=0, atol=6e-5)
    np.testing.assert_allclose(g.xyz, rec.gyroscope.xyz, rtol=0, atol=1e-6)
    np.testing.assert_allclose(got.recording.gps.bearing, bearing, rtol=0, atol=1e-3)
    np.testing.assert_allclose(got.recording.gps.speed, rec.gps.speed, rtol=0, atol=1e-3)
    np.testing.assert_allclose(
        got.recording.accelerometer.xyz, rec.accelerometer.xyz, rtol=0, atol=2e-4
    )


@pytest.mark.parametrize("writer", [export.sensorlogger_zip, export.sensorlogger_json])
def test_the_writers_samsung_export_gives_the_100_hz_source(turning, writer):
    """The simulator's own TotalAcceleration at 59 Hz beside 100 Hz Accelerometer and Gravity."""
    rec, _ = turning
    got = load_upload(writer(rec, total_rate_hz=59.0),
                      content_type=ZIP if writer is export.sensorlogger_zip else JSON)
    r = got.recording.accelerometer
    np.testing.assert_allclose(r.t, rec.accelerometer.t, rtol=0, atol=6e-5)
    np.testing.assert_allclose(r.xyz, rec.accelerometer.xyz, rtol=0, atol=2e-4)
    note = next(n for n in got.notes if n.startswith("Acceleration from"))
    assert "(59 Hz over 100 % of the trip)" in note
    assert "it has the highest rate" in note


@pytest.mark.parametrize(
    "writer",
    [
        lambda r, log: export.sensorlogger_zip(r, gps_log=log),
        lambda r, log: export.sensorlogger_zip(r, platform="ios", gps_log=log),
        lambda r, log: export.phyphox_zip(r, gps_log=log),
        lambda r, log: export.phyphox_zip(r, column_style="simple", gps_log=log),
    ],
    ids=["sensorlogger-android", "sensorlogger-ios", "phyphox-experiment", "phyphox-simple"],
)
def test_gps_rows_as_the_phone_wrote_them_come_back_sorted_once_each(turning, writer):
    """Repeated and late rows, network fixes without speed or bearing (written -1)."""
    rec, _ = turning
    gps = rec.gps
    rng = np.random.default_rng(5)
    order = np.arange(gps.t.size)
    order[[10, 11]] = order[[11, 10]]  # a late fix, written after the next one
    rows = np.concatenate([order[:20], [19, 19], order[20:]])  # a fix repeated twice
    speed = gps.speed[rows].copy()
    bearing = rng.uniform(0.0, 360.0, rows.size)
    network = np.isin(rows, [25, 26, 27])
    speed[network] = np.nan
    bearing[network] = np.nan
    log = GpsLog(
        t=gps.t[rows], lat=gps.lat[rows], lon=gps.lon[rows], speed=speed,
        accuracy=np.where(network, 65.0, gps.accuracy[rows]), bearing=bearing,
        fault=np.where(network, "network", ""),
    )
    t, lat, lon, speed_kept, accuracy, bearing_kept, _ = log.as_recorded()
    got = load_upload(writer(rec, log), content_type=ZIP)
    r = got.recording.gps
    np.testing.assert_allclose(r.t, t, rtol=0, atol=1e-3)
    np.testing.assert_allclose(r.lat, lat, rtol=0, atol=1e-8)
    np.testing.assert_allclose(r.speed, speed_kept, rtol=0, atol=1e-3)  # NaN where -1
    np.testing.assert_allclose(r.accuracy, accuracy, rtol=0, atol=1e-3)
    np.testing.assert_allclose(r.bearing, bearing_kept, rtol=0, atol=1e-3)
    assert np.isnan(r.speed[25:28]).all()
    assert any("2 GPS fixes" in n and "repeated another's time" in n for n in got.notes)


@pytest.mark.parametrize(
    "writer",
    [
        lambda r, log: export.sensorlogger_zip(r, platform="android", gps_log=log),
        lambda r, log: export.phyphox_zip(r, gps_log=log),
    ],
    ids=["sensorlogger", "phyphox"],
)
def test_of_two_gps_rows_at_one_time_the_more_accurate_is_kept(turning, writer):
    """A network fall-back written under the time of a GPS fix, before it in the file."""
    rec, _ = turning
    gps = rec.gps
    rows = np.concatenate([np.arange(30), [30, 30], np.arange(31, gps.t.size)])
    first_of_pair = np.zeros(rows.size, bool)
    first_of_pair[30] = True
    log = GpsLog(
        t=gps.t[rows], lat=np.where(first_of_pair, gps.lat[rows] + 0.005, gps.lat[rows]),
        lon=gps.lon[rows], speed=np.where(first_of_pair, np.nan, gps.speed[rows]),
        accuracy=np.where(first_of_pair, 65.0, gps.accuracy[rows]),
        bearing=np.full(rows.size, np.nan), fault=np.where(first_of_pair, "network", ""),
    )
    r = load_upload(writer(rec, log), content_type=ZIP).recording.gps
    assert r.t.size == gps.t.size
    np.testing.assert_allclose(r.lat, gps.lat, rtol=0, atol=1e-8)
    np.testing.assert_allclose(r.accuracy, gps.accuracy, rtol=0, atol=1e-3)


def test_native_json_with_an_empty_location_says_it_has_no_gps_fix(turning):
    """The bearing's length does not hide the root of the trouble."""
    rec, _ = turning
    body = _gyro_body(rec)
    body["location"].update(t=[], lat=[], lon=[], speed=[], accuracy=[])
    with pytest.raises(UploadError) as info:
        load_upload(json.dumps(body).encode(), content_type=JSON)
    assert (info.value.status_code, info.value.field) == (422, "location.t")
    assert "no GPS fix" in str(info.value)


def test_the_phones_speed_and_bearing_accuracy_come_through(turning):
    """Sensor Logger's speedAccuracy and bearingAccuracy, and the native JSON's own."""
    rec, _ = turning
    n = rec.gps.t.size
    claims = {"speed_accuracy": np.linspace(0.2, 4.0, n),
              "bearing_accuracy": np.linspace(1.0, 40.0, n)}
    with_claims = dataclasses.replace(rec, gps=dataclasses.replace(rec.gps, **claims))
    sl = load_upload(export.sensorlogger_zip(with_claims, platform="android"),
                     content_type=ZIP).recording.gps
    np.testing.assert_allclose(sl.speed_accuracy, claims["speed_accuracy"], rtol=0, atol=1e-3)
    assert np.isnan(sl.bearing_accuracy).all()  # the export writes -1: not known
    body = from_recording(with_claims, client_trip_id="claims")
    native = load_upload(json.dumps(body).encode(), content_type="application/json").recording.gps
    for name, values in claims.items():
        np.testing.assert_allclose(getattr(native, name), values, rtol=0, atol=1e-3)
