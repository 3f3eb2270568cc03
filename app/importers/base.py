"""What every importer returns, and the one error every importer raises."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.engine.recording import Recording, RecordingError, VehicleHints, make_recording

#: Standard gravity (m/s^2), used to convert values given in g (CGPM 1901; ISO 80000-3).
STANDARD_GRAVITY = 9.80665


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
        flat at rest reads +9.81 m/s^2 on z), Unix seconds.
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
) -> Recording:
    """``make_recording``, with its :class:`RecordingError` turned into ``UploadError(422)``."""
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
            vehicle=vehicle,
        )
    except RecordingError as exc:
        raise UploadError(str(exc), status_code=422, field=exc.field) from None


def clean_series(
    t: np.ndarray, *columns: np.ndarray
) -> tuple[np.ndarray, tuple[np.ndarray, ...], int]:
    """Sort samples by time and drop repeated times (the first one is kept).

    Phone apps sometimes write a sample twice or slightly out of order (buffered
    sensor events). Returns the times, the columns in the same order, and how many
    samples were dropped.
    """
    order = np.argsort(t, kind="stable")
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


def gps_fixes(
    t: np.ndarray,
    lat: np.ndarray,
    lon: np.ndarray,
    speed: np.ndarray,
    accuracy: np.ndarray,
    *,
    where: str,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """Keep the rows that are a GPS fix; reject a recording whose GPS never has one.

    A fix is a row with a finite time, a latitude in -90..90 and a longitude in
    -180..180 that is not exactly (0, 0) (what a phone writes before its first fix).
    """
    notes: list[str] = []
    if t.size == 0:
        raise UploadError(
            f"The recording's GPS never has a fix: {where} has no rows.",
            status_code=422,
            field="location",
        )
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
    t, (lat, lon, speed, accuracy), dropped = clean_series(
        t[ok], lat[ok], lon[ok], unknown_to_nan(speed[ok]), unknown_to_nan(accuracy[ok])
    )
    if dropped:
        notes.append(f"{dropped} repeated GPS fixes in {where} were left out.")
    return t, lat, lon, speed, accuracy, notes


#: How far (s) the nearest gravity sample may be from an accelerometer sample.
MAX_GRAVITY_GAP_S = 2.0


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
