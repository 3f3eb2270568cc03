"""Robust statistics and run-finding shared by the engine's steps.

The median absolute deviation scaled by 1.4826 estimates a normal standard
deviation (the factor is 1 / Phi^-1(3/4); Hampel 1974, Rousseeuw and Croux
1993) while ignoring the features a road signal is full of; an interquartile
range divided by 1.349 (= 2 Phi^-1(3/4)) is the same estimate from quartiles.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

#: MAD to standard deviation of a normal distribution: 1 / Phi^-1(0.75).
MAD_TO_SIGMA = 1.4826
#: Interquartile range to standard deviation of a normal distribution: 2 Phi^-1(0.75).
IQR_TO_SIGMA = 1.349


#: Points looked at once by :func:`abs_local_max`.
BLOCK = 1 << 16


def robust_sigma(x: np.ndarray, *, overwrite_input: bool = False) -> float:
    """Standard deviation of ``x`` estimated from its median absolute deviation.

    NaN values are ignored; an empty (or all-NaN) input gives 0. With
    ``overwrite_input``, ``x`` (a float array) may be reordered and overwritten
    instead of copied.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> x = rng.normal(0.0, 2.0, 100_000)
    >>> x[:1000] = 500.0  # outliers barely move it
    >>> round(robust_sigma(x), 1)
    2.0
    """
    x = np.asarray(x, dtype=float)
    finite = np.isfinite(x)
    if not finite.all():
        x, overwrite_input = x[finite], True
    if x.size == 0:
        return 0.0
    centre = np.median(x, overwrite_input=overwrite_input)
    deviation = np.subtract(x, centre, out=x if overwrite_input else None)
    np.abs(deviation, out=deviation)
    # the deviation is this function's own (or x, given to overwrite): the median may
    # reorder it in place
    return float(MAD_TO_SIGMA * np.median(deviation, overwrite_input=True))


def abs_local_max(x: np.ndarray, half: int) -> np.ndarray:
    """Where ``|x|`` is the largest within ``half`` points either side (a boolean array).

    As ``a == ndimage.maximum_filter1d(a, 2 * half + 1)`` with ``a = |x|`` (its
    reflecting ends), found block after block, each block with ``half`` points of its
    neighbours: no array of x's length is made but the answer.

    Examples
    --------
    >>> abs_local_max(np.array([0.0, 2.0, -3.0, 1.0, 0.0, 0.5, 0.0]), 1).nonzero()[0]
    array([2, 5])
    """
    n = x.size
    out = np.empty(n, bool)
    for i in range(0, n, BLOCK):
        j = min(n, i + BLOCK)
        a0, a1 = max(0, i - half), min(n, j + half)
        a = np.abs(x[a0:a1])
        out[i:j] = (a == ndimage.maximum_filter1d(a, 2 * half + 1))[i - a0: j - a0]
    return out


def runs(mask: np.ndarray, offset: int = 0) -> list[tuple[int, int]]:
    """Index ranges ``[i0, i1)`` of the runs of True in a boolean array.

    Examples
    --------
    >>> runs(np.array([0, 1, 1, 0, 1], bool))
    [(1, 3), (4, 5)]
    >>> runs(np.array([1, 1, 0], bool), offset=10)
    [(10, 12)]
    """
    m = np.asarray(mask, bool)
    edges = np.flatnonzero(m[1:] != m[:-1]) + 1  # where a run starts or ends
    starts = np.concatenate(([0], edges))
    stops = np.concatenate((edges, [m.size]))
    true = m[starts] if m.size else np.zeros(0, bool)
    return [(offset + int(a), offset + int(b)) for a, b in zip(starts[true], stops[true],
                                                                strict=True)]
