"""Speed bumps and potholes: the profile's excursions and the impacts the car felt.

Two detectors look at every trip (docs/method.md, "Anomalies"):

- **The profile.** A candidate is a peak of the deechoed profile above a local
  baseline (a moving median, which a feature up to a few metres long does not
  pull), higher than a threshold that grows with the road's own roughness (a
  moving robust deviation of the residual). Its height is then measured
  against the road on either side of it: a robust level of the profile over a
  few metres just outside the feature on each side, joined by a straight line
  across it; the feature's extent is found again from that line, and again,
  until it settles. A speed table 8 m long thereby keeps its height, where the
  moving median alone, dragged up by the table, would halve it.
- **The impact** (:mod:`app.engine.impact`): the jolt a short, sharp feature
  (a metal bump, a pothole's edge, a joint) gives the wheels, which the profile
  barely shows.

An impact where the profile has an event confirms it (``detected_by="both"``);
an impact with no event becomes an anomaly of its own (``"impact"``) when its
jolt is large enough, its type from the sign of the jolt's first big swing (the
profile's sign is unreliable over a feature it cannot resolve: on simulated
trips it typed two bridged potholes as bumps where the swing typed none), its
height the profile's, flagged ``height_resolved=False`` when the feature is too
short for the profile to show its height. The rear axle's hit, a wheelbase
later, is the same feature. A feature and its lobes are one event: SMND's
ringing, a rebound and any echo the deechoing left behind sit within a wheelbase
and a few metres of the feature, weaker than it, with no impact of their own.
Every anomaly gets the peak vertical acceleration felt at the phone around it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import ndimage

from app.engine.filters import running_mean
from app.engine.impact import Impact, ImpactSettings, find_impacts
from app.engine.orientation import VerticalSignal
from app.engine.results import Anomaly, Profile
from app.engine.robust import MAD_TO_SIGMA, abs_local_max, robust_sigma, runs

#: The moving median's window (m) of :func:`baseline` by default (the deechoing's
#: residual uses it too): more than twice the common features (humps up to 4 m).
BASELINE_WINDOW_M = 10.0
#: The window (m) of the moving robust deviation of the residual by default.
NOISE_WINDOW_M = 60.0
#: Grid points interpolated at once from a sub-grid.
_BLOCK = 1 << 16


@dataclass(frozen=True)
class DetectionSettings:
    """Settings of the detectors (m unless said).

    "Simulated trips" below are half-car trips of ``app.simulator`` on training
    seeds (1 to 99; the benchmarks use others); "realistic tuning trips" are
    :func:`app.simulator.scenario.realistic_trip` on its tuning seeds 0 to 79.
    """

    #: The smallest excursion reported (m): potholes of moderate severity start
    #: at 25 mm (docs/method.md, "Potholes"); street humps are 7.5 to 10 cm high
    #: (docs/method.md, "Speed humps, tables and bumps").
    min_height_m: float = 0.025
    #: ... and it must stand this many local robust sigmas above the residual's
    #: noise (set on the simulated trips, ISO 8608 classes A to C, when the
    #: detector was first written).
    snr: float = 4.5
    #: A first pass keeps peaks at this share of the thresholds: a feature
    #: longer than half the baseline's window drags the moving median up and
    #: shows only part of its height until it is measured against its sides. On
    #: the realistic tuning trips the first-pass peaks of the 5 to 10 m features
    #: finally kept were as low as 0.62 of the threshold (one in ten under 1).
    candidate_share: float = 0.6
    #: A feature's extent runs to where it falls to this share of its height.
    edge_fraction: float = 0.2
    #: Peaks are local maxima of |residual| over this half-width (m): narrower
    #: than the gap between a feature and its own lobes (about 1.5 m), so that a
    #: lobe stays a peak of its own and is judged as a lobe.
    peak_window_m: float = 0.75
    #: The moving median of the first pass: its window, the sub-grid it is
    #: computed on (101 points per window, interpolated back) and the running
    #: mean that smooths the median's steps, shorter than any hump (m).
    baseline_window_m: float = BASELINE_WINDOW_M
    baseline_step_m: float = 0.1
    baseline_smooth_m: float = 2.0
    #: The moving robust deviation of the residual: window and sub-grid (m); 60
    #: m hold a few hundred independent values of the residual even on a road
    #: with a feature every 25 m (the simulator's closest spacing).
    noise_window_m: float = NOISE_WINDOW_M
    noise_step_m: float = 0.25
    #: The road on either side of a feature: a window of ``side_window_m`` that
    #: starts ``side_gap_m`` beyond the feature's edge (its foot, under
    #: ``edge_fraction``, stays out). Its median is the road's level there. The
    #: real humps of issue 7 rise 5 to 11 cm above the road 3 to 8 m from
    #: their centres.
    side_gap_m: float = 0.5
    side_window_m: float = 3.0
    #: Rounds of (sides, line, extent): on the realistic tuning trips eight
    #: rounds instead of three changed neither the recall nor the heights.
    refine_rounds: int = 3
    #: The longest feature (m): speed tables reach 8 m (docs/method.md, "Speed
    #: humps, tables and bumps"), and the profile lengthens them (its smoothing,
    #: and the rear axle's echo where deechoing leaves some): tables of 6.1 to 8
    #: m measured 6.2 to 10.3 m on the realistic tuning trips. A longer
    #: excursion is the road's roughness, which IRI describes.
    max_length_m: float = 12.0
    #: length = width at ``edge_fraction`` of the height times this factor (a
    #: round or sinusoidal bump is wider at its foot than at 20 % of its
    #: height; fitted on the simulated trips).
    length_factor: float = 1.12
    #: Potholes are up to 1.5 m long in the simulator and rarely longer than
    #: 2 m on roads; a depression longer than this is a sag of the road, which
    #: its roughness (IRI) describes.
    max_pothole_length_m: float = 2.5
    #: A feature longer than ``long_m`` must rise at least ``min_long_height_m``:
    #: the road's own long waves would otherwise pass for humps once measured
    #: against their sides (measured as here, an ISO 8608 class C road's waves of
    #: 5 m have an RMS of about 1 cm), and long humps and tables are built 7.5 to
    #: 10 cm high.
    long_m: float = 2.5
    min_long_height_m: float = 0.035
    #: Longer than ``hump_m``, a feature must rise at least ``min_hump_height_m``:
    #: only street humps and speed tables are that long, and they are built 7.5
    #: to 10 cm high (docs/method.md, "Speed humps, tables and bumps"); the
    #: engine's profile shows them at 5 to 11 cm (issue 7's real humps; 5 to 8.4
    #: cm for simulated 4.7 to 8 m ones), while the simulated roads' long waves
    #: that passed the other rules rose 3.5 to 4.2 cm over 5 to 7.3 m.
    hump_m: float = 4.5
    min_hump_height_m: float = 0.045
    #: Longer than ``table_m``, only a speed table (built 7.6 to 10 cm high, ITE's
    #: 22-foot table), measured long by the profile: such a feature must rise
    #: ``min_table_height_m``. On the realistic tuning trips 0 to 159, the 15 true
    #: tables and humps measured over 8.4 m rose 7.7 to 11.7 cm, the 5 false
    #: features that long (the road's waves, a pocket's rocking) 4.5 to 4.7 cm.
    table_m: float = 8.4
    min_table_height_m: float = 0.06
    #: ... and stand ``long_snr`` sigmas above the road's own excursions at its
    #: length: the same measure (the profile against the line across its sides)
    #: taken everywhere within ``noise_window_m`` of it, on a sub-grid of
    #: ``long_step_m``. The road's waves grow with their length (ISO 8608: the
    #: displacement's spectrum falls as the wavenumber squared). Simulated humps
    #: and tables of 3.7 to 8 m stood 3.4 sigmas and more above them.
    long_snr: float = 3.0
    long_step_m: float = 0.25
    #: Narrower than this, an excursion is noise the tyre could not feel
    #: (unless an impact says otherwise).
    min_length_m: float = 0.2
    #: Lobes: a weaker excursion (of either sign) within the echo lag plus this
    #: (m) of a stronger event's extent, under ``lobe_fraction`` of its height and
    #: with no impact of its own, is part of it: SMND's ringing, a rebound or a
    #: residual echo. Issue 7's false bumps lay 5 to 6 m from a real feature,
    #: within a wheelbase (2.4 to 3.1 m) and 3.5 m of its edge. On 48 simulated
    #: trips and the realistic tuning trips, 0.75 left 2 and 20 false anomalies
    #: where 0.6 left 3 and 23, with the same recall.
    lobe_reach_m: float = 3.5
    lobe_fraction: float = 0.75
    #: The wheelbase assumed for pairing hits when no echo lag was found (m): a
    #: mid-size passenger car (2.4 to 3.1 m, the simulator's range).
    default_wheelbase_m: float = 2.7
    #: confidence = 1 - exp(-(snr - threshold + offset) / scale), clipped to
    #: 0..1, for the profile (in sigmas over ``snr``) and for an impact (its
    #: strength over ``ImpactSettings.threshold`` alone, over its
    #: ``pair_threshold`` when it confirms an event; ``impact_confidence_scale``);
    #: two detectors that agree combine as independent evidence,
    #: 1 - (1 - c1)(1 - c2). It is calibrated
    #: roughly: on the realistic tuning trips (seeds 0 to 59) anomalies of
    #: confidence 0.5 to 0.8 were true in 6 of 9, 0.8 and above in 94 to 96 % of
    #: 228, under 0.5 in 1 of 4.
    confidence_offset: float = 1.0
    confidence_scale: float = 3.0
    impact_confidence_scale: float = 1.0
    #: An impact and an event are the same feature when the impact lies within
    #: the event's extent widened by this (m) plus ``match_slack_s`` of travel:
    #: both share the odometry, so the GPS's error cancels out, and the impacts
    #: of simulated features lay within 1.1 m of the front wheel's arrival at
    #: them (10th to 90th percentile, 3 to 22 m/s).
    match_slack_m: float = 1.0
    match_slack_s: float = 0.05
    #: The tyre's contact patch (m): a feature shorter than it is not followed
    #: by the tyre, whose deflection, not the road, makes the height the car
    #: feels (about 0.2 to 0.3 m for passenger cars, issue 7).
    contact_patch_m: float = 0.25
    #: The profile resolves a feature's height when the car crosses it in at
    #: least this long (s) and over at least this many samples of the
    #: accelerometer. On 240 features of 0.2 to 3 m crossed at 3 to 22 m/s by
    #: 50 and 100 Hz phones (simulated), the 164 so judged resolved had height
    #: errors of 0.70 cm median and 1.65 cm at the 90th percentile, the other 50
    #: of 2.46 cm median (the profile shows them at about half their height).
    min_resolved_s: float = 0.05
    min_resolved_samples: float = 4.0
    #: An impact with no event becomes an anomaly, and keeps a weaker excursion
    #: from being taken for a lobe, when its jolt (peak |vertical acceleration|
    #: at the phone) reaches this (m/s^2): a fifth of g, three times the RMS of
    #: ordinary driving on rough streets (0.6 m/s^2 at 50 Hz, issue 7); the real
    #: metal bumps gave 5 to 10 m/s^2 peak to peak. Weaker impacts still confirm
    #: a profile event.
    min_jolt_mps2: float = 2.0
    #: ... or when both axles hit it a wheelbase apart, which only a road feature
    #: does, and its strength reaches this, however soft the phone's mount: a
    #: pocket's cushion takes most of a 12 m/s pothole's jolt away (realistic
    #: tuning trips 0 to 159: 3 cm potholes at 12 m/s in pockets gave jolts of 1.2
    #: to 2 m/s^2 at strengths of 3.4 to 7.2; the paired impacts away from any
    #: feature that were that soft reached 3.1, and 4.1 once).
    soft_pair_strength: float = 4.0
    #: An impact that no profile event confirms becomes an anomaly of its own only at
    #: this strength (``ImpactSettings.threshold`` finds it, and a weaker one still
    #: confirms an event): on the realistic tuning trips 0 to 159, the 13 impacts
    #: alone that were no feature reached 2.6 to 3.5, 12 of them a phone in a
    #: compliant holder, whose resonance rings on; 6 of the 124 at features were that
    #: weak (3 cm potholes at 12 m/s on soft mounts).
    alone_strength: float = 3.6
    #: A feature the profile alone found must have been felt: a smooth bump of
    #: height h and length L crossed at speed v moves the wheel with a peak
    #: acceleration of about h (2 pi v / L)^2 / 2 (a raised cosine's), and the body
    #: above the wheel-hop band follows it within a factor of a few. A profile-only
    #: anomaly whose jolt is under ``felt_share`` of that, where that is at least
    #: ``felt_check_mps2``, is dropped: the phone saw a shape the car did not feel
    #: (a phone in a pocket rocking on its cushion). Set on the realistic tuning
    #: trips (seeds 0 to 79), where it removed such false bumps of 7 to 9 cm with
    #: jolts of 0.3 to 0.6 m/s^2 and no true feature.
    felt_share: float = 0.25
    felt_check_mps2: float = 2.0
    #: The profile's excursion near such an impact is its feature only when it is
    #: no longer than this (m): what an impact alone finds is short (metal bumps,
    #: pothole edges, joints; potholes up to ``max_pothole_length_m``); a longer
    #: excursion there is the road's own wave.
    impact_max_length_m: float = 2.5
    #: The severity is the peak |vertical acceleration| from this long (s)
    #: before the front wheel reaches the feature to this long after the rear
    #: wheel leaves it: a wheel-hop ring and a holder's decay last about that.
    severity_pad_s: float = 0.25
    #: An event shorter than this many times :func:`resolvable_length_m`, confirmed
    #: by an impact whose first swing disagrees with its sign, takes the impact's
    #: type: on realistic simulated trips (tuning seeds 0 to 79, 146 events with
    #: an impact) the two disagreed 9 times under 1.5 times the resolvable length,
    #: and the impact was right 7 times; above it they disagreed 9 times and the
    #: profile was right every time.
    impact_types_below: float = 1.5
    #: ... provided the profile shows an excursion of the impact's sign there at
    #: least this share of the event's own height.
    impact_type_share: float = 0.25
    #: An impact alone takes the sign opposite to its first swing when the profile's
    #: excursion of that sign near it is less than this share of the opposite one's.
    impact_sign_share: float = 0.7
    impact: ImpactSettings = field(default_factory=ImpactSettings)


@dataclass(frozen=True)
class Detection:
    """One event on the grid: indices of start, peak and end, signed height, confidence,
    and its length (m; NaN when not measured)."""

    start: int
    peak: int
    end: int
    height_m: float
    snr: float
    confidence: float
    length_m: float = float("nan")


def _coarse_filter(x: np.ndarray, step: int, size: int, fn) -> np.ndarray:
    coarse = fn(x[::step], size=max(3, size | 1), mode="nearest")
    return _from_coarse(coarse, step, x.size)


def _from_coarse(coarse: np.ndarray, step: int, n: int) -> np.ndarray:
    """Values on the sub-grid of every ``step``-th point, interpolated back to all ``n``
    (block after block: no array of the ``n`` indices)."""
    at = np.arange(0, n, step, dtype=float)[: coarse.size]
    out = np.empty(n)
    for i in range(0, n, _BLOCK):
        out[i: i + _BLOCK] = np.interp(np.arange(i, min(n, i + _BLOCK), dtype=float), at, coarse)
    return out


def _fill_gaps(profile: np.ndarray) -> np.ndarray:
    """The profile with its gaps (NaN) bridged linearly and held at the ends (0 when all
    NaN): a copy when there are gaps, the profile itself when there are none."""
    x = np.asarray(profile, dtype=float)
    finite = np.isfinite(x)
    if finite.all():
        return x
    x = x.copy()
    if not finite.any():
        x[:] = 0.0
        return x
    for a, b in runs(~finite):
        # a gap lies between two finite neighbours (one at either end of the profile)
        ends = [i for i in (a - 1, b) if 0 <= i < x.size]
        x[a:b] = np.interp(np.arange(a, b, dtype=float), ends, x[ends])
    return x


def baseline(profile: np.ndarray, spacing_m: float, window_m: float = BASELINE_WINDOW_M, *,
             step_m: float = 0.1, smooth_m: float = 2.0) -> np.ndarray:
    """Local baseline: a moving median over ``window_m`` (on a ``step_m`` sub-grid),
    smoothed by a running mean over ``smooth_m``; gaps (NaN) are bridged linearly.

    Examples
    --------
    A 1 m bump on a slope leaves the baseline on the slope:

    >>> dx = 0.05
    >>> s = np.arange(0, 100, dx)
    >>> road = 0.001 * s + 0.05 * (np.abs(s - 50) < 0.5)
    >>> b = baseline(road, dx)
    >>> bool(abs(b[1000] - 0.001 * s[1000]) < 0.002)
    True
    """
    step = max(1, int(round(step_m / spacing_m)))
    med = _coarse_filter(_fill_gaps(profile), step, int(round(window_m / (spacing_m * step))),
                         ndimage.median_filter)
    smooth = max(1, int(round(smooth_m / spacing_m)))
    return running_mean(med, smooth)


def local_residual(profile: np.ndarray, spacing_m: float,
                   window_m: float = BASELINE_WINDOW_M, *, step_m: float = 0.1,
                   smooth_m: float = 2.0) -> np.ndarray:
    """The profile minus its :func:`baseline` (same arguments); 0 in gaps (NaN)."""
    r = baseline(profile, spacing_m, window_m, step_m=step_m, smooth_m=smooth_m)
    np.subtract(profile, r, out=r)
    r[~np.isfinite(profile)] = 0.0
    return r


def local_sigma(residual: np.ndarray, usable: np.ndarray, spacing_m: float,
                window_m: float = NOISE_WINDOW_M, *, step_m: float = 0.25) -> np.ndarray:
    """Moving robust standard deviation of the usable residual: ``MAD_TO_SIGMA``
    times the moving median of |residual| (the residual's median is zero by
    construction), over ``window_m`` on a ``step_m`` sub-grid."""
    step = max(1, int(round(step_m / spacing_m)))
    coarse = np.where(usable[::step], np.abs(residual[::step]), np.nan)
    good = np.isfinite(coarse)
    fill = np.nanmedian(coarse) if good.any() else 0.0
    coarse = np.where(good, coarse, fill)
    size = max(3, int(round(window_m / (spacing_m * step))) | 1)
    med = ndimage.median_filter(coarse, size=size, mode="nearest")
    sigma = _from_coarse(med, step, residual.size)
    sigma *= MAD_TO_SIGMA
    return sigma


def _confidence(excess: float, offset: float, scale: float) -> float:
    return float(np.clip(1.0 - np.exp(-(excess + offset) / scale), 0.0, 1.0))


def _walk(r: np.ndarray, p: int, level: float, limit: int) -> tuple[int, int]:
    """The run around ``p`` where ``r`` exceeds ``level``, at most ``limit`` samples each way."""
    lo = p
    while lo > 0 and p - lo < limit and r[lo - 1] > level:
        lo -= 1
    hi = p
    while hi < r.size - 1 and hi - p < limit and r[hi + 1] > level:
        hi += 1
    return lo, hi


def _extent(residual: np.ndarray, sign: float, p: int, level: float,
            limit: int) -> tuple[int, int]:
    """:func:`_walk` over ``sign * residual``, of which it reads only ``limit`` either side."""
    a = max(0, p - limit)
    lo, hi = _walk(sign * residual[a: p + limit + 1], p - a, level, limit)
    return a + lo, a + hi


def _threshold(sigma, s: DetectionSettings):
    """The height an event must reach where the residual's local deviation is ``sigma``
    (a number, or an array: then a new one, built in place)."""
    height = np.multiply(s.snr, sigma)
    return np.maximum(s.min_height_m, height, out=height if np.ndim(height) else None)


def _candidates(residual: np.ndarray, sigma: np.ndarray, usable: np.ndarray, half: int,
                s: DetectionSettings) -> np.ndarray:
    """The usable grid points where |residual| is the largest within ``half`` points
    either side and above ``candidate_share`` of the threshold, in order."""
    peak = abs_local_max(residual, half)
    peak &= usable
    at = np.flatnonzero(peak)
    return at[np.abs(residual[at]) > s.candidate_share * _threshold(sigma[at], s)]


def _slack(speed_mps: float, dx: float, s: DetectionSettings) -> int:
    """How far (grid points) an impact may lie outside an event's extent at this speed."""
    return int(round(float(s.match_slack_m + s.match_slack_s * np.nan_to_num(speed_mps)) / dx))


def side_line(
    profile: np.ndarray, lo: int, hi: int, spacing_m: float,
    settings: DetectionSettings = DetectionSettings(),
) -> tuple[float, float, float, float]:
    """The road on either side of ``[lo, hi]``: (left position, left level, right position,
    right level), positions in grid indices; a side outside the profile (or all NaN)
    gives NaN, and :func:`line_across` then holds the other side's level.

    Examples
    --------
    >>> x = np.zeros(400); x[150:250] = 0.08; x[250:] = 0.01
    >>> xl, yl, xr, yr = side_line(x, 150, 249, 0.05)
    >>> round(yl, 3), round(yr, 3)
    (0.0, 0.01)
    """
    gap = int(round(settings.side_gap_m / spacing_m))
    win = max(1, int(round(settings.side_window_m / spacing_m)))
    a0, a1 = max(0, lo - gap - win), max(0, lo - gap)
    b0, b1 = min(profile.size, hi + 1 + gap), min(profile.size, hi + 1 + gap + win)
    left, right = profile[a0:a1], profile[b0:b1]
    left, right = left[np.isfinite(left)], right[np.isfinite(right)]
    yl = float(np.median(left)) if left.size else float("nan")
    yr = float(np.median(right)) if right.size else float("nan")
    return 0.5 * (a0 + a1 - 1), yl, 0.5 * (b0 + b1 - 1), yr


def line_across(sides: tuple[float, float, float, float], idx: np.ndarray) -> np.ndarray:
    """The straight line between the two sides' levels at grid indices ``idx``."""
    xl, yl, xr, yr = sides
    if not np.isfinite(yl):
        yl = yr
    if not np.isfinite(yr):
        yr = yl
    if xr <= xl:
        return np.full(idx.shape, 0.5 * (yl + yr))
    return yl + (yr - yl) * (idx - xl) / (xr - xl)


def measure(
    profile: np.ndarray, lo: int, hi: int, sign: float, spacing_m: float,
    settings: DetectionSettings = DetectionSettings(),
) -> tuple[int, int, int, float] | None:
    """A feature's extent and height against the road on either side of it.

    Starting from the extent ``[lo, hi]``, the sides' levels give a line across
    the feature; its peak (of ``sign``) above the line is the height, and the
    extent is where it stays above ``edge_fraction`` of it; repeated
    ``refine_rounds`` times or until the extent settles.

    Returns
    -------
    (lo, peak, hi, height) in grid indices and m, or None when no excursion of
    that sign stands above the line (or neither side has a level).

    Examples
    --------
    A 6.7 m table 8 cm high: its height above its sides, whatever the first extent:

    >>> dx = 0.05
    >>> s = np.arange(0, 60, dx)
    >>> x = 0.08 * np.clip((3.35 - np.abs(s - 30)) / 1.675, 0, 1)
    >>> lo, pk, hi, h = measure(x, 560, 640, 1.0, dx)
    >>> round(h, 3), round((hi - lo) * dx, 1)
    (0.08, 6.0)
    """
    s = settings
    limit = int(round(s.max_length_m / spacing_m))
    n = profile.size
    result = None
    for _ in range(max(1, s.refine_rounds)):
        sides = side_line(profile, lo, hi, spacing_m, s)
        if not (np.isfinite(sides[1]) or np.isfinite(sides[3])):
            return result
        a, b = max(0, lo - limit), min(n, hi + limit + 1)
        idx = np.arange(a, b)
        r = sign * (profile[a:b] - line_across(sides, idx))
        r = np.where(np.isfinite(r), r, -np.inf)
        inside = r[lo - a: hi - a + 1]
        if not np.isfinite(inside).any() or np.max(inside) <= 0:
            return result
        p = lo - a + int(np.argmax(inside))
        h = float(r[p])
        new_lo, new_hi = _walk(r, p, s.edge_fraction * h, limit)
        result = (a + new_lo, a + p, a + new_hi, sign * h)
        if (a + new_lo, a + new_hi) == (lo, hi):
            break
        lo, hi = a + new_lo, a + new_hi
    return result


def road_sigma(profile: np.ndarray, lo: int, hi: int, length_m: float, spacing_m: float,
               usable: np.ndarray, settings: DetectionSettings = DetectionSettings()) -> float:
    """The road's own excursions at a feature's length around ``[lo, hi]`` (m, a robust sigma).

    At every point within ``noise_window_m`` of the feature (the feature and its
    sides left out), the profile against the mean of the medians of two windows
    of ``side_window_m``, ``length_m / 2 + side_gap_m`` beyond it on either
    side: the statistic a feature of that length is measured with.

    Examples
    --------
    On white roughness of 1 cm the sides' medians over 3 m barely move:

    >>> rng = np.random.default_rng(2)
    >>> x = 0.01 * rng.standard_normal(4000)
    >>> round(road_sigma(x, 1900, 2000, 5.0, 0.05, np.ones(4000, bool)), 3)
    0.011
    """
    s = settings
    step = max(1, int(round(s.long_step_m / spacing_m)))
    half = int(round(0.5 * s.noise_window_m / spacing_m))
    a, b = max(0, lo - half), min(profile.size, hi + half + 1)
    xs = profile[a:b:step]
    ok = usable[a:b:step] & np.isfinite(xs)
    win = max(1, int(round(s.side_window_m / (step * spacing_m))))
    off = int(round((0.5 * length_m + s.side_gap_m + 0.5 * s.side_window_m) / (step * spacing_m)))
    if xs.size <= 2 * off + 1:
        return float("inf")
    med = ndimage.median_filter(np.where(ok, xs, np.nanmedian(xs[ok]) if ok.any() else 0.0),
                                size=win, mode="nearest")
    m = xs[off:-off] - 0.5 * (med[: -2 * off] + med[2 * off:])
    idx = a + step * np.arange(off, xs.size - off)
    keep = ok[off:-off] & ((idx < lo - off * step) | (idx > hi + off * step))
    return robust_sigma(m[keep]) if keep.sum() > 2 * off else float("inf")


@dataclass
class _Event:
    lo: int
    peak: int
    hi: int
    height: float
    snr: float
    length: float


def find_events(
    residual: np.ndarray,
    sigma: np.ndarray,
    usable: np.ndarray,
    spacing_m: float,
    settings: DetectionSettings = DetectionSettings(),
    lag_m: float | None = None,
    *,
    profile: np.ndarray | None = None,
    impacts_m: Sequence[float] = (),
    impact_signs: Sequence[int] | None = None,
    speed_mps: float | np.ndarray = 0.0,
) -> list[Detection]:
    """Events of the profile in order along it, lobes merged into their event.

    Parameters
    ----------
    residual : (n,) array
        The profile minus its moving-median baseline (candidates are its peaks).
    sigma : (n,) array
        Its local robust deviation.
    usable : (n,) bool array
    spacing_m : float
    settings : DetectionSettings
    lag_m : float, optional
        The rear axle's echo lag (m); lobes are looked for this much farther.
    profile : (n,) array, optional
        The profile itself, against whose sides heights are measured (the
        residual when not given).
    impacts_m : sequence of float
        Grid positions (m) of the front wheel's impacts: a weaker excursion with
        an impact of its own (not the stronger event's, nor its rear axle's)
        is a feature, not a lobe.
    impact_signs : sequence of int, optional
        The impacts' first swings (+1 up, -1 down): an impact between two events
        goes to one of its own sign.
    speed_mps : float or (n,) array
        The car's speed along the profile (m/s): an impact may lie
        ``match_slack_m`` plus ``match_slack_s`` of travel outside an event's
        extent and still be its.

    Examples
    --------
    >>> dx = 0.05
    >>> s = np.arange(0, 200, dx)
    >>> r = 0.06 * np.exp(-((s - 80) / 0.4) ** 2) - 0.015 * np.exp(-((s - 81.5) / 0.3) ** 2)
    >>> ev = find_events(r, np.full(s.size, 0.002), np.ones(s.size, bool), dx)
    >>> len(ev), round(float(s[ev[0].peak]), 1), round(ev[0].height_m, 2)
    (1, 80.0, 0.06)
    """
    s = settings
    dx = spacing_m
    x = residual if profile is None else profile
    half = max(1, int(round(s.peak_window_m / dx)))
    peaks = _candidates(residual, sigma, usable, half, s)
    peaks = peaks[np.argsort(-np.abs(residual[peaks]))]
    max_half = int(round(s.max_length_m / dx))
    taken = np.zeros(residual.size, bool)
    events: list[_Event] = []
    for p in peaks:
        if taken[p]:
            continue
        sign = float(np.sign(residual[p]))
        lo, hi = _extent(residual, sign, p, s.edge_fraction * abs(residual[p]), max_half)
        got = measure(x, lo, hi, sign, dx, s)
        if got is None:
            taken[lo: hi + 1] = True
            continue
        lo2, pk, hi2, h = got
        taken[min(lo, lo2): max(hi, hi2) + 1] = True
        length = feature_length_m(x, lo2, pk, hi2, h, dx, s)
        if (abs(h) < _threshold(sigma[pk], s) or not usable[lo2: hi2 + 1].all()
                or length < s.min_length_m or length > s.max_length_m
                or (h < 0 and length > s.max_pothole_length_m)
                or (length > s.hump_m and abs(h) < s.min_hump_height_m)
                or (length > s.table_m and abs(h) < s.min_table_height_m)
                or (length > s.long_m and (abs(h) < s.min_long_height_m or abs(h) < s.long_snr
                                           * road_sigma(x, lo2, hi2, length, dx, usable, s)))):
            continue
        events.append(_Event(lo2, pk, hi2, h, abs(h) / max(float(sigma[pk]), 1e-4), length))
    rear = s.default_wheelbase_m if _lag(lag_m) is None else lag_m
    signs = None if impact_signs is None else np.asarray(impact_signs, dtype=float)
    events = _merge_lobes(events, dx, s, lag_m, np.asarray(impacts_m, dtype=float), speed_mps,
                          rear, signs)
    out = []
    for e in events:
        conf = _confidence(e.snr - s.snr, s.confidence_offset, s.confidence_scale)
        out.append(Detection(e.lo, e.peak, e.hi, float(e.height), float(e.snr), conf,
                             float(e.length)))
    return sorted(out, key=lambda d: d.peak)


def _owners(spans: Sequence[tuple[int, int, int]], hits: np.ndarray, lag_i: int,
            span_signs: Sequence[float] | None = None,
            hit_signs: np.ndarray | None = None) -> np.ndarray:
    """Which event holds each impact: among the events whose extent ``[lo, hi]`` (or
    the same shifted by the echo lag, for the rear axle's hit), widened by its
    slack ``k``, reaches it, one whose sign agrees with the impact's first swing
    (when signs are given), then the nearest; ties go to the earlier span. -1 for
    none.

    Examples
    --------
    >>> _owners([(100, 120, 10), (150, 160, 10)], np.array([95, 145, 180, 300]), 60)
    array([ 0,  1,  0, -1])
    >>> _owners([(100, 120, 10), (125, 140, 10)], np.array([122]), 0, [1, -1], np.array([-1]))
    array([1])
    """
    owner = np.full(hits.size, -1)
    best = np.full(hits.size, np.inf)
    for e, (lo, hi, k) in enumerate(spans):
        for shift in ((0, lag_i) if lag_i else (0,)):
            d = np.maximum(np.maximum(lo + shift - hits, hits - (hi + shift)), 0).astype(float)
            ok = d <= k
            if span_signs is not None and hit_signs is not None:
                d = d + np.where(hit_signs == np.sign(span_signs[e]), 0.0, 2.0 * k + 1.0)
            ok &= d < best
            owner[ok], best[ok] = e, d[ok]
    return owner


def _merge_lobes(events: list[_Event], dx: float, s: DetectionSettings, lag_m: float | None,
                 impacts_m: np.ndarray, speed_mps, rear_lag_m: float,
                 impact_signs: np.ndarray | None = None) -> list[_Event]:
    """Drop an event overlapping a stronger one, or lying within its lobe reach with
    no impact of its own and weaker than it by ``lobe_fraction``; an event with an
    impact outranks one without (the profile may show a short feature's ringing
    larger than the feature), whose lobes it then takes up to ``1 / lobe_fraction``
    of its height."""
    lag = 0.0 if _lag(lag_m) is None else lag_m
    reach = int(round((s.lobe_reach_m + lag) / dx))
    imp = np.round(impacts_m / dx).astype(int) if impacts_m.size else np.zeros(0, int)
    by_height = sorted(events, key=lambda e: -abs(e.height))

    def k(e: _Event) -> int:
        return _slack(speed_mps[e.peak] if np.ndim(speed_mps) else speed_mps, dx, s)

    owner = _owners([(e.lo, e.hi, k(e)) for e in by_height], imp, int(round(rear_lag_m / dx)),
                    [e.height for e in by_height], impact_signs)
    has = [bool(np.any(owner == i)) for i in range(len(by_height))]
    order = sorted(range(len(by_height)), key=lambda i: (not has[i], i))
    kept: list[int] = []
    for i in order:
        e = by_height[i]
        lobe = False
        for j in kept:
            big = by_height[j]
            if e.hi >= big.lo and e.lo <= big.hi:
                lobe = True
                break
            near = e.lo <= big.hi + reach and e.hi >= big.lo - reach
            limit = (1.0 / s.lobe_fraction) if has[j] else s.lobe_fraction
            if near and not has[i] and abs(e.height) < limit * abs(big.height):
                lobe = True
                break
        if not lobe:
            kept.append(i)
    return [by_height[i] for i in kept]


def feature_length_m(profile: np.ndarray, lo: int, peak: int, hi: int, height: float,
                     spacing_m: float, settings: DetectionSettings = DetectionSettings()) -> float:
    """A feature's length: its width at ``edge_fraction`` of its height above the line
    across its sides, interpolated between grid points, times ``length_factor``."""
    s = settings
    a, b = max(0, lo - 1), min(profile.size, hi + 2)
    r = profile[a:b] - line_across(side_line(profile, lo, hi, spacing_m, s), np.arange(a, b))
    local = Detection(lo - a, peak - a, hi - a, height, 0.0, 0.0)
    return width_m(local, spacing_m, r, s.edge_fraction) * s.length_factor


def width_m(detection: Detection, spacing_m: float, residual: np.ndarray, fraction: float) -> float:
    """Width of the event where the residual exceeds ``fraction`` of its peak,
    interpolated between grid points."""
    h = detection.height_m
    lvl = fraction * abs(h)
    sgn = np.sign(h)
    lo, hi = detection.start, detection.end

    def cross(i_in: int, i_out: int) -> float:
        v_in, v_out = residual[i_in] * sgn, residual[i_out] * sgn
        if v_in == v_out:
            return float(i_in)
        return i_in + (i_out - i_in) * (v_in - lvl) / (v_in - v_out)

    left = cross(lo, lo - 1) if lo > 0 else float(lo)
    right = cross(hi, hi + 1) if hi < residual.size - 1 else float(hi)
    return max(0.0, right - left) * spacing_m


@dataclass(frozen=True)
class GridImpact:
    """An impact placed on the profile's grid: its front wheel's hit at ``s_m`` (m, the
    odometry's distance), on grid point ``index``."""

    impact: Impact
    s_m: float
    index: int


def _rear_delay(t: np.ndarray, odometry, lag_m: float) -> np.ndarray:
    """Seconds from the front wheel's passage to the rear wheel's, at the times ``t``."""
    s = odometry.value("distance_m", t)
    s += lag_m
    delay = odometry.time_at_distance(s)
    delay -= t
    return delay


def grid_impacts(vertical: Sequence[VerticalSignal], odometry, grid: np.ndarray,
                 usable: np.ndarray, *, echo_lag_m: float | None,
                 settings: DetectionSettings = DetectionSettings()) -> tuple[GridImpact, ...]:
    """The impacts of every part (:func:`app.engine.impact.find_impacts`) whose front
    wheel's hit falls on a usable grid point, in the parts' order.

    They need the time signals, the odometry and the grid, not the profile: the
    pipeline finds them before the profile's positions are built, so that their
    filters, which run over whole parts, do not add to that memory. The rear axle's
    hit is looked for ``echo_lag_m`` later (``default_wheelbase_m`` without a lag).
    """
    s = settings
    lag_m = _lag(echo_lag_m)
    lag_m = s.default_wheelbase_m if lag_m is None else lag_m
    out = []
    dx = float(grid[1] - grid[0]) if grid.size > 1 else 1.0
    for v in vertical:
        t = v.t
        delay = _rear_delay(t, odometry, lag_m)
        speed = odometry.value("speed_mps", t)
        del t
        for imp in find_impacts(v, s.impact, rear_delay_s=delay, speed_mps=speed):
            at = float(odometry.value("distance_m", imp.t))
            i = int(round((at - grid[0]) / dx))
            if 0 <= i < grid.size and usable[i]:
                out.append(GridImpact(imp, at, i))
    return tuple(out)


def _lag(echo_lag_m: float | None) -> float | None:
    """The echo's lag when there is one (finite), else None."""
    return echo_lag_m if echo_lag_m is not None and np.isfinite(echo_lag_m) else None


def _severity(vertical: Sequence[VerticalSignal], t0: float, t1: float) -> float:
    """Peak |vertical acceleration| (m/s^2) over [t0, t1]; NaN when no sample lies there."""
    best = float("nan")
    for v in vertical:
        i0 = int(np.ceil((t0 - v.t0) * v.fs))
        i1 = int(np.floor((t1 - v.t0) * v.fs)) + 1
        i0, i1 = max(0, i0), min(v.acc.size, i1)
        if i1 > i0:
            m = float(np.max(np.abs(v.acc[i0:i1])))
            best = m if not np.isfinite(best) else max(best, m)
    return best


def find_anomalies(
    profile: Profile,
    usable: np.ndarray,
    vertical: Sequence[VerticalSignal],
    odometry,
    *,
    echo_lag_m: float | None,
    front_offset_m: float,
    settings: DetectionSettings = DetectionSettings(),
    hits: Sequence[GridImpact] | None = None,
) -> tuple[Anomaly, ...]:
    """The anomalies of one trip: the engine's detection step.

    Parameters
    ----------
    profile : Profile
        The deechoed road profile on its distance grid.
    usable : (n,) bool array
        Grid points where the profile can be trusted (moving, phone at rest in
        its holder, trusted distance, away from the edges of a part).
    vertical : sequence of VerticalSignal
        The vertical acceleration of every part (time domain): the impacts are
        found in it, and every anomaly's severity is read from it.
    odometry : Odometry
        Time to distance and position (``at(t)`` and ``time_at_distance(s)``).
    echo_lag_m : float or None
        The rear axle's echo lag (m) when one was found; ``default_wheelbase_m``
        pairs the axles' hits otherwise.
    front_offset_m : float
        How far the front wheel is ahead of the phone (m).
    settings : DetectionSettings
    hits : sequence of GridImpact, optional
        The impacts, when :func:`grid_impacts` already found them with the same
        grid, usable points and echo lag; found here otherwise.

    Returns
    -------
    tuple of Anomaly, in order along the trip.
    """
    s = settings
    odo = odometry
    dx = profile.spacing_m
    grid = profile.distance_m
    e = profile.elevation_m
    finite = np.isfinite(e)
    usable = usable & finite
    if not usable.any():
        return ()
    lag = _lag(echo_lag_m)
    if hits is None:
        hits = grid_impacts(vertical, odo, grid, usable, echo_lag_m=lag, settings=s)
    resid = local_residual(e, dx, s.baseline_window_m, step_m=s.baseline_step_m,
                           smooth_m=s.baseline_smooth_m)
    x = _fill_gaps(e)
    sigma = local_sigma(resid, usable, dx, s.noise_window_m, step_m=s.noise_step_m)
    speed = profile.speed_mps
    strong = [h for h in hits if _felt_hard(h.impact, s)]
    events = find_events(resid, sigma, usable, dx, s, lag_m=lag, profile=x,
                         impacts_m=[h.s_m - grid[0] for h in strong],
                         impact_signs=[h.impact.first_sign for h in strong], speed_mps=speed)
    lag_i = int(round((lag if lag is not None else s.default_wheelbase_m) / dx))
    events = sorted(events, key=lambda d: -abs(d.height_m))
    owner = _owners([(d.start, d.end, _slack(speed[d.peak], dx, s)) for d in events],
                    np.array([h.index for h in hits], dtype=int), lag_i,
                    [d.height_m for d in events],
                    np.array([h.impact.first_sign for h in hits], dtype=float))
    claimed = owner >= 0
    out = []
    for i, d in enumerate(events):
        mine = np.flatnonzero(owner == i).tolist()
        conf = d.confidence
        by = "profile"
        if mine:
            by = "both"
            strongest = max(mine, key=lambda j: hits[j].impact.strength)
            d = _typed_by_impact(d, hits[strongest].impact, x, sigma, profile, s, vertical)
            best = hits[strongest].impact.strength
            c_imp = _confidence(best - s.impact.pair_threshold, s.confidence_offset,
                                s.impact_confidence_scale)
            conf = 1.0 - (1.0 - conf) * (1.0 - c_imp)
        out.append(_anomaly(d, x, profile, s, odo, front_offset_m, vertical, lag_i, conf, by))
    # impacts with no event of their own; the strongest first claims its rear hit's place
    for j in sorted(range(len(hits)), key=lambda j: -hits[j].impact.strength):
        if claimed[j]:
            continue
        h = hits[j]
        if not _felt_hard(h.impact, s) or h.impact.strength < s.alone_strength:
            continue
        k = _slack(speed[h.index], dx, s)
        near = [i for i, g in enumerate(hits) if abs(g.index - h.index) <= k
                or abs(abs(g.index - h.index) - lag_i) <= k]
        claimed[near] = True
        out.append(_impact_anomaly(h, x, resid, sigma, profile, s, odo, front_offset_m, vertical,
                                   lag_i, usable))
    return tuple(sorted((a for a in out if a is not None and _felt(a, s)),
                        key=lambda a: a.centre_m))


def _felt_hard(impact: Impact, s: DetectionSettings) -> bool:
    """Whether an impact is one the car felt (``min_jolt_mps2``), or a strong one both
    axles hit a wheelbase apart (``soft_pair_strength``)."""
    return impact.peak_mps2 >= s.min_jolt_mps2 or (
        np.isfinite(impact.t_rear) and impact.strength >= s.soft_pair_strength)


def _pair(i: float, n: int) -> int:
    """The first of the two grid points (of ``n``) around the fractional index ``i``."""
    return max(0, min(int(np.floor(i)), n - 2))


def _at(values: np.ndarray, i: float) -> float:
    """``values`` on the grid linearly interpolated at the fractional index ``i``: as
    ``np.interp(i, np.arange(n), values)``, reading two of them."""
    j = _pair(i, values.size)
    return float(np.interp(i, (j, j + 1), values[j: j + 2]))


def _felt(a: Anomaly, s: DetectionSettings) -> bool:
    """Whether an anomaly the profile alone found was felt as its shape implies
    (see ``DetectionSettings.felt_share``); every other anomaly was felt."""
    if a.detected_by != "profile" or not np.isfinite(a.severity_mps2) or a.length_m <= 0:
        return True
    implied = abs(a.height_m) * (2 * np.pi * a.speed_mps / a.length_m) ** 2 / 2
    return implied < s.felt_check_mps2 or a.severity_mps2 >= s.felt_share * implied


def _typed_by_impact(d: Detection, impact: Impact, x, sigma, profile: Profile,
                     s: DetectionSettings, vertical) -> Detection:
    """A profile event too short for its shape to be trusted takes its type from its
    impact's first swing when the two disagree (``impact_types_below``)."""
    speed = float(profile.speed_mps[d.peak])
    if d.length_m >= s.impact_types_below * resolvable_length_m(speed, _rate(vertical), s) \
            or np.sign(d.height_m) == impact.first_sign:
        return d
    sign = float(impact.first_sign)
    got = measure(x, d.start, d.end, sign, profile.spacing_m, s)
    if got is None:  # nothing of the impact's sign: the profile's excursion is not its shape
        return replace(d, height_m=sign * float(sigma[d.peak]))
    if abs(got[3]) < s.impact_type_share * abs(d.height_m):
        return d
    lo, pk, hi, h = got
    return replace(d, start=lo, peak=pk, end=hi, height_m=h,
                   length_m=feature_length_m(x, lo, pk, hi, h, profile.spacing_m, s))


def resolvable_length_m(speed_mps: float, fs: float,
                        settings: DetectionSettings = DetectionSettings()) -> float:
    """The shortest feature whose height the profile resolves at this speed and rate (m).

    Examples
    --------
    >>> round(resolvable_length_m(12.0, 100.0), 2), round(resolvable_length_m(12.0, 50.0), 2)
    (0.6, 0.96)
    >>> round(resolvable_length_m(3.0, 100.0), 2)
    0.25
    """
    s = settings
    return float(max(s.contact_patch_m, speed_mps * s.min_resolved_s,
                     speed_mps * s.min_resolved_samples / fs))


def _rate(vertical: Sequence[VerticalSignal]) -> float:
    return float(vertical[0].fs) if vertical else 100.0


def _anomaly(d: Detection, x, profile: Profile, s: DetectionSettings, odo, front_offset_m: float,
             vertical, lag_i: int, confidence: float, detected_by: str) -> Anomaly:
    length = d.length_m
    speed = float(profile.speed_mps[d.peak])
    resolved = length >= resolvable_length_m(speed, _rate(vertical), s)
    return _build(profile, odo, front_offset_m, vertical, s, lag_i,
                  lo=d.start, hi=d.end, peak=d.peak, height=d.height_m, length=length,
                  confidence=confidence, resolved=resolved, detected_by=detected_by)


def _impact_anomaly(h: GridImpact, x, resid, sigma, profile: Profile, s: DetectionSettings, odo,
                    front_offset_m: float, vertical, lag_i: int, usable) -> Anomaly | None:
    """An anomaly from an impact alone.

    Its type is the sign of the jolt's first big swing; its height and length
    are the profile's excursion of that sign near the impact (measured against
    its sides; the local noise level and the tyre's contact patch when there is
    none), a length the profile cannot resolve being capped at what it can.
    It starts where the impact places the front wheel's hit (the feature's
    leading edge).
    """
    dx = profile.spacing_m
    n = x.size
    speed = float(profile.speed_mps[h.index])
    k = max(1, _slack(speed, dx, s))
    a, b = max(0, h.index - k), min(n, h.index + k + 1)

    def excursion(sign: float):
        """The profile's excursion of this sign near the impact, if short enough."""
        p = a + int(np.argmax(sign * resid[a:b]))
        lo, hi = _extent(resid, sign, p, s.edge_fraction * max(sign * resid[p], 0.0),
                         int(round(s.max_length_m / dx)))
        got = measure(x, lo, hi, sign, dx, s)
        return got if got is not None and (got[2] - got[0] + 1) * dx <= s.impact_max_length_m \
            else None

    sign = float(h.impact.first_sign)
    got, other = excursion(sign), excursion(-sign)
    if got is not None and other is not None \
            and abs(got[3]) < s.impact_sign_share * abs(other[3]):
        # the first swing said one thing, the profile plainly the other: a cushion
        # (a pocket, a soft holder) smooths a wheel's drop into a hole away, and
        # the far edge's hit is then the first big swing
        sign, got = -sign, other
    shortest = resolvable_length_m(speed, _rate(vertical), s)
    if got is not None:
        lo, pk, hi, height = got
        length = feature_length_m(x, lo, pk, hi, height, dx, s)
        resolved = length >= shortest
        # a tyre feels no less than its contact patch: an unresolved length is
        # reported between that and the shortest length the profile resolves
        length = length if resolved else min(max(length, s.contact_patch_m), shortest)
    else:
        height = sign * float(sigma[h.index])
        length, resolved = s.contact_patch_m, False
    lo = h.index
    hi = min(n - 1, lo + max(1, int(round(length / dx))))
    if not usable[lo: hi + 1].all():
        return None
    conf = _confidence(h.impact.strength - s.impact.threshold, s.confidence_offset,
                       s.impact_confidence_scale)
    return _build(profile, odo, front_offset_m, vertical, s, lag_i, lo=lo, hi=hi,
                  peak=(lo + hi) // 2, height=height, length=length, confidence=conf,
                  resolved=resolved, detected_by="impact")


def _build(profile: Profile, odo, front_offset_m: float, vertical, s: DetectionSettings,
           lag_i: int, *, lo: int, hi: int, peak: int, height: float, length: float,
           confidence: float, resolved: bool, detected_by: str) -> Anomaly:
    grid = profile.distance_m
    n = grid.size
    # centre: the middle of the segment (a flat-topped hump's peak may sit anywhere on top)
    c = 0.5 * (lo + hi)
    j = _pair(c, n)  # the front wheel's time at the centre, from the grid points around it
    t_road = odo.time_at_distance(grid[j: j + 2] + front_offset_m)
    acc = float(odo.value("accuracy_m", float(np.interp(c, (j, j + 1), t_road))))
    t_lo = _at(profile.t, lo) - s.severity_pad_s
    t_hi = _at(profile.t, min(n - 1, hi + lag_i)) + s.severity_pad_s
    return Anomaly(
        type="speed_bump" if height > 0 else "pothole",
        height_m=float(height),
        length_m=float(length),
        start_m=float(grid[lo]),
        end_m=float(grid[hi]),
        centre_m=_at(grid, c),
        lat=_at(profile.lat, c), lon=_at(profile.lon, c),
        start_lat=_at(profile.lat, lo), start_lon=_at(profile.lon, lo),
        end_lat=_at(profile.lat, hi), end_lon=_at(profile.lon, hi),
        speed_mps=float(profile.speed_mps[peak]),
        confidence=float(confidence),
        t=_at(profile.t, c),
        position_accuracy_m=float(acc),
        severity_mps2=_severity(vertical, t_lo, t_hi),
        height_resolved=bool(resolved),
        detected_by=detected_by,
    )
