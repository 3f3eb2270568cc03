"""What every importer returns, and the one error every importer raises."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from app.engine.recording import Recording, RecordingError, VehicleHints, make_recording

#: Standard gravity (m/s^2), used to convert values given in g (CGPM 1901; ISO 80000-3).
STANDARD_GRAVITY = 9.80665


@dataclass(frozen=True)
class StreamSettings:
    """How the importers tell what an app's stream holds and which stream to use.

    Attributes
    ----------
    max_gap_s : float
        Samples further apart than this leave a gap: a stream does not cover it,
        and gravity is not interpolated across it. The apps start and stop their
        sensors one by one and a sensor can pause; 2 s is 200 samples at 100 Hz,
        far more than any jitter, and short enough not to invent minutes of gravity.
    with_gravity_min_mps2 : float
        A stream of acceleration whose median magnitude is at least this includes
        gravity. Measured on the real phyphox export of a six-minute city drive on
        a rough road that the test suite reads (the ``real_city_drive`` fixture of
        ``tests/conftest.py``): median 9.87 m/s^2 with gravity, 1.15 m/s^2 without
        (95th percentile 3.1); 5 lies between them.
    in_g_min, in_g_max : float
        A stream whose median magnitude lies between these is in g, not m/s^2:
        gravity is 1 in g and 9.81 in m/s^2, and a drive moves the median of
        either by well under half of it (the same export: 8.3 to 11.5 m/s^2, 5th
        to 95th percentile).
    startup_slack_s : float
        A candidate stream still counts as covering the trip when it covers this
        much less of it than the best one: sensors started by the same button
        begin a fraction of a second apart (0.15 s between the accelerometer and
        the linear accelerometer of the real phyphox export).
    coverage_tolerance : float
        ... or this fraction of the trip, whichever is more (a stream that misses
        more than 1 % of the trip, 6 s of ten minutes, has a gap or stopped early).
    same_rate_tolerance : float
        Rates within this fraction of each other are the same nominal rate (the
        same export: 99.60 Hz and 99.43 Hz for two streams of the same 100 Hz);
        between streams of the same rate the one that needs least done to it wins.
    """

    max_gap_s: float = 2.0
    with_gravity_min_mps2: float = 5.0
    in_g_min: float = 0.5
    in_g_max: float = 1.5
    startup_slack_s: float = 1.0
    coverage_tolerance: float = 0.01
    same_rate_tolerance: float = 0.05


#: The settings the importers use.
STREAMS = StreamSettings()


class UploadError(Exception):
    """An upload pavetrace cannot use; the message is one sentence for a person.

    Attributes
    ----------
    status_code : int
        The HTTP status a web service should answer with: 415 (not a kind of file
        pavetrace reads), 413 (too large, or expands to too much), 422 (a kind
        pavetrace reads, but something in it is wrong).
    field : str or None
        The part of the upload that is wrong (a file inside a zip and its column,
        ``"location"``, ``"accelerometer.t"``...), when one applies.
    """

    def __init__(self, message: str, *, status_code: int = 422, field: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.status_code = status_code
        self.field = field

    def __repr__(self) -> str:
        return (
            f"UploadError({self.message!r}, status_code={self.status_code}, field={self.field!r})"
        )


@dataclass(frozen=True)
class ImportedTrip:
    """One upload turned into the engine's :class:`~app.engine.Recording`.

    Attributes
    ----------
    recording : Recording
        SI units, gravity included, the Android axis convention (a phone lying
        flat at rest reads +9.81 m/s^2 on z), Unix seconds; the gyroscope, when
        the upload has one, in rad/s about the same axes (right-handed), and the
        GPS bearing in degrees clockwise from north (NaN where not known).
    source : str
        ``"pavetrace-json"``, ``"sensorlogger-csv-zip"``, ``"sensorlogger-csv-folder"``,
        ``"sensorlogger-json"``, ``"phyphox-zip"`` or ``"phyphox-folder"``.
    notes : tuple of str
        Sentences for a person: which files and columns were used, the platform,
        conversions made, whether the start time had to be assumed.
    start_time_known : bool
        False when the file only had times relative to its start and the upload's
        time was taken as the start.
    client_trip_id, vehicle_id, wheelbase_m
        What the upload itself says about them (only the project's own JSON
        carries them; None otherwise).
    """

    recording: Recording
    source: str
    notes: tuple[str, ...]
    start_time_known: bool
    client_trip_id: str | None = None
    vehicle_id: str | None = None
    wheelbase_m: float | None = None


def build_recording(
    *,
    t: np.ndarray,
    xyz: np.ndarray,
    gravity: np.ndarray | None,
    gps_t: np.ndarray,
    lat: np.ndarray,
    lon: np.ndarray,
    speed: np.ndarray,
    accuracy: np.ndarray,
    vehicle: VehicleHints | None,
    bearing: np.ndarray | None = None,
    gyroscope: tuple[np.ndarray, np.ndarray] | None = None,
    speed_accuracy: np.ndarray | None = None,
    bearing_accuracy: np.ndarray | None = None,
) -> Recording:
    """``make_recording``, with its :class:`RecordingError` turned into ``UploadError(422)``.

    ``gyroscope`` is ``(t, xyz)`` in Unix seconds and rad/s, or None.
    """
    try:
        return make_recording(
            t=t,
            xyz=xyz,
            gravity=gravity,
            gps_t=gps_t,
            lat=lat,
            lon=lon,
            speed=speed,
            accuracy=accuracy,
            bearing=bearing,
            speed_accuracy=speed_accuracy,
            bearing_accuracy=bearing_accuracy,
            gyroscope_t=None if gyroscope is None else gyroscope[0],
            gyroscope_xyz=None if gyroscope is None else gyroscope[1],
            vehicle=vehicle,
        )
    except RecordingError as exc:
        raise UploadError(str(exc), status_code=422, field=exc.field) from None


def clean_series(
    t: np.ndarray, *columns: np.ndarray, prefer: np.ndarray | None = None
) -> tuple[np.ndarray, tuple[np.ndarray, ...], int]:
    """Sort samples by time and keep one sample per time.

    Phone apps sometimes write a sample twice or slightly out of order (buffered
    sensor events). Of the rows that share a time, the one with the smallest
    ``prefer`` is kept (a GPS fix's claimed accuracy: a network fall-back written
    under the time of the GPS fix beside it must not replace it), the first one in
    the file where ``prefer`` is not given or ties (NaN counts as the largest).
    Returns the times, the columns in the same order, and how many samples were
    dropped.

    Examples
    --------
    >>> t, (acc,), dropped = clean_series(np.array([2.0, 1.0, 2.0]), np.array([65.0, 5.0, 4.0]),
    ...                                   prefer=np.array([65.0, 5.0, 4.0]))
    >>> t.tolist(), acc.tolist(), dropped
    ([1.0, 2.0], [5.0, 4.0], 1)
    """
    rank = np.zeros(t.size) if prefer is None else np.where(np.isnan(prefer), np.inf, prefer)
    order = np.lexsort((np.arange(t.size), rank, t))
    t = t[order]
    keep = np.ones(t.size, dtype=bool)
    if t.size > 1:
        keep[1:] = np.diff(t) > 0
    dropped = int(t.size - keep.sum())
    return t[keep], tuple(c[order][keep] for c in columns), dropped


def resample_onto(t_src: np.ndarray, values: np.ndarray, t_dst: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``(n, k)`` values onto other times, held constant past the ends."""
    return np.column_stack([np.interp(t_dst, t_src, values[:, j]) for j in range(values.shape[1])])


def unknown_to_nan(values: np.ndarray) -> np.ndarray:
    """Negative values mean "not known" in Sensor Logger and phyphox: make them NaN."""
    out = np.array(values, dtype=float, copy=True)
    out[~np.isfinite(out) | (out < 0)] = np.nan
    return out


def bearing_or_nan(values: np.ndarray) -> np.ndarray:
    """A bearing in degrees clockwise from north, 0 to 360; anything else is not known (NaN).

    Both apps write -1 for a bearing the phone did not have; 360 is north (0).
    """
    out = np.array(values, dtype=float, copy=True)
    out[~np.isfinite(out) | (out < 0) | (out > 360)] = np.nan
    return np.where(out == 360.0, 0.0, out)


class Fixes(NamedTuple):
    """The GPS fixes of an export, sorted by time, unknown values NaN."""

    t: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    speed: np.ndarray
    accuracy: np.ndarray
    bearing: np.ndarray
    notes: list[str]
    speed_accuracy: np.ndarray
    bearing_accuracy: np.ndarray


def gps_fixes(
    t: np.ndarray,
    lat: np.ndarray,
    lon: np.ndarray,
    speed: np.ndarray,
    accuracy: np.ndarray,
    bearing: np.ndarray | None = None,
    *,
    where: str,
    speed_accuracy: np.ndarray | None = None,
    bearing_accuracy: np.ndarray | None = None,
) -> Fixes:
    """Keep the rows that are a GPS fix; reject a recording whose GPS never has one.

    A fix is a row with a finite time, a latitude in -90..90 and a longitude in
    -180..180 that is not exactly (0, 0) (what a phone writes before its first fix).
    Negative speeds and accuracies (of the position, the speed and the bearing), and
    bearings outside 0..360, are not known (NaN); a column that is not given is not
    known throughout. Of two fixes at the same time the more accurate is kept.
    """
    notes: list[str] = []
    if t.size == 0:
        raise UploadError(
            f"The recording's GPS never has a fix: {where} has no rows.",
            status_code=422,
            field="location",
        )
    unknown = np.full(t.size, np.nan)
    bearing = unknown if bearing is None else bearing
    speed_accuracy = unknown if speed_accuracy is None else speed_accuracy
    bearing_accuracy = unknown if bearing_accuracy is None else bearing_accuracy
    ok = (
        np.isfinite(t)
        & np.isfinite(lat)
        & np.isfinite(lon)
        & (np.abs(lat) <= 90)
        & (np.abs(lon) <= 180)
        & ~((lat == 0) & (lon == 0))
    )
    if not ok.any():
        raise UploadError(
            f"The recording's GPS never has a fix: {where} has {t.size} rows, "
            "none with a position.",
            status_code=422,
            field="location",
        )
    if not ok.all():
        notes.append(
            f"{int((~ok).sum())} of the {t.size} rows of {where} had no position and were left out."
        )
    accuracy = unknown_to_nan(accuracy[ok])
    t, (lat, lon, speed, accuracy, bearing, speed_accuracy, bearing_accuracy), dropped = (
        clean_series(
            t[ok],
            lat[ok],
            lon[ok],
            unknown_to_nan(speed[ok]),
            accuracy,
            bearing_or_nan(bearing[ok]),
            unknown_to_nan(speed_accuracy[ok]),
            unknown_to_nan(bearing_accuracy[ok]),
            prefer=accuracy,
        )
    )
    if dropped:
        notes.append(
            f"{dropped} GPS fixes in {where} repeated another's time; the more accurate was kept."
        )
    return Fixes(t, lat, lon, speed, accuracy, bearing, notes, speed_accuracy, bearing_accuracy)


#: How far (s) the nearest gravity sample may be from an accelerometer sample.
MAX_GRAVITY_GAP_S = STREAMS.max_gap_s


def gravity_covers(t_acc: np.ndarray, t_grav: np.ndarray) -> np.ndarray:
    """Which accelerometer samples have a gravity sample within :data:`MAX_GRAVITY_GAP_S`.

    The apps start and stop their sensors one by one, and a sensor can pause;
    interpolating gravity across minutes without a sample would invent it.
    """
    if t_grav.size == 0:
        return np.zeros(t_acc.size, dtype=bool)
    i = np.clip(np.searchsorted(t_grav, t_acc), 1, t_grav.size - 1) if t_grav.size > 1 else None
    if i is None:
        nearest = np.abs(t_acc - t_grav[0])
    else:
        nearest = np.minimum(np.abs(t_acc - t_grav[i - 1]), np.abs(t_acc - t_grav[i]))
    return nearest <= MAX_GRAVITY_GAP_S


def median_magnitude(xyz: np.ndarray) -> float:
    """The median length of ``(n, 3)`` vectors (0 for none)."""
    return float(np.median(np.linalg.norm(xyz, axis=1))) if xyz.size else 0.0


def in_g(xyz: np.ndarray) -> bool:
    """True when a stream that holds gravity is in g rather than m/s^2 (by its median magnitude)."""
    return STREAMS.in_g_min < median_magnitude(xyz) < STREAMS.in_g_max


@dataclass(frozen=True)
class Coverage:
    """How much of a time span a stream covers, and at what rate.

    Attributes
    ----------
    covered_s : float
        Seconds of the span between consecutive samples no more than
        :attr:`StreamSettings.max_gap_s` apart.
    rate_hz : float
        Samples per second over the covered time (0 when it covers nothing).
    fraction : float
        ``covered_s`` over the span's length.
    """

    covered_s: float
    rate_hz: float
    fraction: float


def coverage(t: np.ndarray, start: float, end: float) -> Coverage:
    """How much of ``[start, end]`` the sorted sample times ``t`` cover, and their rate.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.concatenate([np.arange(0, 10, 0.01), np.arange(20, 30, 0.01)])
    >>> c = coverage(t, 0.0, 30.0)
    >>> round(c.covered_s, 2), round(c.rate_hz), round(c.fraction, 3)
    (19.98, 100, 0.666)
    """
    inside = t[(t >= start) & (t <= end)]
    span = max(float(end - start), 0.0)
    if inside.size < 2 or span <= 0:
        return Coverage(0.0, 0.0, 0.0)
    d = np.diff(inside)
    run = d <= STREAMS.max_gap_s
    covered = float(d[run].sum())
    rate = float(run.sum()) / covered if covered > 0 else 0.0
    return Coverage(covered, rate, covered / span)
