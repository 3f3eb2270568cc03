"""GPS as real phones give it: first fixes far off, network fall-backs, repeats, late rows, gaps.

:func:`apply_gps_faults` takes the clean 1 Hz fixes that :func:`app.simulator.trip.simulate_trip`
makes (the phone's true position plus a Gauss-Markov error) and spoils them the way
phone exports are spoiled, as measured on real drives (phyphox and Sensor Logger
exports of city drives, Android phones; the README's "A real drive" shows one):

- the **first fix** is up to a kilometre off, with an accuracy of 200 to 2,800 m,
  and has no speed; one to three such fixes, then the receiver **settles**: the
  accuracy starts near 48 m and shrinks to its usual few metres over some seconds
  (measured on real drives: 48, 32, 24, 16, 12, 8 m), the error shrinking with it;
- a **network fall-back** now and then: two to five fixes of accuracy 65 m (about
  three in ten 300 to 500 m) with no speed and no bearing, 140 to 1,000 m away from
  the car and nearly still; the first one carries the timestamp of the GPS fix just
  before it (the same time twice in the file), the others come at irregular
  intervals; the GPS then comes back and settles again;
- a **repeated** fix: the previous fix's position, speed and accuracy given again
  under the next second's timestamp;
- a **late** fix: written in the file after the fix that follows it (its timestamp
  one second before the previous row's);
- **gaps**: a few seconds without any fix, and single missed seconds.

The file rows (:class:`GpsLog`) are what an export writes. The recording holds what
an importer makes of them: the rows sorted by time, a repeated time kept once (the
row with the best claimed accuracy, the first of equals), as
:func:`app.importers.base.clean_series` does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Mean Earth radius (m), IUGG.
EARTH_RADIUS_M = 6_371_008.8

#: The fault labels that mark a fix whose position or accuracy is not to be trusted.
FAULTY = ("first_fix", "network", "repeated")


@dataclass(frozen=True)
class GpsFaults:
    """How often and how badly the GPS fails; every default was measured on real drives
    (Android phones, phyphox and Sensor Logger exports of city drives) unless said otherwise.

    Attributes
    ----------
    first_fix_count : (int, int)
        Number of fixes of the first, far-off position (inclusive range); measured: 1.
    first_fix_accuracy_m : (float, float)
        Their accuracy, drawn log-uniformly; measured: 200 to 2,800 m.
    first_fix_offset_share : (float, float)
        Their error as a share of their accuracy; measured: 1,085 m at 2,017 m (0.54).
    first_fix_max_offset_m : float
        And never more than this; measured: "up to a kilometre".
    settling_accuracy_m : float
        Accuracy of the first GPS fix after a first fix or a fall-back; measured: 48 m.
    settling_time_s : float
        e-folding time of the accuracy's excess over its usual value; measured: 48 to
        8 m in about 12 s (ln 6 / 12 s, about 7 s).
    network_per_min : float
        Network fall-backs per minute (a Poisson rate); measured: 3 in 6 minutes.
    network_fixes : (int, int)
        Fixes per fall-back (inclusive); measured: 2 to 5.
    network_accuracy_m : float
        Accuracy of a network fix; measured: 65 m.
    network_coarse_share : float
        Share of fall-backs with a coarser accuracy drawn from ``network_coarse_accuracy_m``;
        measured: 2 of 5 (381 and 480 m).
    network_coarse_accuracy_m : (float, float)
    network_jump_m : (float, float)
        Distance of the network position from the car; measured: 140 to 1,000 m.
    network_jitter_m : float
        Standard deviation per axis of the network fixes about their position;
        measured: steps of 1 to 5 m between them.
    repeated_prob : float
        Probability that a fix repeats the previous one (a modelling choice: rare).
    late_prob : float
        Probability that a fix is written after the next one (a modelling choice: rare).
    gap_per_min : float
        Gaps per minute (Poisson); a modelling choice for short tunnels and urban canyons.
    gap_s : (float, float)
        Length of a gap.
    missed_prob : float
        Probability that a single fix is missing; measured: about 3 % of the seconds
        have a 2 s interval.
    """

    first_fix_count: tuple[int, int] = (1, 3)
    first_fix_accuracy_m: tuple[float, float] = (200.0, 2800.0)
    first_fix_offset_share: tuple[float, float] = (0.3, 0.6)
    first_fix_max_offset_m: float = 1000.0
    settling_accuracy_m: float = 48.0
    settling_time_s: float = 7.0
    network_per_min: float = 0.5
    network_fixes: tuple[int, int] = (2, 5)
    network_accuracy_m: float = 65.0
    network_coarse_share: float = 0.3
    network_coarse_accuracy_m: tuple[float, float] = (300.0, 500.0)
    network_jump_m: tuple[float, float] = (140.0, 1000.0)
    network_jitter_m: float = 2.0
    repeated_prob: float = 0.02
    late_prob: float = 0.01
    gap_per_min: float = 0.3
    gap_s: tuple[float, float] = (2.0, 8.0)
    missed_prob: float = 0.03


@dataclass(frozen=True, eq=False)
class GpsLog:
    """GPS rows in the order a phone app writes them to its file.

    ``t`` in the recording's seconds (Unix), ``lat``/``lon`` degrees, ``speed`` m/s,
    ``accuracy`` m, ``bearing`` degrees clockwise from north; unknown values NaN
    (an export writes what its app writes for them, e.g. -1). ``fault`` labels each
    row: ``""`` for a good fix, ``"settling"`` for a fix after a re-acquisition (its
    error is within its larger accuracy: not a fault), or ``"first_fix"``,
    ``"network"``, ``"repeated"``, ``"late"``.
    """

    t: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    speed: np.ndarray
    accuracy: np.ndarray
    bearing: np.ndarray
    fault: np.ndarray

    def as_recorded(self) -> tuple[np.ndarray, ...]:
        """The rows an importer keeps: sorted by time, a repeated time kept once (its
        most accurate row, the first of equals).

        Returns ``(t, lat, lon, speed, accuracy, bearing, fault)``.
        """
        rank = np.where(np.isnan(self.accuracy), np.inf, self.accuracy)
        order = np.lexsort((np.arange(self.t.size), rank, self.t))
        t = self.t[order]
        keep = np.ones(t.size, dtype=bool)
        keep[1:] = np.diff(t) > 0
        cols = (self.t, self.lat, self.lon, self.speed, self.accuracy, self.bearing, self.fault)
        return tuple(c[order][keep] for c in cols)


def offset_latlon(lat, lon, east_m, north_m):
    """Latitude and longitude moved by metres east and north (local spherical scale)."""
    lat = np.asarray(lat, dtype=float)
    new_lat = lat + np.degrees(np.asarray(north_m) / EARTH_RADIUS_M)
    new_lon = np.asarray(lon, dtype=float) + np.degrees(
        np.asarray(east_m) / (EARTH_RADIUS_M * np.cos(np.radians(lat))))
    return new_lat, new_lon


def error_m(lat, lon, lat_true, lon_true) -> np.ndarray:
    """(east, north) metres of each fix from the true position, ``(n, 2)``."""
    north = np.radians(np.asarray(lat) - lat_true) * EARTH_RADIUS_M
    east = np.radians(np.asarray(lon) - lon_true) * EARTH_RADIUS_M * np.cos(np.radians(lat_true))
    return np.column_stack((east, north))


def _poisson_starts(rng, n_fixes: int, rate_per_min: float, lo: int, width: int) -> list[int]:
    count = rng.poisson(rate_per_min * n_fixes / 60.0)
    if count == 0 or n_fixes - width - lo <= 0:
        return []
    return sorted(int(i) for i in rng.integers(lo, n_fixes - width, size=count))


def apply_gps_faults(
    t: np.ndarray,
    lat: np.ndarray,
    lon: np.ndarray,
    speed: np.ndarray,
    accuracy: np.ndarray,
    bearing: np.ndarray,
    *,
    faults: GpsFaults,
    rng: np.random.Generator,
    true_position,
) -> tuple[GpsLog, list[tuple[float, float]]]:
    """Spoil clean 1 Hz fixes as real phones do; the file's rows and the gaps.

    Parameters
    ----------
    t, lat, lon, speed, accuracy, bearing : (n,) arrays
        The clean fixes, one a second (times in the recording's seconds).
    faults : GpsFaults
    rng : numpy.random.Generator
    true_position : callable
        ``true_position(t) -> (lat, lon)``: where the phone really was at times ``t``.

    Returns
    -------
    log : GpsLog
        The rows in file order, each labelled.
    gaps : list of (float, float)
        The intervals (recording seconds) in which fixes were dropped: gaps of
        several seconds and single missed fixes (the interval between the fixes
        either side).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(120.0)
    >>> pos = lambda tt: (37.0 + 1e-5 * np.asarray(tt), np.full(np.shape(tt), -80.0))
    >>> lat, lon = pos(t)
    >>> log, gaps = apply_gps_faults(t, lat, lon, np.full(120, 1.1), np.full(120, 5.0),
    ...                              np.zeros(120), faults=GpsFaults(),
    ...                              rng=np.random.default_rng(3), true_position=pos)
    >>> str(log.fault[0]), bool(log.accuracy[0] >= 200.0)
    ('first_fix', True)
    """
    n = t.size
    lat, lon = lat.astype(float).copy(), lon.astype(float).copy()
    speed, accuracy, bearing = speed.astype(float).copy(), accuracy.astype(float).copy(), \
        bearing.astype(float).copy()
    fault = np.full(n, "", dtype=object)
    dropped = np.zeros(n, dtype=bool)
    reacquired: list[int] = []  # fix indices at which the receiver starts to settle

    # 1. the first fix
    k0 = min(int(rng.integers(faults.first_fix_count[0], faults.first_fix_count[1] + 1)), n - 1)
    lo_acc, hi_acc = np.log(faults.first_fix_accuracy_m[0]), np.log(faults.first_fix_accuracy_m[1])
    acc0 = float(np.exp(rng.uniform(lo_acc, hi_acc)))
    off = min(acc0 * rng.uniform(*faults.first_fix_offset_share), faults.first_fix_max_offset_m)
    ang = rng.uniform(0, 2 * np.pi)
    lat_t, lon_t = true_position(t[:k0])
    lat[:k0], lon[:k0] = offset_latlon(lat_t, lon_t, off * np.sin(ang) + rng.normal(0, 5, k0),
                                       off * np.cos(ang) + rng.normal(0, 5, k0))
    accuracy[:k0] = np.round(acc0 * rng.uniform(0.9, 1.1, k0), 1)
    speed[:k0] = np.nan
    bearing[:k0] = np.nan
    fault[:k0] = "first_fix"
    reacquired.append(k0)

    # 2. network fall-backs (kept apart from the start and from each other)
    extra: list[tuple] = []  # rows that are not one of the 1 Hz fixes, with their place
    busy = np.zeros(n, dtype=bool)
    busy[: k0 + 15] = True
    for i_s in _poisson_starts(rng, n, faults.network_per_min, k0 + 15, 12):
        m = int(rng.integers(faults.network_fixes[0], faults.network_fixes[1] + 1))
        if busy[i_s:i_s + m + 12].any():
            continue
        busy[i_s:i_s + m + 12] = True
        jump = rng.uniform(*faults.network_jump_m)
        ang = rng.uniform(0, 2 * np.pi)
        coarse = rng.uniform() < faults.network_coarse_share
        acc_n = round(float(rng.uniform(*faults.network_coarse_accuracy_m)), 1) if coarse \
            else faults.network_accuracy_m
        lat_c, lon_c = true_position(np.array([t[i_s]]))
        # the first network fix carries the time of the GPS fix before it; the rest
        # come at irregular times before the GPS is back at fix i_s + m + 1
        times = [t[i_s]] + sorted(rng.uniform(t[i_s] + 0.05, t[i_s + m] + 0.9, m - 1))
        for tt in times:
            la, lo_ = offset_latlon(lat_c, lon_c,
                                    jump * np.sin(ang) + rng.normal(0, faults.network_jitter_m),
                                    jump * np.cos(ang) + rng.normal(0, faults.network_jitter_m))
            extra.append((i_s, float(tt), float(la[0]), float(lo_[0]), np.nan, acc_n, np.nan,
                          "network"))
        dropped[i_s + 1:i_s + m + 1] = True
        reacquired.append(i_s + m + 1)

    # 3. settling after each re-acquisition: accuracy and error shrink together
    t_since = np.full(n, np.inf)
    for k in reacquired:
        if k < n:
            t_since[k:] = np.minimum(t_since[k:], t[k:] - t[k])
    excess = (faults.settling_accuracy_m - accuracy) * np.exp(-t_since / faults.settling_time_s)
    settling = (excess > 1.0) & (fault == "") & ~dropped
    if settling.any():
        # an error within the accuracy: a share of its excess, in one direction
        ang = rng.uniform(0, 2 * np.pi)
        direction = rng.uniform(0.2, 0.8) * np.array([np.sin(ang), np.cos(ang)])
        lat[settling], lon[settling] = offset_latlon(
            lat[settling], lon[settling], excess[settling] * direction[0],
            excess[settling] * direction[1])
        accuracy[settling] = np.round(accuracy[settling] + excess[settling], 1)
        fault[settling] = "settling"

    # 4. gaps and missed fixes
    gaps: list[tuple[float, float]] = []
    for i_g in _poisson_starts(rng, n, faults.gap_per_min, k0 + 5, 10):
        length = rng.uniform(*faults.gap_s)
        hole = (t > t[i_g]) & (t < t[i_g] + length) & ~busy
        dropped |= hole
    dropped |= (rng.uniform(size=n) < faults.missed_prob) & ~busy & (np.arange(n) > k0)

    # 5. repeated and late fixes among the good ones
    good = (fault == "") & ~dropped & ~busy
    good[0] = False
    rep = np.flatnonzero(good & (rng.uniform(size=n) < faults.repeated_prob))
    for i in rep:
        j = i - 1
        while j > 0 and dropped[j]:
            j -= 1
        lat[i], lon[i], speed[i], accuracy[i], bearing[i] = lat[j], lon[j], speed[j], \
            accuracy[j], bearing[j]
        fault[i] = "repeated"
    good &= fault == ""
    late = {int(i) for i in np.flatnonzero(good & (rng.uniform(size=n) < faults.late_prob))
            if i + 1 < n and not dropped[i + 1]}

    kept = np.flatnonzero(~dropped)
    edges = np.concatenate(([-1], kept, [n]))
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        if b - a > 1 and a >= 0 and b < n and not busy[a + 1:b].all():
            gaps.append((float(t[a]), float(t[b])))

    # rows in file order
    rows = []
    for i in kept:
        rows.append((float(t[i]), lat[i], lon[i], speed[i], accuracy[i], bearing[i], fault[i]))
        rows.extend(e[1:] for e in extra if e[0] == i)
    for i in sorted(late, reverse=True):
        a = next(k for k, r in enumerate(rows) if r[0] == float(t[i]) and r[6] == "")
        if a + 1 < len(rows) and rows[a + 1][6] == "" and rows[a + 1][0] > rows[a][0]:
            rows[a], rows[a + 1] = rows[a + 1], (*rows[a][:6], "late")
    cols = list(zip(*rows, strict=True))
    log = GpsLog(*(np.array(c, dtype=float) for c in cols[:6]), np.array(cols[6], dtype=object))
    return log, gaps
