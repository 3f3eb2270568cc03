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
over, or moved to another holder), the samples are flagged and gravity's
direction is found afresh on each side of the move, so the slow low-pass never
smears one orientation into the other; the engine cuts the recording there as
at a pause.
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
    """Zero-phase second-order Butterworth low-pass with Gustafsson's initial
    conditions, whose edges settle far faster than padding's at low cut-offs.

    A cut-off far below the sample rate is applied at a lower rate (block means
    of the signal, at least 40 times the cut-off) and interpolated back: the
    same result to within the block mean's own, negligible, attenuation.
    """
    step = int(fs // max(40.0 * cutoff_hz, 1e-9))
    n = x.shape[0]
    if step >= 4 and n // step >= 16:
        m = n // step
        coarse = x[: m * step].reshape(m, step, *x.shape[1:]).mean(axis=1)
        b, a = signal.butter(2, cutoff_hz, fs=fs / step)
        low = signal.filtfilt(b, a, coarse, axis=0, method="gust")
        centres = (np.arange(m) + 0.5) * step - 0.5
        idx = np.arange(n)
        if low.ndim == 1:
            return np.interp(idx, centres, low)
        return np.column_stack([np.interp(idx, centres, low[:, j]) for j in range(low.shape[1])])
    b, a = signal.butter(2, cutoff_hz, fs=fs)
    return signal.filtfilt(b, a, x, axis=0, method="gust")


def vertical_acceleration(
    t: np.ndarray,
    xyz: np.ndarray,
    gravity: np.ndarray | None = None,
    *,
    fs: float | None = None,
    gravity_cutoff_hz: float = 0.25,
    magnitude_cutoff_hz: float = 0.02,
    turn_rate_deg_s: float = 25.0,
    guard_s: float = 0.5,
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
        A turn of gravity's direction (smoothed over 1 Hz) faster than this
        marks the phone as moving; a car entering a bend at 0.3 g tilts it by
        under 10 degrees per second, a hand moving the phone by far more.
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
    n = a.shape[0]
    g_sensor = None if gravity is None else resample_uniform(t, gravity, fs)[1]
    if n < 8:
        return VerticalSignal(t0, fs, np.zeros(n), np.ones(n, bool), float("nan"))

    # 1. where the phone was moved: a quick turn of the (lightly smoothed) vertical
    quick = _unit(_lowpass(a if g_sensor is None else g_sensor, fs, min(1.0, 0.4 * fs)))
    lag = max(1, int(round(0.25 * fs)))
    cosang = np.clip(np.einsum("ij,ij->i", quick[lag:], quick[:-lag]), -1.0, 1.0)
    rate = np.zeros(n)
    rate[lag:] = np.degrees(np.arccos(cosang)) * fs / lag
    moving = rate > turn_rate_deg_s
    if moving.any():
        guard = int(round(guard_s * fs))
        moving = np.convolve(moving.astype(float), np.ones(2 * guard + 1), mode="same") > 0

    # 2. on each stretch where it stayed put, the vertical and the projection on it
    acc = np.zeros(n)
    tilt = []
    edges = np.flatnonzero(np.diff(np.concatenate(([1], moving.astype(int), [1]))))
    for i0, i1 in zip(edges[::2], edges[1::2], strict=True):
        if i1 - i0 < 8:
            moving[i0:i1] = True
            continue
        if g_sensor is not None:
            # the gravity sensor is already low-passed by the phone; smooth only lightly
            u = _unit(_lowpass(g_sensor[i0:i1], fs, min(2.0, 0.4 * fs)))
        else:
            u = _unit(_lowpass(a[i0:i1], fs, gravity_cutoff_hz))
        proj = np.einsum("ij,ij->i", a[i0:i1], u)
        # gravity's magnitude (plus the sensor's bias) is the projection's slow part
        acc[i0:i1] = proj - _lowpass(proj, fs, magnitude_cutoff_hz)
        tilt.append(np.degrees(np.median(np.arccos(np.clip(u[:, 2], -1.0, 1.0)))))
    return VerticalSignal(t0, fs, acc, moving, float(np.median(tilt)) if tilt else float("nan"))


def _unit(g: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(g, axis=1)
    norm[norm < 1e-6] = 1e-6
    return g / norm[:, None]
