"""Odometry: distance travelled and position from the GPS fixes that real phones give.

A phone's GPS is not a clean 1 Hz track. Real exports hold a first fix a
kilometre off (accuracy 200 to 2,800 m), network-location fall-backs (about
65 m, no speed) that jump hundreds of metres away and back, repeated and late
fixes, gaps, and even stretches where the receiver follows a false track for
tens of seconds while claiming 6 to 16 m. This module turns such fixes into a
distance and a position on a uniform time grid, and says where they cannot be
trusted (docs/method.md, "Odometry"):

1. **Screening.** Fixes without a position, late (out of order) and repeated
   fixes, coarse fixes (accuracy beyond :attr:`OdometrySettings.max_accuracy_m`)
   and network fall-backs (no Doppler speed, accuracy of a network location) are
   left out.
2. **Kalman filter.** A nearly-constant-velocity model over east/north position
   and velocity in a local tangent plane (white acceleration whose spectral
   density is set by how hard cars accelerate) fuses every remaining fix: its
   position with the noise its accuracy claims, its Doppler speed as a
   measurement of the velocity's magnitude (linearised about the predicted
   direction, an extended Kalman filter), or of the whole velocity where the
   phone also gives a bearing, and a standing car (speed near zero) as a zero
   velocity. A fix whose innovation fails a chi-square test on its Mahalanobis
   distance, or that implies an impossible speed, is left out.
3. **Track restarts and detours.** When several consecutive fixes with a speed
   agree with each other but not with the track, the receiver has settled
   somewhere else: the track restarts there (and the jump is reported). When,
   soon after, the fixes come back to the old track, the stretch between was a
   detour of the GPS, not of the car: its positions are left out.
4. **Rauch-Tung-Striebel smoother** over every stretch of the track, and cubic
   Hermite interpolation of the smoothed positions and velocities onto the grid
   (the smoothed mean of the white-acceleration model between two fixes).
5. **Distance** is the integral of the speed: the Doppler speed, smoothed by a
   random-walk Kalman filter and RTS smoother of its own. Doppler speed is far
   more precise from second to second than differences of positions, whose
   errors drift slowly, and it stays right where the positions jump; the
   positions carry the distance only where no Doppler speed is given.
6. **Trust.** Distance and position are untrusted before the first and after the
   last usable fix, across a gap with no usable fix longer than
   :attr:`OdometrySettings.max_gap_s`, across a track restart or detour, and
   where the smoothed position is more uncertain than
   :attr:`OdometrySettings.max_trusted_accuracy_m`.

References
----------
.. [1] R. E. Kalman, "A new approach to linear filtering and prediction
   problems", Journal of Basic Engineering 82 (1960) 35-45.
.. [2] H. E. Rauch, F. Tung and C. T. Striebel, "Maximum likelihood estimates of
   linear dynamic systems", AIAA Journal 3 (1965) 1445-1450.
.. [3] Y. Bar-Shalom, X. R. Li and T. Kirubarajan, "Estimation with Applications
   to Tracking and Navigation", Wiley 2001, chapter 5 (the extended Kalman
   filter, gating), chapter 6 (white-noise acceleration models).
.. [4] ISO 15622:2018, Intelligent transport systems - Adaptive cruise control
   systems: performance requirements and test procedures (limits of 2 m/s^2
   acceleration and 3.5 m/s^2 deceleration in ordinary driving).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import uniform_filter1d

from app.engine.recording import Gps

EARTH_RADIUS_M = 6_371_008.8
#: Below this speed (m/s) the car is taken as standing: nothing is measured.
STANDING_SPEED_MPS = 1.0

#: Why a fix was left out, in the order the warnings list them.
REJECTION_KINDS = ("first", "network", "jump", "coarse", "repeated", "late", "invalid")


def haversine_m(lat1, lon1, lat2, lon2) -> np.ndarray:
    """Great-circle distance (m) between points given in degrees."""
    p1, p2 = np.radians(lat1), np.radians(lat2)
    dp, dl = p2 - p1, np.radians(np.asarray(lon2) - np.asarray(lon1))
    h = np.sin(dp / 2) ** 2 + np.cos(p1) * np.cos(p2) * np.sin(dl / 2) ** 2
    return 2 * EARTH_RADIUS_M * np.arcsin(np.sqrt(np.clip(h, 0.0, 1.0)))


def distance_grid(total_m: float, spacing_m: float) -> np.ndarray:
    """The uniform grid ``0, dx, 2 dx, ...`` up to ``total_m``."""
    return np.arange(int(np.floor(total_m / spacing_m)) + 1) * spacing_m


@dataclass(frozen=True)
class OdometrySettings:
    """Every tuned number of the odometry, with its source.

    "The real export" is ``phyphox-city-drive-bad-road.zip`` (the project's real
    recordings, ``tests/conftest.py``), measured while this module was written.
    """

    #: rate of the output time grid (Hz)
    rate_hz: float = 10.0
    #: a fix's accuracy over its per-axis standard deviation: Android's accuracy
    #: is the radius of 68 % confidence, and for a circular normal error that
    #: radius is sqrt(-2 ln 0.32) = 1.51 standard deviations
    accuracy_sigma_ratio: float = 1.51
    #: the least per-axis position noise (m), for fixes that claim 0 m
    min_position_sigma_m: float = 1.0
    #: the accuracy (m) taken for a fix that gives none: the service's
    #: PAVETRACE_DEFAULT_ACCURACY_M (README, "Running the service")
    default_accuracy_m: float = 10.0
    #: fixes claiming a worse accuracy (m) are left out: first fixes and cell
    #: fixes claim 200 to 2,800 m (issue 7's real drives; the real export's first
    #: fix 2,017 m, its worst later ones 381 to 480 m) while its GPS fixes claim
    #: 4 to 64 m
    max_accuracy_m: float = 100.0
    #: a fix with no speed claiming at least this accuracy (m) is a network
    #: (Wi-Fi or cell) fall-back: 65 m on the real export, whose GPS fixes without
    #: a speed claim 24 to 32 m
    network_accuracy_m: float = 40.0
    #: Doppler speed noise (m/s): on the real export consecutive speeds at
    #: steady driving differ by a median 0.25 m/s per second, and phones often
    #: repeat a speed for a second or two
    speed_sigma_mps: float = 0.5
    #: bearing noise (degrees): on the real export the bearing differs from the
    #: course between positions by 1.1 degrees at the 68th percentile and 4.3 to
    #: 4.9 at the 90th (stale bearings in turns)
    bearing_sigma_deg: float = 5.0
    #: below this speed (m/s) a phone's bearing is not used (phones keep the last
    #: bearing, or none, when the car is slow)
    bearing_min_speed_mps: float = 2.0
    #: a Doppler speed under this (m/s) is a standing car: zero velocity, and no
    #: distance (phones report 0 to a few tenths of a m/s at rest)
    standstill_speed_mps: float = 0.5
    #: spectral density of the car's acceleration (m^2/s^3) in the white-noise
    #: acceleration model: an acceleration standard deviation of 2 m/s^2 over
    #: one second, between half and all of the 2 to 3.5 m/s^2 of ordinary
    #: driving (ISO 15622), as Bar-Shalom et al. (2001, chapter 6) advise; the real
    #: export's Doppler speed changes by at most 2.3 m/s per second at the 95th
    #: percentile and 3.6 at the 99th
    accel_psd_m2ps3: float = 4.0
    #: a fix's velocity starts this uncertain (m/s per axis) when its speed is
    #: unknown (covers road speeds up to about 110 km/h within one sigma)
    initial_speed_sigma_mps: float = 30.0
    #: the Doppler speed is used as the velocity's magnitude only once the
    #: predicted speed lies this many standard deviations above zero (the
    #: direction it is linearised about is known)
    direction_sigmas: float = 2.0
    #: chi-square gate of a position innovation (2 degrees of freedom, 99.9 %)
    position_gate_chi2: float = 13.82
    #: chi-square gate of a velocity innovation (2 degrees of freedom, 99.9 %)
    velocity_gate_chi2: float = 13.82
    #: chi-square gate of a speed innovation (1 degree of freedom, 99.9 %)
    speed_gate_chi2: float = 10.83
    #: no road car moves faster (m/s; 252 km/h): a fix implying more, beyond both
    #: fixes' accuracies, is left out
    max_speed_mps: float = 70.0
    #: the track restarts where this many consecutive fixes with a speed agree
    #: with each other but not with it ...
    restart_fixes: int = 5
    #: ... over at least this long (s): on the real export a re-acquired GPS
    #: settles from 48-64 m to 16 m within 3 to 5 fixes
    restart_min_s: float = 4.0
    #: a new track that the fixes leave, back to the old one, within this long (s)
    #: was a detour of the GPS; on the real export the false track lasts 46 s,
    #: the true tracks around it 107 and 150 s
    detour_max_s: float = 60.0
    #: a gap (s) with no usable fix longer than this is not trusted: bridged by a
    #: straight line of speed, a gap of T errs by up to a T^2 / 8 (12 m at an
    #: ordinary 1 m/s^2 over 10 s, about a car's wheelbase four times over)
    max_gap_s: float = 10.0
    #: how far (s) before the first and after the last usable fix the track is
    #: still trusted (one or two missed 1 Hz fixes)
    max_extrapolation_s: float = 2.0
    #: a smoothed position less accurate than this (m, the fixes' convention) is
    #: not trusted: the service merges a detection into an anomaly within at
    #: most 25 m (README, "Crowdsourcing")
    max_trusted_accuracy_m: float = 25.0
    #: the car's accelerations are smoothed over this long (s): one GPS interval
    accel_smoothing_s: float = 1.0
    #: the distance grows by at least this much (m) per grid step, so that time
    #: can be read off it (numerically zero)
    min_step_m: float = 1e-6
    #: the distance's source is "gps-doppler" when the Doppler speed carried at
    #: least this share of the time, else "gps-positions"
    doppler_source_share: float = 0.5
    #: untrusted stretches listed one by one in the warnings (the longest ones)
    max_listed_stretches: int = 5


@dataclass(frozen=True, eq=False)
class Odometry:
    """Distance travelled and position as functions of time, from the GPS.

    ``t`` is a uniform time grid (:attr:`OdometrySettings.rate_hz`) over the
    requested span; every array is sampled on it. Use :meth:`at` to read them at
    other times, :meth:`time_at_distance` to go back from distance to time and
    :meth:`trusted_at` to know whether a time can be trusted.

    Attributes
    ----------
    t : (n,) float array
        Grid times (s, the GPS's clock).
    distance_m : (n,) float array
        Distance travelled since ``t[0]`` (m), strictly increasing.
    speed_mps : (n,) float array
        The fused speed (m/s); zero for a standing car.
    lat, lon : (n,) float arrays
        Fused position (degrees).
    accuracy_m : (n,) float array
        Accuracy of the fused position, in the fixes' convention (radius of 68 %).
    heading_rad : (n,) float array
        Direction of travel, clockwise from north, in [0, 2 pi); held while
        the car stands.
    along_accel_mps2, across_accel_mps2 : (n,) float arrays
        The car's own horizontal acceleration: dv/dt along the direction of
        travel, and v dheading/dt across it (positive turning right), smoothed.
    trusted : (n,) bool array
        Where distance and position can be trusted.
    source : str
        "gps-doppler" (the Doppler speed carried the distance), "gps-positions"
        (only positions) or "none" (no usable fix).
    fixes_used, fixes_rejected : int
        How many fixes' positions were fused, and how many were left out.
    rejected_by_kind : dict
        Left-out fixes by reason (keys from :data:`REJECTION_KINDS`): "first"
        (a coarse or stray fix before the track began), "network" (a network
        fall-back), "jump" (an impossible jump, a failed innovation test, a
        detour), "coarse", "repeated", "late" (out of order), "invalid".
    speeds_rejected : int
        Doppler speeds left out (they failed the innovation test).
    fix_status : (m,) str array
        For every fix of the input, in its order: "used", or why it was left out.
    warnings : tuple of str
        Sentences for a person.
    """

    t: np.ndarray
    distance_m: np.ndarray
    speed_mps: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    accuracy_m: np.ndarray
    heading_rad: np.ndarray
    along_accel_mps2: np.ndarray
    across_accel_mps2: np.ndarray
    trusted: np.ndarray
    source: str
    fixes_used: int
    fixes_rejected: int
    rejected_by_kind: dict[str, int] = field(default_factory=dict)
    speeds_rejected: int = 0
    fix_status: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype="<U8"))
    warnings: tuple[str, ...] = ()

    def at(self, t: np.ndarray) -> dict[str, np.ndarray]:
        """Every quantity at the times ``t`` (held constant outside the grid)."""
        return {name: self.value(name, t) for name in (
            "distance_m", "speed_mps", "lat", "lon", "accuracy_m", "along_accel_mps2",
            "across_accel_mps2", "heading_rad")}

    def value(self, name: str, t: np.ndarray) -> np.ndarray:
        """One quantity (a field's name, e.g. ``"speed_mps"``) at the times ``t``."""
        if name == "heading_rad":
            return np.mod(np.interp(t, self.t, np.unwrap(self.heading_rad)), 2 * np.pi)
        return np.interp(t, self.t, getattr(self, name))

    def time_at_distance(self, s: np.ndarray) -> np.ndarray:
        """The time at which the distance ``s`` (m) was reached."""
        return np.interp(s, self.distance_m, self.t)

    def trusted_at(self, t: np.ndarray) -> np.ndarray:
        """Whether distance and position can be trusted at the times ``t``.

        A time between two grid samples is trusted when both are; times outside
        the grid are not.
        """
        tq = np.atleast_1d(np.asarray(t, dtype=float))
        last = self.t.size - 1
        # i, the sample at or before each time, and then j = i + 1, in one array
        i = np.searchsorted(self.t, tq, side="right")
        i -= 1
        np.clip(i, 0, last, out=i)
        out = self.trusted[i]
        gap = self.t[i]
        np.subtract(tq, gap, out=gap)
        on_sample = np.abs(gap, out=gap) <= 1e-9
        del gap
        i += 1
        np.minimum(i, last, out=i)
        on_sample |= self.trusted[i]
        del i
        out &= on_sample
        out &= tq >= self.t[0]
        out &= tq <= self.t[-1]
        return out if np.ndim(t) else out[0]

    @property
    def untrusted_distance_m(self) -> float:
        """Distance (m) travelled where it could not be trusted."""
        step = np.diff(self.distance_m)
        bad = ~(self.trusted[1:] & self.trusted[:-1])
        return float(step[bad].sum())


# ---------------------------------------------------------------------------
# local tangent plane


def _unit(lat, lon) -> np.ndarray:
    p, q = np.radians(lat), np.radians(lon)
    return np.stack([np.cos(p) * np.cos(q), np.cos(p) * np.sin(q), np.sin(p)], axis=-1)


class _Plane:
    """Orthographic projection onto the tangent plane at a reference point
    (scale within 0.05 % up to 200 km from it)."""

    def __init__(self, lat0: float, lon0: float) -> None:
        p, q = np.radians(lat0), np.radians(lon0)
        self.up = _unit(lat0, lon0)
        self.east = np.array([-np.sin(q), np.cos(q), 0.0])
        self.north = np.array([-np.sin(p) * np.cos(q), -np.sin(p) * np.sin(q), np.cos(p)])

    def to_local(self, lat, lon) -> tuple[np.ndarray, np.ndarray]:
        u = _unit(lat, lon) * EARTH_RADIUS_M
        return u @ self.east, u @ self.north

    def to_geo(self, e, n) -> tuple[np.ndarray, np.ndarray]:
        e, n = np.asarray(e, dtype=float), np.asarray(n, dtype=float)
        h = np.sqrt(np.maximum(EARTH_RADIUS_M**2 - e**2 - n**2, 0.0))
        p = e[..., None] * self.east + n[..., None] * self.north + h[..., None] * self.up
        lat = np.degrees(np.arcsin(np.clip(p[..., 2] / EARTH_RADIUS_M, -1.0, 1.0)))
        lon = np.degrees(np.arctan2(p[..., 1], p[..., 0]))
        return lat, lon


# ---------------------------------------------------------------------------
# the fixes


@dataclass(eq=False)
class _Fixes:
    t: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    speed: np.ndarray
    accuracy: np.ndarray
    bearing: np.ndarray  # radians, NaN unknown
    sigma: np.ndarray  # per-axis position noise (m)
    e: np.ndarray
    n: np.ndarray
    speed_sigma: np.ndarray  # Doppler speed noise (m/s)
    bearing_sigma: np.ndarray  # bearing noise (radians)


def _fixes(gps: Gps, cfg: OdometrySettings) -> _Fixes:
    t = np.asarray(gps.t, dtype=float)
    lat, lon = np.asarray(gps.lat, dtype=float), np.asarray(gps.lon, dtype=float)

    def optional(values) -> np.ndarray:
        a = np.full(t.size, np.nan) if values is None else np.array(values, dtype=float)
        a[~(a >= 0)] = np.nan  # negative: not known (phyphox and Sensor Logger write -1)
        return a

    speed, acc = optional(gps.speed), optional(gps.accuracy)
    acc = np.where(np.isfinite(acc), acc, cfg.default_accuracy_m)
    bearing = np.radians(optional(gps.bearing))
    sigma = np.maximum(acc / cfg.accuracy_sigma_ratio, cfg.min_position_sigma_m)
    # a phone's own claim for its speed or bearing only ever widens the noise: a
    # fix that says its speed is worth +-3 m/s counts for less, one that claims
    # better than the measured noise counts as the measured noise
    speed_sigma = np.fmax(optional(gps.speed_accuracy), cfg.speed_sigma_mps)
    bearing_sigma = np.radians(np.fmax(optional(gps.bearing_accuracy), cfg.bearing_sigma_deg))
    return _Fixes(t, lat, lon, speed, acc, bearing, sigma, np.zeros(t.size), np.zeros(t.size),
                  speed_sigma, bearing_sigma)


def _screen(f: _Fixes, cfg: OdometrySettings) -> np.ndarray:
    """The rejection kind of every fix by its own attributes ("" = goes to the filter)."""
    kinds = np.full(f.t.size, "", dtype=object)
    t_max = -np.inf
    prev = -1
    for k in range(f.t.size):
        if not (np.isfinite(f.t[k]) and np.isfinite(f.lat[k]) and np.isfinite(f.lon[k])
                and abs(f.lat[k]) <= 90 and abs(f.lon[k]) <= 180):
            kinds[k] = "invalid"
            continue
        if f.t[k] < t_max:
            kinds[k] = "late"
            continue
        if f.t[k] == t_max:
            kinds[k] = "repeated"
            continue
        t_max = f.t[k]
        if prev >= 0 and f.lat[k] == f.lat[prev] and f.lon[k] == f.lon[prev]:
            s = f.speed[k] if np.isfinite(f.speed[k]) else f.speed[prev]
            if not (s < cfg.standstill_speed_mps):  # moving, or not known to stand
                kinds[k] = "repeated"
                continue
        prev = k
        if f.accuracy[k] > cfg.max_accuracy_m:
            kinds[k] = "coarse"
        elif not np.isfinite(f.speed[k]) and f.accuracy[k] >= cfg.network_accuracy_m:
            kinds[k] = "network"
    return kinds


# ---------------------------------------------------------------------------
# the Kalman filter over position and velocity


_I4 = np.eye(4)
_DT = np.zeros((4, 4))
_DT[0, 2] = _DT[1, 3] = 1.0
_Q3 = np.diag([1.0, 1.0, 0.0, 0.0]) / 3  # Q = q (dt^3 Q3 + dt^2 Q2 + dt Q1)
_Q2 = (_DT + _DT.T) / 2
_Q1 = np.diag([0.0, 0.0, 1.0, 1.0])


def _transition(dt: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    """Transition and process noise of the white-acceleration model over ``dt``."""
    return _I4 + dt * _DT, q * (dt**3 * _Q3 + dt**2 * _Q2 + dt * _Q1)


def _inv2(m: np.ndarray) -> np.ndarray:
    a, b, c, d = m[0, 0], m[0, 1], m[1, 0], m[1, 1]
    return np.array([[d, -b], [-c, a]]) / (a * d - b * c)


class _Track:
    """A forward Kalman pass over a run of mutually consistent fixes."""

    def __init__(self, f: _Fixes, k: int, cfg: OdometrySettings) -> None:
        self.f, self.cfg = f, cfg
        self.idx: list[int] = []
        self.xp: list[np.ndarray] = []
        self.pp: list[np.ndarray] = []
        self.xf: list[np.ndarray] = []
        self.pf: list[np.ndarray] = []
        s = f.speed[k]
        v0 = (cfg.initial_speed_sigma_mps if not np.isfinite(s)
              else float(np.hypot(s / np.sqrt(2.0), f.speed_sigma[k])))
        x = np.array([f.e[k], f.n[k], 0.0, 0.0])
        p = np.diag([f.sigma[k] ** 2, f.sigma[k] ** 2, v0**2, v0**2])
        xu, pu = self._velocity_update(x, p, k)
        self._record(k, x, p, xu, pu)

    def __len__(self) -> int:
        return len(self.idx)

    @property
    def t_first(self) -> float:
        return float(self.f.t[self.idx[0]])

    @property
    def t_last(self) -> float:
        return float(self.f.t[self.idx[-1]])

    def _record(self, k, xp, pp, xf, pf) -> None:
        self.idx.append(k)
        self.xp.append(xp)
        self.pp.append(pp)
        self.xf.append(xf)
        self.pf.append(pf)

    def try_fix(self, k: int) -> bool:
        """Fuse fix ``k`` if it agrees with the track; False (and nothing changed) if not."""
        f, cfg = self.f, self.cfg
        last = self.idx[-1]
        dt = f.t[k] - f.t[last]
        jump = float(np.hypot(f.e[k] - f.e[last], f.n[k] - f.n[last]))
        if (jump - f.accuracy[k] - f.accuracy[last]) / dt > cfg.max_speed_mps:
            return False
        fm, qm = _transition(dt, cfg.accel_psd_m2ps3)
        xp = fm @ self.xf[-1]
        pp = fm @ self.pf[-1] @ fm.T + qm
        nu = np.array([f.e[k] - xp[0], f.n[k] - xp[1]])
        s = pp[:2, :2].copy()
        s[0, 0] += f.sigma[k] ** 2
        s[1, 1] += f.sigma[k] ** 2
        s_inv = _inv2(s)
        if float(nu @ s_inv @ nu) > cfg.position_gate_chi2:
            return False
        gain = pp[:, :2] @ s_inv
        x = xp + gain @ nu
        p = pp - gain @ s @ gain.T
        x, p = self._velocity_update(x, 0.5 * (p + p.T), k)
        self._record(k, xp, pp, x, p)
        return True

    def _velocity_update(self, x, p, k):
        """The fix's Doppler speed (and bearing) as a measurement of the velocity."""
        f, cfg = self.f, self.cfg
        s, b = f.speed[k], f.bearing[k]
        if not np.isfinite(s):
            return x, p
        ss = f.speed_sigma[k]
        if s < cfg.standstill_speed_mps:
            z = np.zeros(2)
            r = np.eye(2) * ss**2
        elif np.isfinite(b) and s >= cfg.bearing_min_speed_mps:
            u = np.array([np.sin(b), np.cos(b)])
            w = np.array([u[1], -u[0]])
            z = s * u
            sb = s * f.bearing_sigma[k]
            r = ss**2 * np.outer(u, u) + sb**2 * np.outer(w, w)
        else:
            # the speed as the velocity's magnitude, linearised about its direction
            v = x[2:]
            speed = float(np.hypot(v[0], v[1]))
            spread = float(np.sqrt((p[2, 2] + p[3, 3]) / 2))
            if speed <= cfg.direction_sigmas * spread:
                return x, p  # the direction is not known yet
            h = np.array([0.0, 0.0, v[0] / speed, v[1] / speed])
            ph = p @ h
            sm = float(h @ ph) + ss**2
            nu1 = s - speed
            if nu1 * nu1 / sm > cfg.speed_gate_chi2:
                return x, p
            gain = ph / sm
            p = p - np.outer(gain, ph)
            return x + gain * nu1, 0.5 * (p + p.T)
        nu = z - x[2:]
        sm = p[2:, 2:] + r
        s_inv = _inv2(sm)
        if float(nu @ s_inv @ nu) > cfg.velocity_gate_chi2:
            return x, p
        gain = p[:, 2:] @ s_inv
        x = x + gain @ nu
        p = p - gain @ sm @ gain.T
        return x, 0.5 * (p + p.T)

    def smooth(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rauch-Tung-Striebel: times, smoothed states (m, 4) and covariances (m, 4, 4)."""
        m = len(self.idx)
        t = self.f.t[np.array(self.idx)]
        xs = np.array(self.xf)
        ps = np.array(self.pf)
        if m < 2:
            return t, xs, ps
        pf, xp, pp = ps.copy(), np.array(self.xp), np.array(self.pp)
        fm = np.broadcast_to(_I4, (m - 1, 4, 4)) + np.diff(t)[:, None, None] * _DT
        gains = pf[:-1] @ fm.transpose(0, 2, 1) @ np.linalg.inv(pp[1:])
        for j in range(m - 2, -1, -1):
            c = gains[j]
            xs[j] = xs[j] + c @ (xs[j + 1] - xp[j + 1])
            ps[j] = pf[j] + c @ (ps[j + 1] - pp[j + 1]) @ c.T
        return t, xs, ps


def _track(f: _Fixes, kinds: np.ndarray, cfg: OdometrySettings):
    """Run the filter over the screened fixes: gating, restarts and detours.

    Returns the finished tracks (in time order), and ``kinds`` updated.
    """
    has_speed = bool(np.isfinite(f.speed[kinds == ""]).any())
    done: list[_Track] = []
    main: _Track | None = None
    cand: _Track | None = None
    # tracks that restarts left while a detour is still possible: (track, the jump
    # away from it (m), when it was left (s))
    left: list[tuple[_Track, float, float]] = []
    for k in np.flatnonzero(kinds == ""):
        if main is None:
            main = _Track(f, k, cfg)
            continue
        while left and f.t[k] - left[0][2] > cfg.detour_max_s:
            done.append(left.pop(0)[0])
        if main.try_fix(k):
            cand = None
            continue
        back_to = None
        for i in range(len(left) - 1, -1, -1):
            old, jump, _ = left[i]
            last = old.idx[-1]
            back = float(np.hypot(f.e[k] - f.e[last], f.n[k] - f.n[last]))
            if back < jump and old.try_fix(k):
                back_to = i
                break
        if back_to is not None:
            # the fixes came back: every track since that restart was a detour
            for tr in [tr for tr, _, _ in left[back_to + 1:]] + [main]:
                for j in tr.idx:
                    kinds[j] = "jump"
            main, cand = left[back_to][0], None
            left = left[:back_to]
            continue
        kinds[k] = "jump"
        if has_speed and not np.isfinite(f.speed[k]):
            continue  # where the GPS gives speeds, a fix without one never starts a track
        if cand is None or not cand.try_fix(k):
            cand = _Track(f, k, cfg)
        if len(cand) >= cfg.restart_fixes and cand.t_last - cand.t_first >= cfg.restart_min_s:
            for j in cand.idx:
                kinds[j] = ""
            if len(main) < cfg.restart_fixes:
                # a stray start that the receiver left at once
                first = not done and not left
                for j in main.idx:
                    kinds[j] = "first" if first else "jump"
            else:
                a, b = main.idx[-1], cand.idx[0]
                jump = float(np.hypot(f.e[b] - f.e[a], f.n[b] - f.n[a]))
                left.append((main, jump, float(f.t[b])))
            main, cand = cand, None
    done.extend(tr for tr, _, _ in left)
    if main is not None:
        done.append(main)
    done.sort(key=lambda tr: tr.t_first)
    # fixes rejected before the first track are a stray start
    if done:
        before = (f.t < done[0].t_first) & np.isin(kinds, ("coarse", "jump"))
        kinds[before] = "first"
    return done, kinds


# ---------------------------------------------------------------------------
# the smoothed trajectory between and beyond its knots


@dataclass(eq=False)
class _Trajectory:
    t: np.ndarray  # knot times (m,)
    x: np.ndarray  # smoothed states (m, 4)
    var: np.ndarray  # mean per-axis position variance (m,)
    brk: np.ndarray  # (m - 1,) True where a track ends and the next begins
    q: float

    def eval(self, tq: np.ndarray):
        """Position, velocity, acceleration and position variance at the times ``tq``."""
        m = self.t.size
        shape = (tq.size, 2)
        pos, vel, acc = np.zeros(shape), np.zeros(shape), np.zeros(shape)
        var = np.zeros(tq.size)
        i = np.searchsorted(self.t, tq, side="right") - 1
        before, after = i < 0, i >= m - 1
        for sel, j, ref in ((before, 0, self.t[0]), (after, m - 1, self.t[-1])):
            dt = tq[sel] - ref
            vel[sel] = self.x[j, 2:]
            pos[sel] = self.x[j, :2] + dt[:, None] * self.x[j, 2:]
            var[sel] = self.var[j] + self.q * np.abs(dt) ** 3 / 3
        inside = ~before & ~after
        if inside.any():
            ii = i[inside]
            t0, t1 = self.t[ii], self.t[ii + 1]
            h = t1 - t0
            s = (tq[inside] - t0) / h
            p0, v0 = self.x[ii, :2], self.x[ii, 2:]
            p1, v1 = self.x[ii + 1, :2], self.x[ii + 1, 2:]
            s2, s3 = s * s, s * s * s
            hh = h[:, None]
            b = [2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2]
            d = [6 * s2 - 6 * s, 3 * s2 - 4 * s + 1, -6 * s2 + 6 * s, 3 * s2 - 2 * s]
            dd = [12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2]
            herm_p = (b[0][:, None] * p0 + b[1][:, None] * hh * v0
                      + b[2][:, None] * p1 + b[3][:, None] * hh * v1)
            herm_v = (d[0][:, None] * p0 + d[1][:, None] * hh * v0
                      + d[2][:, None] * p1 + d[3][:, None] * hh * v1) / hh
            herm_a = (dd[0][:, None] * p0 + dd[1][:, None] * hh * v0
                      + dd[2][:, None] * p1 + dd[3][:, None] * hh * v1) / hh**2
            # across a restart the two tracks are not one curve: a straight line
            cut = self.brk[ii][:, None]
            pos[inside] = np.where(cut, p0 + s[:, None] * (p1 - p0), herm_p)
            vel[inside] = np.where(cut, v0 + s[:, None] * (v1 - v0), herm_v)
            acc[inside] = np.where(cut, (v1 - v0) / hh, herm_a)
            tau = tq[inside] - t0
            # the white-acceleration bridge between two known states
            bridge = self.q * tau**3 * (h - tau) ** 3 / (3 * h**3)
            var[inside] = (1 - s) * self.var[ii] + s * self.var[ii + 1] + bridge
        return pos, vel, acc, var


def _trajectory(tracks: list[_Track], q: float) -> _Trajectory | None:
    if not tracks:
        return None
    ts, xs, vs, brk = [], [], [], []
    for tr in tracks:
        t, x, p = tr.smooth()
        ts.append(t)
        xs.append(x)
        vs.append(0.5 * (p[:, 0, 0] + p[:, 1, 1]))
        b = np.zeros(t.size, dtype=bool)
        b[-1] = True
        brk.append(b)
    return _Trajectory(np.concatenate(ts), np.concatenate(xs), np.concatenate(vs),
                       np.concatenate(brk)[:-1], q)


# ---------------------------------------------------------------------------
# the Doppler speed on its own


def _smooth_speed(t: np.ndarray, s: np.ndarray, sigma: np.ndarray, cfg: OdometrySettings):
    """Random-walk Kalman filter and RTS smoother of the Doppler speed, with gating.

    ``sigma`` is each speed's noise (m/s). Returns the knot times, smoothed speeds
    and the number of speeds left out.
    """
    q = cfg.accel_psd_m2ps3
    keep = np.ones(t.size, dtype=bool)
    xf, pf, xp, pp = (np.zeros(t.size) for _ in range(4))
    x, p = s[0], sigma[0] ** 2
    xf[0] = xp[0] = x
    pf[0] = pp[0] = p
    last = 0
    for k in range(1, t.size):
        r = sigma[k] ** 2
        x_pred, p_pred = xf[last], pf[last] + q * (t[k] - t[last])
        nu = s[k] - x_pred
        if nu * nu / (p_pred + r) > cfg.speed_gate_chi2:
            keep[k] = False
            continue
        gain = p_pred / (p_pred + r)
        xp[k], pp[k] = x_pred, p_pred
        xf[k], pf[k] = x_pred + gain * nu, (1 - gain) * p_pred
        last = k
    idx = np.flatnonzero(keep)
    xs = xf[idx].copy()
    for j in range(idx.size - 2, -1, -1):
        a, b = idx[j], idx[j + 1]
        c = pf[a] / pp[b]
        xs[j] = xf[a] + c * (xs[j + 1] - xp[b])
    return t[idx], np.maximum(xs, 0.0), int((~keep).sum())


def _covered(knots: np.ndarray, tq: np.ndarray, cfg: OdometrySettings,
             brk: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Where times lie beyond the knots, in a long gap between them, or across a break."""
    n = tq.size
    if knots.size == 0:
        return {"edge": np.ones(n, bool), "gap": np.zeros(n, bool), "break": np.zeros(n, bool)}
    i = np.searchsorted(knots, tq, side="right") - 1
    before, after = i < 0, i >= knots.size - 1
    edge = (before & (knots[0] - tq > cfg.max_extrapolation_s)) | (
        after & (tq - knots[-1] > cfg.max_extrapolation_s))
    inside = ~before & ~after
    gap, cut = np.zeros(n, bool), np.zeros(n, bool)
    ii = i[inside]
    long_gap = (knots[ii + 1] - knots[ii]) > cfg.max_gap_s
    across = brk[ii] if brk is not None else np.zeros(ii.size, bool)
    gap[inside] = long_gap & ~across
    cut[inside] = across
    return {"edge": edge, "gap": gap, "break": cut}


# ---------------------------------------------------------------------------
# words


def _metres(d: float) -> str:
    if round(d, -1) >= 1000:
        return f"{d / 1000:.1f} km"
    if d >= 100:
        return f"{round(d, -1):.0f} m"
    return f"{d:.0f} m"


def _plural(n: int, one: str, many: str) -> str:
    return f"{n} {one if n == 1 else many}"


def _rejection_sentence(kinds: np.ndarray, offsets: np.ndarray,
                        cfg: OdometrySettings) -> str | None:
    total = int(np.sum(kinds != ""))
    if total == 0:
        return None
    parts = []
    for kind in REJECTION_KINDS:
        sel = kinds == kind
        k = int(sel.sum())
        if not k:
            continue
        off = offsets[sel]
        far = float(np.nanmax(off)) if np.isfinite(off).any() else float("nan")
        if kind == "first":
            parts.append(_plural(k, "first fix", "first fixes")
                         + (f" {_metres(far)} off" if k == 1 else f" up to {_metres(far)} off"))
        elif kind == "network":
            parts.append(_plural(k, "network fix", "network fixes")
                         + f" that jumped up to {_metres(far)}")
        elif kind == "jump":
            parts.append(_plural(k, "fix", "fixes") + f" that jumped up to {_metres(far)} off "
                         "the track")
        elif kind == "coarse":
            parts.append(_plural(k, "coarse fix", "coarse fixes")
                         + f" (accuracy over {cfg.max_accuracy_m:.0f} m)")
        elif kind == "repeated":
            parts.append(_plural(k, "repeated fix", "repeated fixes"))
        elif kind == "late":
            parts.append(_plural(k, "late fix", "late fixes") + " (out of order)")
        else:
            parts.append(_plural(k, "fix", "fixes") + " without a position")
    first = "1 GPS fix was" if total == 1 else f"{total} GPS fixes were"
    return f"{first} left out: " + ", ".join(parts) + "."


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) of every run of True."""
    d = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


# ---------------------------------------------------------------------------
# the whole


def odometry(gps: Gps, *, t_start: float, t_end: float,
             settings: OdometrySettings | None = None) -> Odometry:
    """Distance and position over ``[t_start, t_end]`` from GPS fixes, with where to trust them.

    Parameters
    ----------
    gps : Gps
        The fixes, in the order the phone gave them: time (s), latitude and
        longitude (degrees), speed (m/s, NaN or negative unknown), accuracy (m,
        NaN unknown), bearing (degrees, optional, NaN unknown).
    t_start, t_end : float
        The span of the output grid (s, the GPS's clock).
    settings : OdometrySettings, optional
        The tuned numbers; the defaults are documented there.

    Returns
    -------
    Odometry
        Distance, speed, position, heading and the car's accelerations on a
        uniform grid, where they can be trusted, and what was left out.

    References
    ----------
    See the module's references: Kalman (1960), Rauch, Tung and Striebel (1965),
    Bar-Shalom, Li and Kirubarajan (2001), ISO 15622; docs/method.md, "Odometry".

    Examples
    --------
    A car at 5 m/s for 20 s travels 100 m; a first fix 1 km off is left out:

    >>> gt = np.arange(0.0, 21.0)
    >>> lat = 45 + gt * 5 / 111_195
    >>> lat[0] += 0.009
    >>> acc = np.full(gt.size, 4.0)
    >>> acc[0] = 1500.0
    >>> gps = Gps(gt, lat, np.zeros_like(gt), np.full(gt.size, 5.0), acc)
    >>> o = odometry(gps, t_start=0.0, t_end=20.0)
    >>> round(float(o.distance_m[-1]), 1), o.source, o.rejected_by_kind
    (100.0, 'gps-doppler', {'first': 1})
    >>> bool(o.trusted.all())
    True
    """
    cfg = settings or OdometrySettings()
    if not t_end > t_start:
        raise ValueError(f"The odometry's span must be increasing, not {t_start} to {t_end}.")
    f = _fixes(gps, cfg)
    kinds = _screen(f, cfg)
    good = kinds == ""
    n_grid = max(2, int(np.ceil((t_end - t_start) * cfg.rate_hz)) + 1)
    t = np.linspace(t_start, t_end, n_grid)

    finite = np.isfinite(f.lat) & np.isfinite(f.lon)
    ref = good if good.any() else finite
    plane = _Plane(float(np.median(f.lat[ref])), float(np.median(f.lon[ref]))) if ref.any() \
        else None
    if plane is not None:
        f.e[finite], f.n[finite] = plane.to_local(f.lat[finite], f.lon[finite])
    tracks, kinds = _track(f, kinds, cfg)
    traj = _trajectory(tracks, cfg.accel_psd_m2ps3)

    # the Doppler speed, from every fix whose time can be believed
    with_speed = np.isfinite(f.speed) & ~np.isin(kinds, ("repeated", "late", "invalid"))
    if with_speed.any():
        ts, ss, speeds_rejected = _smooth_speed(f.t[with_speed], f.speed[with_speed],
                                                f.speed_sigma[with_speed], cfg)
    else:
        ts, ss, speeds_rejected = np.zeros(0), np.zeros(0), 0

    if traj is not None:
        pos, vel, acc, var = traj.eval(t)
        knots, brk = traj.t, traj.brk
    else:
        pos, vel, acc = np.zeros((n_grid, 2)), np.zeros((n_grid, 2)), np.zeros((n_grid, 2))
        var = np.full(n_grid, np.inf)
        knots, brk = np.zeros(0), None
    v2d = np.hypot(vel[:, 0], vel[:, 1])
    by_pos = _covered(knots, t, cfg, brk)
    pos_ok = ~(by_pos["edge"] | by_pos["gap"] | by_pos["break"])
    by_speed = _covered(ts, t, cfg)
    doppler_ok = ~(by_speed["edge"] | by_speed["gap"])
    s1d = np.interp(t, ts, ss) if ts.size else np.zeros(n_grid)
    if ts.size:
        speed = np.where(doppler_ok | ~pos_ok, s1d, v2d)
    else:
        speed = v2d
    speed_raw = speed
    speed = np.where(speed < cfg.standstill_speed_mps, 0.0, speed)
    # beyond the fixes (by more than max_extrapolation_s) nothing says the car moved:
    # no distance is made up there, where a held speed would stretch a lone fix
    # into a whole trip of road
    known = np.concatenate([np.asarray(k, float) for k in (knots, ts)])
    if known.size:
        beyond = (t < known.min() - cfg.max_extrapolation_s) | (
            t > known.max() + cfg.max_extrapolation_s)
        speed = np.where(beyond, 0.0, speed)
    else:
        speed = np.zeros_like(speed)

    step = 0.5 * (speed[1:] + speed[:-1]) * np.diff(t) + cfg.min_step_m
    distance = np.concatenate(([0.0], np.cumsum(step)))

    # heading and the car's own acceleration
    moving = v2d >= cfg.standstill_speed_mps
    heading = np.mod(np.arctan2(vel[:, 0], vel[:, 1]), 2 * np.pi)
    if moving.any():
        last = np.maximum.accumulate(np.where(moving, np.arange(n_grid), -1))
        last[last < 0] = np.flatnonzero(moving)[0]
        heading = heading[last]
    else:
        heading = np.zeros(n_grid)
    win = max(1, int(round(cfg.accel_smoothing_s * cfg.rate_hz)))
    along = uniform_filter1d(np.gradient(speed_raw, t), win, mode="nearest")
    turn = (vel[:, 1] * acc[:, 0] - vel[:, 0] * acc[:, 1]) / np.maximum(v2d, 1e-9) ** 2
    across = uniform_filter1d(np.where(moving, speed_raw * turn, 0.0), win, mode="nearest")

    accuracy = cfg.accuracy_sigma_ratio * np.sqrt(var)
    uncertain = pos_ok & (accuracy > cfg.max_trusted_accuracy_m)
    trusted = pos_ok & ~uncertain
    # The accuracy reported with a position is at least what the fixes around it
    # claimed: a receiver's errors are correlated over tens of seconds (multipath,
    # the atmosphere), which the filter, assuming independent fixes, would average
    # away and so overstate its precision several times (Misra and Enge 2006, ch. 10).
    # The service's merge radius is built on this accuracy.
    used = (kinds == "") & finite
    if used.any():
        accuracy = np.maximum(accuracy, np.interp(t, f.t[used], f.accuracy[used]))
    if plane is not None and traj is not None:
        lat, lon = plane.to_geo(pos[:, 0], pos[:, 1])
    else:
        lat = np.full(n_grid, np.nan)
        lon = np.full(n_grid, np.nan)

    # how far each left-out fix lay from the fused track
    offsets = np.full(f.t.size, np.nan)
    out = (kinds != "") & finite
    if traj is not None and out.any():
        p_out, _, _, _ = traj.eval(f.t[out])
        offsets[out] = np.hypot(f.e[out] - p_out[:, 0], f.n[out] - p_out[:, 1])

    warnings = _warnings(f, kinds, offsets, tracks, t, t_start, trusted, by_pos, uncertain,
                         accuracy, speeds_rejected, cfg)
    if traj is None:
        source = "none"
    else:
        share = float(np.mean(doppler_ok)) if ts.size else 0.0
        source = "gps-doppler" if share >= cfg.doppler_source_share else "gps-positions"
    counts = {k: int(np.sum(kinds == k)) for k in REJECTION_KINDS if np.any(kinds == k)}
    return Odometry(
        t=t, distance_m=distance, speed_mps=speed, lat=lat, lon=lon, accuracy_m=accuracy,
        heading_rad=heading, along_accel_mps2=along, across_accel_mps2=across, trusted=trusted,
        source=source, fixes_used=int(np.sum(kinds == "")),
        fixes_rejected=int(np.sum(kinds != "")), rejected_by_kind=counts,
        speeds_rejected=speeds_rejected,
        fix_status=np.where(kinds == "", "used", kinds).astype("<U8"), warnings=tuple(warnings),
    )


def _warnings(f, kinds, offsets, tracks, t, t_start, trusted, by_pos, uncertain, accuracy,
              speeds_rejected, cfg) -> list[str]:
    out: list[str] = []
    if not tracks:
        out.append("No GPS fix could be used; distance and position cannot be trusted anywhere.")
    sentence = _rejection_sentence(kinds, offsets, cfg)
    if sentence:
        out.append(sentence)
    for a, b in zip(tracks[:-1], tracks[1:], strict=False):
        i, j = a.idx[-1], b.idx[0]
        d = float(np.hypot(f.e[j] - f.e[i], f.n[j] - f.n[i]))
        out.append(f"The GPS track jumped {_metres(d)} at {f.t[j] - t_start:.0f} s and went on "
                   "from there; positions on either side of the jump may not agree.")
    if speeds_rejected:
        out.append(f"{_plural(speeds_rejected, 'GPS speed was', 'GPS speeds were')} left out "
                   "(they disagreed with the speeds around them).")
    runs = _runs(~trusted)
    if not runs or not tracks:
        return out
    runs_by_length = sorted(runs, key=lambda r: r[1] - r[0], reverse=True)
    listed = sorted(runs_by_length[: cfg.max_listed_stretches])
    for a, b in listed:
        t0, t1 = t[a], t[b - 1]
        inside = (f.t >= t0) & (f.t <= t1)
        reasons = []
        if by_pos["edge"][a:b].any():
            reasons.append("before the first usable GPS fix" if a == 0 else
                           "after the last usable GPS fix")
        if by_pos["break"][a:b].any():
            reasons.append("the GPS track jumped")
        if by_pos["gap"][a:b].any():
            jumped = inside & (kinds == "jump")
            if jumped.any():
                far = _metres(float(np.nanmax(offsets[jumped])))
                reasons.append(f"the GPS positions jumped up to {far} away and back")
            elif (inside & (kinds == "network")).any():
                reasons.append("only network fixes, no GPS fix with a speed")
            elif (inside & (kinds != "")).any():
                reasons.append("only rejected GPS fixes")
            else:
                reasons.append(f"no GPS fix for {t1 - t0:.0f} s")
        if uncertain[a:b].any():
            reasons.append(f"position uncertain by up to {_metres(float(np.max(accuracy[a:b])))}")
        out.append(f"The distance from {t0 - t_start:.0f} s to {t1 - t_start:.0f} s could not be "
                   f"trusted ({'; '.join(reasons)}); that stretch is left out.")
    rest = runs_by_length[cfg.max_listed_stretches:]
    if rest:
        seconds = sum(t[b - 1] - t[a] for a, b in rest)
        out.append(f"{_plural(len(rest), 'shorter stretch', 'shorter stretches')} "
                   f"({seconds:.0f} s in all) could not be trusted either.")
    return out
