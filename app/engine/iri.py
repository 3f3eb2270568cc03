"""International Roughness Index (IRI) of a longitudinal road profile.

Two ways are here. :func:`iri` and :func:`iri_segments` run ASTM E1926 over a
profile as it is. :func:`level_iri` estimates the IRI a phone cannot measure
directly: the golden car responds most to wavelengths of 1.5 to 4 m (about two
thirds of its output on an ISO 8608 road), where a phone on the car's body sees the
road through the wheelbase's nulls and the wheels' hop; so the road's level
``Gd(n0)`` is measured in the band the phone resolves (11 to 30 m) and the IRI
follows from the level as the golden car's response to an ISO 8608 road of that
level (the expected rectified slope of a Gaussian road, ``sqrt(2/pi)`` times its
RMS).

The IRI is the average rectified suspension slope of the "golden car", a quarter
car with fixed parameters driven over the profile at 80 km/h, in m/km. This
module follows ASTM E1926 and Sayers (1995): the golden car's state-transition
matrices for the profile's sample spacing, a 250 mm moving average of the
profile, and an initial state taken from the profile's slope over its first 11 m.

References
----------
.. [1] ASTM E1926, "Standard Practice for Computing International Roughness Index
   of Roads from Longitudinal Profile Measurements".
.. [2] M. W. Sayers, "On the calculation of International Roughness Index from
   longitudinal road profile", Transportation Research Record 1501, 1995, pp. 1-12.
.. [3] ISO 8608:2016, "Mechanical vibration -- Road surface profiles -- Reporting of
   measured data": ``Gd(n) = Gd(n0) (n / n0)^-w``, ``n0 = 0.1`` cycles/m, ``w = 2``.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.linalg import expm
from scipy.signal import butter

from app.engine.filters import sosfiltfilt

#: Golden-car parameters per unit sprung mass (ASTM E1926; Sayers 1995, eq. 1-4):
#: tyre stiffness k1, suspension stiffness k2 (1/s^2), suspension damping c (1/s)
#: and the unsprung-to-sprung mass ratio mu.
GOLDEN_K1 = 653.0
GOLDEN_K2 = 63.3
GOLDEN_C = 6.0
GOLDEN_MU = 0.15
#: The golden car's speed, 80 km/h, in m/s.
GOLDEN_SPEED_MPS = 80.0 / 3.6
#: Base length of the moving average applied to the profile (m).
MOVING_AVERAGE_M = 0.25
#: Length of profile whose slope initialises the golden car (m).
INIT_LENGTH_M = 11.0
#: ISO 8608's reference spatial frequency n0 (cycles/m) and its waviness w, with which
#: :func:`level_iri` extends the level measured in its band to all wavelengths.
ISO8608_N0 = 0.1
ISO8608_WAVINESS = 2.0
#: Order of the Butterworth band-pass that isolates the band :func:`level_iri` measures
#: (run forwards and backwards: zero phase, twice the order).
LEVEL_BAND_ORDER = 4
#: The least profile (m) inside a stretch's window, in runs long enough for the
#: band-pass, from which :func:`level_iri` measures a level; with less, no value.
LEVEL_MIN_SUPPORT_M = 50.0
#: Spatial frequencies (cycles/m) over which the golden car's response to an ISO 8608
#: road is integrated: wavelengths of 1 km down to 5 cm (beyond both, nothing counts).
_RESPONSE_N = (1e-3, 20.0)
#: Values computed at once in the long loops (frequencies of :func:`golden_car_response`,
#: samples of :func:`_propagate`): a block's temporaries stay a few MiB, whatever the
#: length of the profile, and the results are the same as in one block.
_BLOCK = 1 << 13


def golden_car_system() -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time state-space matrices of the golden car.

    The state is ``z = (z_s, z_s', z_u, z_u')``: sprung-mass displacement and
    velocity, unsprung-mass displacement and velocity, driven by the road
    elevation ``y`` through the tyre: ``z' = A z + B y``.

    Returns
    -------
    A : (4, 4) ndarray
    B : (4,) ndarray

    References
    ----------
    Sayers (1995), equations 1 to 4; ASTM E1926, section 7.
    """
    k1, k2, c, mu = GOLDEN_K1, GOLDEN_K2, GOLDEN_C, GOLDEN_MU
    a = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-k2, -c, k2, c],
            [0.0, 0.0, 0.0, 1.0],
            [k2 / mu, c / mu, -(k1 + k2) / mu, -c / mu],
        ]
    )
    b = np.array([0.0, 0.0, 0.0, k1 / mu])
    return a, b


def golden_car_matrices(dx_m: float) -> tuple[np.ndarray, np.ndarray]:
    """State-transition matrices of the golden car for a profile spacing ``dx_m``.

    With ``dt = dx / v`` at v = 80 km/h, ``ST = expm(A dt)`` and
    ``PR = A^-1 (ST - I) B``, so that one step over an interval of constant input
    slope is ``z[i] = ST z[i-1] + PR y'[i]``.

    Parameters
    ----------
    dx_m : float
        Sample spacing of the profile (m), positive.

    Returns
    -------
    ST : (4, 4) ndarray
    PR : (4,) ndarray

    References
    ----------
    Sayers (1995), equations 5 to 8 and Table 1 (the values for dx = 0.25 m).

    Examples
    --------
    >>> st, pr = golden_car_matrices(0.25)
    >>> round(float(st[0, 0]), 7), round(float(pr[3]), 4)
    (0.9966071, 35.7926)
    """
    dx = _check_spacing(dx_m)
    a, b = golden_car_system()
    st = expm(a * (dx / GOLDEN_SPEED_MPS))
    pr = np.linalg.solve(a, (st - np.eye(4)) @ b)
    return st, pr


def golden_car_response(frequency_rad_s: np.ndarray | float) -> np.ndarray:
    """Complex gain from road elevation to suspension stroke ``z_s - z_u``.

    Evaluates ``H(j w) = (C (j w I - A)^-1 B)`` with ``C = (1, 0, -1, 0)``; the same
    gain maps the road's slope to the suspension's slope, whose rectified mean is
    the IRI.

    Parameters
    ----------
    frequency_rad_s : float or ndarray
        Temporal angular frequency (rad/s) at the golden car's 80 km/h.

    Returns
    -------
    ndarray of complex
    """
    a, b = golden_car_system()
    c_out = np.array([1.0, 0.0, -1.0, 0.0])
    w = np.atleast_1d(np.asarray(frequency_rad_s, dtype=float))
    h = np.empty(w.size, complex)
    for i in range(0, w.size, _BLOCK):  # a 4 x 4 complex system per frequency
        wi = w[i: i + _BLOCK]
        m = 1j * wi[:, None, None] * np.eye(4) - a
        h[i: i + _BLOCK] = np.linalg.solve(
            m, np.broadcast_to(b, (wi.size, 4))[..., None])[..., 0] @ c_out
    return h.reshape(np.shape(frequency_rad_s))


def rectified_slope(elevation_m: np.ndarray, dx_m: float) -> np.ndarray:
    """Rectified suspension slope ``|z1 - z3|`` of the golden car over a profile (m/m).

    One value per smoothed slope interval of the profile; the IRI is their mean
    (times 1000 for m/km). The profile is smoothed by a 250 mm moving average
    when ``dx_m`` < 0.25 m (applied, as ASTM E1926 does, as the slope over a
    base of ``round(0.25 / dx)`` samples), and the car starts from the slope over
    the first 11 m: ``z1 = z3 = slope``, ``z2 = z4 = 0``.

    Parameters
    ----------
    elevation_m : (n,) array_like
        Profile elevation (m) at uniform spacing ``dx_m``, all finite, at least
        11 m long.
    dx_m : float
        Sample spacing (m).

    Returns
    -------
    (n - base,) ndarray
        ``|z1 - z3|`` after each interval, where ``base = max(1, round(0.25 / dx))``.

    Raises
    ------
    ValueError
        If the profile is not one-dimensional, holds NaN or infinity, or is
        shorter than 11 m.

    References
    ----------
    ASTM E1926, sections 7 and 8; Sayers (1995), equations 9 to 13.
    """
    dx = _check_spacing(dx_m)
    p = np.asarray(elevation_m, dtype=float)
    if p.ndim != 1:
        raise ValueError(f"elevation_m must be one-dimensional, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("elevation_m holds NaN or infinite values; split the profile at gaps")
    i11 = max(1, int(round(INIT_LENGTH_M / dx)))
    base = max(1, int(round(MOVING_AVERAGE_M / dx)))
    if p.size <= max(i11, base):
        raise ValueError(
            f"the profile is {(p.size - 1) * dx:.2f} m long; IRI needs more than "
            f"{INIT_LENGTH_M:g} m (the golden car starts from the slope over the first 11 m)"
        )
    slope = (p[base:] - p[:-base]) / (base * dx)
    st, pr = golden_car_matrices(dx)
    z0 = (p[i11] - p[0]) / (i11 * dx)
    stroke = np.array([1.0, 0.0, -1.0, 0.0])  # z1 - z3, the suspension's slope
    out = _propagate(st, pr, slope, np.array([z0, 0.0, z0, 0.0]), stroke)
    return np.abs(out, out=out)


def iri(elevation_m: np.ndarray, dx_m: float) -> float:
    """International Roughness Index of a profile, in m/km.

    Parameters
    ----------
    elevation_m : (n,) array_like
        Profile elevation (m) at uniform spacing ``dx_m``, finite, longer than 11 m.
    dx_m : float
        Sample spacing (m).

    Returns
    -------
    float
        IRI in m/km (equivalently mm/m).

    References
    ----------
    ASTM E1926; Sayers (1995).

    Examples
    --------
    >>> x = np.arange(0.0, 200.0, 0.25)
    >>> round(iri(0.01 * x, 0.25), 9)  # a constant grade is not rough
    0.0
    """
    return float(np.mean(rectified_slope(elevation_m, dx_m)) * 1000.0)


def iri_segments(
    distance_m: np.ndarray,
    elevation_m: np.ndarray,
    segment_m: float = 100.0,
    *,
    min_length_m: float = 20.0,
) -> list[tuple[float, float, float]]:
    """IRI over consecutive stretches of a profile that may hold NaN gaps.

    The profile is cut into runs of finite samples; the golden car runs over each
    run continuously (initialised on the run's first 11 m) and its rectified
    slope is averaged over each ``segment_m`` stretch, the stretches being
    counted from ``distance_m[0]``. A stretch that a gap crosses is split into the
    pieces on either side of it; a piece shorter than ``min_length_m`` (or a run
    shorter than 11 m) gives no value.

    Parameters
    ----------
    distance_m : (n,) array_like
        Uniformly spaced, increasing distance along the road (m).
    elevation_m : (n,) array_like
        Profile elevation (m); NaN marks missing samples.
    segment_m : float, default 100.0
        Length of the reporting stretches (m).
    min_length_m : float, default 20.0
        Shortest piece of valid profile that gets an IRI (m); at least 11 m.

    Returns
    -------
    list of (start_m, end_m, iri_m_per_km)
        One entry per stretch (or piece of a stretch), in order of distance.

    Raises
    ------
    ValueError
        If the arrays differ in shape, the distance is not uniformly increasing,
        or a length is not positive.

    References
    ----------
    ASTM E1926, section 8 (IRI over sections of a long profile).
    """
    d = np.asarray(distance_m, dtype=float)
    p = np.asarray(elevation_m, dtype=float)
    if d.ndim != 1 or d.shape != p.shape:
        raise ValueError(
            f"distance_m and elevation_m must be 1-D of one length, got {d.shape} and {p.shape}"
        )
    if not segment_m > 0 or not np.isfinite(segment_m):
        raise ValueError(f"segment_m must be positive, got {segment_m}")
    if not min_length_m >= INIT_LENGTH_M:
        raise ValueError(f"min_length_m must be at least {INIT_LENGTH_M:g} m, got {min_length_m}")
    if d.size < 2:
        return []
    if not np.all(np.isfinite(d)):
        raise ValueError("distance_m holds NaN or infinite values")
    steps = np.diff(d)
    dx = float(np.mean(steps))
    steps -= dx
    if not dx > 0 or np.max(np.abs(steps, out=steps)) > 1e-6 * max(dx, 1.0) + 1e-9:
        raise ValueError("distance_m must increase in uniform steps")
    del steps

    base = max(1, int(round(MOVING_AVERAGE_M / dx)))
    i11 = max(1, int(round(INIT_LENGTH_M / dx)))
    out: list[tuple[float, float, float]] = []
    for lo, hi in _finite_runs(p):
        if hi - lo <= max(i11, base):
            continue
        rs = rectified_slope(p[lo:hi], dx)
        # Each value belongs to the interval [d[i], d[i + base]]; place it at its middle,
        # and number the stretch it falls in (in place: floor((centre - d[0]) / segment_m)).
        index = d[lo : hi - base] + 0.5 * base * dx
        index -= d[0]
        index /= segment_m
        np.floor(index, out=index)
        edges = np.flatnonzero(index[1:] != index[:-1]) + 1
        starts = np.concatenate(([0], edges))
        stretch = index[starts].astype(np.int64)
        del index
        for k, a, b in zip(stretch.tolist(), starts.tolist(),
                           np.concatenate((edges, [rs.size])).tolist(), strict=True):
            start = max(d[0] + k * segment_m, float(d[lo]))
            end = min(d[0] + (k + 1) * segment_m, float(d[hi - 1]))
            if end - start + 1e-9 < min_length_m:
                continue
            out.append((float(start), float(end), float(np.mean(rs[a:b]) * 1000.0)))
    return out


@lru_cache(maxsize=8)
def iri_per_root_level(waviness: float = ISO8608_WAVINESS) -> float:
    """IRI (m/km) of a Gaussian road with the ISO 8608 PSD ``Gd(n0) (n / n0)^-w``, per
    ``sqrt(Gd(n0))`` (``Gd(n0)`` in m^3).

    The golden car's suspension slope is a linear response to the road: its variance
    is ``sigma^2 = int |2 pi n H(2 pi n v)|^2 M(n)^2 Gd(n) dn``, with ``H`` the gain
    from elevation to stroke (:func:`golden_car_response`) at v = 80 km/h and ``M``
    the 250 mm moving average (``sinc(0.25 n)``); a Gaussian's mean absolute value is
    ``sqrt(2 / pi) sigma``, and the IRI is that mean in m/km.

    Examples
    --------
    >>> round(iri_per_root_level() * (256e-6) ** 0.5, 1)  # ISO 8608 class C's centre
    8.7
    """
    n = np.linspace(*_RESPONSE_N, 200_001)
    slope_gain = np.abs(2 * np.pi * n * golden_car_response(2 * np.pi * n * GOLDEN_SPEED_MPS))
    psd = (n / ISO8608_N0) ** -float(waviness)
    power = slope_gain**2 * np.sinc(MOVING_AVERAGE_M * n) ** 2 * psd
    return float(1000.0 * np.sqrt(2.0 / np.pi) * np.sqrt(np.trapezoid(power, n)))


def level_iri(
    distance_m: np.ndarray,
    elevation_m: np.ndarray,
    stretches: list[tuple[float, float]],
    *,
    band_m: tuple[float, float] = (11.0, 30.0),
    pad_m: float = 200.0,
    amplitude_gain: float = 1.0,
) -> np.ndarray:
    """IRI (m/km) of each stretch from the road's ISO 8608 level in a band of wavelengths.

    The profile's finite runs (NaN marks what cannot be trusted) are band-passed to
    wavelengths ``band_m``; over each stretch widened by ``pad_m`` on both sides the
    band's mean square ``P`` gives the level, since for ``Gd(n) = Gd(n0) (n0 / n)^2``
    the band holds ``Gd(n0) int |B(n)|^4 (n0 / n)^2 dn``
    (``B`` the band-pass, run forwards and backwards; ``n0^2 (L_hi - L_lo)`` for an
    ideal band); the profile's amplitude in the band
    is divided by ``amplitude_gain`` (the share of the road's amplitude the engine's
    profile keeps there, measured on simulated trips) and the IRI is
    ``iri_per_root_level() sqrt(Gd(n0))``. The estimate holds for roads whose
    spectrum falls as ISO 8608's (w = 2); a road with more short-wave roughness
    than that (w < 2) comes out smoother than it is, one with less rougher.

    Parameters
    ----------
    distance_m : (n,) array_like
        Uniformly spaced, increasing distance (m).
    elevation_m : (n,) array_like
        Profile elevation (m); NaN where it cannot be trusted.
    stretches : list of (start_m, end_m)
        The stretches to estimate.
    band_m : (float, float)
        Shortest and longest wavelength of the band (m).
    pad_m : float
        How far either side of a stretch its level is measured (m).
    amplitude_gain : float
        The profile's amplitude over the road's in the band (positive).

    Returns
    -------
    (len(stretches),) ndarray
        NaN for a stretch with under :data:`LEVEL_MIN_SUPPORT_M` of band-passed
        profile in its window (runs shorter than twice the band's longest wavelength
        give none).

    Raises
    ------
    ValueError
        If the arrays differ in shape, the distance is not uniform, or a setting is
        not positive.

    Examples
    --------
    >>> x = np.arange(0.0, 300.0, 0.05)
    >>> z = 0.01 * np.sin(2 * np.pi * x / 20.0)  # 20 m waves 1 cm high: the band's
    >>> round(float(level_iri(x, z, [(100.0, 200.0)])[0]), 1)  # power of ISO 8608 class C
    9.0
    """
    d = np.asarray(distance_m, dtype=float)
    p = np.asarray(elevation_m, dtype=float)
    lo, hi = (float(b) for b in band_m)
    if d.ndim != 1 or d.shape != p.shape:
        raise ValueError(
            f"distance_m and elevation_m must be 1-D of one length, got {d.shape} and {p.shape}"
        )
    if not 0 < lo < hi or not pad_m >= 0 or not amplitude_gain > 0:
        raise ValueError(
            f"band_m must be two increasing positive wavelengths, pad_m non-negative and "
            f"amplitude_gain positive; got {band_m}, {pad_m} and {amplitude_gain}"
        )
    out = np.full(len(stretches), np.nan)
    if d.size < 2 or not stretches:
        return out
    dx = _check_spacing(float(d[1] - d[0]))
    sos = butter(LEVEL_BAND_ORDER, [1.0 / hi, 1.0 / lo], btype="band", fs=1.0 / dx,
                 output="sos")
    # the band-passed profile over the runs long enough for the filter (0 elsewhere)
    runs = np.array([(a, b) for a, b in _finite_runs(p) if (b - a) * dx >= 2.0 * hi],
                    dtype=np.int64).reshape(-1, 2)
    band = np.zeros(p.size)
    for a, b in runs.tolist():
        run = band[a:b]
        np.subtract(p[a:b], np.mean(p[a:b]), out=run)
        sosfiltfilt(sos, run, out=run)
    level_per_power = 1.0 / _band_share(sos, dx, lo, hi)
    gain = iri_per_root_level(ISO8608_WAVINESS)
    # running sum of the band's power, from 0 (in place)
    squared = np.square(band, out=band)
    cum_power = np.zeros(p.size + 1)
    np.cumsum(squared, out=cum_power[1:])
    del band, squared
    for k, (start, end) in enumerate(stretches):
        i0, i1 = np.searchsorted(d, [start - pad_m, end + pad_m])
        # band-passed points within the window
        count = int(np.sum(np.clip(np.minimum(runs[:, 1], i1) - np.maximum(runs[:, 0], i0),
                                   0, None)))
        if count * dx < LEVEL_MIN_SUPPORT_M:
            continue
        power = (cum_power[i1] - cum_power[i0]) / count / amplitude_gain**2
        out[k] = gain * np.sqrt(power * level_per_power)
    return out


def _band_share(sos: np.ndarray, dx: float, lo: float, hi: float) -> float:
    """``int |B(n)|^4 (n0 / n)^2 dn`` (m^-1 per unit level): the part of a w = 2 road's
    variance that the zero-phase band-pass ``sos`` keeps."""
    from scipy.signal import sosfreqz

    n = np.geomspace(0.05 / hi, min(20.0 / lo, 0.5 / dx), 20_000)
    _, h = sosfreqz(sos, worN=n, fs=1.0 / dx)
    return float(np.trapezoid(np.abs(h) ** 4 * (ISO8608_N0 / n) ** 2, n))


def _check_spacing(dx_m: float) -> float:
    dx = float(dx_m)
    if not np.isfinite(dx) or dx <= 0:
        raise ValueError(f"the profile spacing dx_m must be positive, got {dx_m}")
    return dx


def _finite_runs(p: np.ndarray) -> list[tuple[int, int]]:
    """Half-open index ranges of the runs of finite values in ``p``."""
    ok = np.concatenate(([False], np.isfinite(p), [False]))
    change = np.flatnonzero(np.diff(ok.astype(np.int8)))
    return list(zip(change[::2].tolist(), change[1::2].tolist(), strict=True))


def _propagate(
    st: np.ndarray, pr: np.ndarray, u: np.ndarray, z0: np.ndarray, out: np.ndarray
) -> np.ndarray:
    """Output ``out @ z[i]`` after each step of ``z[i] = ST z[i-1] + PR u[i]``, from ``z0``.

    Runs as one first-order linear filter per eigenvalue of ST
    (scipy.signal.lfilter in the modal coordinates), so that long profiles cost a
    few vectorised passes, not a Python loop.
    """
    from scipy.signal import lfilter

    evals, vecs = np.linalg.eig(st)
    inv = np.linalg.inv(vecs)
    q_in = inv @ pr  # input gain in modal coordinates
    q0 = inv @ z0.astype(complex)
    w = out @ vecs  # output weight of each modal coordinate
    y = np.zeros(u.size)
    # q_j[i] = evals_j q_j[i-1] + q_in_j u[i], with q_j[-1] = q0_j; block after block of
    # samples, each filter's state carried from one to the next
    state = [np.array([evals[j] * q0[j]]) * w[j] for j in range(4)]
    for i in range(0, u.size, _BLOCK):
        u_c = u[i: i + _BLOCK].astype(complex)
        for j in range(4):
            q, state[j] = lfilter([q_in[j] * w[j]], [1.0, -evals[j]], u_c, zi=state[j])
            y[i: i + _BLOCK] += q.real
    return y
