"""Filtering in blocks gives scipy's numbers to the last bit, whatever the blocks."""

import numpy as np
import pytest
from scipy import ndimage, signal

from app.engine import filters, robust
from app.engine.filters import forward_backward_padded, running_mean, sosfiltfilt
from app.engine.integrate import pad_even
from app.engine.robust import abs_local_max, robust_sigma

BAND = signal.butter(4, [3.0, 25.0], "bandpass", fs=100.0, output="sos")
HIGH = signal.butter(2, 0.5, "highpass", fs=100.0, output="sos")


@pytest.fixture(params=[997, filters.BLOCK], ids=lambda b: f"block{b}")
def block(request, monkeypatch):
    monkeypatch.setattr(filters, "BLOCK", request.param)
    monkeypatch.setattr(robust, "BLOCK", request.param)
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


@pytest.mark.parametrize("n", [1, 2, 39, 1000, 200_001])
@pytest.mark.parametrize("size", [1, 2, 3, 40, 41])
def test_running_mean_is_ndimages_uniform_filter(block, n, size):
    x = 10.0 * np.random.default_rng(size).standard_normal(n) + 5.0
    expected = ndimage.uniform_filter1d(x, size, mode="nearest")
    assert np.array_equal(running_mean(x, size), expected)


@pytest.mark.parametrize("n", [1, 5, 1000, 200_001])
@pytest.mark.parametrize("half", [1, 15, 60])
def test_abs_local_max_is_the_maximum_filters_answer(block, n, half):
    # coarse values, so that equal neighbours (plateaus) are common
    x = np.round(np.random.default_rng(half).standard_normal(n), 1)
    a = np.abs(x)
    expected = a == ndimage.maximum_filter1d(a, 2 * half + 1)
    assert np.array_equal(abs_local_max(x, half), expected)


def test_robust_sigma_overwriting_its_input_gives_the_same_number():
    x = np.random.default_rng(4).standard_normal(100_001) ** 3
    expected = robust_sigma(x)
    copy = x.copy()
    assert robust_sigma(copy, overwrite_input=True) == expected
    assert not np.array_equal(copy, x)  # it did work in the array it was given
