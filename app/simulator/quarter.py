"""The SMND paper's SDOF quarter car, integrated as the paper did (Newmark), and its roads.

The car body is one mass on a spring and a damper over the road (paper, Figure 1):

    m x'' + c (x' - y') + k (x - y) = 0,
    i.e.  x'' + 2 zeta wn x' + wn^2 x = wn^2 y + 2 zeta wn y'

with x the absolute body displacement and y the road under the wheel. The paper
obtains the body's response with the Newmark linear-acceleration method
(gamma = 1/2, beta = 1/6). This module gives that integrator, the two numerical
roads of the paper's Section 3 (rebuilt: the paper gives figures, not numbers),
and a helper that turns them into paper-style recordings.

References
----------
.. [1] "Application of Smartphones in Pavement Profile Estimation Using SDOF
   Model-Based Noisy Deconvolution", Shock and Vibration, 2021 (Eqs. (1)-(2),
   Sections 2.2, 3 and 4; Figures 1, 3 and 4).
.. [2] A. K. Chopra, Dynamics of Structures, Section 5.4 (Newmark's method,
   Table 5.4.2, linear systems).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.engine.recording import Recording, VehicleHints, make_recording

#: Standard gravity (m/s^2).
G = 9.80665
#: Mean Earth radius (m), IUGG.
EARTH_RADIUS_M = 6_371_008.8
#: The paper's speed study (Section 4.2), m/s, on the Figure 4 road with amplitudes x2.
PAPER_SPEEDS_MPS = (2.6, 5.1, 6.0, 7.8, 9.4, 11.1, 13.6)
#: The paper's vehicle study (Section 4.1): ten natural frequencies (rad/s) at zeta = 0.5,
#: evenly spaced here (the paper gives only the range) ...
PAPER_WN_RADPS = tuple(float(w) for w in np.linspace(7.32, 10.67, 10))
#: ... and ten damping ratios at wn = 9.68 rad/s.
PAPER_DAMPING_RATIOS = tuple(float(z) for z in np.linspace(0.3, 0.65, 10))
#: The paper's Figure 3 car: 1.18 Hz, zeta 0.5, at 2.24 m/s.
PAPER_FIGURE3_CAR = (1.18, 0.5, 2.24)
#: Where paper-style recordings start: Blacksburg, Virginia, the paper's test site.
PAPER_START = (37.2296, -80.4139)


def _wn(natural_frequency_hz: float, damping_ratio: float) -> float:
    if not natural_frequency_hz > 0:
        raise ValueError(f"natural_frequency_hz must be positive, not {natural_frequency_hz}.")
    if not 0 <= damping_ratio < 1:
        raise ValueError(f"damping_ratio must lie in [0, 1), not {damping_ratio}.")
    return 2 * np.pi * natural_frequency_hz


def simulate_sdof(
    y,
    dt: float,
    natural_frequency_hz: float,
    damping_ratio: float,
    *,
    yd=None,
    x0: float | None = None,
    v0: float | None = None,
    gamma: float = 0.5,
    beta: float = 1.0 / 6.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Body response of the SDOF quarter car to a road, by Newmark's method.

    Solves x'' + 2 zeta wn (x' - y') + wn^2 (x - y) = 0 step by step with
    Newmark's incremental scheme for linear systems (Chopra, Table 5.4.2); the
    default gamma = 1/2, beta = 1/6 is the linear-acceleration method the paper used.

    Parameters
    ----------
    y : (n,) array
        Road elevation under the wheel at the uniform times ``k dt`` (m).
    dt : float
        Time step (s).
    natural_frequency_hz : float
        fn = wn / (2 pi) (Hz). The paper quotes wn in rad/s: pass ``wn / (2 * np.pi)``.
    damping_ratio : float
        zeta = c / (2 sqrt(k m)).
    yd : (n,) array, optional
        Road velocity y' (m/s); by default ``np.gradient(y, dt)``.
    x0, v0 : float, optional
        Initial body displacement and velocity; by default the car rides on the
        road at rest relative to it (x0 = y[0], v0 = yd[0]).
    gamma, beta : float
        Newmark parameters (1/2, 1/4 is the constant average acceleration method).

    Returns
    -------
    x, xd, xdd : (n,) arrays
        Absolute body displacement (m), velocity (m/s) and acceleration (m/s^2).

    References
    ----------
    Paper [1], Eqs. (1)-(2) and Section 3.1; Chopra [2], Table 5.4.2.

    Examples
    --------
    >>> x, xd, xdd = simulate_sdof(np.zeros(100), 0.01, 1.2, 0.3, x0=0.01)
    >>> bool(abs(x[-1]) < 0.01)
    True
    """
    y = np.asarray(y, dtype=float)
    if y.ndim != 1 or y.size < 2:
        raise ValueError("y must be a 1-d array of at least two samples.")
    if not dt > 0:
        raise ValueError(f"dt must be positive, not {dt}.")
    wn = _wn(natural_frequency_hz, damping_ratio)
    yd = np.gradient(y, dt) if yd is None else np.asarray(yd, dtype=float)
    if yd.shape != y.shape:
        raise ValueError("yd must have the shape of y.")
    c = 2 * damping_ratio * wn  # per unit mass
    k = wn * wn
    p = k * y + c * yd  # force per unit mass
    n = y.size
    x = np.empty(n)
    v = np.empty(n)
    a = np.empty(n)
    x[0] = y[0] if x0 is None else x0
    v[0] = yd[0] if v0 is None else v0
    a[0] = p[0] - c * v[0] - k * x[0]
    k_hat = k + gamma / (beta * dt) * c + 1.0 / (beta * dt * dt)
    a1 = 1.0 / (beta * dt) + gamma / beta * c
    b1 = 1.0 / (2 * beta) + dt * (gamma / (2 * beta) - 1.0) * c
    dp = np.diff(p)
    xi, vi, ai = x[0], v[0], a[0]
    g_b = gamma / beta
    g_bdt = gamma / (beta * dt)
    v_fac = dt * (1.0 - gamma / (2 * beta))
    inv_bdt2 = 1.0 / (beta * dt * dt)
    inv_bdt = 1.0 / (beta * dt)
    inv_2b = 1.0 / (2 * beta)
    for i in range(n - 1):
        dx = (dp[i] + a1 * vi + b1 * ai) / k_hat
        dv = g_bdt * dx - g_b * vi + v_fac * ai
        da = inv_bdt2 * dx - inv_bdt * vi - inv_2b * ai
        xi += dx
        vi += dv
        ai += da
        x[i + 1], v[i + 1], a[i + 1] = xi, vi, ai
    return x, v, a


@dataclass(frozen=True, eq=False)
class PaperProfile:
    """A numerical road of the paper on a uniform distance grid.

    Attributes
    ----------
    distance_m : (n,) float array
        Distance along the road (m).
    elevation_m : (n,) float array
        What the single SDOF wheel rides over (for Figure 3: the bump and its echo).
    true_elevation_m : (n,) float array
        The road to recover (for Figure 3: the single bump).
    wheelbase_m : float or None
        Distance between the bump and its echo (Figure 3), None without echo.
    echo_ratio : float or None
        Height of the echo over the height of the bump.
    name : str
    """

    distance_m: np.ndarray
    elevation_m: np.ndarray
    true_elevation_m: np.ndarray
    wheelbase_m: float | None
    echo_ratio: float | None
    name: str


def _raised_cosine(x, start, length, height):
    u = (x - start) / length
    inside = (u >= 0) & (u <= 1)
    return np.where(inside, height * 0.5 * (1 - np.cos(2 * np.pi * u)), 0.0)


def _plateau(x, start, ramp, top, height):
    """Raised-cosine ramps of length ``ramp`` on both sides of a flat top ``top`` long."""
    up = np.clip((x - start) / ramp, 0.0, 1.0)
    down = np.clip((x - (start + ramp + top)) / ramp, 0.0, 1.0)
    return height * 0.5 * ((1 - np.cos(np.pi * up)) - (1 - np.cos(np.pi * down)))


#: The pieces of :func:`paper_road`: (kind, start m, length or ramp m, height m[, top m]).
PAPER_ROAD_PIECES = (
    ("bump", 0.8, 1.2, 0.030),
    ("dip", 2.5, 0.8, -0.020),
    ("bump", 3.8, 0.6, 0.015),
    ("plateau", 5.0, 0.4, 0.020, 1.0),
    ("dip", 7.3, 1.0, -0.025),
    ("bump", 8.7, 0.5, 0.010),
)


def paper_road(dx_m: float = 0.01, scale: float = 1.0) -> PaperProfile:
    """The "arbitrary pattern" road of the paper's Figure 4, rebuilt: 10.2 m long.

    The paper gives this road only as a figure, so this is a documented stand-in
    of the same kind and size: a 3 cm bump (1.2 m), a 2 cm dip (0.8 m), a 1.5 cm
    bump (0.6 m), a 2 cm plateau (0.4 m ramps, 1 m top), a 2.5 cm dip (1 m) and a
    1 cm bump (0.5 m), all raised-cosine shaped (so y' is continuous), flat at both
    ends (see ``PAPER_ROAD_PIECES``). The paper's speed study (Section 4.2) uses it
    with amplitudes multiplied by 2 (``scale=2``) at 2.6 to 13.6 m/s.

    Examples
    --------
    >>> p = paper_road()
    >>> round(float(p.distance_m[-1]), 2), round(float(p.elevation_m.max()), 3)
    (10.2, 0.03)
    """
    x = np.arange(int(round(10.2 / dx_m)) + 1) * dx_m
    z = np.zeros_like(x)
    for piece in PAPER_ROAD_PIECES:
        kind, start, length, height = piece[:4]
        if kind == "plateau":
            z += _plateau(x, start, length, piece[4], height)
        else:
            z += _raised_cosine(x, start, length, height)
    z *= scale
    return PaperProfile(x, z, z.copy(), None, None, f"paper Figure 4 road (x{scale:g})")


def paper_double_bump(
    dx_m: float = 0.01,
    *,
    height_m: float = 0.075,
    length_m: float = 1.04,
    wheelbase_m: float = 2.7,
    echo_ratio: float = 1.0,
    lead_m: float = 2.0,
) -> PaperProfile:
    """The paper's Figure 3 input: a speed bump and its echo one wheelbase later.

    The single SDOF wheel rides over the bump and, ``wheelbase_m`` later, over a
    copy ``echo_ratio`` times as high, which is how the paper imitates a rear axle.
    Defaults: the 7.5 cm by 104 cm bump the paper measured in Blacksburg
    (Section 5) and the 2.70 m wheelbase of the paper's 2011 Hyundai Elantra;
    raised-cosine shape.

    Examples
    --------
    >>> p = paper_double_bump()
    >>> round(float(p.elevation_m.max() - p.true_elevation_m.max()), 6)
    0.0
    """
    total = lead_m + length_m + wheelbase_m + lead_m
    x = np.arange(int(round(total / dx_m)) + 1) * dx_m
    true = _raised_cosine(x, lead_m, length_m, height_m)
    z = true + _raised_cosine(x, lead_m + wheelbase_m, length_m, echo_ratio * height_m)
    return PaperProfile(x, z, true, wheelbase_m, echo_ratio, "paper Figure 3 double bump")


@dataclass(frozen=True, eq=False)
class PaperRecording:
    """An SDOF car at constant speed over a paper road, sampled uniformly.

    Attributes
    ----------
    t_s : (n,) float array
        Uniform sample times from 0 (s).
    acceleration_mps2 : (n,) float array
        Body vertical acceleration x'' with the added noise (no gravity).
    clean_acceleration_mps2 : (n,) float array
        x'' without noise.
    displacement_m, velocity_mps : (n,) float arrays
        The body's true x and x'.
    road_m : (n,) float array
        y(t), what the wheel rode over.
    true_road_m : (n,) float array
        The road to recover in time (the single bump for Figure 3).
    distance_m : (n,) float array
        Position of the wheel on the profile at each sample (m; negative in the lead-in).
    profile : PaperProfile
    speed_mps, natural_frequency_hz, damping_ratio, fs_hz, noise_sigma_mps2 : float
    recording : Recording
        The same run as a phone lying flat (z up, gravity G added), with GPS fixes
        at 1 Hz on a straight road heading north from Blacksburg, VA; vehicle hints
        carry the car's frequency and damping when ``with_hints`` was set.
    """

    t_s: np.ndarray
    acceleration_mps2: np.ndarray
    clean_acceleration_mps2: np.ndarray
    displacement_m: np.ndarray
    velocity_mps: np.ndarray
    road_m: np.ndarray
    true_road_m: np.ndarray
    distance_m: np.ndarray
    profile: PaperProfile
    speed_mps: float
    natural_frequency_hz: float
    damping_ratio: float
    fs_hz: float
    noise_sigma_mps2: float
    recording: Recording


def paper_recording(
    profile: PaperProfile,
    *,
    speed_mps: float = 2.24,
    natural_frequency_hz: float = 1.18,
    damping_ratio: float = 0.5,
    fs_hz: float = 100.0,
    noise_sigma_mps2: float = 0.0,
    seed: int = 0,
    lead_in_s: float = 6.0,
    lead_out_s: float = 6.0,
    with_hints: bool = True,
    start_unix_s: float = 1.7e9,
) -> PaperRecording:
    """A paper-style run: the SDOF car at constant speed over ``profile``.

    The road is flat (held at its end values) for ``lead_in_s`` before and
    ``lead_out_s`` after the profile; the response is computed by
    :func:`simulate_sdof` (Newmark linear acceleration) at ``fs_hz``, and white
    Gaussian noise of ``noise_sigma_mps2`` is added to the acceleration (paper,
    Section 3.2). Defaults: the paper's Figure 3 car (1.18 Hz, zeta 0.5, 2.24 m/s).

    Examples
    --------
    >>> run = paper_recording(paper_road(), speed_mps=2.6)
    >>> run.recording.accelerometer.xyz.shape[1]
    3
    """
    if not speed_mps > 0:
        raise ValueError(f"speed_mps must be positive, not {speed_mps}.")
    if not fs_hz > 0:
        raise ValueError(f"fs_hz must be positive, not {fs_hz}.")
    dt = 1.0 / fs_hz
    x_prof = profile.distance_m
    length = float(x_prof[-1] - x_prof[0])
    duration = lead_in_s + length / speed_mps + lead_out_s
    t = np.arange(int(np.floor(duration * fs_hz)) + 1) * dt
    s = x_prof[0] + speed_mps * (t - lead_in_s)
    slope = np.gradient(profile.elevation_m, x_prof)
    y = np.interp(s, x_prof, profile.elevation_m)
    yd = np.interp(s, x_prof, slope, left=0.0, right=0.0) * speed_mps
    y_true = np.interp(s, x_prof, profile.true_elevation_m)
    x, xd, xdd = simulate_sdof(y, dt, natural_frequency_hz, damping_ratio, yd=yd)
    rng = np.random.default_rng(seed)
    noisy = xdd + (rng.normal(0.0, noise_sigma_mps2, size=t.size) if noise_sigma_mps2 > 0 else 0.0)
    t_unix = start_unix_s + t
    xyz = np.column_stack((np.zeros(t.size), np.zeros(t.size), G + noisy))
    gps_t = np.arange(0.0, t[-1] + 1e-9, 1.0)
    gps_s = speed_mps * gps_t
    lat = PAPER_START[0] + np.degrees(gps_s / EARTH_RADIUS_M)  # due north
    lon = np.full(gps_t.size, PAPER_START[1])
    hints = (VehicleHints(natural_frequency_hz=natural_frequency_hz, damping_ratio=damping_ratio)
             if with_hints else VehicleHints())
    rec = make_recording(
        t=t_unix, xyz=xyz, gps_t=start_unix_s + gps_t, lat=lat, lon=lon,
        speed=np.full(gps_t.size, speed_mps), accuracy=np.full(gps_t.size, 3.0), vehicle=hints,
    )
    return PaperRecording(
        t, noisy, xdd, x, xd, y, y_true, s, profile, float(speed_mps),
        float(natural_frequency_hz), float(damping_ratio), float(fs_hz),
        float(noise_sigma_mps2), rec,
    )
