"""The engine's input: one phone recording, validated.

A :class:`Recording` holds what a phone measured during one trip, in SI units and
in the phone's own frame, with gravity included. Every importer (the project's own
JSON, Sensor Logger, phyphox) produces one, and everything after the import is
the same for every source.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: The lowest accelerometer rate the engine accepts (samples per second).
MIN_SAMPLE_RATE_HZ = 40.0
#: The shortest recording the engine accepts (seconds).
MIN_DURATION_S = 5.0
#: The longest recording the engine accepts (seconds).
MAX_DURATION_S = 4 * 3600.0


class RecordingError(ValueError):
    """A recording the engine cannot process; the message is one sentence for a person.

    ``field`` names the part of the recording that is wrong (for example
    ``"accelerometer.t"``), so that a web service can point at it.
    """

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.field = field


@dataclass(frozen=True, eq=False)
class Accelerometer:
    """Accelerometer samples in the phone's frame, m/s^2, gravity included.

    Attributes
    ----------
    t : (n,) float array
        Sample times in seconds (Unix time or from the start), increasing.
    xyz : (n, 3) float array
        Acceleration along the phone's x, y and z axes.
    gravity : (n, 3) float array or None
        The phone's own estimate of gravity at each sample (a "gravity sensor"),
        when the source has one; otherwise gravity is found by low-pass filtering.
    """

    t: np.ndarray
    xyz: np.ndarray
    gravity: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class Gyroscope:
    """Gyroscope samples in the phone's frame: rotation rate (rad/s) about the
    phone's x, y and z axes, right-handed, at times ``t`` (s, the accelerometer's
    clock). Its own rate and times need not match the accelerometer's."""

    t: np.ndarray
    xyz: np.ndarray


@dataclass(frozen=True, eq=False)
class Gps:
    """GPS fixes: time (s), latitude and longitude (degrees), speed (m/s),
    horizontal accuracy (m) and bearing (degrees clockwise from north, the
    direction of travel); unknown speed, accuracy or bearing is NaN.

    ``speed_accuracy`` (m/s) and ``bearing_accuracy`` (degrees) are the phone's own
    one-sigma claims for its speed and bearing (Android's ``speedAccuracy`` and
    ``bearingAccuracy``, iOS's ``speedAccuracy`` and ``courseAccuracy``), NaN or
    None where not known.

    Speed is the receiver's own (Doppler) speed where the phone reports one;
    ``None``, NaN or a negative value in a source means it was not known.
    """

    t: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    speed: np.ndarray
    accuracy: np.ndarray
    bearing: np.ndarray | None = None
    speed_accuracy: np.ndarray | None = None
    bearing_accuracy: np.ndarray | None = None


@dataclass(frozen=True)
class VehicleHints:
    """What is known of the vehicle before this recording (all optional)."""

    wheelbase_m: float | None = None
    natural_frequency_hz: float | None = None
    damping_ratio: float | None = None


@dataclass(frozen=True, eq=False)
class Recording:
    """One trip as the phone saw it."""

    accelerometer: Accelerometer
    gps: Gps
    vehicle: VehicleHints = field(default_factory=VehicleHints)
    #: the phone's gyroscope, when the source recorded one
    gyroscope: Gyroscope | None = None

    @property
    def duration_s(self) -> float:
        t = self.accelerometer.t
        return float(t[-1] - t[0]) if t.size else 0.0


def _array(values, name: str, ndim: int = 1) -> np.ndarray:
    try:
        a = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise RecordingError(f"{name} must hold numbers only.", name) from None
    if a.ndim != ndim:
        raise RecordingError(f"{name} must be a {ndim}-dimensional array, not {a.ndim}.", name)
    return a


def make_recording(
    *,
    t,
    xyz,
    gps_t,
    lat,
    lon,
    speed=None,
    accuracy=None,
    gravity=None,
    bearing=None,
    gyroscope_t=None,
    gyroscope_xyz=None,
    vehicle: VehicleHints | None = None,
    speed_accuracy=None,
    bearing_accuracy=None,
) -> Recording:
    """Build a :class:`Recording` from array-likes and check it.

    ``speed``, ``accuracy``, ``bearing``, ``speed_accuracy`` and ``bearing_accuracy``
    may be None or hold NaN (None entries are read as NaN); the gyroscope is given by
    ``gyroscope_t`` and ``gyroscope_xyz`` together, or not at all.
    Raises :class:`RecordingError` naming the first thing that is wrong.
    """
    t = _array(t, "accelerometer.t")
    xyz = _array(xyz, "accelerometer.xyz", 2)
    gps_t = _array(gps_t, "location.t")
    lat = _array(lat, "location.lat")
    lon = _array(lon, "location.lon")
    n_fix = gps_t.size

    def optional(values, name):
        if values is None:
            return np.full(n_fix, np.nan)
        a = np.array([np.nan if v is None else v for v in values], dtype=float) if isinstance(
            values, list
        ) else _array(values, name)
        return a

    speed = optional(speed, "location.speed")
    accuracy = optional(accuracy, "location.accuracy")
    bearing = None if bearing is None else optional(bearing, "location.bearing")
    speed_accuracy = (None if speed_accuracy is None
                      else optional(speed_accuracy, "location.speed_accuracy"))
    bearing_accuracy = (None if bearing_accuracy is None
                        else optional(bearing_accuracy, "location.bearing_accuracy"))
    grav = None if gravity is None else _array(gravity, "accelerometer.gravity", 2)
    if (gyroscope_t is None) != (gyroscope_xyz is None):
        raise RecordingError(
            "gyroscope needs both its times and its three axes.", "gyroscope"
        )
    gyro = None
    if gyroscope_t is not None:
        gyro = Gyroscope(
            _array(gyroscope_t, "gyroscope.t"), _array(gyroscope_xyz, "gyroscope.xyz", 2)
        )
    rec = Recording(
        Accelerometer(t, xyz, grav),
        Gps(gps_t, lat, lon, speed, accuracy, bearing, speed_accuracy, bearing_accuracy),
        vehicle or VehicleHints(),
        gyro,
    )
    validate(rec)
    return rec


def validate(rec: Recording) -> None:
    """Raise :class:`RecordingError` if the recording cannot be processed."""
    acc, gps = rec.accelerometer, rec.gps
    t, xyz = acc.t, acc.xyz
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise RecordingError("accelerometer must have three axes x, y and z.", "accelerometer")
    if t.shape[0] != xyz.shape[0]:
        raise RecordingError(
            f"accelerometer.t has {t.shape[0]} samples but the axes have {xyz.shape[0]}.",
            "accelerometer",
        )
    if acc.gravity is not None and acc.gravity.shape != xyz.shape:
        raise RecordingError(
            "accelerometer.gravity must have one row of three values per sample.",
            "accelerometer.gravity",
        )
    if t.size < 2:
        raise RecordingError(
            "The recording has fewer than two accelerometer samples.", "accelerometer.t"
        )
    for name, a in (("accelerometer.t", t), ("accelerometer.xyz", xyz)):
        if not np.all(np.isfinite(a)):
            raise RecordingError(f"{name} holds NaN or infinite values.", name)
    if acc.gravity is not None and not np.all(np.isfinite(acc.gravity)):
        raise RecordingError(
            "accelerometer.gravity holds NaN or infinite values.", "accelerometer.gravity"
        )
    if np.any(np.diff(t) <= 0):
        i = int(np.argmax(np.diff(t) <= 0))
        raise RecordingError(
            f"accelerometer.t goes backwards or repeats at sample {i + 1}.", "accelerometer.t"
        )
    duration = float(t[-1] - t[0])
    if duration < MIN_DURATION_S:
        raise RecordingError(
            f"The recording is too short: {duration:.1f} s, "
            f"at least {MIN_DURATION_S:.0f} s are needed.",
            "accelerometer.t",
        )
    if duration > MAX_DURATION_S:
        raise RecordingError(
            f"The recording is too long: {duration / 3600:.1f} h, at most 4 h are accepted.",
            "accelerometer.t",
        )
    rate = (t.size - 1) / duration
    if rate < MIN_SAMPLE_RATE_HZ:
        raise RecordingError(
            f"The accelerometer runs at {rate:.1f} samples per second; at least "
            f"{MIN_SAMPLE_RATE_HZ:.0f} are needed.",
            "accelerometer.t",
        )
    n = gps.t.size
    for name, a in (("location.lat", gps.lat), ("location.lon", gps.lon),
                    ("location.speed", gps.speed), ("location.accuracy", gps.accuracy)):
        if a.shape != (n,):
            raise RecordingError(
                f"{name} has {a.size} values but location.t has {n}.", name
            )
    if n == 0:
        raise RecordingError("The recording has no GPS fix.", "location")
    for name, a in (("location.t", gps.t), ("location.lat", gps.lat), ("location.lon", gps.lon)):
        if not np.all(np.isfinite(a)):
            raise RecordingError(f"{name} holds NaN or infinite values.", name)
    if gps.bearing is not None and gps.bearing.shape != (n,):
        raise RecordingError(
            f"location.bearing has {gps.bearing.size} values but location.t has {n}.",
            "location.bearing",
        )
    if gps.bearing is not None and np.any(np.isinf(gps.bearing)):
        raise RecordingError("location.bearing holds infinite values.", "location.bearing")
    claims = [(name, a) for name, a in (("location.speed_accuracy", gps.speed_accuracy),
                                        ("location.bearing_accuracy", gps.bearing_accuracy))
              if a is not None]
    for name, a in claims:
        if a.shape != (n,):
            raise RecordingError(f"{name} has {a.size} values but location.t has {n}.", name)
    for name, a in (("location.speed", gps.speed), ("location.accuracy", gps.accuracy),
                    *claims):
        if np.any(np.isinf(a)):
            raise RecordingError(f"{name} holds infinite values.", name)
        if np.any(a[np.isfinite(a)] < 0):
            raise RecordingError(f"{name} holds negative values.", name)
    if np.any(np.diff(gps.t) <= 0):
        raise RecordingError("location.t goes backwards or repeats.", "location.t")
    if np.any(np.abs(gps.lat) > 90):
        raise RecordingError("location.lat holds a latitude outside -90..90.", "location.lat")
    if np.any(np.abs(gps.lon) > 180):
        raise RecordingError("location.lon holds a longitude outside -180..180.", "location.lon")
    overlap = min(t[-1], gps.t[-1]) - max(t[0], gps.t[0])
    if n < 2 or overlap <= 0:
        raise RecordingError(
            "The GPS has fewer than two fixes during the accelerometer recording.", "location"
        )
    _validate_gyroscope(rec.gyroscope)
    if rec.vehicle.wheelbase_m is not None and not 1.0 <= rec.vehicle.wheelbase_m <= 8.0:
        raise RecordingError(
            "vehicle.wheelbase_m must lie between 1 and 8 m.", "vehicle.wheelbase_m"
        )


def _validate_gyroscope(gyro: Gyroscope | None) -> None:
    if gyro is None:
        return
    if gyro.xyz.ndim != 2 or gyro.xyz.shape[1] != 3:
        raise RecordingError("gyroscope must have three axes x, y and z.", "gyroscope")
    if gyro.t.shape[0] != gyro.xyz.shape[0]:
        raise RecordingError(
            f"gyroscope.t has {gyro.t.shape[0]} samples but the axes have {gyro.xyz.shape[0]}.",
            "gyroscope",
        )
    for name, a in (("gyroscope.t", gyro.t), ("gyroscope.xyz", gyro.xyz)):
        if not np.all(np.isfinite(a)):
            raise RecordingError(f"{name} holds NaN or infinite values.", name)
    if np.any(np.diff(gyro.t) <= 0):
        raise RecordingError("gyroscope.t goes backwards or repeats.", "gyroscope.t")
