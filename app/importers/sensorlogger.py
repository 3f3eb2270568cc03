"""Sensor Logger (Tsz Hei Choi; Android and iOS): the zipped CSV export and the JSON export.

What this module assumes about the app's files (from the app's public
documentation, the "awesome-sensor-logger" pages UNITS.md, COORDINATES.md and
CROSSPLATFORM.md, as far as they go):

- One CSV per sensor, named after it (``Accelerometer.csv``, ``Gravity.csv``,
  ``TotalAcceleration.csv``, ``Orientation.csv``, ``Location.csv``, ``Metadata.csv``...).
  Columns ``time`` (Unix epoch, nanoseconds) and ``seconds_elapsed`` (seconds
  since the start, may be negative), then the values; for the three-axis sensors
  in the order ``z, y, x``. Columns are found by name, so their order does not matter.
- The JSON export is one array of objects, each with ``"sensor"`` (the CSV's name
  without ``.csv``), ``"time"`` and the values, every value a string (numbers are
  accepted too). A ``"Metadata"`` object, when present, is read like Metadata.csv.
- ``Accelerometer`` is the acceleration with gravity removed, in m/s^2, on both
  platforms; ``Gravity`` the gravity vector in m/s^2; ``TotalAcceleration``
  (Android only) the acceleration with gravity included. On iOS the total is
  Accelerometer + Gravity. ``AccelerometerUncalibrated`` is raw, gravity
  included; on iOS it is in g unless "Standardise Units & Frames" was on.
- The streams of one export need not run at the same rate: a real Android export
  (a Samsung phone, app 1.28.1) has Accelerometer and Gravity at 100 Hz and
  TotalAcceleration at 59 Hz. So the acceleration is taken from the best
  complete source the export has, among TotalAcceleration, Accelerometer + Gravity
  (gravity interpolated onto the accelerometer's times) and
  AccelerometerUncalibrated: those that cover the trip (all but
  :attr:`~app.importers.base.StreamSettings.startup_slack_s` or
  :attr:`~app.importers.base.StreamSettings.coverage_tolerance` of what the best
  one covers) are kept, and of those the one with the highest rate wins; at the
  same rate the one that needs least done to it (TotalAcceleration, then the
  sum, then the uncalibrated one). A note gives every candidate's rate and
  coverage and says which was used and why.
- ``Gyroscope`` (``GyroscopeUncalibrated`` when there is no other) is the rotation
  rate in rad/s about the same axes as the acceleration, right-handed, on both
  platforms ("iOS and Android have consistent definitions"; "Standardise Units &
  Frames" changes nothing there): it is taken as it is, at its own rate.
- iOS and Android differ by a sign on all three axes of the acceleration and of
  gravity unless "Standardise Units & Frames" (version 1.29 on) was on, in which case
  iOS follows Android. ``Metadata.csv`` has the columns ``platform`` (``ios`` or
  ``android``) and ``standardisation`` (``true`` or ``false``; absent before 1.29,
  read as false). pavetrace uses the Android convention: a phone lying flat at
  rest reads +9.81 m/s^2 on z.
- Some iOS versions are reported to write acceleration in g when not standardised.
  Rather than trust a version list, the importer looks at the data: gravity (or a
  total acceleration) whose median magnitude lies between 0.5 and 1.5 is in g, and
  that file and the gravity-removed acceleration recorded with it are multiplied
  by 9.80665 m/s^2; a note says so.
- ``Location`` has ``latitude``, ``longitude``, ``altitude``, ``speed`` (m/s),
  ``bearing`` (degrees from north, 0 to 360), ``horizontalAccuracy`` (m),
  ``verticalAccuracy``, ``speedAccuracy``, ``bearingAccuracy`` (iOS also
  ``altitudeAboveMeanSeaLevel``); a negative value or an empty cell means "not
  known". pavetrace reads the position, speed, horizontal accuracy, bearing, and
  the speed's and the bearing's accuracy (which widen the odometry's noise for
  that fix); a column that is missing is not known throughout. Of two rows at the
  same time the one with the better horizontal accuracy is kept.
- The sensors run at their own rates: gravity is linearly interpolated onto the
  accelerometer's times.

Without Metadata the platform is unknown: an export with ``TotalAcceleration.csv``
is Android's; otherwise the Android convention is assumed and a note says so.
Changing the sign of all three axes of both the acceleration and gravity does not
change the acceleration along gravity, which is what the engine uses.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from operator import attrgetter
from typing import NamedTuple

import msgspec
import numpy as np
import orjson

from app.engine.recording import VehicleHints
from app.importers.archive import Members
from app.importers.base import (
    STANDARD_GRAVITY,
    STREAMS,
    Coverage,
    ImportedTrip,
    UploadError,
    build_recording,
    clean_series,
    coverage,
    gps_fixes,
    gravity_covers,
    in_g,
    median_magnitude,
    resample_onto,
)
from app.importers.tables import RecordTable, Table

#: The Sensor Logger files that, with a ``time`` column, tell a Sensor Logger export.
SENSOR_FILES = (
    "accelerometer",
    "totalacceleration",
    "gravity",
    "location",
    "metadata",
    "orientation",
    "accelerometeruncalibrated",
    "gyroscope",
    "gyroscopeuncalibrated",
)

_AXES_EXPECTED = "time, seconds_elapsed, z, y, x"
_LOCATION_EXPECTED = "time, latitude, longitude (and speed, horizontalAccuracy, bearing)"

TableLike = Table | RecordTable

#: The acceleration sources, in the order preferred between sources of the same rate
#: (the one that needs least done to it first).
_SOURCES = ("totalacceleration", "accelerometer+gravity", "accelerometeruncalibrated")


def looks_like_sensorlogger(members: Members) -> bool:
    """True when the export holds Sensor Logger's CSV files (by their header, not only names)."""
    base = members.basenames()
    for stem in ("accelerometer", "totalacceleration", "location", "gravity"):
        path = base.get(stem + ".csv")
        if path is None:
            continue
        try:
            head = members.read(path)[:200].decode("utf-8-sig", "replace").lower()
        except UploadError:
            return True  # it is named like one; let the reader report what is wrong
        first = head.splitlines()[0] if head.splitlines() else ""
        cols = [c.strip().strip('"') for c in first.split(",")]
        if "time" in cols or "seconds_elapsed" in cols:
            return True
    return False


def _metadata_from_table(table: TableLike) -> dict[str, str]:
    if isinstance(table, RecordTable):
        return {h.lower(): (table.strings(h)[0] if table.n_rows else "") for h in table.header}
    rows = table._split_rows()
    first = rows[0] if rows else []
    return {
        h.lower(): (first[i].strip() if i < len(first) else "") for i, h in enumerate(table.header)
    }


@dataclass
class _Stream:
    """One three-axis sensor's table: its columns checked at once, its numbers read on demand."""

    table: TableLike
    _t: np.ndarray | None = field(default=None, repr=False)
    _xyz: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        for column in ("time", "x", "y", "z"):
            self.table.require(column, _AXES_EXPECTED)

    @property
    def name(self) -> str:
        return self.table.name

    def times(self) -> np.ndarray:
        """Unix seconds, sorted, repeats removed."""
        if self._t is None:
            if self.table.n_rows == 0:
                self._t = np.empty(0)
            else:
                t = self.table.numbers(self.table.require("time", _AXES_EXPECTED)) / 1e9
                self._t, _, _ = clean_series(t)
        return self._t

    def axes(self) -> tuple[np.ndarray, np.ndarray]:
        """Times (Unix s) and ``(n, 3)`` x, y, z, sorted, repeats removed."""
        if self._xyz is None:
            table = self.table
            if table.n_rows == 0:
                raise UploadError(f"{table.name} has no rows of data.", field=table.name)
            t = table.numbers(table.require("time", _AXES_EXPECTED)) / 1e9
            xyz = np.column_stack(
                [table.numbers(table.require(a, _AXES_EXPECTED)) for a in "xyz"]
            )
            self._t, (self._xyz,), _ = clean_series(t, xyz)
        return self.times(), self._xyz


@dataclass
class _Candidate:
    """One way of getting the acceleration with gravity included, and how well it covers."""

    key: str  # one of _SOURCES: what kind of source, for the preference between equal rates
    label: str
    times: np.ndarray
    stream: _Stream | None  # the one stream it is, None for Accelerometer + Gravity
    cover: Coverage | None = None


def _describe(c: _Candidate) -> str:
    return f"{c.label} ({c.cover.rate_hz:.0f} Hz over {100 * c.cover.fraction:.0f} % of the trip)"


def _choose(candidates: list[_Candidate]) -> tuple[_Candidate, str]:
    """The best complete candidate, and a sentence saying why."""
    start = min(float(c.times[0]) for c in candidates if c.times.size)
    end = max(float(c.times[-1]) for c in candidates if c.times.size)
    for c in candidates:
        c.cover = coverage(c.times, start, end)
    best_cover = max(c.cover.covered_s for c in candidates)
    slack = max(STREAMS.startup_slack_s, STREAMS.coverage_tolerance * (end - start))
    complete = [c for c in candidates if c.cover.covered_s >= best_cover - slack]
    top_rate = max(c.cover.rate_hz for c in complete)
    fast = [c for c in complete if c.cover.rate_hz >= (1 - STREAMS.same_rate_tolerance) * top_rate]
    chosen = min(fast, key=lambda c: _SOURCES.index(c.key))
    if len(candidates) == 1:
        return chosen, f"the only source of acceleration: {_describe(chosen)}"
    others = [c for c in candidates if c is not chosen]
    reasons = []
    if any(c not in complete for c in others):
        reasons.append("it covers the trip")
    if any(c in complete and c not in fast for c in others):
        reasons.append("it has the highest rate")
    if any(c in fast for c in others):
        reasons.append("at the same rate it needs least done to it")
    why = " and ".join(reasons) if reasons else "it is the best"
    return chosen, (
        f"chosen among {', '.join(_describe(c) for c in candidates)}, because {why}"
    )


def _gyroscope(
    streams: dict[str, _Stream], t_acc: np.ndarray
) -> tuple[tuple[np.ndarray, np.ndarray] | None, list[str]]:
    """The gyroscope (Unix s, rad/s in the phone's frame) and notes, or None."""
    stream = streams.get("gyroscope") or streams.get("gyroscopeuncalibrated")
    if stream is None:
        return None, []
    kind = "" if stream is streams.get("gyroscope") else " (uncalibrated: its bias is not removed)"
    if stream.table.n_rows < 2:
        return None, [f"{stream.name} has fewer than two samples; the gyroscope was not used."]
    t, xyz = stream.axes()
    if t.size < 2:
        return None, [f"{stream.name} has fewer than two samples; the gyroscope was not used."]
    cover = coverage(t, float(t_acc[0]), float(t_acc[-1]))
    notes = [
        f"Gyroscope from {stream.name}{kind}, columns time, x, y, z, in rad/s as the app "
        f"gives it on both platforms: {cover.rate_hz:.0f} Hz over "
        f"{100 * cover.fraction:.0f} % of the recording."
    ]
    return (t, xyz), notes


def assemble(
    tables: dict[str, TableLike],
    *,
    source: str,
    vehicle: VehicleHints | None,
    where: str,
) -> ImportedTrip:
    """The :class:`ImportedTrip` from Sensor Logger tables keyed by lower-case sensor name."""
    notes: list[str] = []
    meta = _metadata_from_table(tables["metadata"]) if "metadata" in tables else None
    platform = (meta or {}).get("platform", "").strip().lower()
    standardised = (meta or {}).get("standardisation", "").strip().lower() in ("true", "1", "yes")
    if meta is None:
        if "totalacceleration" in tables:
            platform = "android"
            notes.append(
                "There is no Metadata: the platform was taken as Android, "
                "since only Android writes TotalAcceleration."
            )
        else:
            notes.append(
                "There is no Metadata: the platform is unknown and the Android axis convention "
                "was assumed (a sign on all three axes would not change the vertical acceleration)."
            )
    elif platform not in ("ios", "android"):
        notes.append(
            f"Metadata gives the platform as {platform!r}; the Android axis convention was assumed."
        )
    else:
        notes.append(
            f"Recorded on {'iOS' if platform == 'ios' else 'Android'}"
            + (" with Standardise Units & Frames on." if standardised else ".")
        )
    sign = -1.0 if platform == "ios" and not standardised else 1.0
    if sign < 0:
        notes.append(
            "iOS axes without standardisation: the sign of all three axes of the acceleration "
            "and gravity was changed to the Android convention (flat at rest reads "
            "+9.81 m/s^2 on z); the gyroscope's are the same on both platforms."
        )

    axis_sensors = (
        "gravity",
        "totalacceleration",
        "accelerometer",
        "accelerometeruncalibrated",
        "gyroscope",
        "gyroscopeuncalibrated",
    )
    streams = {k: _Stream(tables[k]) for k in axis_sensors if k in tables}

    gravity_t = gravity = None
    gravity_in_g = False
    if "gravity" in streams:
        gravity_t, gravity = streams["gravity"].axes()
        if in_g(gravity):
            gravity_in_g = True
            gravity = gravity * STANDARD_GRAVITY
            notes.append("Gravity was in g (median magnitude near 1) and was converted to m/s^2.")
        gravity = gravity * sign

    t, xyz, chosen_key = _acceleration(
        streams, gravity_t, gravity, gravity_in_g, sign, notes, where
    )

    grav_on_acc = None
    if gravity is not None and not gravity_covers(t, gravity_t).all():
        notes.append(
            f"{streams['gravity'].name} does not cover the whole recording (no sample within 2 s "
            "somewhere); it was not used and the engine finds gravity itself."
        )
    elif gravity is not None:
        grav_on_acc = resample_onto(gravity_t, gravity, t)
        if chosen_key != "accelerometer+gravity":
            notes.append(
                f"{streams['gravity'].name} interpolated onto the accelerometer's times "
                "gives the orientation."
            )

    gyro, gyro_notes = _gyroscope(streams, t)
    notes.extend(gyro_notes)

    if "location" not in tables:
        raise UploadError(
            "The recording has no GPS: the Sensor Logger export has no Location data; "
            "record with the Location sensor turned on.",
            field="location",
        )
    loc = tables["location"]
    it = loc.require("time", _LOCATION_EXPECTED)
    ilat = loc.require("latitude", _LOCATION_EXPECTED)
    ilon = loc.require("longitude", _LOCATION_EXPECTED)
    ispeed = loc.find("speed")
    iacc = loc.find("horizontalAccuracy")
    ibear = loc.find("bearing")
    ispeed_acc = loc.find("speedAccuracy")
    ibear_acc = loc.find("bearingAccuracy")
    if loc.n_rows == 0:
        raise UploadError(
            f"The recording's GPS never has a fix: {loc.name} has no rows.", field="location"
        )
    gps_t = loc.numbers(it) / 1e9
    lat = loc.numbers(ilat, allow_missing=True)
    lon = loc.numbers(ilon, allow_missing=True)
    n = gps_t.size

    def optional(index: int | None) -> np.ndarray:
        return loc.numbers(index, allow_missing=True) if index is not None else np.full(n, np.nan)

    fixes = gps_fixes(
        gps_t, lat, lon, optional(ispeed), optional(iacc), optional(ibear), where=loc.name,
        speed_accuracy=optional(ispeed_acc), bearing_accuracy=optional(ibear_acc),
    )
    columns = {"speed": ispeed, "horizontalAccuracy": iacc, "bearing": ibear,
               "speedAccuracy": ispeed_acc, "bearingAccuracy": ibear_acc}
    used = ["time", "latitude", "longitude"] + [
        name for name, index in columns.items() if index is not None]
    notes.append(
        f"GPS from {loc.name}, columns {', '.join(used)}; negative or empty values read as "
        "not known."
    )
    notes.extend(fixes.notes)

    rec = build_recording(
        t=t,
        xyz=xyz,
        gravity=grav_on_acc,
        gps_t=fixes.t,
        lat=fixes.lat,
        lon=fixes.lon,
        speed=fixes.speed,
        accuracy=fixes.accuracy,
        bearing=fixes.bearing,
        speed_accuracy=fixes.speed_accuracy,
        bearing_accuracy=fixes.bearing_accuracy,
        gyroscope=gyro,
        vehicle=vehicle,
    )
    return ImportedTrip(recording=rec, source=source, notes=tuple(notes), start_time_known=True)


def _acceleration(
    streams: dict[str, _Stream],
    gravity_t: np.ndarray | None,
    gravity: np.ndarray | None,
    gravity_in_g: bool,
    sign: float,
    notes: list[str],
    where: str,
) -> tuple[np.ndarray, np.ndarray, str]:
    """The acceleration with gravity included from the best complete source: ``(t, xyz, key)``."""
    candidates: list[_Candidate] = []
    if "totalacceleration" in streams:
        s = streams["totalacceleration"]
        candidates.append(_Candidate("totalacceleration", s.name, s.times(), s))
    accel = streams.get("accelerometer")
    accel_has_gravity = False
    if accel is not None:
        if gravity is not None:
            times = accel.times()
            candidates.append(
                _Candidate(
                    "accelerometer+gravity",
                    f"{accel.name} + {streams['gravity'].name}",
                    times[gravity_covers(times, gravity_t)],
                    None,
                )
            )
        elif accel.table.n_rows:
            # without Gravity, an Accelerometer is only usable if it includes gravity itself
            accel_has_gravity = median_magnitude(accel.axes()[1]) >= STREAMS.with_gravity_min_mps2
            if accel_has_gravity:
                candidates.append(_Candidate("totalacceleration", accel.name, accel.times(), accel))
    if "accelerometeruncalibrated" in streams:
        s = streams["accelerometeruncalibrated"]
        candidates.append(_Candidate("accelerometeruncalibrated", s.name, s.times(), s))
    candidates = [c for c in candidates if c.times.size >= 2]
    if not candidates:
        if accel is not None and accel.table.n_rows and gravity is None:
            raise UploadError(
                f"{accel.name} has gravity removed and the export has neither Gravity nor "
                "TotalAcceleration to add it back; record with the Gravity sensor turned on.",
                field="gravity",
            )
        for k in ("totalacceleration", "accelerometer", "accelerometeruncalibrated"):
            if k in streams:
                raise UploadError(
                    f"{streams[k].name} has too few rows of data to use.", field=streams[k].name
                )
        raise UploadError(
            "The Sensor Logger export has no accelerometer data; expected Accelerometer "
            f"and Gravity, or TotalAcceleration (found: {where}).",
            field="accelerometer",
        )
    chosen, why = _choose(candidates)
    if chosen.stream is None:  # Accelerometer + Gravity
        t, lin = accel.axes()
        if median_magnitude(lin) >= STREAMS.with_gravity_min_mps2:
            notes.append(
                f"Acceleration from {accel.name}, which here includes gravity (median magnitude "
                f"near 9.8 m/s^2), so {streams['gravity'].name} was not added; {why}."
            )
            return t, lin * sign, "totalacceleration"
        if gravity_in_g:
            lin = lin * STANDARD_GRAVITY
            notes.append(f"{accel.name} was taken to be in g as well and was converted to m/s^2.")
        covered = gravity_covers(t, gravity_t)
        if not covered.all():
            notes.append(
                f"{int((~covered).sum())} samples of {accel.name} had no "
                f"{streams['gravity'].name} sample within 2 s and were left out."
            )
            t, lin = t[covered], lin[covered]
        xyz = lin * sign + resample_onto(gravity_t, gravity, t)
        notes.append(
            f"Acceleration from {accel.name} (gravity removed) plus {streams['gravity'].name} "
            f"interpolated onto its times, so that gravity is included; {why}."
        )
        return t, xyz, chosen.key
    t, xyz = chosen.stream.axes()
    if in_g(xyz):
        xyz = xyz * STANDARD_GRAVITY
        notes.append(
            f"{chosen.label} was in g (median magnitude near 1) and was converted to m/s^2."
        )
    if chosen.stream is accel:
        what = "which here includes gravity (median magnitude near 9.8 m/s^2)"
    elif chosen.key == "totalacceleration":
        what = "gravity included"
    else:
        what = "raw, gravity included"
    notes.append(f"Acceleration from {chosen.label} ({what}), columns time, x, y, z; {why}.")
    return t, xyz * sign, chosen.key


def read_members(members: Members, *, vehicle: VehicleHints | None) -> ImportedTrip:
    """A Sensor Logger CSV export (a zip, or its unzipped folder)."""
    base = members.basenames()
    tables: dict[str, TableLike] = {}
    for stem in SENSOR_FILES:
        path = base.get(stem + ".csv")
        if path is not None and stem != "orientation":
            tables[stem] = Table.from_csv(members.read(path), path)
    source = "sensorlogger-csv-zip" if members.kind == "zip" else "sensorlogger-csv-folder"
    return assemble(tables, source=source, vehicle=vehicle, where=members.describe())


def read_json_records(records: list, *, vehicle: VehicleHints | None) -> ImportedTrip:
    """The Sensor Logger JSON export: one array of ``{"sensor": ..., "time": ..., ...}`` objects."""
    groups: dict[str, list[dict]] = {}
    names: dict[str, str] = {}
    for i, rec in enumerate(records):
        if not isinstance(rec, dict):
            raise UploadError(
                f"Element {i + 1} of the JSON array is not an object; a Sensor Logger export "
                "holds one object per reading.",
                field=f"[{i}]",
            )
        sensor = rec.get("sensor")
        if not isinstance(sensor, str) or not sensor:
            raise UploadError(
                f'Element {i + 1} of the JSON array has no "sensor" name; a Sensor Logger export '
                "names the sensor of every reading.",
                field=f"[{i}].sensor",
            )
        key = sensor.lower()
        groups.setdefault(key, []).append(rec)
        names.setdefault(key, sensor)
    tables: dict[str, TableLike] = {
        key: RecordTable(names[key], recs) for key, recs in groups.items() if key in SENSOR_FILES
    }
    where = ", ".join(sorted(names.values())) or "no readings"
    return assemble(tables, source="sensorlogger-json", vehicle=vehicle, where=where)


# --------------------------------------------------------------------------- HTTP Push
#
# Sensor Logger pushes what it records while it records (the app's PUSHING.md, and the "Live
# Data Streaming" section of the awesome-sensor-logger README): each message is a JSON object
# with ``messageId``, ``sessionId``, ``deviceId`` and ``payload``, a list of readings, each
# with ``name`` (the export's file name in lower case: ``accelerometer``, ``gravity``,
# ``totalacceleration``, ``gyroscope``, ``location``...), ``time`` (UTC epoch nanoseconds)
# and the sensor's fields, in the same units and frames as the export (UNITS.md,
# COORDINATES.md). The fields sit under ``values`` in the app's TypeScript schema and in the
# messages its users captured, beside ``name`` in the message shown in PUSHING.md: both are
# read. Android adds a legacy ``accuracy`` (0 to 3) beside ``name``, which is ignored. A
# message carries no Metadata, so the platform is told as for an export without one.
#
# A message as the app sends it is read by a compiled schema (msgspec: the JSON straight into
# typed readings, types checked as it is parsed) and its readings become arrays, a few numpy
# calls per sensor (:func:`read_push_message`); anything else (a string where a number
# belongs, a value missing, a time as a float) is read again reading by reading
# (:func:`push_readings`), which says what is wrong where.
#
# A session's messages are written as the export the app would have written
# (:func:`push_export_zip`) and read by :func:`read_members`, so a pushed trip goes through
# the very same names, units, frames and choices of source as an uploaded export.

#: The pushed sensors pavetrace reads, by the lower-case name of a reading, with the export's
#: file name (without .csv) and the fields written to it besides ``time``.
_AXIS_FIELDS = ("x", "y", "z")
_LOCATION_FIELDS = ("latitude", "longitude", "altitude", "speed", "bearing",
                    "horizontalAccuracy", "verticalAccuracy", "speedAccuracy",
                    "bearingAccuracy")
PUSH_SENSORS: dict[str, tuple[str, tuple[str, ...]]] = {
    "accelerometer": ("Accelerometer", _AXIS_FIELDS),
    "gravity": ("Gravity", _AXIS_FIELDS),
    "totalacceleration": ("TotalAcceleration", _AXIS_FIELDS),
    "accelerometeruncalibrated": ("AccelerometerUncalibrated", _AXIS_FIELDS),
    "gyroscope": ("Gyroscope", _AXIS_FIELDS),
    "gyroscopeuncalibrated": ("GyroscopeUncalibrated", _AXIS_FIELDS),
    "location": ("Location", _LOCATION_FIELDS),
}
#: The sensors whose missing or non-finite values are "not known" rather than wrong.
_OPTIONAL_SENSORS = ("location",)
#: The motion sensors whose readings count as a trip's samples (the largest of them).
_SAMPLE_SENSORS = ("accelerometer", "totalacceleration", "accelerometeruncalibrated")
#: Epoch nanoseconds outside this are not times (before 1973, or past int64).
_MIN_TIME_NS, _MAX_TIME_NS = 10**17, 2**63 - 1


class PushColumn(NamedTuple):
    """One sensor's readings of a push message, in the app's order."""

    #: UTC epoch nanoseconds, int64, as the app gave them.
    time: np.ndarray
    #: float64, one row a reading, one column a field of :data:`PUSH_SENSORS` (in its order);
    #: NaN where a location's value is not known.
    values: np.ndarray


#: A message's readings that pavetrace uses, by sensor (the lower-case name).
PushColumns = dict[str, PushColumn]


def _number(value, *, where: str, sensor: str, name: str, optional: bool) -> float:
    if isinstance(value, bool):
        value = None
    said = f"{where} ({sensor})"
    if value is None or (isinstance(value, str) and value.strip().lower() in ("", "nan")):
        if optional:
            return float("nan")
        raise UploadError(f"{said} has no number for {name!r}.", field=f"{where}.{name}")
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise UploadError(f"{said} holds {str(value)[:40]!r} for {name!r}, which is not a "
                          "number.", field=f"{where}.{name}") from None
    if out != out or out in (float("inf"), float("-inf")):
        if optional:
            return float("nan")
        raise UploadError(f"{said} holds a value for {name!r} that is not finite.",
                          field=f"{where}.{name}")
    return out


# The compiled schema of a message as the app sends it. Every field a pushed sensor of
# PUSH_SENSORS has, as a number or null, under ``values`` or beside ``name``; fields of
# other sensors are skipped by the parser (unless they reuse these names with other types:
# the message is then read by the checked path, which skips them). gc=False: these objects
# hold no references that could make a cycle, so the collector never scans them.


#: Every field of the sensors of PUSH_SENSORS, a number or null.
_Fields = msgspec.defstruct(
    "_Fields", [(f, float | None, None)
                for f in dict.fromkeys(f for _stem, fs in PUSH_SENSORS.values() for f in fs)],
    gc=False, kw_only=True)


class _Reading(_Fields, gc=False, kw_only=True):
    name: str
    time: int
    #: absent: the fields are beside ``name`` (null is not the app's: the checked path says so)
    values: _Fields | msgspec.UnsetType = msgspec.UNSET


class _Message(msgspec.Struct, gc=False):
    messageId: int
    sessionId: str | int
    payload: list[_Reading]
    deviceId: str | int | None = None


_DECODER = msgspec.json.Decoder(_Message)
_FIELD_GETTERS = {key: attrgetter(*fields) for key, (_stem, fields) in PUSH_SENSORS.items()}
_FIELD_GETTER = {key: [attrgetter(f) for f in fields]
                 for key, (_stem, fields) in PUSH_SENSORS.items()}
_TIME = attrgetter("time")


@dataclass(frozen=True)
class PlainPush:
    """A push message read by :func:`read_push_message`: its ids as the app gave them (not
    yet checked) and its readings."""

    message_id: int
    session_id: str | int
    device_id: str | int | None
    columns: PushColumns
    samples: int


def read_push_message(data: bytes) -> PlainPush | None:
    """A push message's body as the app sends it (every used value a finite number, the
    location's possibly null, times whole nanoseconds), read by the compiled schema with a few
    numpy calls per sensor; None for anything else, which :func:`push_readings` reads (and
    says what is wrong with)."""
    try:
        message = _DECODER.decode(data)
    except (msgspec.DecodeError, UnicodeDecodeError, RecursionError):
        return None
    by_name: dict[str, list[_Reading]] = {}
    for reading in message.payload:
        readings = by_name.get(reading.name)
        if readings is None:
            by_name[reading.name] = [reading]
        else:
            readings.append(reading)
    columns: PushColumns = {}
    try:
        for name, readings in by_name.items():
            key = name.lower()
            if key not in PUSH_SENSORS:
                continue
            if key in columns:  # two spellings of one sensor: the checked path keeps order
                return None
            time = np.fromiter(map(_TIME, readings), np.int64, len(readings))
            if time.min() < _MIN_TIME_NS:
                return None
            fields = [r if r.values is msgspec.UNSET else r.values for r in readings]
            if key in _OPTIONAL_SENSORS:  # null where not known: NaN
                values = np.array(list(map(_FIELD_GETTERS[key], fields)), dtype=np.float64)
                values[~np.isfinite(values)] = np.nan
            else:  # a field at a time (a null raises TypeError)
                values = np.empty((len(fields), len(PUSH_SENSORS[key][1])))
                for j, getter in enumerate(_FIELD_GETTER[key]):
                    values[:, j] = np.fromiter(map(getter, fields), np.float64, len(fields))
                if not np.isfinite(values).all():
                    return None
            columns[key] = PushColumn(time, values)
    except (OverflowError, TypeError):  # a time past int64, a value missing
        return None
    return PlainPush(message_id=message.messageId, session_id=message.sessionId,
                     device_id=message.deviceId, columns=columns, samples=_samples(columns))


def push_readings(payload) -> tuple[PushColumns, int]:
    """The readings of one push message's ``payload`` (decoded JSON) that pavetrace uses, as
    columns by sensor (times as the app gave them, in its order), and the message's samples
    (its most numerous motion sensor), reading by reading. Readings of other sensors are
    left out. Raises :class:`UploadError` (422) naming the reading that is wrong."""
    if not isinstance(payload, list):
        raise UploadError("payload is not a list of readings.", field="payload")
    rows: dict[str, tuple[list[int], list[list[float]]]] = {}
    for i, reading in enumerate(payload):
        where = f"payload[{i}]"
        if not isinstance(reading, dict):
            raise UploadError(f"{where} is not an object; a reading has a name, a time and "
                              "its values.", field=where)
        name = reading.get("name")
        if not isinstance(name, str):
            raise UploadError(f"{where} has no sensor name (\"name\").", field=f"{where}.name")
        sensor = PUSH_SENSORS.get(name.lower())
        if sensor is None:
            continue
        time_ns = reading.get("time")
        if isinstance(time_ns, float) and time_ns.is_integer():
            time_ns = int(time_ns)
        elif isinstance(time_ns, str) and time_ns.strip().isdigit():
            time_ns = int(time_ns)
        if not isinstance(time_ns, int) or isinstance(time_ns, bool) \
                or not _MIN_TIME_NS <= time_ns <= _MAX_TIME_NS:
            raise UploadError(f"{where} ({name}) has no time in UTC epoch nanoseconds "
                              f"(found {str(time_ns)[:40]!r}).", field=f"{where}.time")
        values = reading.get("values", reading)
        if not isinstance(values, dict):
            raise UploadError(f"{where} ({name}) has values that are not an object.",
                              field=f"{where}.values")
        key = name.lower()
        optional = key in _OPTIONAL_SENSORS
        # a location's latitude and longitude may be missing: the fix is then left out
        row = [_number(values.get(f), where=where, sensor=name, name=f, optional=optional)
               for f in sensor[1]]
        times, values_rows = rows.setdefault(key, ([], []))
        times.append(time_ns)
        values_rows.append(row)
    columns = {key: PushColumn(np.array(times, dtype=np.int64),
                               np.array(values_rows, dtype=np.float64))
               for key, (times, values_rows) in rows.items()}
    return columns, _samples(columns)


def _samples(columns: PushColumns) -> int:
    return max((len(columns[k].time) for k in _SAMPLE_SENSORS if k in columns), default=0)


def push_span(columns: PushColumns) -> tuple[int, int] | None:
    """The earliest and latest time (ns) of a message's readings, None when it has none."""
    times = [(int(c.time.min()), int(c.time.max())) for c in columns.values() if len(c.time)]
    if not times:
        return None
    return min(t[0] for t in times), max(t[1] for t in times)


def _cells(values: np.ndarray) -> list[str]:
    """A column's numbers as the CSV's cells: each the shortest text that reads back as the
    same float (orjson's, a quarter of the time ``repr`` takes; ``-4.7e-6`` where repr
    writes ``-4.7e-06``), a value not known (NaN, JSON's null) an empty cell."""
    cells = orjson.dumps(values.tolist()).decode()[1:-1].split(",")
    if np.isnan(values).any():
        cells = ["" if c == "null" else c for c in cells]
    return cells


def push_export_zip(parts: list[PushColumns]) -> bytes:
    """The readings of a session's messages (in any order, repeats included) as the zipped
    CSV export the app would have written: one ``<Sensor>.csv`` per sensor with the columns
    ``time`` and the sensor's fields, rows in time order; numbers exactly as pushed (a
    missing location value is an empty cell, which :func:`read_members` reads as not known).
    The members are stored, not deflated: the caller compresses the whole once (as every
    raw upload is kept gzipped), which deflating them first would only make twice the work.
    """
    import io
    import zipfile

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as zf:
        for key, (stem, fields) in PUSH_SENSORS.items():
            found = [p[key] for p in parts if key in p and len(p[key].time)]
            if not found:
                continue
            times = np.concatenate([c.time for c in found])
            values = np.concatenate([c.values.reshape(-1, len(fields)) for c in found])
            order = np.argsort(times, kind="stable")
            values = values[order]
            columns = [list(map(str, times[order].tolist()))]
            columns += [_cells(values[:, j]) for j in range(len(fields))]
            rows = map(",".join, zip(*columns, strict=True))
            zf.writestr(f"{stem}.csv", "\n".join(["time," + ",".join(fields), *rows]) + "\n")
    return buf.getvalue()
