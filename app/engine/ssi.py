"""Automatic covariance-driven stochastic subspace identification (SSI-Cov) of the car body.

The phone's vertical acceleration during ordinary driving is the car's response to
the road's roughness, close to a response to white noise. Its output covariances
``R_k`` are sums of damped exponentials, one per mode of the car: SSI-Cov stacks
them into a block Toeplitz (here, for one channel, Hankel) matrix, factors it by
SVD into an observability matrix, and reads the modes off the eigenvalues of the
system matrix A found from the observability matrix's shift structure. Over a
range of model orders the physical mode reappears at every order while numerical
poles wander; a stabilization diagram separates them, and a clustering of the
stable poles picks the body mode in 0.5 to 4 Hz with no person looking.

The steps, each a pure function:

1. :func:`decimate_fir` -- zero-phase FIR anti-alias decimation to about 25 Hz
   (an IIR filter would add poles of its own to the data).
2. :func:`window_covariances` -- covariance sums and counts per window of the
   ordinary-driving stretches; summing them pools a whole trip (:func:`pool`).
3. :func:`ssi_cov_poles` -- Hankel matrix of ``R_1 .. R_{2s-1}``, SVD, A for every
   model order, eigenvalues to frequency and damping.
4. :func:`stabilization_diagram` and :func:`choose_body_mode` -- stable poles and
   the automatic choice of the body mode.
5. :func:`identify_body_mode` -- all of it on one recording, with the spread over
   at most 12 blocks of windows.

References
----------
.. [1] B. Peeters and G. De Roeck, "Reference-based stochastic subspace
   identification for output-only modal analysis", Mechanical Systems and Signal
   Processing 13(6), 1999, pp. 855-878 (eq. 9-12: covariances, Toeplitz matrix,
   its factorisation; eq. 19-21: A from the observability matrix, modal
   parameters).
.. [2] P. Van Overschee and B. De Moor, "Subspace Identification for Linear
   Systems", Kluwer, 1996.
.. [3] "Application of Smartphones in Pavement Profile Estimation Using SDOF
   Model-Based Noisy Deconvolution", Shock and Vibration, 2021, section 2.1
   (s = 20 block rows on 7.5 s windows; stability tolerances 0.07 Hz and 0.11).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.signal import resample_poly

from app.engine.results import StabilizationDiagram

#: Band in which the car body's mode is sought (Hz).
BODY_BAND_HZ = (0.5, 4.0)
#: Largest damping ratio accepted for the body mode. Cars are damped at 0.2 to 0.5;
#: the limits of general-purpose OMA libraries (0.15 or 0.2) would reject them.
MAX_BODY_DAMPING = 0.8
#: Stability tolerances of the paper (section 2.1): frequency (Hz) and damping ratio.
FREQUENCY_TOLERANCE_HZ = 0.07
DAMPING_TOLERANCE = 0.11
#: Default rate for identification after decimation (Hz): 25 Hz keeps the body
#: band well inside the filter's flat passband and gives the Hankel matrix enough
#: lags within the one second that a heavily damped body mode lasts.
DEFAULT_DECIMATED_RATE_HZ = 25.0
#: Time covered by the Hankel matrix's block rows (s): a body period or so; the
#: covariance of a mode with zeta 0.3 has decayed to noise after about 2 s.
DEFAULT_LAG_SPAN_S = 1.0
#: Highest model order of the stabilization diagram.
DEFAULT_MAX_ORDER = 16
#: Least modal amplitude times sqrt(pooled samples) for the body mode: noise fits
#: numerical poles of amplitude about 1 / sqrt(N).
MIN_SIGNIFICANCE = 4.0
#: Least likelihood ratio (Whittle) of the fitted SDOF car against white noise.
#: On noise alone it is about chi-squared with 3 or 4 degrees of freedom (0.7 to
#: 11 measured on 20 white-noise records of 1 to 60 minutes), so 20 is in its
#: tail (p < 1e-3); a car damped at zeta 0.5 gives 18 to 40 from one minute.
MIN_LIKELIHOOD_RATIO = 20.0
#: Longest rear-axle echo delay (s) of a window that identification keeps when
#: the delays are given (2.7 m of wheelbase at 1.8 m/s).
MAX_ECHO_DELAY_S = 1.5
#: Least ordinary driving that identification accepts (s).
MIN_IDENTIFICATION_S = 20.0
#: Least RMS of the decimated acceleration (m/s^2): below it the signal is flat
#: (a phone's own noise is about 0.01 m/s^2).
MIN_VIBRATION_MPS2 = 1e-4
#: Most blocks of windows over which the spread is estimated.
MAX_SPREAD_BLOCKS = 12


class IdentificationError(ValueError):
    """The body mode could not be identified from this recording.

    The message says why in one sentence (too little ordinary driving, no stable
    mode in the body band, ...). ``diagram`` holds the stabilization diagram
    when one was computed, so that it can still be shown.
    """

    def __init__(self, message: str, diagram: StabilizationDiagram | None = None) -> None:
        super().__init__(message)
        self.diagram = diagram


@dataclass(frozen=True)
class ModalEstimate:
    """The car body's equivalent SDOF mode, identified by SSI-Cov.

    Attributes
    ----------
    frequency_hz, damping_ratio : float
        Natural frequency (Hz) and damping ratio from the pooled covariances.
    frequency_spread_hz, damping_spread : float
        Interquartile range of the estimates of the blocks of windows (NaN when
        fewer than four blocks gave one).
    windows : int
        Number of ordinary-driving windows pooled.
    seconds : float
        Seconds of ordinary driving pooled.
    diagram : StabilizationDiagram
        The pooled identification's poles over all model orders.
    blocks : int
        Number of blocks of windows identified for the spread.
    blocks_identified : int
        How many of them gave a body mode.
    """

    frequency_hz: float
    damping_ratio: float
    frequency_spread_hz: float
    damping_spread: float
    windows: int
    seconds: float
    diagram: StabilizationDiagram
    blocks: int = 0
    blocks_identified: int = 0
    #: How the estimate was made: ``"ssi-cov"`` (the stabilization diagram's
    #: mode), ``"ssi-cov+ml"`` (that mode refined by the maximum-likelihood SDOF
    #: fit) or ``"ml"`` (the fit alone, when the diagram held no stable body mode).
    #: The SSI-Cov mode itself is ``diagram.chosen_frequency_hz`` and
    #: ``diagram.chosen_damping_ratio`` (NaN when there was none).
    method: str = "ssi-cov+ml"
    #: Likelihood ratio of the fitted SDOF car against white noise (NaN without the fit).
    likelihood_ratio: float = float("nan")


@dataclass(frozen=True, eq=False)
class Covariances:
    """Output covariance sums and periodograms per window.

    ``sums[w, k] = sum_t y[t + k] y[t]`` over window ``w``; ``counts[w, k]`` is the
    number of products in it, so that the covariance of any set of windows is the
    ratio of their summed sums and counts. ``power[w]`` is the window's raw
    periodogram ``|Y_w(f)|^2`` at the frequencies ``freqs`` (Hz), all windows
    sharing one FFT length. ``label[w]`` is the median over the window of an
    optional per-sample value given with the stretches (the rear axle's echo
    delay), NaN without one.
    """

    sums: np.ndarray
    counts: np.ndarray
    power: np.ndarray
    freqs: np.ndarray
    fs: float
    label: np.ndarray | None = None

    @property
    def windows(self) -> int:
        return int(self.sums.shape[0])

    @property
    def seconds(self) -> float:
        return float(np.sum(self.counts[:, 0]) / self.fs) if self.windows else 0.0


def decimate_fir(x: np.ndarray, fs: float, target_fs: float = DEFAULT_DECIMATED_RATE_HZ):
    """Zero-phase FIR anti-alias filtering and decimation by an integer factor.

    The factor is ``q = floor(fs / target_fs)`` (at least 1), so the new rate is
    between ``target_fs`` and twice it. The filter is scipy's polyphase
    Kaiser-window FIR (linear phase, delay compensated, flat within 0.2 % up to
    80 % of the new Nyquist frequency), which has no poles: the covariances keep
    the car's poles and gain none of the filter's, as an IIR filter's would.

    Parameters
    ----------
    x : (n,) ndarray
        Uniformly sampled signal.
    fs : float
        Its sample rate (Hz).
    target_fs : float
        Lowest acceptable rate after decimation (Hz).

    Returns
    -------
    y : ndarray
        The decimated signal, ``ceil(n / q)`` samples.
    fs_out : float
        Its rate, ``fs / q``.
    edge : int
        Samples at each end of ``y`` that the filter's zero padding reaches.

    Examples
    --------
    >>> y, fs_out, edge = decimate_fir(np.zeros(1000), 100.0)
    >>> y.size, fs_out, edge
    (250, 25.0, 10)
    """
    if not fs > 0 or not np.isfinite(fs):
        raise ValueError(f"the sample rate must be positive, got {fs}")
    if not target_fs > 0:
        raise ValueError(f"the decimated rate must be positive, got {target_fs}")
    x = np.asarray(x, dtype=float)
    q = max(1, int(np.floor(fs / target_fs + 1e-9)))
    if q == 1:
        return x.copy(), float(fs), 0
    # resample_poly's default filter is a Kaiser-window FIR of half length 10 q.
    return resample_poly(x, 1, q), float(fs) / q, 10


def window_covariances(
    stretches: Sequence[np.ndarray],
    max_lag: int,
    window: int,
    fs: float,
    labels: Sequence[np.ndarray] | None = None,
) -> Covariances:
    """Covariance sums of ``y`` at lags ``0 .. max_lag`` in windows of ``window`` samples.

    Each stretch (a piece of ordinary driving) has its mean removed and is cut
    into ``max(1, round(len / window))`` windows of nearly equal length; products
    never straddle two windows or two stretches. Stretches shorter than
    ``4 max_lag`` samples are skipped. One FFT per window gives both its
    covariances (the inverse FFT of its periodogram, zero-padded so that lags do
    not wrap around) and its periodogram.

    Parameters
    ----------
    stretches : sequence of (n_i,) ndarray
        Uniformly sampled pieces of the signal, at rate ``fs``.
    max_lag : int
        Largest lag (samples).
    window : int
        Nominal window length (samples).
    fs : float
        Sample rate (Hz), kept with the result.
    labels : sequence of (n_i,) ndarray, optional
        A per-sample value for each stretch; each window keeps its median.

    Returns
    -------
    Covariances

    References
    ----------
    Peeters and De Roeck (1999), eq. 9 (the output covariance estimate).
    """
    pieces: list[np.ndarray] = []
    label: list[float] = []
    for i, y in enumerate(stretches):
        y = np.asarray(y, dtype=float)
        if y.size < 4 * max_lag:
            continue
        parts = max(1, int(round(y.size / window)))
        pieces.extend(np.array_split(y - np.mean(y), parts))
        if labels is not None:
            label.extend(float(np.median(v)) for v in np.array_split(labels[i], parts))
        else:
            label.extend([float("nan")] * parts)
    longest = max((p.size for p in pieces), default=window)
    nfft = 1 << int(np.ceil(np.log2(longest + max_lag + 1)))
    freqs = np.fft.rfftfreq(nfft, 1.0 / fs)
    if not pieces:
        empty = np.zeros((0, max_lag + 1))
        return Covariances(empty, empty, np.zeros((0, freqs.size)), freqs, float(fs))
    lags = np.arange(max_lag + 1)
    power = np.empty((len(pieces), freqs.size))
    sums = np.empty((len(pieces), max_lag + 1))
    counts = np.empty((len(pieces), max_lag + 1))
    for i, w in enumerate(pieces):
        spec = np.fft.rfft(w, nfft)
        power[i] = spec.real**2 + spec.imag**2
        sums[i] = np.fft.irfft(power[i], nfft)[: max_lag + 1]
        counts[i] = w.size - lags
    return Covariances(sums, counts, power, freqs, float(fs), np.array(label))


def pool(cov: Covariances, windows: np.ndarray | slice | None = None) -> np.ndarray:
    """Pooled covariance ``R_k`` (k = 0 .. max_lag) of a set of windows.

    Sums of products and their counts are added over the windows, so that every
    product of the whole trip has the same weight (pooling, rather than voting
    over per-window estimates).
    """
    sel = slice(None) if windows is None else windows
    return np.sum(cov.sums[sel], axis=0) / np.sum(cov.counts[sel], axis=0)


@dataclass(frozen=True, eq=False)
class Poles:
    """Poles of one SSI-Cov run: one row per (order, pole) with positive frequency.

    ``amplitude`` is the pole's modal amplitude in the covariance sequence,
    ``2 |c_i g_i| / R_0`` (``R_k = sum_i c_i mu_i^(k-1) g_i``): about 1 for a
    mode that carries the whole signal, about ``1 / sqrt(N)`` for a numerical
    pole fitted to the estimation noise of ``N`` samples.
    """

    order: np.ndarray
    frequency_hz: np.ndarray
    damping_ratio: np.ndarray
    amplitude: np.ndarray


def ssi_cov_poles(
    r: np.ndarray, fs: float, block_rows: int, orders: Sequence[int], *, first_lag: int = 1
) -> Poles:
    """Poles of a single-channel covariance sequence for a range of model orders.

    The Hankel matrix ``H[i, j] = R_{i + j + k0}`` (i, j = 0 .. s - 1,
    k0 = ``first_lag``; lag 0 left out, since measurement noise sits there)
    factors as ``O Gamma`` with the observability matrix ``O = [C; C A; ...]``.
    From its SVD ``U S V^T``,
    ``O_n = U_n S_n^(1/2)`` for order n, ``A = O_n[:-1]^+ O_n[1:]`` (least squares
    on the shift structure), and each eigenvalue ``mu`` of A gives
    ``lambda = ln(mu) fs``, ``f = |lambda| / 2 pi``, ``zeta = -Re(lambda) / |lambda|``.
    Complex-conjugate pairs are kept once (positive imaginary part); real
    eigenvalues are not oscillating modes and are dropped.

    Parameters
    ----------
    r : (>= 2 s,) ndarray
        Covariances ``R_0 .. R_{2s-1}``.
    fs : float
        Sample rate of the covariances (Hz).
    block_rows : int
        Block rows ``s`` of the Hankel matrix.
    orders : sequence of int
        Model orders (at most ``s - 1``; larger ones are skipped).
    first_lag : int
        Lag of ``H[0, 0]`` (default 1). Starting after the rear axle's echo
        delay removes its bias: for lags beyond the delay the covariance is again
        a sum of the car's modes alone.

    Returns
    -------
    Poles

    References
    ----------
    Peeters and De Roeck (1999), eq. 10-12, 19-21; Van Overschee and De Moor
    (1996), chapter 3.
    """
    s = int(block_rows)
    k0 = max(1, int(first_lag))
    if r.size < k0 + 2 * s - 1:
        raise ValueError(
            f"{k0 + 2 * s - 1} covariance lags are needed for {s} block rows, got {r.size}"
        )
    idx = np.arange(s)
    hankel = r[k0 + idx[:, None] + idx[None, :]]
    u, sv, vt = np.linalg.svd(hankel)
    r0 = float(r[0]) if r[0] > 0 else 1.0
    rows: list[tuple[int, float, float, float]] = []
    for n in orders:
        n = int(n)
        if n < 1 or n > s - 1 or sv[n - 1] <= 0:
            continue
        root = np.sqrt(sv[:n])
        obs = u[:, :n] * root  # O_n
        a, *_ = np.linalg.lstsq(obs[:-1], obs[1:], rcond=None)
        mu, vecs = np.linalg.eig(a)
        # Modal amplitudes: R_k = C A^(k-1) G = sum_i (C v_i) mu_i^(k-1) (w_i G),
        # with C the first row of O_n and G the first column of Gamma_n.
        g = root * vt[:n, 0]
        try:
            amp = 2.0 * np.abs((obs[0] @ vecs) * np.linalg.solve(vecs, g)) / r0
        except np.linalg.LinAlgError:
            amp = np.full(n, np.nan)
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = np.log(mu.astype(complex)) * fs
        for m in np.flatnonzero((mu.imag > 1e-12) & np.isfinite(lam)):
            mag = abs(lam[m])
            rows.append((n, mag / (2 * np.pi), -lam[m].real / mag, float(amp[m])))
    if not rows:
        empty = np.zeros(0)
        return Poles(empty.astype(int), empty, empty, empty)
    arr = np.array(rows)
    return Poles(arr[:, 0].astype(int), arr[:, 1], arr[:, 2], arr[:, 3])


def stabilization_diagram(
    poles: Poles,
    *,
    frequency_tol_hz: float = FREQUENCY_TOLERANCE_HZ,
    damping_tol: float = DAMPING_TOLERANCE,
) -> StabilizationDiagram:
    """Mark the poles that the next-lower model order confirms.

    A pole of order n is stable when the nearest pole (in frequency) of the
    next-lower order in the run lies within ``frequency_tol_hz`` and its damping
    ratio within ``damping_tol``. No damping limit and no modal phase
    collinearity test are applied: a single channel's MPC is always 1.

    Parameters
    ----------
    poles : Poles
    frequency_tol_hz, damping_tol : float
        The paper's tolerances, 0.07 Hz and 0.11.

    Returns
    -------
    StabilizationDiagram

    References
    ----------
    The SMND paper, section 2.1 (tolerances); Peeters and De Roeck (1999), section 5.
    """
    stable = np.zeros(poles.order.size, dtype=bool)
    levels = np.unique(poles.order)
    for lower, upper in zip(levels[:-1], levels[1:], strict=True):
        lo = np.flatnonzero(poles.order == lower)
        for i in np.flatnonzero(poles.order == upper):
            j = lo[np.argmin(np.abs(poles.frequency_hz[lo] - poles.frequency_hz[i]))]
            stable[i] = (
                abs(poles.frequency_hz[j] - poles.frequency_hz[i]) < frequency_tol_hz
                and abs(poles.damping_ratio[j] - poles.damping_ratio[i]) < damping_tol
            )
    return StabilizationDiagram(
        order=poles.order.copy(),
        frequency_hz=poles.frequency_hz.copy(),
        damping_ratio=poles.damping_ratio.copy(),
        stable=stable,
        amplitude=poles.amplitude.copy(),
    )


@dataclass(frozen=True)
class ModeCluster:
    """A cluster of stable poles across model orders: the medians of its members."""

    frequency_hz: float
    damping_ratio: float
    orders: int
    amplitude: float


def choose_body_mode(
    diagram: StabilizationDiagram,
    *,
    band_hz: tuple[float, float] = BODY_BAND_HZ,
    max_damping: float = MAX_BODY_DAMPING,
    frequency_tol_hz: float = FREQUENCY_TOLERANCE_HZ,
    damping_tol: float = DAMPING_TOLERANCE,
    min_orders: int = 2,
    min_amplitude: float = 0.0,
    near_hz: float | None = None,
) -> ModeCluster | None:
    """Pick the body mode from a stabilization diagram, with no person looking.

    Candidates are the stable poles in ``band_hz`` with ``0 < zeta < max_damping``
    and a modal amplitude of at least ``min_amplitude``. Each candidate gathers,
    at every model order, the nearest candidate within the tolerances of it; the
    candidate that gathers the most orders wins (ties: the larger amplitude),
    and the mode is the median frequency and damping of its cluster.
    ``near_hz`` restricts the candidates to within 25 % of a frequency (used to
    follow the pooled mode in the blocks' diagrams).

    Returns
    -------
    ModeCluster or None
        None when no cluster spans at least ``min_orders`` model orders.
    """
    f, z = diagram.frequency_hz, diagram.damping_ratio
    amp = diagram.amplitude if diagram.amplitude is not None else np.ones_like(f)
    ok = diagram.stable & (f >= band_hz[0]) & (f <= band_hz[1]) & (z > 0) & (z < max_damping)
    ok &= np.nan_to_num(amp) >= min_amplitude
    if near_hz is not None:
        ok &= np.abs(f - near_hz) <= 0.25 * near_hz
    cand = np.flatnonzero(ok)
    if cand.size == 0:
        return None
    order = diagram.order[cand]
    df = np.abs(f[cand][:, None] - f[cand][None, :]) / frequency_tol_hz
    dz = np.abs(z[cand][:, None] - z[cand][None, :]) / damping_tol
    close = (df < 1.0) & (dz < 1.0)
    dist = np.where(close, df + dz, np.inf)
    best: tuple[int, float, np.ndarray] | None = None
    for i in range(cand.size):
        members = []
        for lv in np.unique(order[close[i]]):
            at = np.flatnonzero((order == lv) & close[i])
            members.append(at[np.argmin(dist[i, at])])
        m = np.array(members)
        weight = float(np.median(np.nan_to_num(amp[cand][m])))
        if best is None or m.size > best[0] or (m.size == best[0] and weight > best[1]):
            best = (m.size, weight, m)
    assert best is not None
    if best[0] < min_orders:
        return None
    m = cand[best[2]]
    return ModeCluster(
        frequency_hz=float(np.median(f[m])),
        damping_ratio=float(np.median(z[m])),
        orders=int(best[0]),
        amplitude=best[1],
    )


def sdof_acceleration_psd(
    freqs_hz: np.ndarray, frequency_hz: float, damping_ratio: float
) -> np.ndarray:
    """Shape of the body-acceleration PSD of the SDOF car on a white road velocity.

    ``|H(j w)|^2`` with ``H(s) = s (2 zeta wn s + wn^2) / (s^2 + 2 zeta wn s + wn^2)``,
    the transfer from the road's vertical velocity ``y'`` to the body's
    acceleration ``x''`` of the SMND paper's car (eq. 1-2). An ISO 8608 road of
    waviness 2 driven at constant speed has a white vertical velocity.
    """
    w = 2 * np.pi * np.asarray(freqs_hz, dtype=float)
    wn = 2 * np.pi * frequency_hz
    num = w**2 * (wn**4 + (2 * damping_ratio * wn * w) ** 2)
    den = (wn**2 - w**2) ** 2 + (2 * damping_ratio * wn * w) ** 2
    return num / den


def refine_sdof(
    freqs_hz: np.ndarray,
    power: np.ndarray,
    starts: Sequence[tuple[float, float]],
    *,
    band_hz: tuple[float, float],
    max_damping: float = MAX_BODY_DAMPING,
    echo_delay_s: float | np.ndarray | None = None,
    echo_weights: np.ndarray | None = None,
) -> tuple[float, float, float]:
    """Maximum-likelihood (Whittle) fit of the equivalent SDOF car to a pooled periodogram.

    Fits ``P(f) ~ g |H(f; fn, zeta)|^2 + n`` (:func:`sdof_acceleration_psd` plus
    a white sensor-noise floor) over ``band_hz`` by minimising the Whittle
    negative log-likelihood ``sum(log S + P / S)`` (Nelder-Mead from each start,
    the best kept), with ``fn`` kept within 0.8 times the lower and 1.2 times
    the upper edge of the body band. SSI-Cov's lag-domain least squares is
    consistent but statistically inefficient for modes as heavily damped as a
    car's; this step uses the SMND paper's car model itself, so the car it
    returns is the SDOF that best explains the spectrum.

    Parameters
    ----------
    freqs_hz, power : ndarray
        The periodogram's frequencies and pooled values.
    starts : sequence of (frequency_hz, damping_ratio)
        Starting points (the SSI-Cov body mode, or a grid).
    band_hz : (float, float)
        Frequencies fitted (Hz).
    max_damping : float
        Upper bound of the damping ratio.
    echo_delay_s : float or ndarray, optional
        Delay of the rear axle's input behind the front one (wheelbase / speed),
        or the delays of the pooled windows. The model's input then is
        ``y(t) + r y(t - delay)``, its spectrum multiplied by
        ``|1 + r exp(-j w delay)|^2`` (averaged over the windows' delays, weighted
        by ``echo_weights``) with ``0 <= r <= 1.5`` fitted: without it the comb
        of the two axles' inputs pulls the fitted mode away.
    echo_weights : ndarray, optional
        Weights of the delays (the windows' sample counts).

    Returns
    -------
    (frequency_hz, damping_ratio, gain)
        The fitted car, and its Whittle log-likelihood gain over white noise
        alone, summed over the fitted ordinates (multiply by the number of
        independent periodograms pooled for a likelihood ratio).

    References
    ----------
    P. Whittle, "Curve and periodogram smoothing", J. R. Stat. Soc. B 19, 1957;
    the SMND paper, eq. 1-2 (the car model).
    """
    from scipy.optimize import minimize

    sel = (freqs_hz >= band_hz[0]) & (freqs_hz <= band_hz[1]) & (power > 0)
    f, p = freqs_hz[sel], power[sel]
    if f.size < 8 or not starts:
        return float("nan"), float("nan"), 0.0
    lo_f, hi_f = BODY_BAND_HZ[0] * 0.8, BODY_BAND_HZ[1] * 1.2
    scale = float(np.mean(p))
    p = p / scale

    cos_wt = None
    if echo_delay_s is not None:
        delays = np.atleast_1d(np.asarray(echo_delay_s, dtype=float))
        weights = np.ones(delays.size) if echo_weights is None else np.asarray(echo_weights)
        cos_wt = np.cos(2 * np.pi * f[:, None] * delays[None, :]) @ (weights / weights.sum())

    def nll(theta: np.ndarray) -> float:
        fn, zeta = np.exp(theta[0]), np.exp(theta[1])
        if not (lo_f <= fn <= hi_f and 0.02 <= zeta <= max_damping):
            return 1e300
        shape = sdof_acceleration_psd(f, fn, zeta)
        if cos_wt is not None:
            r = theta[4]
            if not 0.0 <= r <= 1.5:
                return 1e300
            shape = shape * (1.0 + r * r + 2.0 * r * cos_wt)
        spec = np.exp(theta[2]) * shape + np.exp(theta[3])
        return float(np.sum(np.log(spec) + p / spec))

    thetas = []
    for fn0, z0 in starts:
        fn0 = float(np.clip(fn0, lo_f * 1.01, hi_f * 0.99))
        z0 = float(np.clip(z0, 0.05, 0.9 * max_damping))
        # Least-squares gain and floor start the two linear parameters.
        shape = sdof_acceleration_psd(f, fn0, z0)
        coef, *_ = np.linalg.lstsq(np.column_stack([shape, np.ones_like(shape)]), p, rcond=None)
        theta0 = np.log([fn0, z0, max(coef[0], 1e-6), max(coef[1], 1e-3)])
        if cos_wt is None:
            thetas.append(theta0)
        else:
            thetas.extend(np.append(theta0, r0) for r0 in (0.1, 0.9))
    # Only the three most likely starts are searched from (a grid is screened).
    thetas.sort(key=nll)
    best = None
    for theta0 in thetas[:3]:
        res = minimize(
            nll,
            theta0,
            method="Nelder-Mead",
            options={"xatol": 1e-4, "fatol": 1e-7, "maxiter": 1500},
        )
        if best is None or res.fun < best.fun:
            best = res
    assert best is not None
    white = float(f.size)  # sum(log mean(p) + p / mean(p)) with mean(p) = 1
    return float(np.exp(best.x[0])), float(np.exp(best.x[1])), white - float(best.fun)


def identify_body_mode(
    acc: np.ndarray,
    fs: float,
    *,
    segments: Sequence[tuple[int, int]] | np.ndarray | None = None,
    window_s: float = 7.5,
    min_seconds: float = MIN_IDENTIFICATION_S,
    decimated_rate_hz: float = DEFAULT_DECIMATED_RATE_HZ,
    lag_span_s: float = DEFAULT_LAG_SPAN_S,
    max_order: int = DEFAULT_MAX_ORDER,
    band_hz: tuple[float, float] = BODY_BAND_HZ,
    max_damping: float = MAX_BODY_DAMPING,
    frequency_tol_hz: float = FREQUENCY_TOLERANCE_HZ,
    damping_tol: float = DAMPING_TOLERANCE,
    min_significance: float = MIN_SIGNIFICANCE,
    min_likelihood_ratio: float = MIN_LIKELIHOOD_RATIO,
    refine: bool = True,
    echo_delay_s: float | np.ndarray | None = None,
    max_blocks: int = MAX_SPREAD_BLOCKS,
) -> ModalEstimate:
    """Identify the car body's natural frequency and damping from ordinary driving.

    The signal is decimated with a zero-phase FIR filter, cut into the
    ordinary-driving stretches (less the filter's reach at their ends) and into
    windows of ``window_s``; the covariances of all windows are pooled for one
    SSI-Cov run over model orders 2, 4, ... ``max_order``, whose stabilization
    diagram gives the body mode (the cluster of stable poles spanning the most
    orders; a mode whose modal amplitude is not clearly above the covariance
    estimate's noise, ``amplitude sqrt(N) < min_significance`` for N pooled
    samples, does not count).

    With ``refine`` (the default) the SSI-Cov mode starts a maximum-likelihood
    fit of the SDOF car to the pooled periodogram (:func:`refine_sdof`), which
    is two to three times more precise from a minute of driving. When the
    diagram holds no stable body mode (cars damped at zeta 0.5 and more, whose
    damping estimates wander across model orders by more than the paper's 0.11),
    the fit starts from a grid over the band instead. Either way the fitted car
    must explain the spectrum better than white noise by a likelihood ratio of
    at least ``min_likelihood_ratio``; noise alone yields no body mode. When
    the fit fails that test (or leaves the band) but the diagram did hold a
    significant stable body mode, the SSI-Cov mode is kept.

    The spread is the interquartile range of the estimates of at most
    ``max_blocks`` consecutive blocks of windows, each identified alone (by the
    fit started at the pooled estimate, or by SSI-Cov without ``refine``).

    Parameters
    ----------
    acc : (n,) array_like
        Vertical acceleration of the car body (m/s^2, gravity removed), uniformly
        sampled. Non-finite samples are left out.
    fs : float
        Sample rate (Hz).
    segments : list of (start, end) or (n,) bool array, optional
        Ordinary-driving stretches as half-open sample ranges, or a mask that is
        True on them. By default the whole signal.
    window_s : float
        Window length (s) for the spread and for cutting stretches; the paper
        used 7.5 s.
    min_seconds : float
        Least ordinary driving accepted (s).
    decimated_rate_hz : float
        Lowest rate after decimation (Hz); see :func:`decimate_fir`.
    lag_span_s : float
        Time spanned by the Hankel matrix's block rows (s); ``s = ceil(lag_span_s
        fs_decimated)``, at least ``max_order + 1``.
    max_order : int
        Highest model order (even).
    band_hz, max_damping, frequency_tol_hz, damping_tol
        See :func:`choose_body_mode` and :func:`stabilization_diagram`.
    min_significance : float
        Least ``amplitude sqrt(N)`` of the SSI-Cov body mode.
    min_likelihood_ratio : float
        Least likelihood ratio of the fitted car against white noise.
    refine : bool
        Refine by the maximum-likelihood SDOF fit (and fall back on it).
    echo_delay_s : float or (n,) ndarray, optional
        Delay of the rear axle's input behind the front one, wheelbase / speed
        (s), when known: one value, or one per sample of ``acc`` (each window
        takes its median). The Hankel matrix then starts after the longest
        window delay (windows delayed by more than ``MAX_ECHO_DELAY_S`` are left
        out: by then the body mode has decayed) and the fit models the two
        axles' comb (:func:`refine_sdof`). On a half car this takes the
        identified mode from up to 30 % off the bounce frequency to within
        about 5 %.
    max_blocks : int
        Most blocks of windows for the spread.

    Returns
    -------
    ModalEstimate

    Raises
    ------
    IdentificationError
        With too little ordinary driving, or when no significant mode lies in
        the band (for example on a signal that is only noise).
    ValueError
        On malformed input (not 1-D, a bad rate, segments out of range).

    References
    ----------
    Peeters and De Roeck (1999); the SMND paper, section 2.1.

    Examples
    --------
    >>> from scipy import signal
    >>> rng = np.random.default_rng(0)
    >>> fs, wn, zeta = 100.0, 2 * np.pi * 1.3, 0.3
    >>> car = signal.StateSpace([[0, 1], [-wn**2, -2*zeta*wn]], [[-1], [2*zeta*wn]],
    ...                         [[-wn**2, -2*zeta*wn]], [[2*zeta*wn]]).to_discrete(1 / fs)
    >>> _, acc, _ = signal.dlsim(car, rng.normal(0.0, 0.1, 12000))  # white road velocity
    >>> est = identify_body_mode(acc[:, 0], fs)
    >>> abs(est.frequency_hz / 1.3 - 1) < 0.05, abs(est.damping_ratio / 0.3 - 1) < 0.2
    (True, True)
    """
    x = np.asarray(acc, dtype=float)
    if x.ndim != 1:
        raise ValueError(f"acc must be one-dimensional, got shape {x.shape}")
    if not np.isfinite(fs) or fs <= 0:
        raise ValueError(f"the sample rate must be positive, got {fs}")
    if not (window_s > 0 and min_seconds >= 0 and max_order >= 2 and max_blocks >= 1):
        raise ValueError("window_s, max_order and max_blocks must be positive")
    if not 0 < band_hz[0] < band_hz[1]:
        raise ValueError(f"band_hz must be an increasing pair of positive frequencies: {band_hz}")
    ranges = _ordinary_ranges(segments, x)

    delay = None
    if echo_delay_s is not None:
        delay = np.broadcast_to(np.asarray(echo_delay_s, dtype=float), x.shape)
        if not np.all(np.isfinite(delay) & (delay >= 0)):
            raise ValueError("echo_delay_s must be non-negative times, one or one per sample")
    q = max(1, int(np.floor(fs / decimated_rate_hz + 1e-9)))
    y_parts, d_parts = [], []
    fs_d = float(fs) / q
    for lo, hi in ranges:
        y, fs_d, edge = decimate_fir(x[lo:hi], fs, decimated_rate_hz)
        if y.size > 2 * edge:
            y_parts.append(y[edge : y.size - edge])
            if delay is not None:
                d_parts.append(delay[lo:hi:q][edge : y.size - edge])
    s = max(int(np.ceil(lag_span_s * fs_d)), max_order + 1)
    k0 = 1
    if delay is not None:
        k0 = int(np.ceil(min(float(np.max(delay)), MAX_ECHO_DELAY_S) * fs_d)) + 1
    cov = window_covariances(
        y_parts,
        k0 + 2 * s,
        max(int(round(window_s * fs_d)), 2 * (k0 + 2 * s)),
        fs_d,
        labels=d_parts if delay is not None else None,
    )
    if delay is not None and cov.label is not None and cov.windows:
        keep = cov.label <= MAX_ECHO_DELAY_S
        cov = replace(
            cov,
            sums=cov.sums[keep],
            counts=cov.counts[keep],
            power=cov.power[keep],
            label=cov.label[keep],
        )
    if cov.seconds < min_seconds:
        raise IdentificationError(
            f"only {cov.seconds:.1f} s of ordinary driving; identification needs "
            f"at least {min_seconds:g} s"
        )
    if not pool(cov)[0] > MIN_VIBRATION_MPS2**2:
        raise IdentificationError(
            f"the acceleration does not vary (RMS under {MIN_VIBRATION_MPS2:g} m/s^2 "
            "after decimation); there is no vibration to identify a car from"
        )
    orders = list(range(2, max_order + 1, 2))
    fit_band = (0.3, min(5.0, 0.8 * fs_d / 2))
    nfft = 2 * (cov.freqs.size - 1)

    def ssi(windows: np.ndarray, near_hz: float | None = None):
        counts = float(np.sum(cov.counts[windows, 0]))
        d = stabilization_diagram(
            ssi_cov_poles(pool(cov, windows), fs_d, s, orders, first_lag=k0),
            frequency_tol_hz=frequency_tol_hz,
            damping_tol=damping_tol,
        )
        c = choose_body_mode(
            d,
            band_hz=band_hz,
            max_damping=max_damping,
            frequency_tol_hz=frequency_tol_hz,
            damping_tol=damping_tol,
            min_orders=max(2, (len(orders) - 1) // 3),
            min_amplitude=min_significance / np.sqrt(counts),
            near_hz=near_hz,
        )
        return d, c

    def fit(windows: np.ndarray, starts) -> tuple[float, float, float] | None:
        counts = float(np.sum(cov.counts[windows, 0]))
        psd = np.sum(cov.power[windows], axis=0) / counts
        fn, zeta, gain = refine_sdof(
            cov.freqs,
            psd,
            starts,
            band_hz=fit_band,
            max_damping=max_damping,
            echo_delay_s=None if delay is None else cov.label[windows],
            echo_weights=cov.counts[windows, 0],
        )
        # Each pooled ordinate averages counts / nfft independent periodogram values.
        ratio = 2.0 * gain * counts / nfft
        if not (ratio >= min_likelihood_ratio and band_hz[0] <= fn <= band_hz[1]):
            return None
        return fn, zeta, ratio

    every = np.arange(cov.windows)
    diagram, chosen = ssi(every)
    estimate = None
    ratio = float("nan")
    method = "ssi-cov"
    if refine:
        grid = np.geomspace(band_hz[0] * 1.2, band_hz[1] / 1.2, 10)
        starts = [(g, z) for g in grid for z in (0.15, 0.3, 0.5)]
        if chosen is not None:
            starts += [(chosen.frequency_hz, chosen.damping_ratio), (chosen.frequency_hz, 0.35)]
        fitted = fit(every, starts)
        if fitted is not None:
            estimate, ratio = fitted[:2], fitted[2]
            method = "ssi-cov+ml" if chosen is not None else "ml"
    if estimate is None and chosen is not None:
        estimate = (chosen.frequency_hz, chosen.damping_ratio)
        method = "ssi-cov"
    if estimate is None:
        raise IdentificationError(
            f"no significant mode between {band_hz[0]:g} and {band_hz[1]:g} Hz "
            f"in {cov.seconds:.0f} s of ordinary driving",
            diagram,
        )
    freq, zeta = estimate
    if chosen is not None:
        diagram = replace(
            diagram,
            chosen_frequency_hz=chosen.frequency_hz,
            chosen_damping_ratio=chosen.damping_ratio,
        )

    blocks = np.array_split(every, min(max_blocks, cov.windows))
    estimates = []
    for b in blocks:
        if method != "ssi-cov":
            e = fit(b, [(freq, zeta)])
        else:
            c = ssi(b, near_hz=freq)[1]
            e = None if c is None else (c.frequency_hz, c.damping_ratio)
        if e is not None:
            estimates.append(e[:2])
    if len(estimates) >= 4:
        q75, q25 = np.percentile(np.array(estimates), [75, 25], axis=0)
        f_spread, z_spread = (float(v) for v in q75 - q25)
    else:
        f_spread = z_spread = float("nan")
    return ModalEstimate(
        frequency_hz=freq,
        damping_ratio=zeta,
        frequency_spread_hz=f_spread,
        damping_spread=z_spread,
        windows=cov.windows,
        seconds=cov.seconds,
        diagram=diagram,
        blocks=len(blocks),
        blocks_identified=len(estimates),
        method=method,
        likelihood_ratio=ratio,
    )


def _ordinary_ranges(segments, x: np.ndarray) -> list[tuple[int, int]]:
    """Half-open ranges of finite samples inside the ordinary-driving stretches."""
    n = x.size
    keep = np.isfinite(x)
    if segments is None:
        pass
    elif isinstance(segments, np.ndarray) and segments.dtype == bool:
        if segments.shape != x.shape:
            raise ValueError(f"the segments mask has shape {segments.shape}, the signal {x.shape}")
        keep &= segments
    else:
        mask = np.zeros(n, dtype=bool)
        for item in segments:
            lo, hi = (int(v) for v in item)
            if not 0 <= lo <= hi <= n:
                raise ValueError(f"segment ({lo}, {hi}) is outside the signal's 0..{n} samples")
            mask[lo:hi] = True
        keep &= mask
    edges = np.flatnonzero(np.diff(np.concatenate(([0], keep.astype(np.int8), [0]))))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))
