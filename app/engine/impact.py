"""Impacts: the short, sharp jolts a car feels through its wheels.

A feature shorter than the tyre's contact patch (a metal bump, a pothole's edge,
an expansion joint) barely shows in the deconvolved profile, whose resolution is
that of the car's body (docs/method.md, "Anomalies"), but the wheel hits it: the
unsprung mass rings at its wheel-hop frequency (9 to 12 Hz for passenger cars) and the force
reaches the body through the suspension within a few hundredths of a second.
This module finds those impacts in the vertical acceleration, in time, beside
the profile detector (:mod:`app.engine.detect`), which fuses the two.

The detector is an energy detector on a prewhitened band (Kay 1998, ch. 5 and
9; prewhitening by linear prediction before a transient detector is the
standard tool of machine diagnostics, Sawalhi and Randall 2004):

1. high-pass above the body modes (bounce and pitch, 1 to 2 Hz);
2. whiten the band by linear prediction: an autoregressive model fitted on
   blocks of ordinary driving (clipped, so the impacts themselves do not shape
   it) predicts what is steady, the road's coloured background, the wheel-hop
   and holder resonances and the engine's narrow-band vibration (a tone is
   perfectly predictable), and leaves the innovations: white where the road is
   ordinary, a burst where something new hits the wheel;
3. band-limit the innovations to the wheel-hop band (3 Hz to 25 Hz, the Nyquist
   frequency of a 50 Hz phone, kept a little below it there: 22.5 Hz at 50 Hz);
4. short-time energy over a tenth of a second, divided by its moving median (the
   noise floor of the surrounding ``floor_window_s``, 6 s), so that a rough road or a
   faster speed raises the floor rather than the detections. Its square root,
   the *strength*, is an RMS ratio: about 1 on ordinary road.

An impact is a run of strength above ``edge``, kept when its peak reaches
``threshold``, or ``pair_threshold`` when the rear axle's hit is there too a
wheelbase later (``rear_delay_s``): a road feature is hit twice, a knock on the
phone or a burst of engine noise once. The two hits are one impact.

References
----------
S. M. Kay, *Fundamentals of Statistical Signal Processing, Volume II: Detection
Theory*, Prentice Hall 1998 (energy detector, prewhitening).
N. Sawalhi and R. B. Randall, "The application of spectral kurtosis to bearing
diagnostics", Proc. Acoustics 2004 (AR prewhitening before transient detection).
ISO 2631-1:1997, Mechanical vibration and shock, Section 6.3 (running RMS over a
short window against the overall RMS to tell shocks from steady vibration).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import linalg, ndimage, signal

from app.engine.filters import running_mean, sosfiltfilt
from app.engine.orientation import VerticalSignal
from app.engine.robust import robust_sigma, runs


@dataclass(frozen=True)
class ImpactSettings:
    """Settings of the impact detector (s and Hz unless said).

    Set on two kinds of simulated data, never on the benchmark's held-out seeds:

    - "the synthetic passes": half cars of ``app.simulator`` (seeds 1 to 16 and
      100 to 115) over 192 + 192 short features (bumps of 2.5 to 7 cm and 0.1 to
      0.4 m, potholes of 3 to 6 cm and 0.3 to 0.8 m) at 5.5 to 22 m/s, and 64 km
      of the same roads without features, their body acceleration passed
      through a holder resonance of 8 to 20 Hz, engine tones of 20 to 60 Hz that
      jump at gear changes, roughness that varies along the road, and sampled
      at 50 or 100 Hz;
    - "the realistic tuning trips": :func:`app.simulator.scenario.realistic_trip`
      on its tuning seeds 0 to 59 (60 km: short passes, city drives, pothole and
      hump trips, five mounts, 50 and 100 Hz).
    """

    #: Lower edge of the band (Hz): above the body's bounce and pitch (1 to 2 Hz
    #: for passenger cars) by more than an octave, below wheel hop (9 to 12 Hz).
    band_low_hz: float = 3.0
    #: Upper edge of the band (Hz): the Nyquist frequency of a 50 Hz phone,
    #: lowered to ``max_band_fraction`` of the rate on slower phones.
    band_high_hz: float = 25.0
    max_band_fraction: float = 0.45
    #: Order of the Butterworth filters (run forward and backward: no delay).
    filter_order: int = 4
    #: Order of the whitening predictor: two poles per resonance for the wheel
    #: hop, the holder and an engine tone with its harmonic, and some to spare
    #: (orders 6 to 20 gave the same recall within one feature in 192 of the
    #: synthetic passes).
    ar_order: int = 12
    #: Blocks whitened with one predictor (s); each predictor is fitted on its
    #: block and half a block on either side. On the realistic tuning trips,
    #: impacts away from any feature fell from 0.10 to 0.03 per km going from
    #: 10 s to 4 s blocks (the predictor follows braking and gear changes); 2 s
    #: lost confirmations of long features.
    ar_block_s: float = 4.0
    #: Samples beyond this many robust sigmas are clipped before the predictor
    #: is fitted, so that the impacts themselves do not shape it.
    ar_clip_sigmas: float = 3.0
    #: Diagonal loading of the autocorrelation (share of its zero lag): keeps
    #: the predictor stable where the band is nearly empty.
    ar_loading: float = 1e-3
    #: Short-time energy window (s): a wheel-hop ring lasts about this long
    #: (10 to 15 Hz damped at 0.2 to 0.3); on the synthetic passes 0.06 s did as
    #: well and 0.04 s or 0.14 s lost 1 to 3 % of recall at the same false rate.
    energy_window_s: float = 0.1
    #: The moving median of the energy (the noise floor) over this window (s),
    #: from medians of ``floor_step_s`` blocks: short enough to follow braking
    #: and pulling away (on the realistic tuning trips 20 s gave 0.37 impacts per
    #: km away from features, 6 s 0.10), long enough that an impact and its rear
    #: hit (under 1 s) stay a small part of it.
    floor_window_s: float = 6.0
    floor_step_s: float = 0.5
    #: With the speed known, the floor is the moving median of the energy over
    #: ``speed ** floor_speed_exponent`` (speeds under ``floor_min_speed_mps``
    #: taken at it), times the same: the road's excitation in the band grows with
    #: the speed (white road velocity, ISO 8608: energy ~ speed; the whitened
    #: band grew as speed^0.3 to speed^0.9 on simulated city drives), and a stop
    #: at a traffic light would otherwise drag the floor down for the start that
    #: follows. Samples slower than ``standing_speed_mps`` are left out of it and
    #: have no impacts.
    floor_speed_exponent: float = 0.5
    floor_min_speed_mps: float = 2.0
    standing_speed_mps: float = 1.0
    #: An impact's strength (RMS over the floor's RMS) must reach this alone: on
    #: the synthetic passes' 64 km without features 0.13 and 0.06 impacts per km
    #: reached it (the two seed sets), on the realistic tuning trips 0.05 per km
    #: away from features; short features of 3 cm and more gave 5 to 40.
    threshold: float = 3.0
    #: ... or this with the rear axle's hit a wheelbase later reaching it too: such
    #: pairs on the synthetic roads without features peaked at 2.58 (0.06 per km
    #: at 2.5).
    pair_threshold: float = 2.5
    #: The run of an impact: where the strength exceeds this (ordinary road stays
    #: under it but for a few per cent of the samples).
    edge: float = 2.0
    #: Runs closer than this (s) are one impact (a wheel's hit and its ringing).
    merge_gap_s: float = 0.15
    #: The rear axle's hit is looked for within this (s) of its expected time,
    #: plus ``rear_tolerance_share`` of the delay: the hits' times scatter by
    #: about 0.02 s, the speed and the echo lag by a few percent. The two hits
    #: are told apart only when they lie more than ``energy_window_s`` apart
    #: beyond the tolerance: delays from 0.156 s, up to about 62 km/h for a 2.7 m
    #: wheelbase (faster, the two hits are one impact).
    rear_tolerance_s: float = 0.04
    rear_tolerance_share: float = 0.1
    #: The band's largest swing follows the front wheel's arrival at a feature's
    #: leading edge by about this (s): a quarter of a wheel-hop period and the
    #: time the force takes through the suspension. Subtracted from the impact's
    #: time, it puts the impacts of 304 features (0.2 to 3 m, 3 to 22 m/s, 50
    #: and 100 Hz, simulated) within -0.09 to +0.04 m of the leading edge
    #: (medians by speed and rate).
    hit_delay_s: float = 0.055
    #: The time-domain acceleration around an impact (s on either side of its
    #: run) over which its peak is taken.
    peak_pad_s: float = 0.1
    #: The "first big swing": the first swing of the acceleration in
    #: ``swing_band_hz`` (Butterworth of ``swing_order``, zero phase) that reaches
    #: ``first_swing_share`` of its largest over the impact; up for a bump (the
    #: wheel is pushed up), down for a pothole (it drops before it hits the far
    #: edge, whose hit is the largest swing). The band keeps the wheel's onset,
    #: which a narrower band smears into the ring that follows it (its top is
    #: kept under ``max_band_fraction`` of the sample rate). On the realistic
    #: tuning trips (seeds 0 to 159, 404 impacts at features, every mount) the sign
    #: was right for 389 with 0.5 to 20 Hz and a share of 0.3, against 377 with
    #: 0.5 to 8 Hz and 0.4 (385 with 0.5 to 20 Hz and 0.4; 0.5 to 4 Hz and 1 to 15 Hz
    #: did worse); on half-car trips (seeds 1 to 49) 319 of 324 either way. Before,
    #: on synthetic passes: the impact band itself (3 to 25 Hz) 877 of 972, a causal
    #: high-pass 507.
    swing_band_hz: tuple[float, float] = (0.5, 20.0)
    swing_order: int = 2
    first_swing_share: float = 0.3


@dataclass(frozen=True)
class Impact:
    """One impact: a road feature hit by the front wheel, and by the rear one when found.

    Attributes
    ----------
    t : float
        Time of the front wheel's hit (s, the recording's clock): when it
        reaches the feature's leading edge (the band's largest swing in the
        hit, less ``hit_delay_s``).
    t_start, t_end : float
        The run of the impact (s), both hits included.
    t_rear : float
        The rear axle's hit (s), NaN when it was not found on its own (at high
        speed the two merge into one run).
    peak_mps2 : float
        Peak |vertical acceleration| at the phone over the run (m/s^2, time domain).
    peak_to_peak_mps2 : float
        Largest minus smallest vertical acceleration over the run (m/s^2).
    strength : float
        Peak of the detection statistic (RMS of the whitened band over its
        moving floor; about 1 on ordinary road).
    first_sign : int
        +1 when the first big swing of the acceleration in ``swing_band_hz`` is up,
        -1 when it is down.
    """

    t: float
    t_start: float
    t_end: float
    t_rear: float
    peak_mps2: float
    peak_to_peak_mps2: float
    strength: float
    first_sign: int

    @property
    def duration_s(self) -> float:
        return self.t_end - self.t_start


def _butter(x: np.ndarray, fs: float, band, kind: str, order: int, *,
            out: np.ndarray | None = None) -> np.ndarray:
    """Butterworth ``kind`` filter of ``order`` at ``band`` (Hz), zero phase (into ``out``,
    which may be ``x``)."""
    sos = signal.butter(order, band, kind, fs=fs, output="sos")
    pad = min(x.size - 1, 3 * int(np.ceil(fs / np.min(np.atleast_1d(band)))))
    return sosfiltfilt(sos, x, padlen=max(pad, 0), out=out)


def whiten(y: np.ndarray, fs: float, settings: ImpactSettings = ImpactSettings()) -> np.ndarray:
    """Innovations of ``y`` under block-wise linear prediction (prediction-error filter).

    Each block of ``ar_block_s`` is filtered by the predictor fitted (Yule-Walker,
    Levinson recursion) on it and half a block on either side, with samples
    beyond ``ar_clip_sigmas`` robust sigmas clipped.

    Examples
    --------
    A loud steady tone is predicted away; a click is not:

    >>> fs = 100.0
    >>> t = np.arange(0, 30, 1 / fs)
    >>> rng = np.random.default_rng(0)
    >>> y = 1.0 * np.sin(2 * np.pi * 21 * t) + 0.05 * rng.standard_normal(t.size)
    >>> y[1500] += 1.0
    >>> e = whiten(y, fs)
    >>> bool(np.std(e[:1400]) < 0.1), bool(abs(e[1500]) > 0.8)
    (True, True)
    """
    s = settings
    p = int(s.ar_order)
    n = y.size
    out = np.zeros(n)
    block = max(int(round(s.ar_block_s * fs)), 4 * p)
    for i0 in range(0, n, block):
        i1 = min(n, i0 + block)
        seg = y[max(0, i0 - block // 2): min(n, i1 + block // 2)]
        if seg.size <= 2 * p:
            out[i0:i1] = y[i0:i1]
            continue
        lim = s.ar_clip_sigmas * (robust_sigma(seg) + 1e-12)
        seg = np.clip(seg, -lim, lim)
        r = np.array([seg[: seg.size - k] @ seg[k:] for k in range(p + 1)]) / seg.size
        if not r[0] > 0:
            continue
        r[0] *= 1.0 + s.ar_loading
        a = linalg.solve_toeplitz(r[:p], r[1:])
        j0 = max(0, i0 - p)
        e = signal.lfilter(np.concatenate(([1.0], -a)), 1.0, y[j0:i1])
        out[i0:i1] = e[i0 - j0:]
    return out


#: Blocks of the floor whose medians are taken at once.
_ROWS = 4096


def _moving_floor(e: np.ndarray, fs: float, s: ImpactSettings,
                  speed: np.ndarray | None = None) -> np.ndarray:
    """Moving median of the energy over ``floor_window_s`` (from block medians); with the
    speed, of the energy over ``speed ** floor_speed_exponent`` while moving, times
    the same at each sample."""
    step = max(1, int(round(s.floor_step_s * fs)))
    scale = None
    r = e
    if speed is not None:
        scale = np.maximum(speed, s.floor_min_speed_mps)
        scale **= s.floor_speed_exponent
        r = e / scale
        r[~(speed >= s.standing_speed_mps)] = np.nan
    nb = e.size // step
    if nb < 3 or not np.isfinite(r).any():
        return _scaled(np.full(e.size, float(np.nanmedian(r)) if np.isfinite(r).any()
                               else float(np.median(e))), scale)
    blocks = r[: nb * step].reshape(nb, step)
    good = np.isfinite(blocks).any(axis=1)
    med = np.full(nb, np.nan)
    for k in range(0, nb, _ROWS):  # the blocks' medians, some at a time (nanmedian copies)
        rows = slice(k, k + _ROWS)
        part = med[rows]
        part[good[rows]] = np.nanmedian(blocks[rows][good[rows]], axis=1)
    centres = (np.arange(nb) + 0.5) * step
    if not good.any():  # moving only in the last partial block: one level for all
        return _scaled(np.full(e.size, float(np.nanmedian(r))), scale)
    del r, blocks
    med = np.interp(centres, centres[good], med[good])
    size = max(3, int(round(s.floor_window_s / s.floor_step_s)) | 1)
    floor = ndimage.median_filter(med, size=size, mode="nearest")
    return _scaled(np.interp(np.arange(e.size, dtype=float), centres, floor), scale)


def _scaled(floor: np.ndarray, scale: np.ndarray | None) -> np.ndarray:
    """The floor times the speed's scale, in place (none without a speed)."""
    if scale is not None:
        floor *= scale
    return floor


def band(acc: np.ndarray, fs: float, settings: ImpactSettings = ImpactSettings(), *,
         out: np.ndarray | None = None) -> np.ndarray:
    """The vertical acceleration in the impact band (no whitening), zero phase (into
    ``out``, which may be ``acc``)."""
    s = settings
    high = min(s.band_high_hz, s.max_band_fraction * fs)
    return _butter(acc, fs, [s.band_low_hz, high], "bandpass", s.filter_order, out=out)


def strength(acc: np.ndarray, fs: float, settings: ImpactSettings = ImpactSettings(),
             unreliable: np.ndarray | None = None,
             speed_mps: np.ndarray | None = None) -> np.ndarray:
    """The detection statistic at every sample: RMS of the whitened band over its floor.

    Parameters
    ----------
    acc : (n,) array
        Vertical acceleration (m/s^2) at the uniform rate ``fs``.
    fs : float
    settings : ImpactSettings
    unreliable : (n,) bool array, optional
        Samples to leave out (strength 0 there, and out of the floor).
    speed_mps : (n,) array, optional
        The car's speed at each sample: the floor then follows it, and a standing
        car has no impacts (strength 0).

    Returns
    -------
    (n,) array, about 1 on ordinary road.
    """
    s = settings
    acc = np.asarray(acc, dtype=float)
    if acc.size < 4 * s.ar_order or acc.size < 2 * fs / s.band_low_hz:
        return np.zeros(acc.size)
    # each full-length step in place where it can be, its input freed before the next
    y = acc - np.mean(acc)
    _butter(y, fs, s.band_low_hz, "highpass", s.filter_order, out=y)
    if unreliable is not None and unreliable.any():
        y[unreliable] = 0.0
    z = whiten(y, fs, s)
    del y
    band(z, fs, s, out=z)
    np.multiply(z, z, out=z)
    w = max(1, int(round(s.energy_window_s * fs)))
    e = running_mean(z, w)
    del z
    # a running mean's sums can dip a rounding error below zero where z is tiny
    np.maximum(e, 0.0, out=e)
    floor = _moving_floor(e, fs, s, speed_mps)
    np.maximum(floor, 1e-12 * (np.max(floor) + 1e-30), out=floor)
    d = np.divide(e, floor, out=e)
    del floor
    np.sqrt(d, out=d)
    if unreliable is not None and unreliable.any():
        d[unreliable] = 0.0
    if speed_mps is not None:
        d[~(speed_mps >= s.standing_speed_mps)] = 0.0
    return d


def find_impacts(
    vertical: VerticalSignal,
    settings: ImpactSettings = ImpactSettings(),
    *,
    rear_delay_s: np.ndarray | float | None = None,
    speed_mps: np.ndarray | None = None,
) -> tuple[Impact, ...]:
    """The impacts in one part of a recording, in time order.

    Parameters
    ----------
    vertical : VerticalSignal
        Vertical acceleration of one part (``acc`` at ``fs``, from ``t0``).
    settings : ImpactSettings
    rear_delay_s : float or (n,) array, optional
        The rear axle's delay behind the front one (wheelbase / speed, s) at each
        sample. With it, an impact whose rear hit is found is kept at
        ``pair_threshold``, and the rear hit is folded into it, never an impact
        of its own; without it, every run is judged alone at ``threshold``.
    speed_mps : (n,) array, optional
        The car's speed at each sample (see :func:`strength`).

    Returns
    -------
    tuple of Impact

    Examples
    --------
    A 6 m/s^2 wheel-hop jolt, hit again by the rear axle 0.5 s later, in 0.3
    m/s^2 of road noise:

    >>> fs = 100.0
    >>> t = np.arange(0, 40, 1 / fs)
    >>> rng = np.random.default_rng(1)
    >>> acc = 0.3 * rng.standard_normal(t.size)
    >>> for t_hit in (20.0, 20.5):
    ...     u = np.clip(t - t_hit, 0, None)
    ...     acc += (t >= t_hit) * 6 * np.exp(-20 * u) * np.sin(2 * np.pi * 12 * u)
    >>> v = VerticalSignal(0.0, fs, acc, np.zeros(t.size, bool), 0.0)
    >>> hits = find_impacts(v, rear_delay_s=0.5)
    >>> len(hits), round(hits[0].t, 1), round(hits[0].t_rear, 1)
    (1, 20.0, 20.5)
    """
    s = settings
    fs = float(vertical.fs)
    acc = np.asarray(vertical.acc, dtype=float)
    n = acc.size
    d = strength(acc, fs, s, np.asarray(vertical.unreliable, bool), speed_mps)
    if not d.any():
        return ()
    gap = int(round(s.merge_gap_s * fs))
    merged: list[list[int]] = []
    for i0, i1 in runs(d > s.edge):
        if merged and i0 - merged[-1][1] <= gap:
            merged[-1][1] = i1
        else:
            merged.append([i0, i1])
    delay = (None if rear_delay_s is None
             else np.broadcast_to(np.asarray(rear_delay_s, dtype=float), (n,)))
    y = band(acc, fs, s)
    swing = [s.swing_band_hz[0], min(s.swing_band_hz[1], s.max_band_fraction * fs)]
    onset = acc - np.mean(acc)
    _butter(onset, fs, swing, "bandpass", s.swing_order, out=onset)
    starts = np.array([i0 for i0, _ in merged])
    used = np.zeros(len(merged), bool)
    half = max(1, int(round(s.energy_window_s * fs)))
    lag = int(round(s.hit_delay_s * fs))
    out: list[Impact] = []
    for k, (i0, i1) in enumerate(merged):
        if used[k]:
            continue
        pk = i0 + int(np.argmax(d[i0:i1]))
        front, rear, partner = pk, None, -np.inf
        if delay is not None and np.isfinite(delay[pk]) and delay[pk] > 0:
            tau = float(delay[pk])
            tol = s.rear_tolerance_s + s.rear_tolerance_share * tau
            if tau - tol >= s.energy_window_s:  # the hits can be told apart
                a, b = pk + int(round((tau - tol) * fs)), pk + int(round((tau + tol) * fs)) + 1
                if a < n:
                    j = a + int(np.argmax(d[a:min(b, n)]))
                    front, rear, partner = pk, j, d[j]
                # within the run, the stronger hit may be the rear one
                a, b = pk - int(round((tau + tol) * fs)), pk - int(round((tau - tol) * fs)) + 1
                a = max(a, i0)
                if a < b and d[a + int(np.argmax(d[a:b]))] > partner:
                    j = a + int(np.argmax(d[a:b]))
                    front, rear, partner = j, pk, d[j]
        paired = rear is not None and min(d[pk], partner) >= s.pair_threshold
        if paired and front == pk and d[pk] < s.threshold and partner >= s.threshold:
            paired = False  # a weak run just ahead of a strong hit is no front hit
        if d[pk] < s.threshold and not paired:
            continue
        if not paired:  # a partner too weak to pair with is no front hit either
            front, rear = pk, None
        used[k] = True
        j1 = i1
        t_rear = float("nan")
        if paired:
            r = _run_of(rear, merged, starts)
            if r > k:
                used[r] = True
                j1 = merged[r][1]
            t_rear = vertical.t0 + (_abs_peak(y, rear, half) - lag) / fs
        pad = int(round(s.peak_pad_s * fs))
        seg = acc[max(0, i0 - pad): min(n, j1 + pad)]
        f = _abs_peak(y, front, half)
        out.append(Impact(
            t=vertical.t0 + (f - lag) / fs,
            t_start=vertical.t0 + i0 / fs,
            t_end=vertical.t0 + (j1 - 1) / fs,
            t_rear=t_rear,
            peak_mps2=float(np.max(np.abs(seg))),
            peak_to_peak_mps2=float(np.ptp(seg)),
            strength=float(d[pk]),
            first_sign=_first_sign(onset[min(i0, f): f + half + 1], s.first_swing_share),
        ))
    return tuple(out)


def _run_of(i: int, merged: list[list[int]], starts: np.ndarray) -> int:
    """Which run ``[i0, i1)`` of ``merged`` (in order, apart) holds sample ``i``; -1 for none."""
    k = int(np.searchsorted(starts, i, side="right")) - 1
    return k if k >= 0 and i < merged[k][1] else -1


def _abs_peak(y: np.ndarray, i: int, half: int) -> int:
    """Index of the largest |y| within ``half`` samples of ``i``."""
    a = max(0, i - half)
    return a + int(np.argmax(np.abs(y[a: i + half + 1])))


def _first_sign(y: np.ndarray, share: float) -> int:
    """Sign of the first sample reaching ``share`` of the largest |y| (+1 when empty)."""
    if y.size == 0 or not np.any(y):
        return 1
    big = np.flatnonzero(np.abs(y) >= share * np.max(np.abs(y)))
    return 1 if y[big[0]] >= 0 else -1
