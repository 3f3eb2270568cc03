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
the neighbourhoods of the strongest features, the ratio from the median of
Peak2/Peak1 over the features whose echo is found, and the deconvolution is a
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
#: With a single feature pair, the autocorrelation must be at least this strong.
LONE_PAIR_STRENGTH = 0.3
#: Range of wheelbases searched when none is given (m): small cars to vans.
WHEELBASE_RANGE_M = (1.9, 4.2)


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
    lo, hi = WHEELBASE_RANGE_M
    if wheelbase_m is not None:
        lo = hi = wheelbase_m
    mask = _strong_mask(r, spacing_m, 4.0, 1.0)
    # the slope of the strong features: its autocorrelation is as narrow as their
    # edges, so a 4 m hump's own width does not hide the echo's peak
    slope = np.gradient(r)
    strong = np.flatnonzero(mask)
    del mask
    if not np.any(slope[strong]):
        return EchoEstimate(wheelbase_m or float("nan"), 0.0, wheelbase_m is None, 0.0, 0)
    n = slope.size
    # the strong features' slopes against the whole profile's: an echo weaker than
    # the threshold still shows one lag behind its feature
    if wheelbase_m is None:
        i_lo = max(2, int(np.floor(lo / spacing_m)))
        i_hi = min(n - 2, int(np.ceil(hi / spacing_m)))
        first = i_lo - 1  # ac[m] is the correlation at lag first + m
        ac = _correlation(slope, strong, range(first, i_hi + 2))
        inner = np.arange(1, ac.size - 1)
        local = inner[(ac[inner] >= ac[inner - 1]) & (ac[inner] >= ac[inner + 1])]
        if local.size == 0:
            return EchoEstimate(float("nan"), 0.0, True, 0.0, 0)
        i = int(local[np.argmax(ac[local])])
        y0, y1, y2 = ac[i - 1], ac[i], ac[i + 1]
        den = y0 - 2 * y1 + y2
        frac = 0.5 * (y0 - y2) / den if den < 0 else 0.0
        lag_m = (first + i + float(np.clip(frac, -0.5, 0.5))) * spacing_m
        strength = float(ac[i])
    else:
        lag_m = wheelbase_m
        k = wheelbase_m / spacing_m
        j = max(0, min(int(np.floor(k)), n - 2))
        strength = float(np.interp(k, (j, j + 1), _correlation(slope, strong, (j, j + 1))))
    del slope, strong
    if strength < min_strength:
        return EchoEstimate(lag_m, 0.0, wheelbase_m is None, strength, 0)
    ratio, fronts = _peak_ratio(r, spacing_m, lag_m)
    if wheelbase_m is None and len(fronts) < 2 and strength < LONE_PAIR_STRENGTH:
        # one pair of features a plausible wheelbase apart is no proof of an echo
        return EchoEstimate(lag_m, 0.0, True, strength, len(fronts))
    if ratio > 0 and refine:
        lag_m, ratio = _refine(r, spacing_m, lag_m, ratio, fronts,
                               search_m=0.3 if wheelbase_m is None else 0.0)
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
        if np.sign(p2) == np.sign(r[p]) and abs(p2) > 0.2 * abs(r[p]):
            ratios.append(abs(p2) / abs(r[p]))
            fronts.append(int(p))
    if not ratios:
        return 0.0, []
    return float(np.median(ratios)), fronts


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
