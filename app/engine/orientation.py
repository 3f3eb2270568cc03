"""Vertical acceleration from a phone at any orientation, on a uniform time grid.

The phone's three axes are rotated arbitrarily with respect to the car, and the
phone may be moved during a trip. Gravity gives the vertical: its direction is
the phone's gravity sensor where the recording has one, otherwise the
low-passed acceleration vector (a car's body pitches by well under a degree,
so the low-passed vector points along gravity, tilted only by sustained
braking or accelerating). The vertical acceleration is the projection of the
acceleration on that direction minus its slowly varying magnitude (|g| plus
the sensor's bias), so a phone whose calibration is off by 0.1 m/s^2 does not
drift.

Where the gravity direction turns quickly (the phone was picked up, knocked
over, or moved to another holder), the projection is unreliable for a few
seconds: those samples are flagged, and the engine neither identifies the car
nor reports anomalies there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

#: A pause longer than this (s) between two samples splits a recording into parts.
MAX_GAP_S = 0.2


@dataclass(frozen=True, eq=False)
class VerticalSignal:
    """One part of a recording: vertical acceleration on a uniform grid.

    Attributes
    ----------
    t0 : float
        Time of the first sample (s, the recording's clock).
    fs : float
        Sample rate (Hz).
    acc : (n,) array
        Vertical acceleration (m/s^2, positive up, gravity removed).
    unreliable : (n,) bool array
        Samples where the phone's orientation was changing.
    tilt_deg : float
        Median angle between the phone's z axis and the vertical (for diagnostics).
    """

    t0: float
    fs: float
    acc: np.ndarray
    unreliable: np.ndarray
    tilt_deg: float

    @property
    def t(self) -> np.ndarray:
        return self.t0 + np.arange(self.acc.size) / self.fs


def split_parts(t: np.ndarray, max_gap_s: float = MAX_GAP_S) -> list[tuple[int, int]]:
    """Index ranges ``[i0, i1)`` of the stretches with no pause longer than ``max_gap_s``.

    Examples
    --------
    >>> split_parts(np.array([0.0, 0.01, 0.02, 0.5, 0.51]))
    [(0, 3), (3, 5)]
    """
    breaks = np.flatnonzero(np.diff(t) > max_gap_s) + 1
    edges = np.concatenate(([0], breaks, [t.size]))
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True)]


def nominal_rate(t: np.ndarray) -> float:
    """The uniform rate to resample to: the median sample rate, rounded to 1 Hz."""
    dt = np.median(np.diff(t))
    return float(max(1.0, np.round(1.0 / dt)))


def resample_uniform(t: np.ndarray, values: np.ndarray, fs: float) -> tuple[float, np.ndarray]:
    """Linear interpolation of ``values`` (n, ...) sampled at jittered times ``t``
    onto ``t[0] + k / fs``. Returns the first time and the resampled array."""
    n = int(np.floor((t[-1] - t[0]) * fs)) + 1
    grid = t[0] + np.arange(n) / fs
    if values.ndim == 1:
        return float(t[0]), np.interp(grid, t, values)
    out = np.empty((n, values.shape[1]))
    for j in range(values.shape[1]):
        out[:, j] = np.interp(grid, t, values[:, j])
    return float(t[0]), out


def _lowpass(x: np.ndarray, fs: float, cutoff_hz: float) -> np.ndarray:
    sos = signal.butter(2, cutoff_hz, fs=fs, output="sos")
    padlen = min(x.shape[0] - 1, int(3 * fs / cutoff_hz))
    return signal.sosfiltfilt(sos, x, axis=0, padlen=padlen)


def vertical_acceleration(
    t: np.ndarray,
    xyz: np.ndarray,
    gravity: np.ndarray | None = None,
    *,
    fs: float | None = None,
    gravity_cutoff_hz: float = 0.25,
    magnitude_cutoff_hz: float = 0.02,
    turn_rate_deg_s: float = 10.0,
    guard_s: float = 2.0,
) -> VerticalSignal:
    """Vertical acceleration of one part of a recording (no pause over 0.2 s).

    Parameters
    ----------
    t : (n,) array
        Sample times (s), increasing.
    xyz : (n, 3) array
        Acceleration in the phone's frame (m/s^2), gravity included.
    gravity : (n, 3) array, optional
        The phone's gravity sensor; its direction is used when given.
    fs : float, optional
        Rate to resample to; the median rate by default.
    gravity_cutoff_hz : float
        Cut-off of the low-pass that finds gravity's direction.
    magnitude_cutoff_hz : float
        Cut-off of the low-pass that finds gravity's magnitude plus the sensor's
        bias: far below any road feature's frequencies (a 4 m hump crossed at
        2 m/s lasts 2 s), so that removing it removes none of the road.
    turn_rate_deg_s : float
        A turn of gravity's direction faster than this marks the phone as moving.
    guard_s : float
        Seconds flagged on either side of such a turn.

    Returns
    -------
    VerticalSignal

    Examples
    --------
    A phone lying tilted at rest, then shaken up and down at 1 Hz:

    >>> t = np.arange(0, 20, 0.01)
    >>> up = np.array([0.0, np.sin(0.5), np.cos(0.5)])
    >>> a = (9.81 + 0.3 * np.sin(2 * np.pi * t))[:, None] * up
    >>> v = vertical_acceleration(t, a)
    >>> bool(np.abs(v.acc[500:1500] - 0.3 * np.sin(2 * np.pi * t[500:1500])).max() < 0.02)
    True
    """
    fs = nominal_rate(t) if fs is None else fs
    t0, a = resample_uniform(t, xyz, fs)
    if a.shape[0] < 8:
        return VerticalSignal(t0, fs, np.zeros(a.shape[0]), np.ones(a.shape[0], bool), float("nan"))
    if gravity is not None:
        _, g = resample_uniform(t, gravity, fs)
        # the gravity sensor is already low-passed by the phone; smooth only lightly
        g = _lowpass(g, fs, min(2.0, 0.4 * fs))
    else:
        g = _lowpass(a, fs, gravity_cutoff_hz)
    norm = np.linalg.norm(g, axis=1)
    norm[norm < 1e-6] = 1e-6
    u = g / norm[:, None]
    proj = np.einsum("ij,ij->i", a, u)
    # magnitude of gravity (plus the sensor's bias) as the projection's slow part
    slow = _lowpass(proj, fs, magnitude_cutoff_hz)
    acc = proj - slow

    # how fast the vertical turns in the phone's frame
    lag = max(1, int(round(0.25 * fs)))
    cosang = np.clip(np.einsum("ij,ij->i", u[lag:], u[:-lag]), -1.0, 1.0)
    rate = np.zeros(u.shape[0])
    rate[lag:] = np.degrees(np.arccos(cosang)) * fs / lag
    moving = rate > turn_rate_deg_s
    if moving.any():
        guard = int(round(guard_s * fs))
        kernel = np.ones(2 * guard + 1)
        moving = np.convolve(moving.astype(float), kernel, mode="same") > 0
    tilt = float(np.degrees(np.median(np.arccos(np.clip(u[:, 2], -1.0, 1.0)))))
    return VerticalSignal(t0, fs, acc, moving, tilt)
