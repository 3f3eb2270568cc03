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
  Accelerometer + Gravity. ``AccelerometerUncalibrated`` (raw, gravity included)
  is used only when none of those are there; on iOS it is in g unless
  "Standardise Units & Frames" was on.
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
  ``bearing``, ``horizontalAccuracy`` (m), ``verticalAccuracy``, ``speedAccuracy``,
  ``bearingAccuracy`` (iOS also ``altitudeAboveMeanSeaLevel``); a negative value
  means "not known".
- The sensors run at their own rates: gravity is linearly interpolated onto the
  accelerometer's times.

Without Metadata the platform is unknown: an export with ``TotalAcceleration.csv``
is Android's; otherwise the Android convention is assumed and a note says so.
Changing the sign of all three axes of both the acceleration and gravity does not
change the acceleration along gravity, which is what the engine uses.
"""

from __future__ import annotations

import numpy as np

from app.engine.recording import VehicleHints
from app.importers.archive import Members
from app.importers.base import (
    STANDARD_GRAVITY,
    ImportedTrip,
    UploadError,
    build_recording,
    clean_series,
    gps_fixes,
    gravity_covers,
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
)

_AXES_EXPECTED = "time, seconds_elapsed, z, y, x"
_LOCATION_EXPECTED = "time, latitude, longitude (and speed, horizontalAccuracy)"

TableLike = Table | RecordTable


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


def _axes(table: TableLike) -> tuple[np.ndarray, np.ndarray]:
    """Times (Unix s) and ``(n, 3)`` x, y, z of a three-axis sensor, sorted, repeats removed."""
    it = table.require("time", _AXES_EXPECTED)
    ix = table.require("x", _AXES_EXPECTED)
    iy = table.require("y", _AXES_EXPECTED)
    iz = table.require("z", _AXES_EXPECTED)
    if table.n_rows == 0:
        raise UploadError(f"{table.name} has no rows of data.", field=table.name)
    t = table.numbers(it) / 1e9
    xyz = np.column_stack([table.numbers(ix), table.numbers(iy), table.numbers(iz)])
    t, (xyz,), _ = clean_series(t, xyz)
    return t, xyz


def _in_g(values: np.ndarray) -> bool:
    m = float(np.median(np.linalg.norm(values, axis=1)))
    return 0.5 < m < 1.5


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
            "iOS axes without standardisation: the sign of all three axes was changed "
            "to the Android convention (flat at rest reads +9.81 m/s^2 on z)."
        )

    gravity_t = gravity = None
    gravity_in_g = False
    if "gravity" in tables:
        gravity_t, gravity = _axes(tables["gravity"])
        if _in_g(gravity):
            gravity_in_g = True
            gravity = gravity * STANDARD_GRAVITY
            notes.append("Gravity was in g (median magnitude near 1) and was converted to m/s^2.")
        gravity = gravity * sign

    if "totalacceleration" in tables:
        t, xyz = _axes(tables["totalacceleration"])
        label = tables["totalacceleration"].name
        if _in_g(xyz):
            xyz = xyz * STANDARD_GRAVITY
            notes.append(f"{label} was in g (median magnitude near 1) and was converted to m/s^2.")
        xyz = xyz * sign
        notes.append(f"Acceleration from {label} (gravity included), columns time, x, y, z.")
    elif "accelerometer" in tables and gravity is not None:
        t, lin = _axes(tables["accelerometer"])
        label = tables["accelerometer"].name
        if gravity_in_g:
            lin = lin * STANDARD_GRAVITY
            notes.append(f"{label} was taken to be in g as well and was converted to m/s^2.")
        covered = gravity_covers(t, gravity_t)
        if not covered.all():
            notes.append(
                f"{int((~covered).sum())} samples of {label} had no {tables['gravity'].name} "
                "sample within 2 s and were left out."
            )
            t, lin = t[covered], lin[covered]
        xyz = lin * sign + resample_onto(gravity_t, gravity, t)
        notes.append(
            f"Acceleration from {label} (gravity removed) plus {tables['gravity'].name} "
            "interpolated onto its times, so that gravity is included."
        )
    elif "accelerometeruncalibrated" in tables:
        t, xyz = _axes(tables["accelerometeruncalibrated"])
        label = tables["accelerometeruncalibrated"].name
        if _in_g(xyz):
            xyz = xyz * STANDARD_GRAVITY
            notes.append(f"{label} was in g (median magnitude near 1) and was converted to m/s^2.")
        xyz = xyz * sign
        notes.append(f"Acceleration from {label} (raw, gravity included).")
    elif "accelerometer" in tables:
        t, xyz = _axes(tables["accelerometer"])
        label = tables["accelerometer"].name
        if float(np.median(np.linalg.norm(xyz, axis=1))) < 5.0:
            raise UploadError(
                f"{label} has gravity removed and the export has neither Gravity nor "
                "TotalAcceleration to add it back; record with the Gravity sensor turned on.",
                field="gravity",
            )
        xyz = xyz * sign
        notes.append(
            f"Acceleration from {label}, which here includes gravity (median magnitude "
            "near 9.8 m/s^2)."
        )
    else:
        raise UploadError(
            f"The Sensor Logger export has no accelerometer data; expected Accelerometer "
            "and Gravity, "
            f"or TotalAcceleration (found: {where}).",
            field="accelerometer",
        )

    grav_on_acc = None
    if gravity is not None and not gravity_covers(t, gravity_t).all():
        notes.append(
            f"{tables['gravity'].name} does not cover the whole recording (no sample within 2 s "
            "somewhere); it was not used and the engine finds gravity itself."
        )
    elif gravity is not None:
        grav_on_acc = resample_onto(gravity_t, gravity, t)
        if "totalacceleration" in tables or "accelerometeruncalibrated" in tables:
            notes.append(
                f"{tables['gravity'].name} interpolated onto the accelerometer's times "
                "gives the orientation."
            )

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
    if loc.n_rows == 0:
        raise UploadError(
            f"The recording's GPS never has a fix: {loc.name} has no rows.", field="location"
        )
    gps_t = loc.numbers(it) / 1e9
    lat = loc.numbers(ilat, allow_missing=True)
    lon = loc.numbers(ilon, allow_missing=True)
    n = gps_t.size
    speed = loc.numbers(ispeed, allow_missing=True) if ispeed is not None else np.full(n, np.nan)
    acc = loc.numbers(iacc, allow_missing=True) if iacc is not None else np.full(n, np.nan)
    gps_t, lat, lon, speed, acc, gps_notes = gps_fixes(gps_t, lat, lon, speed, acc, where=loc.name)
    used = (
        ["time", "latitude", "longitude"]
        + (["speed"] if ispeed is not None else [])
        + (["horizontalAccuracy"] if iacc is not None else [])
    )
    notes.append(
        f"GPS from {loc.name}, columns {', '.join(used)}; negative values read as not known."
    )
    notes.extend(gps_notes)

    rec = build_recording(
        t=t,
        xyz=xyz,
        gravity=grav_on_acc,
        gps_t=gps_t,
        lat=lat,
        lon=lon,
        speed=speed,
        accuracy=acc,
        vehicle=vehicle,
    )
    return ImportedTrip(recording=rec, source=source, notes=tuple(notes), start_time_known=True)


def read_members(members: Members, *, vehicle: VehicleHints | None) -> ImportedTrip:
    """A Sensor Logger CSV export (a zip, or its unzipped folder)."""
    base = members.basenames()
    tables: dict[str, TableLike] = {}
    wanted = ["metadata", "location", "gravity"]
    if "totalacceleration.csv" in base:
        wanted.append("totalacceleration")
    elif "accelerometer.csv" in base:
        wanted.append("accelerometer")
    else:
        wanted.append("accelerometeruncalibrated")
    for stem in wanted:
        path = base.get(stem + ".csv")
        if path is not None:
            tables[stem] = Table.from_csv(members.read(path), path)
    if (
        "accelerometer" in tables
        and "gravity" not in tables
        and "accelerometeruncalibrated.csv" in base
    ):
        del tables["accelerometer"]
        path = base["accelerometeruncalibrated.csv"]
        tables["accelerometeruncalibrated"] = Table.from_csv(members.read(path), path)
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
