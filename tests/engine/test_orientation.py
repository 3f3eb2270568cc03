"""Vertical acceleration at any phone orientation, parts split at pauses, moves flagged."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from app.engine.orientation import split_parts, vertical_acceleration

G = 9.80665


def _drive(rng, n=6000, fs=100.0):
    t = np.arange(n) / fs + rng.uniform(-0.001, 0.001, n)
    t[0] = 0.0
    vertical = 0.4 * np.sin(2 * np.pi * 1.3 * t) + 0.2 * np.sin(2 * np.pi * 3.1 * t + 1.0)
    forward = 0.5 * np.sin(2 * np.pi * 0.05 * t)  # braking and accelerating
    world = np.column_stack((forward, np.zeros(n), G + vertical))
    return t, world, vertical


@pytest.mark.parametrize("seed", range(6))
def test_any_orientation_gives_the_same_vertical_acceleration(seed):
    rng = np.random.default_rng(seed)
    t, world, vertical = _drive(rng)
    rot = Rotation.random(random_state=seed)
    phone = rot.inv().apply(world)  # what the phone's axes read
    v = vertical_acceleration(t, phone, fs=100.0)
    flat = vertical_acceleration(t, world, fs=100.0)
    inner = slice(1000, -1000)
    truth = np.interp(v.t, t, vertical)
    np.testing.assert_allclose(v.acc[inner], flat.acc[inner], atol=2e-3)
    np.testing.assert_allclose(v.acc[inner], truth[inner], atol=0.02)
    assert not v.unreliable.any()


def test_a_sensor_bias_does_not_leak_into_the_vertical():
    rng = np.random.default_rng(1)
    t, world, vertical = _drive(rng)
    v = vertical_acceleration(t, world + np.array([0.0, 0.0, 0.15]), fs=100.0)
    assert abs(np.mean(v.acc[1000:-1000])) < 0.005


def test_a_pause_splits_the_recording():
    t = np.concatenate((np.arange(0, 10, 0.01), 10.5 + np.arange(0, 10, 0.01)))
    assert split_parts(t) == [(0, 1000), (1000, 2000)]
    assert split_parts(t, max_gap_s=1.0) == [(0, 2000)]


def test_moving_the_phone_is_flagged_and_each_side_is_right():
    rng = np.random.default_rng(3)
    t, world, vertical = _drive(rng, n=8000)
    before, after = Rotation.from_euler("xyz", [10, 5, 30], degrees=True), Rotation.from_euler(
        "xyz", [150, -20, 80], degrees=True)
    frac = np.clip(t - 40.0, 0.0, 1.0)
    from scipy.spatial.transform import Slerp

    rots = Slerp([0.0, 1.0], Rotation.concatenate([before, after]))(frac)
    phone = rots.inv().apply(world)
    v = vertical_acceleration(t, phone, fs=100.0)
    flagged = v.t[v.unreliable]
    assert flagged.size
    assert flagged.min() > 38.5
    assert flagged.max() < 42.5
    truth = np.interp(v.t, t, vertical)
    away = (np.abs(v.t - 40.5) > 6.0) & (v.t > 10) & (v.t < 70)
    np.testing.assert_allclose(v.acc[away], truth[away], atol=0.03)
