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


def _rough(rng, length_m):
    """Roughness whose slope is white (an ISO 8608 road of waviness 2), 4 mm a metre."""
    return 0.004 * np.cumsum(rng.standard_normal(int(length_m / DX))) * np.sqrt(DX)


def _hump(s, centre, length, height):
    """A raised cosine ``length`` long."""
    u = np.clip((s - centre) / length, -0.5, 0.5)
    return height * 0.5 * (1 + np.cos(2 * np.pi * u))


@pytest.mark.parametrize(("wheelbase", "ratio"), [(2.5, 0.4), (2.9, 0.9)])
def test_on_a_road_of_long_humps_the_roughness_gives_the_lag(wheelbase, ratio):
    """Humps of 4.5 to 7 m, longer than the wheelbase, merge with their echo and correlate
    with themselves near the wheelbase; the road's own roughness between them still
    shows the lag, and with no feature standing apart from its echo the ratio is the
    one for unseparated features."""
    from app.engine.deecho import UNSEPARATED_RATIO

    rng = np.random.default_rng(int(wheelbase * 10))
    road = _rough(rng, 1200.0)
    s = np.arange(road.size) * DX
    for centre, length in [(150, 4.5), (420, 6.7), (700, 5.5), (1000, 7.0)]:
        road = road + _hump(s, centre, length, 0.08)
    e = estimate_echo(_echoed(road, wheelbase, ratio), DX)
    assert e.lag_m == pytest.approx(wheelbase, abs=0.1)
    assert e.ratio == UNSEPARATED_RATIO
    # the same road seen by one axle (a quarter car): no echo in the roughness either
    assert estimate_echo(road, DX).ratio == 0.0
