"""Filtering in blocks: the numbers of scipy's, in the memory of the output.

``scipy.signal.sosfiltfilt`` pads a copy of its input, runs the filter over it
into a second array and backwards into a third: four arrays of the signal's
length at once, 60 MiB for a 3-hour trip at 100 Hz. The filters here run block
after block of :data:`BLOCK` samples, the filter's state carried from one block
to the next, forwards into the output and then backwards over it in place. A
recursive filter computes each sample from the previous ones the same way
whatever the blocks, so the result is the same to the last bit
(``tests/engine/test_filters.py``). :func:`running_mean` is
``scipy.ndimage.uniform_filter1d`` the same way (ndimage holds two more copies of
the line it filters, outside numpy's arrays).
"""

from __future__ import annotations

import numpy as np
from scipy import signal

#: Samples filtered at once.
BLOCK = 1 << 16


def sosfiltfilt(sos: np.ndarray, x: np.ndarray, padlen: int | None = None, *,
                out: np.ndarray | None = None) -> np.ndarray:
    """``scipy.signal.sosfiltfilt(sos, x, padlen=padlen)`` (odd padding), in blocks.

    Parameters
    ----------
    sos : (n_sections, 6) array
    x : (n,) array
    padlen : int, optional
        As scipy's: three times the filter's number of taps by default.
    out : (n,) float array, optional
        Where the result is written; it may be ``x`` itself.

    Returns
    -------
    (n,) array: ``out``, or a new array.

    Examples
    --------
    >>> sos = signal.butter(4, [3.0, 25.0], "bandpass", fs=100.0, output="sos")
    >>> x = np.random.default_rng(0).standard_normal(300_000)
    >>> bool(np.array_equal(sosfiltfilt(sos, x), signal.sosfiltfilt(sos, x)))
    True
    """
    sos = np.asarray(sos, dtype=float)
    x = np.asarray(x, dtype=float)
    if padlen is None:
        taps = 2 * sos.shape[0] + 1 - min(int((sos[:, 2] == 0).sum()),
                                          int((sos[:, 5] == 0).sum()))
        padlen = 3 * taps
    if x.size <= padlen:
        raise ValueError(f"the signal ({x.size} samples) must be longer than padlen ({padlen})")
    # scipy's odd extension: 2 x[0] - x[padlen:0:-1] before, 2 x[-1] - x[-2::-1] after
    left = 2 * x[:1] - x[padlen:0:-1]
    right = 2 * x[-1:] - x[-2: -(padlen + 2): -1]
    return _passes(sos, sos, x, left, right, steady=True, out=out)


def running_mean(x: np.ndarray, size: int) -> np.ndarray:
    """``scipy.ndimage.uniform_filter1d(x, size, mode="nearest")``, in blocks.

    The mean of ``size`` values around each (``size // 2`` of them before it), the
    ends held; computed as ndimage computes it, a running sum updated by each
    value coming in and each going out and divided by ``size``, so the numbers are
    ndimage's.

    Examples
    --------
    >>> from scipy import ndimage
    >>> x = np.random.default_rng(0).standard_normal(200_000)
    >>> bool(np.array_equal(running_mean(x, 40), ndimage.uniform_filter1d(x, 40, mode="nearest")))
    True
    """
    x = np.asarray(x, dtype=float)
    n, before = x.size, size // 2

    def padded(a: int, b: int) -> np.ndarray:  # values a..b-1 of x held at both ends
        return x[np.clip(np.arange(a - before, b - before), 0, n - 1)]

    out = np.empty(n)
    if n == 0:
        return out
    total = np.cumsum(padded(0, size))[-1]  # the first window's sum, added in order
    out[0] = total
    for i in range(1, n, BLOCK):
        j = min(n, i + BLOCK)
        # the sum: each value in, each value out, in order from the window before
        change = padded(i + size - 1, j + size - 1) - padded(i - 1, j - 1)
        change[0] += total
        np.cumsum(change, out=out[i:j])
        total = out[j - 1]
    out /= size
    return out


def forward_backward_padded(forward: np.ndarray, backward: np.ndarray, x: np.ndarray,
                            left: np.ndarray, right: np.ndarray, *,
                            out: np.ndarray | None = None) -> np.ndarray:
    """Run ``forward`` (sos) from rest over ``left``, ``x`` and ``right`` in turn,
    ``backward`` (sos) from rest over all of it in reverse, and return the part over
    ``x``: ``sosfilt(backward, sosfilt(forward, concatenate((left, x, right)))[::-1])``
    reversed, cut to ``x``, in blocks (``out`` may be ``x`` itself)."""
    return _passes(forward, backward, np.asarray(x, dtype=float), left, right, steady=False,
                   out=out)


def _passes(forward: np.ndarray, backward: np.ndarray, x: np.ndarray, left: np.ndarray,
            right: np.ndarray, *, steady: bool, out: np.ndarray | None) -> np.ndarray:
    """The two passes over ``left, x, right``: each from rest, or (``steady``) from the
    steady state of its first input sample as scipy's ``sosfiltfilt`` starts them. Only
    the output over ``x`` is kept; the pads' own are needed only for the states."""
    out = np.empty(x.size) if out is None else out

    def start(sos: np.ndarray, first: float) -> np.ndarray:
        return signal.sosfilt_zi(sos) * first if steady else np.zeros((sos.shape[0], 2))

    state = start(forward, left[0] if left.size else x[0])
    if left.size:
        _, state = signal.sosfilt(forward, left, zi=state)
    for i in range(0, x.size, BLOCK):
        out[i: i + BLOCK], state = signal.sosfilt(forward, x[i: i + BLOCK], zi=state)
    tail = right
    if right.size:
        tail, state = signal.sosfilt(forward, right, zi=state)
    state = start(backward, tail[-1] if tail.size else out[-1])
    if tail.size:
        _, state = signal.sosfilt(backward, tail[::-1], zi=state)
    for j in range(x.size, 0, -BLOCK):
        piece = out[max(0, j - BLOCK): j]
        back, state = signal.sosfilt(backward, piece[::-1], zi=state)
        piece[:] = back[::-1]
    return out


__all__ = ["BLOCK", "forward_backward_padded", "running_mean", "sosfiltfilt"]
