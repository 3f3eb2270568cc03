"""Deechoing: one feature on the road, not two.

The rear axle meets every feature one wheelbase L after the front one, so after
SMND every feature appears twice. In distance the echo's lag is always L,
whatever the speed (docs/method.md, 'Two axles and deechoing'). The phone sits
on the body between the axles
and sees, at low frequency, a weighted sum of both wheels' inputs,

    y_m(s) = alpha y(s) + beta y(s - L),   alpha + beta = 1,

so the echo kernel is ``[1/(1+r), 0 ... 0, r/(1+r)]`` with the echo ratio
``r = beta / alpha`` (the paper's Peak2/Peak1, equation 9). It is normalised
so that a road that rises uniformly by 5 cm gives a profile that rises by 5 cm.

The lag (when the wheelbase is not known) comes from the autocorrelation of
the neighbourhoods of the strongest features, with the road's own roughness
away from them as a second witness (a hump longer than the wheelbase hides the
echo from the first), the ratio from the median of Peak2/Peak1 over the short
features whose echo is found, and the deconvolution is a
Wiener inverse over the whole profile: exact where the kernel's spectrum is
far from zero, bounded where it is not (with ``r`` near 1 the kernel has zeros
at wavelengths ``2 L / (2 m + 1)``), with no segment picked by a person.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from app.engine.detect import local_residual
from app.engine.robust import abs_local_max, robust_sigma, runs

#: Wiener regularisation of the echo's inverse, relative to the smallest
#: |H|^2 = ((1 - r) / (1 + r))^2 of the kernel: the inverse is exact but for a
#: tenth at the kernel's notches, and capped at 0.02 for r near 1.
REGULARISATION = 0.1
#: Ratios searched by the refinement, relative to the median Peak2/Peak1.
RATIO_SEARCH = np.linspace(0.85, 1.15, 7)
#: Only features shorter than this share of the lag, at half their height, are
#: paired with their echo: a longer one overlaps it.
SHORT_SHARE = 0.5
#: Where the lag was seen in the roughness, fewer feature pairs than this are too few
#: for Peak2/Peak1 (a given wheelbase needs one), and :data:`UNSEPARATED_RATIO` is used.
MIN_PAIRS = 3
#: With a single feature pair, the autocorrelation must be at least this strong.
LONE_PAIR_STRENGTH = 0.3
#: Range of wheelbases searched when none is given (m): small cars to vans.
WHEELBASE_RANGE_M = (1.9, 4.2)
#: The road's own roughness as a second witness of the lag: the strong features and
#: this much around them are left out, and at least ``ROUGHNESS_MIN_M`` of road must
#: remain (a 5 to 10 s pass over one bump has too little road left to trust it).
ROUGHNESS_GUARD_M = 5.0
ROUGHNESS_MIN_M = 200.0
#: The roughness's autocorrelation's scatter is read every this many metres of lag.
ROUGHNESS_SCATTER_STEP_M = 0.25
#: The roughness's autocorrelation at the lag must be at least this, and this many
#: times its scatter at lags of 6 to 30 m, for the lag to count (tuning seeds: a
#: real echo gave 0.1 to 0.55 and 6 to 23 times the scatter).
ROUGHNESS_MIN_STRENGTH = 0.1
ROUGHNESS_MIN_SIGNIFICANCE = 6.0
#: Where the features' and the roughness's lags differ by more than this (m), the
#: roughness is believed: a hump longer than the wheelbase puts its own edges'
#: correlation at lags near the wheelbase, the roughness has no such features.
ROUGHNESS_OVERRULES_M = 0.15
#: The echo ratio used where the lag is known but no feature shows its echo apart
#: from itself (humps and tables longer than the wheelbase merge with their echo):
#: on tuning seeds, the hump heights' error was least for ratios of 0.25 to 0.5 with
#: the true wheelbase, whatever the mount; the features' own ratios are 0.2 to 1.6.
UNSEPARATED_RATIO = 0.3


@dataclass(frozen=True)
class EchoEstimate:
    """The rear axle's echo: lag (m), ratio Peak2/Peak1, and how it was found.

    ``strength`` is the normalised autocorrelation at the lag (0 when the lag
    was given); ``pairs`` the number of feature pairs behind the ratio.
    """

    lag_m: float
    ratio: float
    lag_from_data: bool
    strength: float
    pairs: int

    @property
    def front_offset_m(self) -> float:
        """How far ahead of the phone the front axle is, by the lever rule:
        ``beta = r / (1 + r)`` of the wheelbase."""
        return self.lag_m * self.ratio / (1.0 + self.ratio)


def _residual_sigma(r: np.ndarray) -> float:
    """The robust sigma of a :func:`local_residual`, its gaps (zeros) left out."""
    return robust_sigma(r[r != 0.0], overwrite_input=True)


def _strong_mask(r: np.ndarray, spacing_m: float, k: float, reach_m: float) -> np.ndarray:
    sigma = _residual_sigma(r)
    strong = np.abs(r) > max(k * sigma, 0.01)
    reach = int(round(reach_m / spacing_m))
    return ndimage.binary_dilation(strong, iterations=max(1, reach)) if strong.any() else strong


def estimate_echo(
    profile: np.ndarray,
    spacing_m: float,
    *,
    wheelbase_m: float | None = None,
    min_strength: float = 0.1,
    refine: bool = True,
) -> EchoEstimate:
    """Find the rear axle's echo in a profile on a uniform distance grid.

    Parameters
    ----------
    profile : (n,) array
        SMND profile (m); NaN in gaps.
    spacing_m : float
        Grid spacing.
    wheelbase_m : float, optional
        Known wheelbase; the lag is then not searched.
    min_strength : float
        Below this normalised autocorrelation the profile is taken to have no
        echo (a quarter car, or no strong feature): ratio 0.
    refine : bool
        Search lag and ratio near the first estimate for the least echo left
        behind the strongest features (see :func:`_refine`).

    Examples
    --------
    >>> dx = 0.05
    >>> s = np.arange(0, 400, dx)
    >>> road = sum(0.05 * np.exp(-((s - c) / 0.3) ** 2) for c in (50, 130, 260, 330))
    >>> lag = int(round(2.7 / dx))
    >>> seen = (road + 0.8 * np.concatenate((np.zeros(lag), road[:-lag]))) / 1.8
    >>> e = estimate_echo(seen, dx)
    >>> round(e.lag_m, 1), round(e.ratio, 1)
    (2.7, 0.8)
    """
    r = local_residual(profile, spacing_m)
    mask = _strong_mask(r, spacing_m, 4.0, 1.0)
    # the slope of the strong features: its autocorrelation is as narrow as their
    # edges, so a 4 m hump's own width does not hide the echo's peak
    slope = np.gradient(r)
    strong = np.flatnonzero(mask)
    if not np.any(slope[strong]):
        return EchoEstimate(wheelbase_m or float("nan"), 0.0, wheelbase_m is None, 0.0, 0)
    n = slope.size
    if wheelbase_m is not None:
        lag_m = wheelbase_m
        k = wheelbase_m / spacing_m
        j = max(0, min(int(np.floor(k)), n - 2))
        strength = float(np.interp(k, (j, j + 1), _correlation(slope, strong, (j, j + 1))))
        trusted = True
    else:
        # the strong features' slopes against the whole profile's: an echo weaker than
        # the threshold still shows one lag behind its feature
        first, last = _lag_range(n, spacing_m)
        lag_m, strength = _highest_peak(_correlation(slope, strong, range(first, last + 1)),
                                        first, spacing_m)
        rough = _roughness_lag(mask, slope, r != 0.0, spacing_m)
        trusted = rough is not None
        if trusted and (not np.isfinite(lag_m) or strength < min_strength
                        or abs(lag_m - rough[0]) > ROUGHNESS_OVERRULES_M):
            lag_m, strength = rough
        elif not np.isfinite(lag_m):
            return EchoEstimate(float("nan"), 0.0, True, 0.0, 0)
    del mask, slope, strong
    if strength < min_strength and not trusted:
        return EchoEstimate(lag_m, 0.0, wheelbase_m is None, strength, 0)
    ratio, fronts = _peak_ratio(r, spacing_m, lag_m)
    if trusted and len(fronts) < (1 if wheelbase_m is not None else MIN_PAIRS):
        # the lag is known, but too few strong features stand apart from their echo
        # to measure Peak2/Peak1 (humps and tables longer than the lag merge with it,
        # and a few small features on their shoulders are no measure)
        return EchoEstimate(lag_m, UNSEPARATED_RATIO, wheelbase_m is None, strength,
                            len(fronts))
    if not trusted and len(fronts) < 2 and strength < LONE_PAIR_STRENGTH:
        # one pair of features a plausible wheelbase apart is no proof of an echo
        return EchoEstimate(lag_m, 0.0, True, strength, len(fronts))
    if ratio > 0 and refine:
        lag_m, ratio = _refine(r, spacing_m, lag_m, ratio, fronts,
                               search_m=0.0 if wheelbase_m is not None else 0.3)
    return EchoEstimate(lag_m, ratio, wheelbase_m is None, strength, len(fronts))


def _correlation(slope: np.ndarray, strong: np.ndarray, lags) -> np.ndarray:
    """The strong points' slopes against the whole slope at each lag ``k``:
    ``sum over strong i of slope[i] slope[i + k]``, over the same at lag 0.

    Summed over the strong points alone (a few per cent of the profile), lag by lag:
    only the lags of plausible wheelbases are needed, where a correlation by FFT
    would take spectra of twice the profile's length.
    """
    weight = slope[strong]

    def at(k: int) -> float:
        m = int(np.searchsorted(strong, slope.size - k))  # the points with i + k inside
        return float(np.sum(weight[:m] * slope[strong[:m] + k]))

    return np.array([at(k) for k in lags]) / at(0)


def _lag_range(n: int, spacing_m: float) -> tuple[int, int]:
    """The grid lags searched for the wheelbase (:data:`WHEELBASE_RANGE_M`), one more
    either side for the local maxima's neighbours."""
    lo, hi = WHEELBASE_RANGE_M
    return max(2, int(np.floor(lo / spacing_m))) - 1, min(n - 2, int(np.ceil(hi / spacing_m))) + 1


def _highest_peak(ac: np.ndarray, first: int, spacing_m: float) -> tuple[float, float]:
    """The highest local maximum of ``ac`` (the correlation at lags ``first``,
    ``first + 1``, ...), between grid points by a parabola: (lag m, value); (NaN, 0)
    when there is none."""
    inner = np.arange(1, ac.size - 1)
    local = inner[(ac[inner] >= ac[inner - 1]) & (ac[inner] >= ac[inner + 1])]
    if local.size == 0:
        return float("nan"), 0.0
    i = int(local[np.argmax(ac[local])])
    y0, y1, y2 = ac[i - 1], ac[i], ac[i + 1]
    den = y0 - 2 * y1 + y2
    frac = 0.5 * (y0 - y2) / den if den < 0 else 0.0
    return (first + i + float(np.clip(frac, -0.5, 0.5))) * spacing_m, float(ac[i])


def _roughness_lag(mask: np.ndarray, slope: np.ndarray, inside: np.ndarray,
                   spacing_m: float) -> tuple[float, float] | None:
    """The lag (m) in the road's own roughness, away from the strong features, and its
    autocorrelation there; None when too little road is left or the peak does not
    stand out (:data:`ROUGHNESS_MIN_STRENGTH`, :data:`ROUGHNESS_MIN_SIGNIFICANCE`).

    The slope of an ISO 8608 road of waviness 2 is white noise, so its
    autocorrelation is a narrow peak at 0 and, through the two axles, a second one
    at the wheelbase (of height ``r / (1 + r^2)`` for an echo ratio ``r``); a hump
    longer than the wheelbase, whose edges correlate at lags near it, is left out.
    The scatter is taken at every :data:`ROUGHNESS_SCATTER_STEP_M` of 6 to 30 m.
    Summed lag by lag over views of one array, as :func:`_correlation` is.
    """
    guard = int(round(ROUGHNESS_GUARD_M / spacing_m))
    keep = ndimage.maximum_filter1d(mask, size=2 * guard + 1)
    np.logical_not(keep, out=keep)
    keep &= inside
    if keep.sum() * spacing_m < ROUGHNESS_MIN_M:
        return None
    w = np.where(keep, slope, 0.0)
    del keep
    n = w.size

    def at(k: int) -> float:
        return float(np.dot(w[: n - k], w[k:]))

    zero = at(0)
    first, last = _lag_range(n, spacing_m)
    lag_m, value = _highest_peak(np.array([at(k) for k in range(first, last + 1)]) / zero,
                                 first, spacing_m)
    step = max(1, int(round(ROUGHNESS_SCATTER_STEP_M / spacing_m)))
    far = np.array([at(k) for k in range(int(6.0 / spacing_m), min(int(30.0 / spacing_m), n),
                                         step)]) / zero
    if not np.isfinite(lag_m) or far.size < 2:
        return None
    if value < ROUGHNESS_MIN_STRENGTH or value < ROUGHNESS_MIN_SIGNIFICANCE * np.std(far):
        return None
    return lag_m, value


def _refine(r: np.ndarray, spacing_m: float, lag_m: float, ratio: float, fronts: list[int],
            search_m: float) -> tuple[float, float]:
    """The lag and ratio that leave the least echo behind the strongest features.

    The rear axle's input reaches the phone through the body's pitch as well as
    its bounce, so the echo that SMND leaves is not exactly one wheelbase
    behind nor exactly Peak2/Peak1 high. Around each of the strongest features
    (at most 20), both are searched (the lag within ``search_m``, the ratio
    within -15 to +15 %) for the smallest energy left one lag behind the
    feature (and, against over-correcting, two lags behind and one ahead)
    relative to the feature's own. A wheelbase that was given is kept.
    """
    fronts = sorted(fronts, key=lambda p: -abs(r[p]))[:20]
    before = int(round((lag_m + search_m + 1.0) / spacing_m))
    after = int(round((2 * (lag_m + search_m) + 1.0) / spacing_m))
    windows = np.array([r[p - before : p + after] for p in fronts
                        if p - before >= 0 and p + after <= r.size])
    if windows.size == 0:
        return lag_m, ratio
    nfft = 1 << int(np.ceil(np.log2(2 * windows.shape[1])))
    spec = np.fft.rfft(windows, nfft, axis=1)
    freq = np.fft.rfftfreq(nfft, d=spacing_m)
    half = int(round(0.5 / spacing_m))
    main = slice(before - half, before + half + 1)
    lags = lag_m + np.arange(-search_m, search_m + 1e-9, spacing_m)
    ratios = ratio * RATIO_SEARCH
    cost = np.empty((lags.size, ratios.size))
    for i, lag in enumerate(lags):
        k = int(round(lag / spacing_m))
        # what is left one lag behind, what over-correcting puts two lags behind,
        # and (for a rear echo stronger than the front) what lands one lag ahead
        echo = np.r_[before + k - half : before + k + half + 1,
                     before + 2 * k - half : before + 2 * k + half + 1,
                     before - k - half : before - k + half + 1]
        for j, rr in enumerate(ratios):
            h = (1.0 + rr * np.exp(-2j * np.pi * freq * lag)) / (1.0 + rr)
            lam = wiener_regularisation(rr)
            out = np.fft.irfft(spec * np.conj(h) / (np.abs(h) ** 2 + lam), nfft, axis=1)
            cost[i, j] = np.sum(out[:, echo] ** 2) / max(np.sum(out[:, main] ** 2), 1e-12)
    i, j = np.unravel_index(int(np.argmin(cost)), cost.shape)
    # between the grid's points, by a parabola through the minimum and its neighbours,
    # so that a tiny change of the input moves the answer a tiny way
    return (_vertex(lags, cost[:, j], int(i)), _vertex(ratios, cost[i, :], int(j)))


def _vertex(x: np.ndarray, y: np.ndarray, i: int) -> float:
    if i == 0 or i == x.size - 1:
        return float(x[i])
    den = y[i - 1] - 2 * y[i] + y[i + 1]
    if den <= 0:
        return float(x[i])
    frac = 0.5 * (y[i - 1] - y[i + 1]) / den
    return float(x[i] + np.clip(frac, -0.5, 0.5) * (x[i + 1] - x[i]))


def _peak_ratio(r: np.ndarray, spacing_m: float, lag_m: float) -> tuple[float, list[int]]:
    """Median of Peak2/Peak1 over strong features whose echo sits one lag later,
    and where those features are."""
    sigma = _residual_sigma(r)
    thr = max(5.0 * sigma, 0.01)
    half = max(1, int(round(0.5 * lag_m / spacing_m)))
    peaks = np.flatnonzero(abs_local_max(r, half))
    peaks = peaks[np.abs(r[peaks]) > thr]
    lag = lag_m / spacing_m
    tol = max(2, int(round(0.25 / spacing_m)))
    ratios, fronts = [], []
    for p in peaks:
        q = int(round(p + lag))
        if q + tol >= r.size:
            continue
        seg = r[q - tol : q + tol + 1]
        j = int(np.argmax(np.abs(seg)))
        p2 = seg[j]
        # the feature before p must not itself be p's front (p would be an echo)
        qb = int(round(p - lag))
        if qb - tol >= 0:
            before = r[qb - tol : qb + tol + 1]
            strongest = before[np.argmax(np.abs(before))]
            if abs(strongest) > 0.5 * abs(r[p]) and np.sign(strongest) == np.sign(r[p]):
                continue
        # a feature longer than half the lag merges with its echo (a hump or a table
        # and its echo make one plateau, whose ends are no Peak1 and Peak2)
        if _half_width(r, p, int(lag)) > SHORT_SHARE * lag:
            continue
        if np.sign(p2) == np.sign(r[p]) and abs(p2) > 0.2 * abs(r[p]):
            ratios.append(abs(p2) / abs(r[p]))
            fronts.append(int(p))
    if not ratios:
        return 0.0, []
    return float(np.median(ratios)), fronts


def _half_width(r: np.ndarray, p: int, limit: int) -> int:
    """How many grid points around ``p`` the residual stays beyond half of ``r[p]``,
    looking at most ``limit`` points either side."""
    half = 0.5 * r[p]
    seg = r[max(0, p - limit): p + limit + 1] * np.sign(r[p])
    q = p - max(0, p - limit)
    below = seg < abs(half)
    left = np.flatnonzero(below[:q][::-1])
    right = np.flatnonzero(below[q:])
    return int((left[0] if left.size else q) + (right[0] if right.size else seg.size - q))


def wiener_regularisation(ratio: float) -> float:
    """The Wiener term for an echo of ``ratio`` (see ``REGULARISATION``)."""
    notch = ((1.0 - ratio) / (1.0 + ratio)) ** 2
    return float(np.clip(REGULARISATION * notch, 1e-4, 0.02))


def deecho(
    profile: np.ndarray,
    spacing_m: float,
    lag_m: float,
    ratio: float,
    *,
    regularisation: float | None = None,
    keep_static_gain: bool = True,
) -> np.ndarray:
    """Remove the echo ``[1/(1+r), 0 ... 0, r/(1+r)]`` from a profile (Wiener inverse).

    The inverse keeps the static gain: a uniform rise stays a uniform rise.
    Each stretch between NaN gaps is deconvolved on its own. With
    ``keep_static_gain=False`` the kernel is the paper's ``[1, 0 ... 0, r]``
    (equation 9), right where the echo is a second copy of the feature on the
    road itself, as in the paper's Figure 3 simulation.

    Examples
    --------
    >>> dx = 0.05
    >>> s = np.arange(0, 100, dx)
    >>> road = 0.05 * np.exp(-((s - 40) / 0.3) ** 2) + 0.05 * (s > 70)
    >>> lag = int(round(2.6 / dx))
    >>> seen = (road + 0.7 * np.concatenate((np.zeros(lag), road[:-lag]))) / 1.7
    >>> out = deecho(seen, dx, 2.6, 0.7)
    >>> bool(np.abs(out - road)[200:-200].max() < 0.005)
    True
    """
    out = np.array(profile, dtype=float)
    if ratio <= 0 or not np.isfinite(lag_m):
        return out
    for i0, i1 in runs(np.isfinite(out)):
        seg = out[i0:i1]
        pad = int(np.ceil(4 * lag_m / spacing_m))
        x = np.concatenate((np.full(pad, seg[0]), seg, np.full(pad, seg[-1])))
        nfft = 1 << int(np.ceil(np.log2(x.size + pad)))
        base = x[0]
        x -= base
        spec = np.fft.rfft(x, nfft)
        del x
        h = 1.0 + ratio * np.exp(-2j * np.pi * np.fft.rfftfreq(nfft, d=spacing_m) * lag_m)
        if keep_static_gain:
            h /= 1.0 + ratio
        lam = wiener_regularisation(ratio) if regularisation is None else regularisation
        gain = np.abs(h) ** 2 + lam
        inverse = spec * np.conj(h)
        del spec, h
        inverse /= gain
        del gain
        y = np.fft.irfft(inverse, nfft)
        del inverse
        y = y[pad : pad + seg.size]
        y += base
        out[i0:i1] = y
    return out
