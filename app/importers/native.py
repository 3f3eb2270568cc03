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
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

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


def to_recording(trip: NativeTrip) -> Recording:
    """Turn a validated upload into the engine's :class:`Recording` (raises RecordingError)."""
    acc, loc, gyro = trip.accelerometer, trip.location, trip.gyroscope
    v = trip.vehicle or NativeVehicle()
    return make_recording(
        t=acc.t,
        xyz=np.column_stack((acc.x, acc.y, acc.z)),
        gps_t=loc.t,
        lat=loc.lat,
        lon=loc.lon,
        speed=loc.speed,
        accuracy=loc.accuracy,
        bearing=loc.bearing,
        speed_accuracy=loc.speed_accuracy,
        bearing_accuracy=loc.bearing_accuracy,
        gyroscope_t=None if gyro is None else gyro.t,
        gyroscope_xyz=None if gyro is None else np.column_stack((gyro.x, gyro.y, gyro.z)),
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
