"""The project's own JSON: the body of ``POST /v1/trips`` and the input of ``pavetrace process``.

::

    {"client_trip_id": "unique for this device",
     "vehicle": {"id": "my-car", "wheelbase_m": 2.7},
     "accelerometer": {"t": [...], "x": [...], "y": [...], "z": [...]},
     "gyroscope": {"t": [...], "x": [...], "y": [...], "z": [...]},
     "location": {"t": [...], "lat": [...], "lon": [...], "speed": [...], "accuracy": [...],
                  "bearing": [...], "speed_accuracy": [...], "bearing_accuracy": [...]}}

Times are Unix seconds, acceleration m/s^2 in the phone's frame with gravity
included (Android's axes: a phone lying flat at rest reads +9.81 on z); speed (m/s),
accuracy (m), bearing (degrees clockwise from north, 0 to 360) and the phone's own
one-sigma accuracy of its speed (m/s) and bearing (degrees) may be left out or hold
nulls. The gyroscope may be left out; when given it is the rotation rate
in rad/s about the phone's x, y and z axes (right-handed, the axes of the
acceleration), at its own times on the accelerometer's clock and at any rate.

:func:`read_json` is the one parser of this format, for the web service and the
command line alike. The accelerometer's and the gyroscope's arrays are most of a
trip (a 3-hour trip at 100 Hz holds 4.3 million numbers in 45 MB), so a body is
parsed by orjson and each of those arrays becomes a numpy array at once, its list of
Python floats freed before the next is converted; the rest of the body (the vehicle,
the GPS fixes) is validated by the pydantic models below. Any body that is not plainly
valid that way is validated by :class:`NativeTrip` as a whole, which gives the same
trip or the same error, at the memory and time cost of lists of Python floats.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import orjson
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from app.engine.recording import Recording, VehicleHints, make_recording


def _finite(values: list[float], name: str) -> list[float]:
    bad = np.flatnonzero(~np.isfinite(np.asarray(values, dtype=float)))
    if bad.size:
        raise ValueError(f"{name}[{int(bad[0])}] is not a finite number")
    return values


class NativeVehicle(BaseModel):
    model_config = ConfigDict(extra="forbid")

    id: str | None = Field(default=None, min_length=1, max_length=100)
    wheelbase_m: float | None = Field(default=None, ge=1.0, le=8.0)
    natural_frequency_hz: float | None = Field(default=None, gt=0.3, lt=5.0)
    damping_ratio: float | None = Field(default=None, gt=0.0, lt=1.0)


class _ThreeAxes(BaseModel):
    """A sensor's samples: times and three axes of one length, all finite."""

    model_config = ConfigDict(extra="forbid")
    #: the sensor's name in the body, for the messages
    sensor: ClassVar[str]
    #: whether its times must increase here (the accelerometer's are checked by the engine)
    increasing: ClassVar[bool] = False

    t: list[float] = Field(min_length=2)
    x: list[float]
    y: list[float]
    z: list[float]

    @model_validator(mode="after")
    def _check(self) -> _ThreeAxes:
        n, name = len(self.t), self.sensor
        _finite(self.t, f"{name}.t")
        for axis in ("x", "y", "z"):
            values = getattr(self, axis)
            if len(values) != n:
                raise ValueError(
                    f"{name}.{axis} has {len(values)} values but {name}.t has {n}"
                )
            _finite(values, f"{name}.{axis}")
        if self.increasing:
            back = np.flatnonzero(np.diff(np.asarray(self.t, dtype=float)) <= 0)
            if back.size:
                raise ValueError(
                    f"{name}.t goes backwards or repeats at sample {int(back[0]) + 1}"
                )
        return self


class NativeAccelerometer(_ThreeAxes):
    sensor: ClassVar[str] = "accelerometer"


class NativeGyroscope(_ThreeAxes):
    sensor: ClassVar[str] = "gyroscope"
    increasing: ClassVar[bool] = True


class NativeLocation(BaseModel):
    model_config = ConfigDict(extra="forbid")
    #: the phone's own accuracy claims for its speed and bearing
    CLAIMS: ClassVar[tuple[str, ...]] = ("speed_accuracy", "bearing_accuracy")

    t: list[float]
    lat: list[float]
    lon: list[float]
    speed: list[float | None] | None = None
    accuracy: list[float | None] | None = None
    bearing: list[float | None] | None = None
    speed_accuracy: list[float | None] | None = None
    bearing_accuracy: list[float | None] | None = None

    @field_validator("lat")
    @classmethod
    def _lat(cls, v: list[float]) -> list[float]:
        _finite(v, "location.lat")
        for i, x in enumerate(v):
            if not -90.0 <= x <= 90.0:
                raise ValueError(f"location.lat[{i}] = {x} lies outside -90..90")
        return v

    @field_validator("lon")
    @classmethod
    def _lon(cls, v: list[float]) -> list[float]:
        _finite(v, "location.lon")
        for i, x in enumerate(v):
            if not -180.0 <= x <= 180.0:
                raise ValueError(f"location.lon[{i}] = {x} lies outside -180..180")
        return v

    @model_validator(mode="after")
    def _check(self) -> NativeLocation:
        n = len(self.t)
        if n == 0:  # the root of every other mismatch: say that first
            raise ValueError("location.t is empty: the recording has no GPS fix")
        _finite(self.t, "location.t")
        for name in ("lat", "lon", "speed", "accuracy", "bearing", *self.CLAIMS):
            values = getattr(self, name)
            if values is not None and len(values) != n:
                raise ValueError(f"location.{name} has {len(values)} values but location.t has {n}")
        for name in ("speed", "accuracy", *self.CLAIMS):
            values = getattr(self, name)
            if values is not None:
                for i, v in enumerate(values):
                    if v is not None and (not math.isfinite(v) or v < 0):
                        raise ValueError(
                            f"location.{name}[{i}] must be a finite number >= 0 or null"
                        )
        for i, v in enumerate(self.bearing or ()):
            if v is not None and not (math.isfinite(v) and 0.0 <= v <= 360.0):
                raise ValueError(
                    f"location.bearing[{i}] = {v} must be a number of degrees from 0 to 360 "
                    "or null"
                )
        return self


class NativeTrip(BaseModel):
    """One trip in the project's own JSON format."""

    model_config = ConfigDict(extra="forbid")

    client_trip_id: str = Field(min_length=1, max_length=200)
    vehicle: NativeVehicle | None = None
    accelerometer: NativeAccelerometer
    gyroscope: NativeGyroscope | None = None
    location: NativeLocation


class _NativeRest(BaseModel):
    """A :class:`NativeTrip` but for its accelerometer and gyroscope (the same fields)."""

    model_config = ConfigDict(extra="forbid")

    client_trip_id: str = Field(min_length=1, max_length=200)
    vehicle: NativeVehicle | None = None
    location: NativeLocation


@dataclass(frozen=True, eq=False)
class NativeJson:
    """A body of the project's JSON, read: what it says of itself, and its recording."""

    client_trip_id: str
    vehicle: NativeVehicle | None
    recording: Recording


def read_json(data: bytes) -> NativeJson:
    """Parse and check a body of the project's JSON.

    Raises pydantic's ``ValidationError`` exactly as ``NativeTrip.model_validate_json``
    does (invalid JSON included), and :class:`~app.engine.recording.RecordingError` for
    what the engine refuses.
    """
    plain = read_plain(data)
    if plain is not None:
        return plain
    return from_model(NativeTrip.model_validate_json(data))


def from_model(trip: NativeTrip) -> NativeJson:
    """The :class:`NativeJson` of a trip validated by :class:`NativeTrip` (RecordingError)."""
    return NativeJson(trip.client_trip_id, trip.vehicle, to_recording(trip))


#: The keys of a body and of a sensor's object.
_BODY_KEYS = frozenset(NativeTrip.model_fields)
_SENSORS = {"accelerometer": NativeAccelerometer, "gyroscope": NativeGyroscope}
_AXES = ("t", "x", "y", "z")
_WS = re.compile(rb"[ \t\n\r]*")
#: A key as the format's keys are spelled (anything else is left to the model).
_KEY = re.compile(rb'"([a-z_]{1,40})"[ \t\n\r]*:[ \t\n\r]*')
_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.DOTALL)
_SCALAR = re.compile(rb"-?[0-9][0-9eE.+-]*|true|false|null")
_NESTING = re.compile(rb'["{}\[\]]')


def _value_end(data: bytes, i: int) -> int:
    """Where the JSON value at ``i`` ends, for a value that orjson then parses alone (-1:
    not found). A wrong end cannot pass: the pieces must parse and join as JSON does."""
    c = data[i:i + 1]
    if c == b'"':
        m = _STRING.match(data, i)
        return m.end() if m else -1
    if c in (b"{", b"["):
        depth, k = 0, i
        while True:
            m = _NESTING.search(data, k)
            if m is None:
                return -1
            token = m.group()
            if token == b'"':
                s = _STRING.match(data, m.start())
                if s is None:
                    return -1
                k = s.end()
                continue
            depth += 1 if token in (b"{", b"[") else -1
            k = m.end()
            if depth == 0:
                return k
    m = _SCALAR.match(data, i)
    return m.end() if m else -1


def _members(data: bytes, i: int):
    """The members of the object at ``i``: yields (key, start of its value); a member's
    value must be consumed by the caller, which sends where it ends. Raises ValueError
    when the text is not an object of plain keys."""
    if data[i:i + 1] != b"{":
        raise ValueError
    i = _WS.match(data, i + 1).end()
    if data[i:i + 1] == b"}":
        return i + 1
    while True:
        m = _KEY.match(data, i)
        if m is None:
            raise ValueError
        end = yield m.group(1).decode(), m.end()
        i = _WS.match(data, end).end()
        c = data[i:i + 1]
        if c == b"}":
            return i + 1
        if c != b",":
            raise ValueError
        i = _WS.match(data, i + 1).end()


def _walk(gen):
    """Drive :func:`_members`: yields (key, start); the caller's answer is the value's end."""
    try:
        key, start = next(gen)
        while True:
            end = yield key, start
            key, start = gen.send(end)
    except StopIteration as stop:
        return stop.value


def _numbers(values) -> np.ndarray | None:
    """A JSON array of numbers as float64 (None for anything else: nulls, strings, nesting).

    numpy reads a list of Python ints and floats to the nearest float64 of each, as
    pydantic's ``float`` does (a ``true`` among numbers is 1.0 for both).
    """
    if type(values) is not list:
        return None
    try:
        a = np.array(values)
    except (ValueError, TypeError, OverflowError):
        return None
    if a.ndim != 1 or a.dtype.kind not in "fiu":
        return None
    return a.astype(float, copy=False)


def _sensor(data: bytes, i: int, model: type[_ThreeAxes]):
    """A sensor's times and (n, 3) axes from its object at ``i``, each array parsed alone
    (its Python floats freed before the next); and where the object ends. None unless
    :class:`_ThreeAxes` would accept it as it is."""
    arrays: dict[str, np.ndarray] = {}
    gen = _walk(_members(data, i))
    try:
        key, start = next(gen)
        while True:
            if key not in _AXES or key in arrays or data[start:start + 1] != b"[":
                return None
            stop = data.find(b"]", start) + 1  # an array of numbers holds no other "]"
            if stop == 0:
                return None
            a = _numbers(orjson.loads(memoryview(data)[start:stop]))
            if a is None or not np.all(np.isfinite(a)):
                return None
            arrays[key] = a
            del a
            key, start = gen.send(stop)
    except StopIteration as done:
        end = done.value
    if len(arrays) != len(_AXES):
        return None
    t = arrays.pop("t")
    if t.size < 2 or any(a.size != t.size for a in arrays.values()):
        return None
    if model.increasing and np.any(np.diff(t) <= 0):
        return None
    xyz = np.empty((t.size, 3))
    for j, axis in enumerate(_AXES[1:]):
        xyz[:, j] = arrays.pop(axis)
    return (t, xyz), end


def read_plain(data: bytes) -> NativeJson | None:
    """The trip in a body that is plainly valid, None for any other (then validate it with
    :class:`NativeTrip`, whose answer may be the same trip or an error).

    The body is read member by member (every piece parsed by orjson): the sensors'
    arrays one at a time into numpy, the rest into the pydantic models. Raises
    RecordingError for what the engine refuses.
    """
    if not data.isascii():  # the offsets are those of the bytes (keys are ASCII anyway)
        return None
    sensors: dict[str, object] = {}
    rest: dict[str, object] = {}
    try:
        gen = _walk(_members(data, _WS.match(data).end()))
        key, start = next(gen)
        while True:
            if key not in _BODY_KEYS or key in sensors or key in rest:
                return None
            if key in _SENSORS and data[start:start + 1] == b"{":
                read = _sensor(data, start, _SENSORS[key])
                if read is None:
                    return None
                sensors[key], end = read
            else:
                end = _value_end(data, start)
                if end < 0:
                    return None
                rest[key] = orjson.loads(memoryview(data)[start:end])
            key, start = gen.send(end)
    except StopIteration as done:
        end = done.value
    except (ValueError, orjson.JSONDecodeError):  # JSONDecodeError is a ValueError
        return None
    if end is None or _WS.match(data, end).end() != len(data) or "accelerometer" not in sensors:
        return None
    if rest.pop("gyroscope", None) is not None:
        return None  # a gyroscope neither an object nor null (left out)
    try:
        body = _NativeRest.model_validate(rest)
    except ValidationError:
        return None
    return NativeJson(body.client_trip_id, body.vehicle,
                      _recording(sensors["accelerometer"], body.location,
                                 sensors.get("gyroscope"), body.vehicle))


def to_recording(trip: NativeTrip) -> Recording:
    """Turn a validated upload into the engine's :class:`Recording` (raises RecordingError)."""
    acc, gyro = trip.accelerometer, trip.gyroscope
    return _recording(
        (acc.t, np.column_stack((acc.x, acc.y, acc.z))),
        trip.location,
        None if gyro is None else (gyro.t, np.column_stack((gyro.x, gyro.y, gyro.z))),
        trip.vehicle,
    )


def _recording(acc, loc: NativeLocation, gyro, vehicle: NativeVehicle | None) -> Recording:
    v = vehicle or NativeVehicle()
    return make_recording(
        t=acc[0],
        xyz=acc[1],
        gps_t=loc.t,
        lat=loc.lat,
        lon=loc.lon,
        speed=loc.speed,
        accuracy=loc.accuracy,
        bearing=loc.bearing,
        speed_accuracy=loc.speed_accuracy,
        bearing_accuracy=loc.bearing_accuracy,
        gyroscope_t=None if gyro is None else gyro[0],
        gyroscope_xyz=None if gyro is None else gyro[1],
        vehicle=VehicleHints(
            wheelbase_m=v.wheelbase_m,
            natural_frequency_hz=v.natural_frequency_hz,
            damping_ratio=v.damping_ratio,
        ),
    )


def from_recording(rec: Recording, *, client_trip_id: str, vehicle_id: str | None = None) -> dict:
    """The project's JSON for a :class:`Recording` (what a phone client uploads)."""
    acc, gps = rec.accelerometer, rec.gps

    def nullable(a):
        return [None if not math.isfinite(x) else round(float(x), 3) for x in a]

    body: dict = {
        "client_trip_id": client_trip_id,
        "accelerometer": {
            "t": [round(float(x), 4) for x in acc.t],
            "x": [round(float(x), 5) for x in acc.xyz[:, 0]],
            "y": [round(float(x), 5) for x in acc.xyz[:, 1]],
            "z": [round(float(x), 5) for x in acc.xyz[:, 2]],
        },
        "location": {
            "t": [round(float(x), 3) for x in gps.t],
            "lat": [round(float(x), 8) for x in gps.lat],
            "lon": [round(float(x), 8) for x in gps.lon],
            "speed": nullable(gps.speed),
            "accuracy": nullable(gps.accuracy),
        },
    }
    for name in ("bearing", *NativeLocation.CLAIMS):
        if getattr(gps, name) is not None:
            body["location"][name] = nullable(getattr(gps, name))
    if rec.gyroscope is not None:
        gyro = rec.gyroscope
        body["gyroscope"] = {
            "t": [round(float(x), 4) for x in gyro.t],
            **{
                axis: [round(float(x), 6) for x in gyro.xyz[:, j]]
                for j, axis in enumerate("xyz")
            },
        }
    vehicle = {}
    if vehicle_id is not None:
        vehicle["id"] = vehicle_id
    if rec.vehicle.wheelbase_m is not None:
        vehicle["wheelbase_m"] = rec.vehicle.wheelbase_m
    if vehicle:
        body["vehicle"] = vehicle
    return body
