"""Vertical acceleration from a phone at any orientation, on a uniform time grid.

The phone's three axes are rotated arbitrarily with respect to the car. Gravity
gives the vertical, and gravity's direction in the phone's frame is constant for
as long as the phone rests where it was put: the car's body pitches and rolls by
a degree or two at most. What makes the *measured* direction swing is the car's
own acceleration: in a turn or under braking (2 to 4 m/s^2) the specific force
tilts by 10 to 25 degrees, and a bump's jolt swings it for a moment. A low-pass
of the acceleration follows those tilts and leaks the car's horizontal
acceleration into the vertical; this module does not.

1. **The rest.** The acceleration is averaged over short blocks; gravity's
   direction is the robust mean of the block directions (a Tukey biweight on
   the angle, started from the component-wise median) over a long window of
   the same resting orientation. Turns, braking and jolts are a minority of any
   such window and fall outside the biweight's cut-off; where the car's own
   acceleration is known (from the GPS), its moments are left out altogether.
2. **Moves.** A move is a lasting change of the rest: wherever the mean
   direction over a few seconds before differs from the one after, the robust
   rests of the windows on each side are compared, and only a difference of
   more than ``OrientationSettings.min_move_deg`` is a candidate. Where the
   recording has a gyroscope, the phone's rotation across the candidate must
   also carry the rest before onto the rest after: a car rotates about the
   vertical (yaw, which leaves gravity's direction in the phone's frame
   unchanged) and pitches or rolls by a degree or two, while a hand turns the
   phone about horizontal axes by tens of degrees. A turn, a braking or a jolt
   returns to the same rest and never cuts. The search is a binary
   segmentation: the strongest confirmed move splits the stretch and each side
   is searched again.
3. **The vertical.** Between moves, the vertical is the rest tracked by the
   same robust mean over a longer window (road grades change it slowly); with
   a gyroscope it is carried by the phone's rotation through the body's roll
   and pitch in turns and braking (a complementary filter, run forwards and
   backwards, drawn back to the rest). The vertical acceleration is the
   projection of the acceleration on it minus its slowly varying magnitude
   (|g| plus the sensor's bias), so a phone whose calibration is off by
   0.1 m/s^2 does not drift. A phone's gravity sensor
   (Android's fused gravity), where the recording has one, is used in place of
   the accelerometer's directions when its rest agrees with the
   accelerometer's, and is left out when it does not.

The samples of a move's transition (timed by the gyroscope where there is one)
are flagged ``unreliable``, with a guard; the engine cuts the recording there as
at a pause.

References
----------
Tukey's biweight: Beaton, A. E. and Tukey, J. W. (1974), "The fitting of power
series, meaning polynomials, illustrated on band-spectroscopic data",
Technometrics 16(2), 147-185. Binary segmentation: Scott, A. J. and Knott, M.
(1974), "A cluster analysis method for grouping means in the analysis of
variance", Biometrics 30(3), 507-512. Gravity's direction propagated by the
gyroscope's rotation: Titterton, D. H. and Weston, J. L. (2004), *Strapdown
Inertial Navigation Technology*, 2nd ed., IET, section 3.6. The method as the
engine uses it: docs/method.md, "Orientation".
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage, signal
from scipy.spatial.transform import Rotation

#: A pause longer than this (s) between two samples splits a recording into parts.
MAX_GAP_S = 0.2


@dataclass(frozen=True)
class OrientationSettings:
    """Every tuned number of the orientation step, with its source.

    "The real export" is ``phyphox-city-drive-bad-road.zip`` (see the tests'
    ``real_city_drive`` fixture): six minutes of city driving on a rough road,
    the phone in one place throughout; the margins quoted were measured on it
    with these settings (tests/engine/test_orientation.py).
    """

    #: Length of the blocks whose mean acceleration gives one direction (s): short
    #: against a move (about 1 s) and long against the road's vibration (body
    #: modes 1 to 2 Hz, half a period to a period).
    block_s: float = 0.25
    #: Tukey biweight cut-off on a block's angle from the rest (degrees). The real
    #: export's 0.25 s blocks lie 3.5 degrees from its rest (median; quartiles 2.0
    #: and 7.4, turns included); a car accelerating at 1.4 m/s^2 or more tilts them
    #: by more than this, so turns and braking carry no weight in a rest.
    biweight_deg: float = 8.0
    #: Biweight iterations after the component-wise median: a fourth would move the
    #: real export's 20 s rests by 0.3 degrees at most, far under ``min_move_deg``.
    biweight_iterations: int = 3
    #: The window on each side of a candidate whose robust mean is its rest (s): as
    #: long as a city turn or braking is (5 to 10 s) at least twice over, so that
    #: they stay a minority of it; a new orientation that lasts this long is a rest.
    rest_window_s: float = 20.0
    #: Seconds of blocks within the biweight's cut-off that a rest needs. On 32
    #: simulated city drives (8 seeds, a phone in a holder, on the dashboard, on
    #: the floor and in a pocket, half with a 30 degree move), 4 s let a rest
    #: squeezed between a move and a corner make one false move; 8 s did not.
    min_rest_s: float = 8.0
    #: Seconds left out on either side of a candidate's time before the rests:
    #: a hand's move of a phone in a holder takes about a second.
    gap_s: float = 1.5
    #: The windows of the quick screen for candidates (s, each side): the mean
    #: direction over this long before and after every block.
    screen_window_s: float = 3.0
    #: A block is a candidate where the screen's means differ by more than this
    #: (degrees); lower than ``min_move_deg`` because plain means smear a move.
    screen_deg: float = 5.0
    #: A change of the rest smaller than this (degrees) is no move. Turns and
    #: braking on the real export change the 20 s rests by 4.6 degrees at most (31
    #: candidates);
    #: a phone knocked by less than this in its holder is followed by the rest's
    #: track instead (a 10 degree error in the vertical loses 1.5 % of it).
    min_move_deg: float = 10.0
    #: With a gyroscope, a move must be carried out by the phone's rotation: the
    #: rest before, rotated by the gyroscope's integral across the transition,
    #: must lie nearer the rest after than this share of the rests' angle. Any 5 s
    #: of the real export turn the phone about horizontal axes by 1.1 degrees
    #: (median), 5.8 at most (the body's pitch and roll, and yaw about a rest a
    #: little off the vertical).
    gyro_explained: float = 0.5
    #: Without a gyroscope, a change of the rest that the specific force's
    #: magnitude explains is the car's own sustained acceleration (a long curve
    #: or ramp: |f| = g / cos(tilt)), not a move: when the tilts implied by the
    #: two rests' magnitudes over gravity's (the median of the part's) add up to
    #: at least this share of the rests' angle. A phone's per-axis scale errors
    #: (1 %) change |g| between orientations by up to 0.1 m/s^2, a tilt of 8
    #: degrees: a move of 16 degrees or more is never taken for the car's.
    magnitude_explained: float = 0.5
    #: With a gyroscope, the vertical between moves follows the phone's rotation
    #: about the rest's track (the body's roll and pitch in turns and braking, a
    #: degree or two, which would leak a_h sin(roll) into the vertical): a
    #: complementary filter run forwards and backwards (a constant gyroscope
    #: bias cancels between the two) that returns to the rest with this time
    #: constant (s). On the tests' drive with a body roll of 0.6 degrees per
    #: m/s^2, the error in 3 m/s^2 turns falls from 0.097 to 0.034 m/s^2 rms
    #: with 10 s (0.032 with 30 s, which strays farther on the real export).
    gyro_time_constant_s: float = 10.0
    #: Seconds added on either side of a transition for the gyroscope's integral
    #: (a move's start and end are found from noisy directions).
    gyro_margin_s: float = 1.0
    #: A transition extends from the move's change point as long as the smoothed
    #: direction lies farther than this share of the rests' angle from the rest
    #: on its side (a third: more than half way there is already "at rest").
    transition_share: float = 1.0 / 3.0
    #: Smoothing of the directions that find a transition (s).
    transition_smoothing_s: float = 1.0
    #: A transition is searched for at most this far (s) on either side of its
    #: change point (a person fiddling with a holder).
    max_transition_s: float = 10.0
    #: Seconds flagged on either side of a transition: half the smoothing of the
    #: directions that find it blurs its ends.
    guard_s: float = 0.5
    #: The car's horizontal acceleration (from the GPS) above which a block is left
    #: out of every rest (m/s^2): a tilt of 5.8 degrees.
    car_acceleration_limit_mps2: float = 1.0
    #: Seconds added around such moments: the GPS's speed and heading lag the car
    #: by about a fix (1 s).
    car_acceleration_guard_s: float = 1.0
    #: The window of the rest's track that the vertical is projected on (s, centred)
    #: and the step between its points (s). Longer than any turn or braking several
    #: times over; a road's grade changes over tens of seconds.
    track_window_s: float = 60.0
    track_step_s: float = 5.0
    #: Cut-off of the low-pass that finds gravity's magnitude plus the sensor's
    #: bias (Hz): far below any road feature's frequencies (a 4 m hump crossed at
    #: 2 m/s lasts 2 s), so that removing it removes none of the road.
    magnitude_cutoff_hz: float = 0.02
    #: The gravity sensor is used when its rest and the accelerometer's agree
    #: within this (degrees): a 0.15 m/s^2 horizontal bias tilts the
    #: accelerometer's by 0.9 degrees; a sensor 3 degrees off is not the phone's.
    gravity_sensor_tolerance_deg: float = 3.0


@dataclass(frozen=True)
class Move:
    """A lasting change of the phone's resting orientation in the car.

    Attributes
    ----------
    t : float
        The move's time (s, the recording's clock): the change point between the rests.
    start, end : float
        The first and last samples flagged around it (s): its transition and a guard.
    angle_deg : float
        The angle between gravity's direction at rest before and after (degrees).
    gyro_deg : float or None
        The phone's rotation about horizontal axes that the gyroscope saw across
        the transition (degrees); None without a gyroscope.
    reason : str
        What was found, in words (for the trip's diagnostics).
    """

    t: float
    start: float
    end: float
    angle_deg: float
    gyro_deg: float | None
    reason: str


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
        Samples around a move of the phone (its transition and a guard).
    tilt_deg : float
        Median angle between the phone's z axis and the vertical (for diagnostics).
    moves : tuple of Move
        The moves, in time order; each flags the samples from its ``start`` to its
        ``end``.
    source : str
        What gave gravity's direction ("accelerometer" or "gravity sensor").
    """

    t0: float
    fs: float
    acc: np.ndarray
    unreliable: np.ndarray
    tilt_deg: float
    moves: tuple[Move, ...] = ()
    source: str = "accelerometer"

    @property
    def t(self) -> np.ndarray:
        t = np.arange(self.acc.size, dtype=float)
        t /= self.fs
        t += self.t0  # t0 + i / fs, in one array
        return t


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


def _unit(g: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(g, axis=-1, keepdims=True)
    return g / np.maximum(norm, 1e-12)


def _angle_deg(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Angle between unit vectors (degrees), rows against rows or against one vector."""
    return np.degrees(np.arccos(np.clip(np.sum(u * v, axis=-1), -1.0, 1.0)))


def robust_direction(
    d: np.ndarray, weight: np.ndarray | None = None, settings: OrientationSettings | None = None
) -> tuple[np.ndarray, float]:
    """Gravity's direction at rest from many unit directions: a Tukey biweight on the angle.

    Parameters
    ----------
    d : (k, 3) array
        Unit directions (one per block).
    weight : (k,) array, optional
        Prior weights (0 leaves a block out); all ones by default.
    settings : OrientationSettings, optional

    Returns
    -------
    direction : (3,) array
        The robust mean direction (unit vector); NaN when no block has weight.
    support : float
        The blocks (times their prior weights) within the cut-off of it: the number
        consistent with it.

    Examples
    --------
    Thirty blocks straight up and ten tilted by 20 degrees (a turn):

    >>> up = np.tile([0.0, 0.0, 1.0], (30, 1))
    >>> turn = np.tile([np.sin(np.radians(20)), 0.0, np.cos(np.radians(20))], (10, 1))
    >>> u, support = robust_direction(np.vstack([up, turn]))
    >>> np.round(u, 6).tolist(), round(support)
    ([0.0, 0.0, 1.0], 30)
    """
    s = settings or OrientationSettings()
    w0 = np.ones(d.shape[0]) if weight is None else np.asarray(weight, float)
    use = w0 > 0
    if not use.any():
        return np.full(3, np.nan), 0.0
    est = _unit(np.median(d[use], axis=0))
    for _ in range(s.biweight_iterations):
        r = _angle_deg(d, est) / s.biweight_deg
        w = w0 * np.where(r < 1.0, (1.0 - r**2) ** 2, 0.0)
        if w.sum() <= 1e-9:
            break
        est = _unit(w @ d)
    return est, float(np.sum(w0 * (_angle_deg(d, est) < s.biweight_deg)))


@dataclass(frozen=True, eq=False)
class _Gyro:
    """The gyroscope inside one part, its bias (median over the part) removed."""

    t: np.ndarray
    w: np.ndarray

    def rotation(self, ta: float, tb: float) -> Rotation | None:
        """The phone's rotation from ``ta`` to ``tb`` (body frame, composed in time
        order), or None when the gyroscope does not cover that time."""
        if ta < self.t[0] or tb > self.t[-1]:
            return None
        i0 = max(int(np.searchsorted(self.t, ta)) - 1, 0)
        i1 = min(int(np.searchsorted(self.t, tb)) + 1, self.t.size)
        tt, ww = self.t[i0:i1], self.w[i0:i1]
        if tt.size < 2:
            return None
        dt = np.diff(np.clip(tt, ta, tb))
        rots = Rotation.from_rotvec(0.5 * (ww[1:] + ww[:-1]) * dt[:, None])
        # a tree of products keeps the time order: (r0 r1)(r2 r3)...
        while len(rots) > 1:
            if len(rots) % 2:
                rots = Rotation.concatenate([rots, Rotation.identity()])
            rots = rots[0::2] * rots[1::2]
        return rots[0]


    def increments(self, times: np.ndarray) -> np.ndarray:
        """The rotation vectors (rad, phone frame) between consecutive ``times``, from the
        rate's running integral; zero where the gyroscope does not cover them."""
        dt = np.diff(self.t)
        c = np.vstack([np.zeros((1, 3)),
                       np.cumsum(0.5 * (self.w[1:] + self.w[:-1]) * dt[:, None], axis=0)])
        at = np.column_stack([np.interp(times, self.t, c[:, j]) for j in range(3)])
        phi = np.diff(at, axis=0)
        inside = (times[:-1] >= self.t[0]) & (times[1:] <= self.t[-1])
        phi[~inside] = 0.0
        return phi


def _follow_gyro(rest: np.ndarray, phi: np.ndarray, alpha: float) -> np.ndarray:
    """Gravity's direction at each block: the rest ``rest`` (k, 3) carried by the phone's
    rotation ``phi`` (k - 1, 3) between blocks and drawn back to the rest by ``alpha``
    per block, forwards and backwards, averaged.

    A rotation by ``phi`` turns a fixed vector, seen in the phone's frame, by
    ``-phi x g`` (first order, exact for a car's yaw about gravity itself).
    """
    k = rest.shape[0]
    r, p = rest.tolist(), phi.tolist()
    keep = 1.0 - alpha
    out = np.empty((2, k, 3))
    for sign, order in ((1.0, range(k - 1)), (-1.0, range(k - 2, -1, -1))):
        gx, gy, gz = r[0] if sign > 0 else r[-1]
        i_first = 0 if sign > 0 else k - 1
        out[int(sign < 0), i_first] = (gx, gy, gz)
        for i in order:
            px, py, pz = p[i]
            cx, cy, cz = py * gz - pz * gy, pz * gx - px * gz, px * gy - py * gx
            j = i + 1 if sign > 0 else i
            ux, uy, uz = r[j]
            gx = keep * (gx - sign * cx) + alpha * ux
            gy = keep * (gy - sign * cy) + alpha * uy
            gz = keep * (gz - sign * cz) + alpha * uz
            norm = (gx * gx + gy * gy + gz * gz) ** 0.5
            gx, gy, gz = gx / norm, gy / norm, gz / norm
            out[int(sign < 0), j] = (gx, gy, gz)
    return _unit(out[0] + out[1])


def _carry(start: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """A fixed direction, seen in the phone's frame, carried by the phone's rotation ``phi``
    (k - 1, 3) from ``start``: (k, 3), first order in each step and renormalised."""
    out = np.empty((phi.shape[0] + 1, 3))
    g = np.asarray(start, float)
    out[0] = g
    for i, step in enumerate(phi):
        g = g - np.cross(step, g)
        g = g / np.linalg.norm(g)
        out[i + 1] = g
    return out


def _as_gyro(gyroscope, t_first: float, t_last: float) -> _Gyro | None:
    if gyroscope is None:
        return None
    if isinstance(gyroscope, tuple):
        gt, gw = gyroscope
    else:
        gt, gw = gyroscope.t, gyroscope.xyz
    gt = np.asarray(gt, float)
    gw = np.asarray(gw, float)
    keep = (gt >= t_first - 1.0) & (gt <= t_last + 1.0) & np.all(np.isfinite(gw), axis=1)
    if keep.sum() < 8:
        return None
    gt, gw = gt[keep], gw[keep]
    return _Gyro(gt, gw - np.median(gw, axis=0))


def _car_weights(car_acceleration, tb: np.ndarray, s: OrientationSettings, block_s: float):
    """1 for blocks where the car's own horizontal acceleration is under the limit, 0 where
    it is over (dilated by the guard); 1 where it is not known."""
    w = np.ones(tb.size)
    if car_acceleration is None:
        return w
    tc, along, across = (np.asarray(x, float) for x in car_acceleration)
    mag = np.hypot(along, across)
    ok = np.isfinite(mag) & np.isfinite(tc)
    if ok.sum() < 2:
        return w
    over = np.interp(tb, tc[ok], (mag[ok] > s.car_acceleration_limit_mps2).astype(float),
                     left=0.0, right=0.0) > 0
    guard = int(round(s.car_acceleration_guard_s / block_s))
    if over.any() and guard > 0:
        over = ndimage.binary_dilation(over, iterations=guard)
    w[over] = 0.0
    return w


class _MoveFinder:
    """Binary segmentation of the block directions into rests (see the module's notes)."""

    def __init__(self, d, w, magnitude, tb, block_s, gyro, s: OrientationSettings):
        self.d, self.w, self.tb, self.gyro, self.s = d, w, tb, gyro, s
        self.magnitude = magnitude
        # gravity's magnitude as this accelerometer reads it (its bias and scale included)
        self.g_ref = float(np.median(magnitude))
        self.block_s = block_s
        m = d.shape[0]
        self.gap = max(1, int(round(s.gap_s / block_s)))
        self.rest = max(2, int(round(s.rest_window_s / block_s)))
        smooth = max(1, int(round(s.transition_smoothing_s / block_s)))
        self.smooth = _unit(ndimage.uniform_filter1d(d * w[:, None], smooth, axis=0,
                                                     mode="nearest") + 1e-12 * d)
        # the quick screen: plain weighted means over a few seconds on each side
        win = max(1, int(round(s.screen_window_s / block_s)))
        c = np.vstack([np.zeros((1, 3)), np.cumsum(d * w[:, None], axis=0)])
        k = np.arange(m + 1)

        def window(lo, hi):
            return c[np.clip(hi, 0, m)] - c[np.clip(lo, 0, m)]

        before = window(k - self.gap - win, k - self.gap)
        after = window(k + self.gap, k + self.gap + win)
        ok = (np.linalg.norm(before, axis=1) > 0) & (np.linalg.norm(after, axis=1) > 0)
        screen = np.where(ok, _angle_deg(_unit(before), _unit(after)), 0.0)
        cands = []
        for a0, a1 in _runs(screen > s.screen_deg):
            cands.append((float(screen[a0:a1].max()), a0 + int(np.argmax(screen[a0:a1]))))
        self.candidates = [k for _, k in sorted(cands, reverse=True)]
        self.rejected: list[tuple[float, float, str]] = []

    def find(self, lo: int, hi: int) -> list[tuple[int, int, Move]]:
        """Moves within blocks [lo, hi), in time order, as (first block, end block, Move)."""
        for k in self.candidates:
            if not lo + self.gap <= k <= hi - self.gap:
                continue
            found = self._check(k, lo, hi)
            if found is not None:
                return self.find(lo, found[0]) + [found] + self.find(found[1], hi)
        return []

    def _check(self, k: int, lo: int, hi: int):
        s, d, w = self.s, self.d, self.w
        b0, b1 = max(lo, k - self.gap - self.rest), k - self.gap
        a0, a1 = k + self.gap, min(hi, k + self.gap + self.rest)
        rb, sb = robust_direction(d[b0:b1], w[b0:b1], s)
        ra, sa = robust_direction(d[a0:a1], w[a0:a1], s)
        t = float(self.tb[k])
        if min(sb, sa) * self.block_s < s.min_rest_s:
            self.rejected.append((t, float("nan"), "too little rest on one side"))
            return None
        angle = float(_angle_deg(rb, ra))
        if angle < s.min_move_deg:
            self.rejected.append((t, angle, "the same rest on both sides"))
            return None

        # the change point: the split that best gives the blocks before to rb, after to ra
        c0, c1 = max(lo, k - self.gap - self.rest), min(hi, k + self.gap + self.rest)
        cost_b = np.minimum(_angle_deg(d[c0:c1], rb), angle) * w[c0:c1]
        cost_a = np.minimum(_angle_deg(d[c0:c1], ra), angle) * w[c0:c1]
        total = np.concatenate(([0.0], np.cumsum(cost_b))) + (
            cost_a.sum() - np.concatenate(([0.0], np.cumsum(cost_a))))
        split = c0 + int(np.argmin(total))

        # the transition: as long as the smoothed direction is at neither rest
        tol = s.transition_share * angle
        reach = int(round(s.max_transition_s / self.block_s))
        k0 = split
        while k0 > max(lo, split - reach) and _angle_deg(self.smooth[k0 - 1], rb) > tol:
            k0 -= 1
        k1 = split
        while k1 < min(hi, split + reach) and _angle_deg(self.smooth[k1], ra) > tol:
            k1 += 1
        t_start = float(self.tb[k0] - 0.5 * self.block_s)
        t_end = float(self.tb[min(max(k1 - 1, k0), self.tb.size - 1)] + 0.5 * self.block_s)
        t_move = float(self.tb[split] - 0.5 * self.block_s) if split < self.tb.size else t_end

        gyro_deg = None
        rest_text = (f"resting orientation changed by {angle:.0f} degrees "
                     f"({sb * self.block_s:.0f} s of rest before, {sa * self.block_s:.0f} s after)")
        if self.gyro is not None:
            rot = self.gyro.rotation(t_start - s.gyro_margin_s, t_end + s.gyro_margin_s)
            if rot is not None:
                predicted = rot.inv().apply(rb)
                gyro_deg = float(_angle_deg(rb, predicted))
                if float(_angle_deg(predicted, ra)) > (1.0 - s.gyro_explained) * angle:
                    self.rejected.append((t, angle, f"the gyroscope saw only {gyro_deg:.0f} "
                                          "degrees of rotation about horizontal axes"))
                    return None
                rest_text += (f"; the gyroscope saw {gyro_deg:.0f} degrees of rotation about "
                              "horizontal axes")
                # the gyroscope times the transition better than the directions, which a
                # turn or braking during the move tilts too
                g0 = max(lo, k0 - int(round(s.gyro_margin_s / self.block_s)))
                g1 = min(hi, k1 + int(round(s.gyro_margin_s / self.block_s)))
                if g1 - g0 >= 2:
                    carried = _carry(rb, self.gyro.increments(self.tb[g0:g1]))
                    gone = _angle_deg(carried, rb) > tol
                    coming = _angle_deg(carried, carried[-1]) > tol
                    moving = np.flatnonzero(gone & coming)
                    if moving.size:
                        k0, k1 = g0 + int(moving[0]), g0 + int(moving[-1]) + 1
                        past = np.flatnonzero(_angle_deg(carried, rb)
                                              >= _angle_deg(carried, carried[-1]))
                        split = g0 + int(past[0]) if past.size else split
                        t_start = float(self.tb[k0] - 0.5 * self.block_s)
                        t_end = float(self.tb[k1 - 1] + 0.5 * self.block_s)
                        t_move = float(self.tb[split] - 0.5 * self.block_s)
            else:
                rest_text += "; the gyroscope does not cover it"
        if gyro_deg is None:
            # each side's tilt that its magnitude over gravity's implies (braking before
            # and accelerating after tilt the two rests apart, each by its own share)
            mb = self._rest_magnitude(b0, b1, rb)
            ma = self._rest_magnitude(a0, a1, ra)
            implied = sum(float(np.degrees(np.arccos(min(1.0, self.g_ref / x))))
                          for x in (mb, ma) if np.isfinite(x))
            if implied >= s.magnitude_explained * angle:
                self.rejected.append((t, angle, f"the specific force was {mb - self.g_ref:+.2f} "
                                      f"and {ma - self.g_ref:+.2f} m/s^2 off gravity's on either "
                                      "side: the car's own acceleration"))
                return None
        return k0, k1, Move(t_move, t_start, t_end, angle, gyro_deg, "phone moved: " + rest_text)


    def _rest_magnitude(self, i0: int, i1: int, rest: np.ndarray) -> float:
        """Median magnitude of the blocks of [i0, i1) that belong to ``rest``."""
        near = (_angle_deg(self.d[i0:i1], rest) < self.s.biweight_deg) & (self.w[i0:i1] > 0)
        return float(np.median(self.magnitude[i0:i1][near])) if near.any() else float("nan")


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    labels, _ = ndimage.label(mask)
    return [(sl[0].start, sl[0].stop) for sl in ndimage.find_objects(labels)]


def _track(d, w, centres_idx, s: OrientationSettings, block_s: float, n: int) -> np.ndarray:
    """Gravity's direction at rest, tracked over blocks [0, n) of one stretch: the robust
    mean over a centred window every ``track_step_s``; (len(centres_idx), 3)."""
    half = max(1, int(round(0.5 * s.track_window_s / block_s)))
    out = np.full((len(centres_idx), 3), np.nan)
    for i, c in enumerate(centres_idx):
        lo, hi = max(0, c - half), min(n, c + half + 1)
        u, support = robust_direction(d[lo:hi], w[lo:hi], s)
        if support > 0:
            out[i] = u
    good = np.all(np.isfinite(out), axis=1)
    if not good.any():  # the car accelerated all along: the rest of all its blocks
        return np.tile(robust_direction(d, None, s)[0], (len(centres_idx), 1))
    # a window wholly of the car's own acceleration takes the rest on either side of it
    at = np.asarray(centres_idx, float)
    return _unit(np.column_stack([np.interp(at, at[good], out[good, j]) for j in range(3)]))


def vertical_acceleration(
    t: np.ndarray,
    xyz: np.ndarray,
    gravity: np.ndarray | None = None,
    *,
    fs: float | None = None,
    gyroscope=None,
    car_acceleration: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    settings: OrientationSettings = OrientationSettings(),  # noqa: B008 (frozen)
) -> VerticalSignal:
    """Vertical acceleration of one part of a recording (no pause over 0.2 s).

    Parameters
    ----------
    t : (n,) array
        Sample times (s), increasing.
    xyz : (n, 3) array
        Acceleration in the phone's frame (m/s^2), gravity included.
    gravity : (n, 3) array, optional
        The phone's gravity sensor at the same times; its directions are used
        when their rest agrees with the accelerometer's.
    fs : float, optional
        Rate to resample to; the median rate by default.
    gyroscope : Gyroscope or (t, xyz) tuple, optional
        The phone's rotation rate (rad/s, phone frame, the accelerometer's clock,
        its own times); only the samples within this part are used. Confirms
        moves (see the module's notes).
    car_acceleration : (t, along, across) tuple of arrays, optional
        The car's own horizontal acceleration (m/s^2, along and across the
        direction of travel, on any time grid; NaN where not known), for example
        from the GPS's speed and heading. Its moments over
        ``settings.car_acceleration_limit_mps2`` are left out of every rest.
    settings : OrientationSettings

    Returns
    -------
    VerticalSignal

    Examples
    --------
    A phone lying tilted at rest, shaken up and down at 1 Hz:

    >>> t = np.arange(0, 20, 0.01)
    >>> up = np.array([0.0, np.sin(0.5), np.cos(0.5)])
    >>> a = (9.81 + 0.3 * np.sin(2 * np.pi * t))[:, None] * up
    >>> v = vertical_acceleration(t, a)
    >>> bool(np.abs(v.acc[500:1500] - 0.3 * np.sin(2 * np.pi * t[500:1500])).max() < 0.02)
    True

    The same phone in a car that turns for 5 s at 3 m/s^2 (across the phone's x
    axis): the vertical stays right, and nothing is cut.

    >>> turn = 3.0 * np.clip(np.minimum(t - 8, 13 - t), 0, 1)[:, None] * [1.0, 0.0, 0.0]
    >>> v = vertical_acceleration(t, a + turn)
    >>> bool(np.abs(v.acc[500:1500] - 0.3 * np.sin(2 * np.pi * t[500:1500])).max() < 0.02)
    True
    >>> v.moves, bool(v.unreliable.any())
    ((), False)
    """
    s = settings
    fs = nominal_rate(t) if fs is None else float(fs)
    t0, a = resample_uniform(t, xyz, fs)
    n = a.shape[0]
    if n < 8:
        return VerticalSignal(t0, fs, np.zeros(n), np.ones(n, bool), float("nan"))
    step = max(1, int(round(s.block_s * fs)))
    m = max(1, n // step)
    block_s = step / fs
    edge = m * step  # samples past the last whole block belong to it

    def blocks(x):
        out = x[:edge].reshape(m, step, 3).mean(axis=1)
        if n > edge:
            out[-1] = x[(m - 1) * step:].mean(axis=0)
        return out

    mean = blocks(a)
    magnitude = np.linalg.norm(mean, axis=1)
    d = _unit(mean)
    source = "accelerometer"
    if gravity is not None:
        g_dir = _unit(blocks(resample_uniform(t, np.asarray(gravity, float), fs)[1]))
        u_acc, _ = robust_direction(d, None, s)
        u_grav, _ = robust_direction(g_dir, None, s)
        if _angle_deg(u_acc, u_grav) <= s.gravity_sensor_tolerance_deg:
            d, source = g_dir, "gravity sensor"
    tb = t0 + ((np.arange(m) + 0.5) * step - 0.5) / fs
    w = _car_weights(car_acceleration, tb, s, block_s)
    gyro = _as_gyro(gyroscope, t0, t0 + (n - 1) / fs)

    finder = _MoveFinder(d, w, magnitude, tb, block_s, gyro, s)
    found = finder.find(0, m)

    # the flagged samples: each move's transition and its guard
    unreliable = np.zeros(n, bool)
    guard = int(round(s.guard_s * fs))
    moves = []
    for k0, k1, move in found:
        i0 = max(0, k0 * step - guard)
        i1 = min(n, (k1 * step if k1 < m else n) + guard)
        unreliable[i0:i1] = True
        moves.append(replace(move, start=t0 + i0 / fs, end=t0 + (i1 - 1) / fs))

    # the vertical on each stretch between moves: the projection on the rest's track
    acc = np.zeros(n)
    tilt = []
    track_step = max(1, int(round(s.track_step_s / block_s)))
    for i0, i1 in _runs(~unreliable):
        if i1 - i0 < 8:
            unreliable[i0:i1] = True
            continue
        j0, j1 = -(-i0 // step), min(m, i1 // step)  # the blocks wholly inside
        if j1 <= j0:
            u = np.tile(_unit(a[i0:i1].mean(axis=0)), (i1 - i0, 1))
        else:
            nb = j1 - j0
            centres = list(range(0, nb, track_step))
            if centres[-1] != nb - 1:
                centres.append(nb - 1)
            track = _track(d[j0:j1], w[j0:j1], centres, s, block_s, nb)
            pos = (np.asarray(centres) + j0 + 0.5) * step - 0.5
            if gyro is not None and nb >= 2:
                # the rest at every block, carried by the gyroscope's rotation
                every = (np.arange(j0, j1) + 0.5) * step - 0.5
                track = _follow_gyro(
                    _unit(np.column_stack([np.interp(every, pos, track[:, j]) for j in range(3)])),
                    gyro.increments(tb[j0:j1]), block_s / s.gyro_time_constant_s)
                pos = every
            idx = np.arange(i0, i1)
            u = _unit(np.column_stack([np.interp(idx, pos, track[:, j]) for j in range(3)]))
        proj = np.einsum("ij,ij->i", a[i0:i1], u)
        acc[i0:i1] = proj - _lowpass(proj, fs, s.magnitude_cutoff_hz)
        tilt.append(np.degrees(np.arccos(np.clip(u[:, 2], -1.0, 1.0))))
    tilt_deg = float(np.median(np.concatenate(tilt))) if tilt else float("nan")
    return VerticalSignal(t0, fs, acc, unreliable, tilt_deg, tuple(moves), source)
