"""Displacement from acceleration: double integration with the drift removed.

Double integration turns any offset or slow noise in the acceleration into a
drift that grows with the square of time, so a high-pass is needed somewhere,
and every high-pass also removes a little of the longest road features
(docs/method.md, 'Drift high-pass and long humps'). Two ways are offered:

- ``"highpass"`` (default): a zero-phase second-order Butterworth high-pass
  folded into the integration. The forward pass is the stable filter
  ``1 / (s^2 + sqrt(2) wc s + wc^2)`` (a double integrator followed by the
  high-pass ``s^2 / (s^2 + sqrt(2) wc s + wc^2)``), the backward pass the same
  high-pass run in reverse, so the phase of the high-pass cancels and the
  result is the exact double integral times ``|HP(j w)|^2``: no drift, no
  phase distortion of bump shapes, and no transient that grows.
- ``"polynomial"``: cumulative trapezoidal integration and a least-squares
  polynomial fit removed, as the paper does (order 14, Section 3.2); only
  sensible on short recordings.
"""

from __future__ import annotations

import numpy as np
from scipy import integrate as sint
from scipy import signal

from app.engine.filters import forward_backward_padded

#: Default cut-off of the drift high-pass (Hz). Low enough that a 4 m hump
#: crossed at 2 m/s keeps its shape, high enough that 0.05 m/s^2 of white
#: noise wanders by under a centimetre (see benchmarks/accuracy.py).
DEFAULT_HIGHPASS_HZ = 0.08


def drift_cutoff_hz(
    noise_sigma_mps2: float, fs: float, *, wander_m: float = 0.004,
    limits_hz: tuple[float, float] = (0.05, 0.3),
) -> float:
    """Cut-off of the drift high-pass chosen from the accelerometer's noise.

    White noise of density ``sigma^2 / (fs / 2)`` double-integrated and
    high-passed at ``fc`` wanders with variance about
    ``sigma^2 / (fs / 2) / ((2 pi)^4 3 fc^3)``; the cut-off is the lowest that
    keeps that wander under ``wander_m``, within ``limits_hz`` (lower keeps long
    humps whole, higher loses them; docs/method.md, 'Integration and SMND').

    Parameters
    ----------
    noise_sigma_mps2 : float
        Standard deviation of the accelerometer's white noise (m/s^2), for
        example :func:`app.engine.denoise.noise_sigma` of the vertical acceleration.
    fs : float
        Sample rate (Hz).
    wander_m : float
        The largest wander of the integrated noise allowed (m): 4 mm, a sixth of
        the smallest anomaly reported (2.5 cm).
    limits_hz : (float, float)
        The cut-off is kept within these (Hz).

    Examples
    --------
    For 0.05 m/s^2 at 100 Hz, about 0.09 Hz:

    >>> round(drift_cutoff_hz(0.05, 100.0), 3)
    0.087
    """
    density = noise_sigma_mps2**2 / (fs / 2)
    fc = (density / ((2 * np.pi) ** 4 * 3 * wander_m**2)) ** (1 / 3)
    return float(np.clip(fc, *limits_hz))


def _sos(zeros, poles, gain, fs: float) -> np.ndarray:
    z, p, k = signal.bilinear_zpk(np.asarray(zeros, complex), np.asarray(poles, complex), gain, fs)
    return signal.zpk2sos(z, p, k)


def butter2_poles(cutoff_hz: float) -> np.ndarray:
    """Poles of the second-order Butterworth filter with cut-off ``cutoff_hz``."""
    wc = 2 * np.pi * cutoff_hz
    return wc * np.exp(1j * np.array([3, 5]) * np.pi / 4)


def highpass_sos(fs: float, cutoff_hz: float) -> np.ndarray:
    """``s^2 / (s^2 + sqrt(2) wc s + wc^2)``, discretised by the bilinear transform."""
    return _sos([0, 0], butter2_poles(cutoff_hz), 1.0, fs)


def pad_even(x: np.ndarray, n: int) -> np.ndarray:
    """Mirror ``x`` by ``n`` samples at both ends.

    An acceleration has no mean; its mirror has none either, whereas filtfilt's
    odd extension (``2 x[0] - x``) adds twice the last sample as an offset over
    the whole pad, which double integration turns into a drift at both ends.
    """
    left, right = _mirrors(x, n)
    return np.concatenate((left, x, right))


def _mirrors(x: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The pads of :func:`pad_even`: ``x`` mirrored by ``n`` samples before and after it."""
    n = min(n, x.size - 1)
    if n <= 0:
        return x[:0], x[:0]
    return x[n:0:-1], x[-2 : -n - 2 : -1]


def forward_backward(
    x: np.ndarray, forward: np.ndarray, backward: np.ndarray, pad: int
) -> np.ndarray:
    """Run ``forward`` (sos) causally and ``backward`` (sos) in reverse over ``x``
    mirrored by ``pad`` samples (:func:`pad_even`), and cut the mirror off (block
    after block: :func:`app.engine.filters.forward_backward_padded`)."""
    return forward_backward_padded(forward, backward, x, *_mirrors(x, pad))


def settle_samples(fs: float, cutoff_hz: float) -> int:
    """Samples the drift filters need to settle (five time constants)."""
    return int(np.ceil(5.0 / (2 * np.pi * cutoff_hz * np.sqrt(0.5)) * fs))


def double_integrate(
    acc: np.ndarray,
    fs: float,
    *,
    highpass_hz: float = DEFAULT_HIGHPASS_HZ,
    method: str = "highpass",
    poly_order: int = 14,
) -> np.ndarray:
    """Displacement (m) from acceleration (m/s^2) sampled at ``fs``.

    Parameters
    ----------
    acc : (n,) array
    fs : float
    highpass_hz : float
        Cut-off of the zero-phase drift high-pass (``method="highpass"``).
    method : {"highpass", "polynomial"}
    poly_order : int
        Order of the fitted polynomial (``method="polynomial"``; paper: 14).

    Examples
    --------
    The double integral of -w^2 sin(w t) is sin(w t):

    >>> fs, w = 100.0, 2 * np.pi * 1.0
    >>> t = np.arange(0, 60, 1 / fs)
    >>> x = double_integrate(-w**2 * np.sin(w * t), fs)
    >>> bool(np.abs(x[2000:4000] - np.sin(w * t[2000:4000])).max() < 0.01)
    True
    """
    acc = np.asarray(acc, dtype=float)
    if method == "highpass":
        integ = _sos([], butter2_poles(highpass_hz), 1.0, fs)
        back = highpass_sos(fs, highpass_hz)
        return forward_backward(acc, integ, back, settle_samples(fs, highpass_hz))
    if method == "polynomial":
        t = np.arange(acc.size) / fs
        v = sint.cumulative_trapezoid(acc, t, initial=0.0)
        x = sint.cumulative_trapezoid(v, t, initial=0.0)
        fit = np.polynomial.Polynomial.fit(t, x, poly_order)
        return x - fit(t)
    raise ValueError(f"unknown integration method {method!r}; use 'highpass' or 'polynomial'")
