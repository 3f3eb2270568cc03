"""IRI (ASTM E1926): published matrices, closed forms, invariants."""

import numpy as np
import pytest

from app.engine.iri import (
    GOLDEN_SPEED_MPS,
    MOVING_AVERAGE_M,
    golden_car_matrices,
    golden_car_response,
    iri,
    iri_per_root_level,
    iri_segments,
    level_iri,
    rectified_slope,
)

# Sayers (1995), Table 1, and ASTM E1926: the golden car's state-transition
# matrix ST and input vector PR for a profile spacing of 0.25 m, as published
# (seven significant digits).
SAYERS_ST_025 = np.array(
    [
        [0.9966071, 0.01091514, -0.002083274, 0.0003190145],
        [-0.5563044, 0.9438768, -0.8324718, 0.05064701],
        [0.02153176, 0.002126763, 0.7508714, 0.008221888],
        [3.335013, 0.3376467, -39.12762, 0.4347564],
    ]
)
SAYERS_PR_025 = np.array([0.005476107, 1.388776, 0.2275968, 35.79262])


def _sinusoid_iri(amplitude, wavelength):
    """Closed-form IRI (m/km) of a sinusoidal profile.

    The suspension slope is the road slope (amplitude 2 pi a / lambda) times the
    golden car's gain |H| at the temporal frequency 2 pi v / lambda, and a
    sinusoid's rectified mean is 2/pi of its amplitude; the 250 mm moving average
    of the slope multiplies by sinc(0.25 / lambda).
    """
    gain = abs(golden_car_response(2 * np.pi * GOLDEN_SPEED_MPS / wavelength))
    smoothing = np.sinc(MOVING_AVERAGE_M / wavelength)
    return 1000.0 * (2 / np.pi) * gain * (2 * np.pi * amplitude / wavelength) * smoothing


def test_transition_matrices_match_sayers_published_values_for_025_m():
    st, pr = golden_car_matrices(0.25)
    # Every published ST entry agrees to its seven digits.
    np.testing.assert_allclose(st, SAYERS_ST_025, rtol=2e-6, atol=5e-10)
    # PR agrees to five digits; the published PR1 (0.005476107) differs from
    # A^-1 (ST - I) B (0.0054762056) in its sixth digit, presumably the original
    # program's single-precision arithmetic, so six digits are not asserted.
    np.testing.assert_allclose(pr, SAYERS_PR_025, rtol=2e-5)


def test_rectified_slope_follows_the_standards_step_by_step_recursion():
    # ASTM E1926 / Sayers (1995) as written: slope over the 250 mm base, start
    # from the 11 m slope, then z = ST z + PR y' one sample at a time.
    rng = np.random.default_rng(5)
    dx = 0.05
    p = np.cumsum(rng.normal(0.0, 1e-3, 1500))
    base, i11 = 5, 220
    st, pr = golden_car_matrices(dx)
    z = np.array([1.0, 0.0, 1.0, 0.0]) * (p[i11] - p[0]) / (i11 * dx)
    expected = []
    for i in range(p.size - base):
        z = st @ z + pr * (p[i + base] - p[i]) / (base * dx)
        expected.append(abs(z[0] - z[2]))
    np.testing.assert_allclose(rectified_slope(p, dx), expected, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("wavelength", [2.0, 5.0, 10.0, 20.0])
def test_sinusoid_matches_closed_form_gain(wavelength):
    dx = 0.05
    x = np.arange(0.0, 2000.0, dx)
    a = 0.004
    profile = a * np.sin(2 * np.pi * x / wavelength)
    np.testing.assert_allclose(iri(profile, dx), _sinusoid_iri(a, wavelength), rtol=0.01)


def test_iri_is_linear_in_the_amplitude():
    x = np.arange(0.0, 500.0, 0.1)
    rng = np.random.default_rng(3)
    profile = np.cumsum(rng.normal(0.0, 1e-3, x.size))
    np.testing.assert_allclose(iri(3 * profile, 0.1), 3 * iri(profile, 0.1), rtol=1e-9)


@pytest.mark.parametrize("dx", [0.01, 0.1, 0.25, 0.5])
def test_constant_grade_has_zero_iri(dx):
    x = np.arange(0.0, 300.0, dx)
    assert iri(1.5 + 0.03 * x, dx) == pytest.approx(0.0, abs=1e-9)


def test_moving_average_leaves_long_wavelengths_alone():
    # At 0.25 m no moving average is applied; at 0.02 m a 13-sample one is. A
    # 25 m wavelength must give the same IRI either way.
    wavelength, a = 25.0, 0.01
    coarse = np.arange(0.0, 1500.0, 0.25)
    fine = np.arange(0.0, 1500.0, 0.02)
    iri_coarse = iri(a * np.sin(2 * np.pi * coarse / wavelength), 0.25)
    iri_fine = iri(a * np.sin(2 * np.pi * fine / wavelength), 0.02)
    np.testing.assert_allclose(iri_fine, iri_coarse, rtol=2e-3)


def test_moving_average_removes_texture_shorter_than_its_base():
    # A 0.25 m wavelength fits the 250 mm base exactly: the averaged slope of it
    # is zero, so it adds no roughness.
    dx = 0.01
    x = np.arange(0.0, 400.0, dx)
    long_wave = 0.005 * np.sin(2 * np.pi * x / 8.0)
    texture = 0.002 * np.sin(2 * np.pi * x / 0.25)
    np.testing.assert_allclose(iri(long_wave + texture, dx), iri(long_wave, dx), rtol=1e-3)


def _iso8608_road(gd_n0, length_m, dx, rng):
    """ISO 8608 road: sum of cosines, amplitudes sqrt(2 Gd(n) dn), random phases.

    The cosines sit on the grid n_k = k / L (0.01 to 10 cycles/m), so their sum
    at x_j = j dx is one inverse real FFT.
    """
    n_samples = int(round(length_m / dx))
    n = np.fft.rfftfreq(n_samples, dx)
    dn = n[1]
    amp = np.zeros_like(n)
    band = (n >= 0.01) & (n <= 10.0)
    amp[band] = np.sqrt(2.0 * gd_n0 * (n[band] / 0.1) ** -2 * dn)
    phase = rng.uniform(0.0, 2 * np.pi, n.size)
    return np.fft.irfft(amp * np.exp(1j * phase) * n_samples / 2, n_samples)


def test_iso8608_constant_follows_from_the_golden_car_gain():
    # For a road of waviness 2 the slope PSD is flat, (2 pi n0)^2 Gd(n0); a
    # Gaussian's mean rectified value is sqrt(2/pi) of its RMS. That gives
    # IRI = 0.543 sqrt(Gd(n0) / 1e-6) m/km (docs/method.md, 'Roughness').
    n = np.linspace(1e-4, 25.0, 250001)
    gain2 = np.abs(golden_car_response(2 * np.pi * n * GOLDEN_SPEED_MPS)) ** 2
    gain2 *= np.sinc(MOVING_AVERAGE_M * n) ** 2
    slope_var = (2 * np.pi * 0.1) ** 2 * 1e-6 * np.trapezoid(gain2, n)
    constant = 1000.0 * np.sqrt(2 / np.pi) * np.sqrt(slope_var)
    np.testing.assert_allclose(constant, 0.543, rtol=2e-3)


def test_iso8608_class_b_road_has_the_expected_iri():
    rng = np.random.default_rng(8608)
    dx = 0.1
    road = _iso8608_road(64e-6, 2000.0, dx, rng)
    np.testing.assert_allclose(iri(road, dx), 0.543 * np.sqrt(64.0), rtol=0.04)


def test_level_gain_is_the_iso8608_constant():
    # iri_per_root_level integrates the same response; per sqrt(1e-6 m^3) it is 0.543.
    np.testing.assert_allclose(iri_per_root_level() * 1e-3, 0.543, rtol=2e-3)
    # less short-wave roughness (w = 2.5) gives a smoother road for the same level
    assert iri_per_root_level(2.5) < 0.8 * iri_per_root_level(2.0)


@pytest.mark.parametrize("gd_n0", [16e-6, 256e-6])
def test_level_iri_of_a_true_iso8608_road_matches_astm_on_it(gd_n0):
    rng = np.random.default_rng(int(gd_n0 * 1e6))
    dx = 0.05
    d = np.arange(0.0, 1200.0, dx)
    road = _iso8608_road(gd_n0, d.size * dx, dx, rng)[: d.size]
    stretches = [(s, s + 100.0) for s in np.arange(200.0, 900.0, 100.0)]
    # over the whole road, the level's IRI is ASTM E1926's
    whole = level_iri(d, road, [(600.0, 600.0)], pad_m=600.0)[0]
    np.testing.assert_allclose(whole, iri(road, dx), rtol=0.05)
    # stretch by stretch, the level is measured over 500 m of one band, some 60 degrees
    # of freedom: about 9 % of sampling error, and the stretch's own ASTM IRI strays
    # some 6 % from the road's expectation
    astm = np.array([iri(road[(d >= a) & (d < b)], dx) for a, b in stretches])
    level = level_iri(d, road, stretches)
    errors = np.abs(level - astm) / astm
    assert np.median(errors) < 0.15
    assert np.max(errors) < 0.4
    # a profile that keeps 87 % of the road's amplitude, told so, reads the same
    np.testing.assert_allclose(level_iri(d, 0.87 * road, stretches, amplitude_gain=0.87),
                               level, rtol=1e-9)


def test_level_iri_needs_enough_band_passed_profile():
    dx = 0.05
    d = np.arange(0.0, 1000.0, dx)
    z = 0.01 * np.sin(2 * np.pi * d / 20.0)
    z[(d > 100.0) & (d < 900.0)] = np.nan
    # 200 m either side of (450, 550) there is nothing; (0, 100) has a 100 m run
    out = level_iri(d, z, [(0.0, 100.0), (450.0, 550.0)])
    assert np.isfinite(out[0])
    assert np.isnan(out[1])
    short = np.where(d < 50.0, z, np.nan)  # a 50 m run: under twice the band's 30 m
    assert np.isnan(level_iri(d, short, [(0.0, 50.0)])[0])
    with pytest.raises(ValueError, match="band_m"):
        level_iri(d, z, [(0.0, 100.0)], band_m=(30.0, 11.0))
    with pytest.raises(ValueError, match="amplitude_gain"):
        level_iri(d, z, [(0.0, 100.0)], amplitude_gain=0.0)


def test_segments_cover_the_profile_and_average_to_the_whole():
    rng = np.random.default_rng(11)
    dx = 0.05
    d = np.arange(0.0, 1000.0 + dx / 2, dx)
    road = _iso8608_road(16e-6, 1010.0, dx, rng)[: d.size]
    segs = iri_segments(d, road, 100.0)
    assert [(round(s), round(e)) for s, e, _ in segs] == [
        (100 * i, 100 * (i + 1)) for i in range(10)
    ]
    # The car runs continuously, so the mean over segments equals the whole.
    np.testing.assert_allclose(np.mean([v for *_, v in segs]), iri(road, dx), rtol=2e-3)


def test_segments_split_at_gaps_and_skip_short_pieces():
    dx = 0.1
    d = np.arange(0.0, 300.0, dx)
    profile = 0.004 * np.sin(2 * np.pi * d / 5.0)
    profile[(d >= 140.0) & (d < 150.0)] = np.nan  # gap inside the second stretch
    profile[(d >= 205.0) & (d < 290.0)] = np.nan  # leaves 5 m and 10 m pieces
    segs = iri_segments(d, profile, 100.0)
    spans = [(round(s, 1), round(e, 1)) for s, e, _ in segs]
    assert spans == [(0.0, 100.0), (100.0, 139.9), (150.0, 200.0)]
    expected = _sinusoid_iri(0.004, 5.0)
    for *_, value in segs:
        # Far enough from the 11 m initialisation, every piece sees the sinusoid.
        np.testing.assert_allclose(value, expected, rtol=0.05)


def test_bad_input_names_the_problem():
    with pytest.raises(ValueError, match="NaN"):
        iri(np.array([0.0, np.nan] * 100), 0.1)
    with pytest.raises(ValueError, match="11 m"):
        iri(np.zeros(50), 0.1)
    with pytest.raises(ValueError, match="dx_m"):
        iri(np.zeros(500), 0.0)
    with pytest.raises(ValueError, match="uniform"):
        iri_segments(np.array([0.0, 0.1, 0.3, 0.4]), np.zeros(4))
