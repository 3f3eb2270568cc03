"""Deechoing: the echo's lag and ratio found from the profile, the static gain kept."""

import numpy as np
import pytest

from app.engine.deecho import deecho, estimate_echo

DX = 0.05


def _road(rng, length=600.0):
    s = np.arange(0, length, DX)
    road = 0.003 * np.cumsum(rng.standard_normal(s.size)) * np.sqrt(DX)  # gentle roughness
    for c in rng.uniform(40, length - 40, 6):
        road += rng.uniform(0.04, 0.09) * np.exp(-(((s - c) / rng.uniform(0.15, 0.5)) ** 2))
    return s, road


def _echoed(road, lag_m, ratio):
    lag = int(round(lag_m / DX))
    delayed = np.concatenate((np.full(lag, road[0]), road[:-lag]))
    return (road + ratio * delayed) / (1 + ratio)


@pytest.mark.parametrize(("wheelbase", "ratio"), [(2.45, 0.5), (2.7, 0.8), (3.05, 1.3)])
def test_lag_and_ratio_are_found_without_help(wheelbase, ratio):
    rng = np.random.default_rng(int(wheelbase * 100))
    s, road = _road(rng)
    e = estimate_echo(_echoed(road, wheelbase, ratio), DX)
    assert e.lag_m == pytest.approx(wheelbase, abs=0.06)
    assert e.ratio == pytest.approx(ratio, rel=0.15)
    assert e.lag_from_data
    assert e.pairs >= 3


def test_a_given_wheelbase_is_used():
    rng = np.random.default_rng(5)
    s, road = _road(rng)
    e = estimate_echo(_echoed(road, 2.6, 0.7), DX, wheelbase_m=2.6)
    assert e.lag_m == 2.6
    assert not e.lag_from_data
    assert e.ratio == pytest.approx(0.7, rel=0.15)


def test_no_echo_is_reported_as_none():
    rng = np.random.default_rng(9)
    s, road = _road(rng)
    assert estimate_echo(road, DX).ratio == 0.0


def test_deechoing_recovers_single_features():
    rng = np.random.default_rng(2)
    s, road = _road(rng)
    out = deecho(_echoed(road, 2.7, 0.8), DX, 2.7, 0.8)
    inner = slice(400, -400)
    assert np.max(np.abs(out - road)[inner]) < 0.012


def test_a_uniform_rise_stays_a_uniform_rise():
    """The static gain: a road that rises by 5 cm gives a profile that rises by 5 cm."""
    s = np.arange(0, 200, DX)
    road = 0.05 * (s > 100)
    out = deecho(_echoed(road, 2.7, 0.6), DX, 2.7, 0.6)
    assert np.median(out[s > 110]) - np.median(out[s < 90]) == pytest.approx(0.05, abs=1e-3)
    # whereas the paper's kernel [1, 0 ... 0, r] keeps only the front wheel's share
    lag = int(round(2.7 / DX))
    paper = _echoed(road, 2.7, 0.6)
    z = paper.copy()
    for i in range(lag, z.size):
        z[i] = paper[i] - 0.6 * z[i - lag]
    assert np.median(z[s > 110]) - np.median(z[s < 90]) == pytest.approx(0.05 / 1.6, abs=1e-3)


def test_gaps_are_left_alone():
    rng = np.random.default_rng(4)
    s, road = _road(rng)
    seen = _echoed(road, 2.7, 0.8)
    seen[3000:3200] = np.nan
    out = deecho(seen, DX, 2.7, 0.8)
    assert np.isnan(out[3000:3200]).all()
    assert np.isfinite(out[:3000]).all()
