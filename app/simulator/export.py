"""A simulated :class:`~app.engine.Recording` written as the phone apps export it.

So that the importers are tested on files the project writes itself (no
recordings from other people's repositories), this module writes a recording,
simulated or not, in the formats of Sensor Logger (zipped CSV and JSON, Android
and iOS sign conventions, with or without "Standardise Units & Frames") and of
phyphox (zipped CSV, two column styles, with or without ``meta/time.csv``). It
returns bytes; nothing touches the disk (``zipfile`` writes into memory).

The formats are those described in :mod:`app.importers.sensorlogger` and
:mod:`app.importers.phyphox`. The recording is in pavetrace's convention
(Android's: a phone lying flat at rest reads +9.81 m/s^2 on z, gravity included);
where a format separates gravity, the recording's own gravity is used, or, when
it has none, the acceleration low-passed at 0.3 Hz and scaled to 9.80665 m/s^2
(what a phone's gravity sensor reports, roughly).

Real exports are messier than one stream per sensor at one rate, and these
writers can be too: the GPS rows as the phone wrote them (``gps_log``: repeated
times, rows out of order, network fixes without speed, from
:class:`app.simulator.trip.SimulatedTrip`), ``TotalAcceleration.csv`` at its own
rate (``total_rate_hz``: 59 Hz beside 100 Hz Accelerometer and Gravity in a real
Sensor Logger Android export, app 1.28.1 on a Samsung phone, measured on real
drives), and the gyroscope (``with_gyroscope``: ``Gyroscope.csv`` in both apps, rad/s,
the phone's frame, the same sign on iOS and Android).
Unknown speed and bearing are written as the apps write them: -1 (phyphox's
``Velocity`` and ``Direction``, measured on a real phyphox export; Sensor
Logger's ``speed`` and ``bearing``).
"""

from __future__ import annotations

import csv
import io
import json
import zipfile
from datetime import UTC, datetime
from typing import Literal

import numpy as np
from scipy import signal

from app.engine.recording import Recording
from app.simulator.gps import GpsLog

G0 = 9.80665
#: Unix time given to recordings whose times start near zero (2026-01-01 00:00 UTC).
DEFAULT_START_UNIX_S = 1_767_225_600.0

Platform = Literal["android", "ios"]


def phone_gravity(rec: Recording) -> np.ndarray:
    """The gravity a phone's gravity sensor would report at each accelerometer sample, ``(n, 3)``.

    The recording's own ``accelerometer.gravity`` when it has one; otherwise the
    acceleration low-passed (2nd-order Butterworth at 0.3 Hz, forward and
    backward) and scaled to 9.80665 m/s^2.
    """
    acc = rec.accelerometer
    if acc.gravity is not None:
        return np.asarray(acc.gravity, dtype=float)
    fs = (acc.t.size - 1) / float(acc.t[-1] - acc.t[0])
    sos = signal.butter(2, 0.3, btype="low", fs=fs, output="sos")
    low = signal.sosfiltfilt(sos, acc.xyz, axis=0)
    return G0 * low / np.linalg.norm(low, axis=1, keepdims=True)


def _unix(rec: Recording, start_unix_s: float | None, gps_t: np.ndarray | None = None
          ) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Accelerometer and GPS times in Unix seconds (recordings that start near 0 are
    moved), the start, and the offset added."""
    t = rec.accelerometer.t
    gt = rec.gps.t if gps_t is None else gps_t
    first = min(float(t[0]), float(np.min(gt)))
    if first < 1e9:
        offset = (DEFAULT_START_UNIX_S if start_unix_s is None else start_unix_s) - first
    else:
        offset = 0.0
    return t + offset, gt + offset, first + offset, offset


def _fmt(values: np.ndarray, spec: str) -> list[str]:
    return [format(float(v), spec) for v in values]


def _fixes(rec: Recording, gps_log: GpsLog | None) -> tuple[np.ndarray, ...]:
    """(t, lat, lon, speed, accuracy, bearing) of the rows to write, in file order."""
    if gps_log is not None:
        return (gps_log.t, gps_log.lat, gps_log.lon, gps_log.speed, gps_log.accuracy,
                gps_log.bearing)
    g = rec.gps
    bearing = g.bearing if g.bearing is not None else _bearing_deg(g.lat, g.lon)
    return g.t, g.lat, g.lon, g.speed, g.accuracy, bearing


def _own_rate(t: np.ndarray, xyz: np.ndarray, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """A stream resampled at its own rate over the same span (linear interpolation)."""
    times = t[0] + np.arange(0.0, float(t[-1] - t[0]), 1.0 / rate_hz)
    return times, np.column_stack([np.interp(times, t, xyz[:, j]) for j in range(3)])


def _bearing_deg(lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
    """Course over ground between consecutive fixes, degrees clockwise from north."""
    if lat.size < 2:
        return np.full(lat.size, -1.0)
    north = np.diff(lat)
    east = np.diff(lon) * np.cos(np.radians(lat[:-1]))
    b = np.degrees(np.arctan2(east, north)) % 360.0
    return np.append(b, b[-1])


def _csv(
    header: list[str], columns: list[list[str]], *, delimiter: str = ",", quote_header: bool = False
) -> bytes:
    out = io.StringIO()
    if quote_header:
        out.write(delimiter.join(f'"{h}"' for h in header) + "\n")
    else:
        csv.writer(out, delimiter=delimiter, lineterminator="\n").writerow(header)
    for row in zip(*columns, strict=True):
        out.write(delimiter.join(row) + "\n")
    return out.getvalue().encode("utf-8")


def _zip(files: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, data in files.items():
            zf.writestr(name, data)
    return buf.getvalue()


# --------------------------------------------------------------------------- Sensor Logger


def _sensorlogger_sensors(
    rec: Recording,
    *,
    platform: Platform,
    standardised: bool,
    gravity_every: int,
    in_g: bool,
    start_unix_s: float | None,
    gps_log: GpsLog | None = None,
    total_rate_hz: float | None = None,
    with_gyroscope: bool = True,
) -> tuple[dict[str, tuple[list[str], list[list[str]]]], dict[str, str]]:
    """Sensor name -> (header, text columns), and the Metadata row."""
    if platform not in ("android", "ios"):
        raise ValueError(f"platform must be 'android' or 'ios', not {platform!r}.")
    if gravity_every < 1:
        raise ValueError(f"gravity_every must be 1 or more, not {gravity_every}.")
    gtime, glat, glon, gspeed, gacc, gbearing = _fixes(rec, gps_log)
    t, gt, t0, offset = _unix(rec, start_unix_s, gtime)
    total = rec.accelerometer.xyz
    gravity = phone_gravity(rec)
    sign = -1.0 if platform == "ios" and not standardised else 1.0
    scale = 1.0 / G0 if (in_g and platform == "ios" and not standardised) else 1.0

    def axes(times: np.ndarray, xyz: np.ndarray) -> tuple[list[str], list[list[str]]]:
        ns = [str(int(round(x * 1e9))) for x in times]
        el = _fmt(times - t0, ".9f")
        return (
            ["time", "seconds_elapsed", "z", "y", "x"],
            [ns, el, _fmt(xyz[:, 2], ".10g"), _fmt(xyz[:, 1], ".10g"), _fmt(xyz[:, 0], ".10g")],
        )

    sensors: dict[str, tuple[list[str], list[list[str]]]] = {}
    sensors["Accelerometer"] = axes(t, sign * scale * (total - gravity))
    k = slice(None, None, gravity_every)
    sensors["Gravity"] = axes(t[k], sign * scale * gravity[k])
    if platform == "android":
        if total_rate_hz is None:
            sensors["TotalAcceleration"] = axes(t, total)
        else:
            sensors["TotalAcceleration"] = axes(*_own_rate(t, total, total_rate_hz))
    if with_gyroscope and rec.gyroscope is not None:
        sensors["Gyroscope"] = axes(rec.gyroscope.t + offset, rec.gyroscope.xyz)

    n = gt.size
    unknown = lambda a: np.where(np.isfinite(a), a, -1.0)  # noqa: E731
    # the speed's accuracy the recording carries, else 0.5 m/s wherever there is a speed
    speed_accuracy = (rec.gps.speed_accuracy if gps_log is None and rec.gps.speed_accuracy
                      is not None else np.where(np.isfinite(gspeed), 0.5, np.nan))
    loc_cols = {
        "time": [str(int(round(x * 1e9))) for x in gt],
        "seconds_elapsed": _fmt(gt - t0, ".9f"),
        "bearingAccuracy": ["-1"] * n if platform == "android" else ["0"] * n,
        "speedAccuracy": _fmt(unknown(speed_accuracy), ".3f"),
        "verticalAccuracy": ["4.0"] * n,
        "horizontalAccuracy": _fmt(unknown(gacc), ".6g"),
        "speed": _fmt(unknown(gspeed), ".6g"),
        "bearing": _fmt(unknown(gbearing), ".4f"),
        "altitude": ["120.5"] * n,
        "longitude": _fmt(glon, ".9f"),
        "latitude": _fmt(glat, ".9f"),
    }
    if platform == "ios":
        loc_cols = {
            "time": loc_cols.pop("time"),
            "seconds_elapsed": loc_cols.pop("seconds_elapsed"),
            "altitudeAboveMeanSeaLevel": ["88.1"] * n,
            **loc_cols,
        }
    sensors["Location"] = (list(loc_cols), list(loc_cols.values()))

    start = datetime.fromtimestamp(t0, tz=UTC)
    names = [name for name in sensors if name != "Location"] + ["Location"]
    dt_ms = 1000.0 * float(np.median(np.diff(rec.accelerometer.t)))
    rates_ms = {name: 1000.0 * float(np.median(np.diff(np.array(sensors[name][1][0], dtype=float)
                                                         / 1e9))) for name in names[:-1]}
    meta = {
        "version": "3",
        "device name": "Pixel 7" if platform == "android" else "iPhone 14",
        "recording epoch time": str(int(round(t0 * 1000))),
        "recording time": start.strftime("%Y-%m-%d_%H-%M-%S"),
        "recording timezone": "UTC",
        "platform": platform,
        "appVersion": "1.40.1",
        "device id": "pavetrace-simulator",
        "sensors": "|".join(names),
        "sampleRateMs": "|".join([f"{rates_ms.get(name, dt_ms):.0f}" for name in names[:-1]]
                                 + ["1000"]),
        "standardisation": "true" if standardised else "false",
        "platform version": "14" if platform == "android" else "17.4",
    }
    return sensors, meta


def sensorlogger_zip(
    rec: Recording,
    *,
    platform: Platform = "android",
    standardised: bool = False,
    gravity_every: int = 1,
    in_g: bool = False,
    with_metadata: bool = True,
    folder: str | None = None,
    start_unix_s: float | None = None,
    gps_log: GpsLog | None = None,
    total_rate_hz: float | None = None,
    with_gyroscope: bool = True,
) -> bytes:
    """The recording as Sensor Logger's zipped CSV export.

    Parameters
    ----------
    rec : Recording
    platform : {"android", "ios"}
        Android writes Accelerometer (gravity removed), Gravity and TotalAcceleration;
        iOS Accelerometer (gravity removed) and Gravity, with all axes negated unless
        ``standardised``.
    standardised : bool
        Sensor Logger's "Standardise Units & Frames" (Metadata's ``standardisation``).
    gravity_every : int
        Write every k-th gravity sample only (the gravity sensor at a lower rate).
    in_g : bool
        iOS without standardisation only: Accelerometer and Gravity in g, as some
        versions are reported to write them.
    with_metadata : bool
        Write ``Metadata.csv``.
    folder : str, optional
        Put the files in this folder inside the zip (as when a folder is re-zipped).
    start_unix_s : float, optional
        Unix time for the start of recordings whose times start near 0.
    gps_log : GpsLog, optional
        The GPS rows as the phone wrote them (``SimulatedTrip.gps_log``); by default
        the recording's fixes.
    total_rate_hz : float, optional
        Android only: write ``TotalAcceleration.csv`` at this rate (59 Hz in a real
        Samsung export) instead of the accelerometer's.

    with_gyroscope : bool
        Write the recording's gyroscope (when it has one) as ``Gyroscope.csv``: time,
        seconds_elapsed, z, y, x in rad/s.

    Examples
    --------
    >>> from app.simulator import paper_recording, paper_road
    >>> data = sensorlogger_zip(paper_recording(paper_road()).recording, platform="ios")
    >>> data[:2]
    b'PK'
    """
    sensors, meta = _sensorlogger_sensors(
        rec,
        platform=platform,
        standardised=standardised,
        gravity_every=gravity_every,
        in_g=in_g,
        start_unix_s=start_unix_s,
        gps_log=gps_log,
        total_rate_hz=total_rate_hz,
        with_gyroscope=with_gyroscope,
    )
    prefix = f"{folder.strip('/')}/" if folder else ""
    files = {f"{prefix}{name}.csv": _csv(header, cols) for name, (header, cols) in sensors.items()}
    if with_metadata:
        files[f"{prefix}Metadata.csv"] = _csv(list(meta), [[v] for v in meta.values()])
    return _zip(files)


def sensorlogger_json(
    rec: Recording,
    *,
    platform: Platform = "android",
    standardised: bool = False,
    gravity_every: int = 1,
    in_g: bool = False,
    with_metadata: bool = True,
    start_unix_s: float | None = None,
    gps_log: GpsLog | None = None,
    total_rate_hz: float | None = None,
    with_gyroscope: bool = True,
) -> bytes:
    """The recording as Sensor Logger's JSON export: one array of readings, every value a string.

    The parameters are those of :func:`sensorlogger_zip`; the metadata, when
    written, is one ``{"sensor": "Metadata", ...}`` object at the start.
    """
    sensors, meta = _sensorlogger_sensors(
        rec,
        platform=platform,
        standardised=standardised,
        gravity_every=gravity_every,
        in_g=in_g,
        start_unix_s=start_unix_s,
        gps_log=gps_log,
        total_rate_hz=total_rate_hz,
        with_gyroscope=with_gyroscope,
    )
    records: list[dict[str, str]] = []
    if with_metadata:
        records.append({"sensor": "Metadata", **meta})
    for name, (header, cols) in sensors.items():
        for row in zip(*cols, strict=True):
            records.append({"sensor": name, **dict(zip(header, row, strict=True))})
    return json.dumps(records, separators=(",", ":")).encode("utf-8")


# --------------------------------------------------------------------------- phyphox

_PHYPHOX_COLUMNS = {
    # style -> (acc file, acc labels, linear file, linear labels, gravity labels, location labels)
    "experiment": (
        "Accelerometer",
        ["Acceleration x (m/s^2)", "Acceleration y (m/s^2)", "Acceleration z (m/s^2)"],
        "Linear Acceleration",
        [
            "Linear Acceleration x (m/s^2)",
            "Linear Acceleration y (m/s^2)",
            "Linear Acceleration z (m/s^2)",
        ],
        ["Gravity x (m/s^2)", "Gravity y (m/s^2)", "Gravity z (m/s^2)"],
        [
            "Latitude (°)",
            "Longitude (°)",
            "Altitude (m)",
            "Altitude WGS84 (m)",
            "Speed (m/s)",
            "Direction (°)",
            "Distance (km)",
            "Horizontal Accuracy (m)",
            "Vertical Accuracy (m)",
            "Satellites",
        ],
    ),
    "simple": (
        "Accelerometer",
        ["X (m/s^2)", "Y (m/s^2)", "Z (m/s^2)"],
        "Linear Accelerometer",
        ["X (m/s^2)", "Y (m/s^2)", "Z (m/s^2)"],
        ["Gravity X (m/s^2)", "Gravity Y (m/s^2)", "Gravity Z (m/s^2)"],
        [
            "Latitude (°)",
            "Longitude (°)",
            "Height (m)",
            "Velocity (m/s)",
            "Direction (°)",
            "Horizontal Accuracy (m)",
            "Vertical Accuracy (°)",
        ],
    ),
}


def phyphox_zip(
    rec: Recording,
    *,
    column_style: Literal["experiment", "simple"] = "experiment",
    time_meta: bool = True,
    device_meta: bool = True,
    gravity_removed: bool = False,
    with_gravity: bool = False,
    single_set: bool = False,
    delimiter: str = ",",
    decimal_comma: bool = False,
    start_unix_s: float | None = None,
    gps_log: GpsLog | None = None,
    with_gyroscope: bool = True,
) -> bytes:
    """The recording as phyphox's zipped CSV export of an experiment with accelerometer and GPS.

    Parameters
    ----------
    rec : Recording
    column_style : {"experiment", "simple"}
        ``"experiment"``: columns named like phyphox's sensor experiments
        (``"Acceleration x (m/s^2)"``, ``"Speed (m/s)"``, unknown values empty);
        ``"simple"``: like the experiments phyphox builds from a list of sensors
        (``"X (m/s^2)"``, ``"Velocity (m/s)"``, unknown values ``NaN``).
    time_meta : bool
        Write ``meta/time.csv`` (START and PAUSE events with their Unix times);
        without it an importer only has times relative to the start.
    device_meta : bool
        Write ``meta/device.csv``.
    gravity_removed : bool
        Write the acceleration without gravity (phyphox's linear acceleration)
        instead of with it; a gravity set is then always written.
    with_gravity : bool
        Also write a gravity set.
    single_set : bool
        One ``Raw Data.csv`` holding every sensor, each with its own time column,
        the shorter ones padded with empty cells.
    delimiter, decimal_comma
        phyphox's CSV variants: ``","``, ``"\\t"`` or ``";"``, with a decimal point or comma.
    start_unix_s : float, optional
        Unix time for the start of recordings whose times start near 0.
    gps_log : GpsLog, optional
        The GPS rows as the phone wrote them (``SimulatedTrip.gps_log``); by default
        the recording's fixes. Unknown speed and direction are written -1.

    with_gyroscope : bool
        Write the recording's gyroscope (when it has one) as ``Gyroscope.csv``:
        ``"X (rad/s)"``... in the simple style, ``"Gyroscope x (rad/s)"``... and
        ``"Absolute (rad/s)"`` in the experiment style.
    """
    if column_style not in _PHYPHOX_COLUMNS:
        raise ValueError(f"column_style must be 'experiment' or 'simple', not {column_style!r}.")
    if delimiter not in (",", "\t", ";"):
        raise ValueError(f"delimiter must be ',', tab or ';', not {delimiter!r}.")
    if decimal_comma and delimiter == ",":
        raise ValueError("a decimal comma needs a tab or ';' delimiter.")
    acc_file, acc_labels, lin_file, lin_labels, grav_labels, loc_labels = _PHYPHOX_COLUMNS[
        column_style
    ]
    gtime, glat, glon, gspeed, gacc, gbearing = _fixes(rec, gps_log)
    t, gt, t0, offset = _unix(rec, start_unix_s, gtime)
    te, gte = t - t0, gt - t0
    missing = "" if column_style == "experiment" else "NaN"

    def num(values: np.ndarray) -> list[str]:
        out = [format(float(v), ".9E") if np.isfinite(v) else missing for v in values]
        return [s.replace(".", ",") for s in out] if decimal_comma else out

    gravity = phone_gravity(rec)
    sets: list[tuple[str, list[str], list[list[str]]]] = []
    if gravity_removed:
        lin = rec.accelerometer.xyz - gravity
        sets.append(
            (lin_file, ["Time (s)", *lin_labels], [num(te)] + [num(lin[:, j]) for j in range(3)])
        )
    else:
        xyz = rec.accelerometer.xyz
        absolute = np.linalg.norm(xyz, axis=1)
        cols = [num(te)] + [num(xyz[:, j]) for j in range(3)]
        labels = ["Time (s)", *acc_labels]
        if column_style == "experiment":
            cols.append(num(absolute))
            labels.append("Absolute acceleration (m/s^2)")
        sets.append((acc_file, labels, cols))
    if gravity_removed or with_gravity:
        sets.append(
            (
                "Gravity",
                ["Time (s)", *grav_labels],
                [num(te)] + [num(gravity[:, j]) for j in range(3)],
            )
        )

    if with_gyroscope and rec.gyroscope is not None:
        gyro_labels = (["X (rad/s)", "Y (rad/s)", "Z (rad/s)"] if column_style == "simple"
                       else ["Gyroscope x (rad/s)", "Gyroscope y (rad/s)", "Gyroscope z (rad/s)"])
        w = rec.gyroscope.xyz
        cols = [num(rec.gyroscope.t + offset - t0)] + [num(w[:, j]) for j in range(3)]
        if column_style == "experiment":
            gyro_labels = [*gyro_labels, "Absolute (rad/s)"]
            cols.append(num(np.linalg.norm(w, axis=1)))
        sets.append(("Gyroscope", ["Time (s)", *gyro_labels], cols))

    n = gt.size
    # phyphox writes -1 for a speed or direction the phone did not give (measured on a
    # real phyphox export: network fixes have Velocity -1 and Direction -1)
    unknown = lambda a: np.where(np.isfinite(a), a, -1.0)  # noqa: E731
    values = {
        "latitude": glat,
        "longitude": glon,
        "altitude": np.full(n, 120.5),
        "altitude wgs84": np.full(n, 150.0),
        "height": np.full(n, 120.5),
        "speed": unknown(gspeed),
        "velocity": unknown(gspeed),
        "direction": unknown(gbearing),
        "distance": np.full(n, np.nan),
        "horizontal accuracy": gacc,
        "vertical accuracy": np.full(n, 4.0),
        "satellites": np.full(n, 9.0),
    }
    loc_cols = [num(gte)]
    for label in loc_labels:
        key = label.split(" (")[0].lower()
        loc_cols.append(num(values[key]))
    sets.append(("Location", ["Time (s)", *loc_labels], loc_cols))

    files: dict[str, bytes] = {}
    if single_set:
        header = [h for _, labels, _ in sets for h in labels]
        rows = max(len(cols[0]) for _, _, cols in sets)
        padded = [c + [""] * (rows - len(c)) for _, _, cols in sets for c in cols]
        files["Raw Data.csv"] = _csv(header, padded, delimiter=delimiter, quote_header=True)
    else:
        for name, labels, cols in sets:
            files[f"{name}.csv"] = _csv(labels, cols, delimiter=delimiter, quote_header=True)
    if device_meta:
        props = [
            ("version", "1.2.0"),
            ("build", "1020003"),
            ("fileFormat", "1.19"),
            ("deviceModel", "Simulated phone"),
            ("deviceBrand", "pavetrace"),
            ("deviceBoard", ""),
            ("deviceManufacturer", "pavetrace"),
            ("deviceBaseOS", ""),
            ("deviceCodename", "REL"),
            ("deviceRelease", "14"),
        ]
        files["meta/device.csv"] = _csv(
            ["property", "value"],
            [[f'"{k}"' for k, _ in props], [f'"{v}"' for _, v in props]],
            delimiter=delimiter,
            quote_header=True,
        )
    if time_meta:
        end = float(max(te[-1], gte[-1]))

        def sci(v: float) -> str:
            s = format(v, ".15E")
            return s.replace(".", ",") if decimal_comma else s

        def text(v: float) -> str:
            d = datetime.fromtimestamp(v, tz=UTC)
            return (
                '"'
                + d.strftime("%Y-%m-%d %H:%M:%S.")
                + f"{d.microsecond // 1000:03d} UTC+00:00"
                + '"'
            )

        files["meta/time.csv"] = _csv(
            ["event", "experiment time", "system time", "system time text"],
            [
                ['"START"', '"PAUSE"'],
                [sci(0.0), sci(end)],
                [sci(t0), sci(t0 + end)],
                [text(t0), text(t0 + end)],
            ],
            delimiter=delimiter,
            quote_header=True,
        )
    return _zip(files)
