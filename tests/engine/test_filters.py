"""Filtering in blocks gives scipy's numbers to the last bit, whatever the blocks."""

import numpy as np
import pytest
from scipy import signal

from app.engine import filters
from app.engine.filters import forward_backward_padded, sosfiltfilt
from app.engine.integrate import pad_even

BAND = signal.butter(4, [3.0, 25.0], "bandpass", fs=100.0, output="sos")
HIGH = signal.butter(2, 0.5, "highpass", fs=100.0, output="sos")


@pytest.fixture(params=[997, filters.BLOCK], ids=lambda b: f"block{b}")
def block(request, monkeypatch):
    monkeypatch.setattr(filters, "BLOCK", request.param)
    return request.param


@pytest.mark.parametrize("n", [41, 1000, 65_537, 200_001])
@pytest.mark.parametrize("padlen", [None, 0, 5, 40])
def test_sosfiltfilt_is_scipys(block, n, padlen):
    x = np.random.default_rng(n).standard_normal(n) + 3.0
    expected = signal.sosfiltfilt(BAND, x, padlen=padlen)
    assert np.array_equal(sosfiltfilt(BAND, x, padlen), expected)
    in_place = x.copy()
    assert sosfiltfilt(BAND, in_place, padlen, out=in_place) is in_place
    assert np.array_equal(in_place, expected)


def test_sosfiltfilt_refuses_a_signal_no_longer_than_its_pad():
    with pytest.raises(ValueError, match="longer than padlen"):
        sosfiltfilt(BAND, np.ones(27))


@pytest.mark.parametrize("n", [2, 1000, 200_001])
@pytest.mark.parametrize("pad", [0, 1, 300])
def test_forward_backward_padded_is_the_two_passes_over_the_padded_copy(block, n, pad):
    x = np.random.default_rng(pad).standard_normal(n) - 1.0
    m = min(pad, n - 1)
    padded = pad_even(x, m)
    expected = signal.sosfilt(HIGH, signal.sosfilt(BAND, padded)[::-1])[::-1][m: m + n]
    left, right = padded[:m], padded[m + n:]
    assert np.array_equal(forward_backward_padded(BAND, HIGH, x, left, right), expected)
