"""A whole simulated phone trip: a driver, a car, a phone in its holder, GPS.

:func:`simulate_trip` drives a car (:class:`app.simulator.halfcar.HalfCar` or
:class:`app.simulator.halfcar.QuarterCar`) over a :class:`app.simulator.road.Road`
and returns what a phone on the car's body would have recorded, as an
:class:`app.engine.recording.Recording`, beside the ground truth.

The chain, all vectorised:

1. Driver: a speed over distance, cruising at about ``cruise_speed_mps`` (slow
   random variations), braking to 2-3 m/s some metres before each speed bump and
   accelerating again once the rear axle is over it; constant decelerations and
   accelerations, smoothed so that the jerk stays finite. Time follows from
   t(s) = integral ds / v(s).
2. Car: each axle rides on the tyre envelope of the road (front at s(t), rear one
   wheelbase behind), simulated at ``sim_rate_hz`` (1 kHz) by the car's exact
   discretisation; the driver's acceleration pitches the body.
3. Phone: on the body ``phone_offset_m`` ahead of the centre of mass; it measures
   the specific force f = a - g in its own frame: gravity (9.80665 m/s^2) tilted by
   the body's pitch, the body's vertical acceleration at the phone
   (z'' + d theta''), the longitudinal acceleration and the lateral acceleration in
   turns (v^2 times the route's curvature), in a holder rotated by any rotation;
   the sensor averages over one sample period (its anti-alias filter), adds a
   small engine vibration (20-45 Hz, rising with speed) and white noise, and
   stamps samples about every 10 ms with +-1 ms of jitter (Unix seconds).
   Optionally the phone is moved in its holder mid-trip: a smooth 1 s rotation.
4. GPS at 1 Hz: the phone's position with a Gauss-Markov error (3 m per axis,
   60 s correlation time), an accuracy field of 3 to 8 m, and the speed with
   0.2 m/s of noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation, Slerp

from app.engine.recording import Recording, VehicleHints, make_recording
from app.simulator.halfcar import modes, simulate_car
from app.simulator.road import Feature, Road, tyre_envelope

#: Standard gravity (m/s^2).
G = 9.80665
#: Mean Earth radius (m), IUGG.
EARTH_RADIUS_M = 6_371_008.8
#: Step of the driver's speed profile (m).
_DS = 0.25


@dataclass(frozen=True)
class FeatureTruth:
    """One feature of the road as the trip met it.

    Attributes
    ----------
    feature : Feature
        The feature (positions along the road).
    lat, lon : float
        Position of the feature's centre (degrees).
    trip_distance_m : float
        Its centre's distance along the trip (from the front wheel at the first sample).
    t_front_s : float
        Unix time at which the front wheel reaches the feature's start.
    t_centre_s : float
        Unix time at which the front wheel is over its centre.
    t_rear_centre_s : float
        Unix time at which the rear wheel is over its centre (= t_centre_s for a
        quarter car).
    speed_mps : float
        Mean speed while the front wheel crosses it.
    """

    feature: Feature
    lat: float
    lon: float
    trip_distance_m: float
    t_front_s: float
    t_centre_s: float
    t_rear_centre_s: float
    speed_mps: float


@dataclass(frozen=True, eq=False)
class TripTruth:
    """What really happened during a simulated trip.

    Attributes
    ----------
    road : Road
    car : HalfCar or QuarterCar
    modes : list of Mode
        The car's modes (frequency Hz, damping ratio, name); the body's "bounce" is
        the one the engine's identification is compared with.
    features : tuple of FeatureTruth
        The features the trip drove over (both axles), in order.
    start_m, end_m : float
        Road distance of the front wheel at the first and last accelerometer sample.
    distance_m : (k,) float array
        Trip distance (m) from the front wheel at the first sample, on the road's grid.
    elevation_m : (k,) float array
        The true road along the trip.
    envelope_m : (k,) float array
        What the tyre felt of it (:func:`app.simulator.road.tyre_envelope`).
    wheelbase_m, a_m, b_m : float
        The car's wheelbase and the centre of mass's distance to each axle.
    phone_offset_m : float
        The phone's distance ahead of the centre of mass.
    phone_behind_front_axle_m : float
        ``a_m - phone_offset_m``: the GPS (the phone) is this far behind the front wheel.
    phone_rotation : (3, 3) float array
        The phone's axes in the car's frame (columns x, y, z; car x forward, y left,
        z up) at the start; a vector v in the car's frame reads ``R.T @ v`` in the phone's.
    phone_rotation_after : (3, 3) float array or None
        The same after the mid-trip move.
    orientation_change_at_s : float or None
        Seconds from the first sample at which the move starts (it takes 1 s).
    t_s : (n,) float array
        The accelerometer's timestamps (Unix s), as in the recording.
    front_distance_m : (n,) float array
        Road distance of the front wheel at each sample.
    speed_mps : (n,) float array
        True speed at each sample.
    vertical_acceleration_mps2 : (n,) float array
        True vertical acceleration of the phone's point of the body, in the world's
        vertical (no gravity, no noise, no engine vibration, sensor averaging included).
    gps_error_m : (m, 2) float array
        The GPS error (east, north) of each fix, metres.
    """

    road: Road
    car: object
    modes: list
    features: tuple[FeatureTruth, ...]
    start_m: float
    end_m: float
    distance_m: np.ndarray
    elevation_m: np.ndarray
    envelope_m: np.ndarray
    wheelbase_m: float
    a_m: float
    b_m: float
    phone_offset_m: float
    phone_behind_front_axle_m: float
    phone_rotation: np.ndarray
    phone_rotation_after: np.ndarray | None
    orientation_change_at_s: float | None
    t_s: np.ndarray
    front_distance_m: np.ndarray
    speed_mps: np.ndarray
    vertical_acceleration_mps2: np.ndarray
    gps_error_m: np.ndarray


@dataclass(frozen=True, eq=False)
class SimulatedTrip:
    """A simulated recording and its ground truth."""

    recording: Recording
    truth: TripTruth


def speed_profile(
    road: Road,
    rng: np.random.Generator,
    *,
    cruise_speed_mps: float = 5.0,
    slow_speed_mps: tuple[float, float] = (2.0, 3.0),
    slow_for_potholes: bool = False,
    speed_variation: float = 0.08,
    deceleration_mps2: float = 1.2,
    acceleration_mps2: float = 0.9,
    rear_clearance_m: float = 4.0,
) -> tuple[np.ndarray, np.ndarray]:
    """The driver's speed over the road: (distance on a 0.25 m grid, speed m/s).

    Cruise speed with slow variations of relative size ``speed_variation``
    (wavelengths 150 to 600 m). Before each speed bump (and pothole, with
    ``slow_for_potholes``) the driver brakes at ``deceleration_mps2`` to a speed
    drawn from ``slow_speed_mps``, reached 10 to 30 m before the feature and held
    until ``rear_clearance_m`` after it, then accelerates at ``acceleration_mps2``;
    a Gaussian smoothing over 3 m rounds the corners (finite jerk).
    """
    if not cruise_speed_mps > 0:
        raise ValueError(f"cruise_speed_mps must be positive, not {cruise_speed_mps}.")
    s = np.arange(0.0, road.length_m + _DS / 2, _DS)
    wl = rng.uniform(150.0, 600.0, size=3)
    ph = rng.uniform(0, 2 * np.pi, size=3)
    wobble = np.sum(np.sin(2 * np.pi * s[None, :] / wl[:, None] + ph[:, None]), axis=0) / 3.0
    v = cruise_speed_mps * (1.0 + speed_variation * wobble)
    v_floor = float(np.min(v))
    for f in road.features:
        if f.type != "speed_bump" and not slow_for_potholes:
            continue
        vb = min(rng.uniform(*slow_speed_mps), v_floor)
        s0 = f.start_m - rng.uniform(10.0, 30.0)
        s1 = f.end_m + rear_clearance_m
        before = np.sqrt(vb**2 + 2 * deceleration_mps2 * np.clip(s0 - s, 0.0, None))
        after = np.sqrt(vb**2 + 2 * acceleration_mps2 * np.clip(s - s1, 0.0, None))
        v = np.minimum(v, np.maximum(before, after))
    v = gaussian_filter1d(v, sigma=3.0 / _DS, mode="nearest")
    return s, np.maximum(v, 0.3)


def _as_rotation(value, rng: np.random.Generator) -> Rotation:
    if value is None:
        return Rotation.random(rng=rng)
    if isinstance(value, Rotation):
        return value
    m = np.asarray(value, dtype=float)
    if m.shape != (3, 3) or not np.allclose(m @ m.T, np.eye(3), atol=1e-6) \
            or np.linalg.det(m) < 0:
        raise ValueError("phone_tilt must be a scipy Rotation or a 3x3 rotation matrix.")
    return Rotation.from_matrix(m)


def _window_mean(t_fine, values, t_samples, width):
    """Mean of a finely sampled signal over [t - width/2, t + width/2] at each sample."""
    dt = t_fine[1] - t_fine[0]
    cum = np.concatenate(([0.0], np.cumsum(0.5 * (values[1:] + values[:-1]) * dt)))
    lo = np.interp(t_samples - width / 2, t_fine, cum)
    hi = np.interp(t_samples + width / 2, t_fine, cum)
    return (hi - lo) / width


def simulate_trip(
    road: Road,
    car,
    *,
    seed: int,
    cruise_speed_mps: float = 5.0,
    noise: float = 0.05,
    phone_tilt=None,
    phone_offset_m: float | None = None,
    orientation_change_at_s: float | None = None,
    orientation_after=None,
    fs_hz: float = 100.0,
    jitter_s: float = 0.001,
    engine_vibration_mps2: float = 0.03,
    gps_sigma_m: float = 3.0,
    gps_correlation_s: float = 60.0,
    gps_speed_sigma_mps: float = 0.2,
    slow_speed_mps: tuple[float, float] = (2.0, 3.0),
    slow_for_potholes: bool = False,
    speed_variation: float = 0.08,
    start_m: float | None = None,
    end_m: float | None = None,
    start_unix_s: float | None = None,
    hints: VehicleHints | None = None,
    sim_rate_hz: float = 1000.0,
) -> SimulatedTrip:
    """Drive ``car`` over ``road`` with a phone on board; the recording and the truth.

    Parameters
    ----------
    road : Road
        From :func:`app.simulator.road.make_road`; the same road (seed) gives the
        same features at the same latitude and longitude whatever the car and
        ``seed``.
    car : HalfCar or QuarterCar
    seed : int
        Seeds the driver, the phone's tilt, the noise, the timing and the GPS.
    cruise_speed_mps : float
        The driver's cruise speed (the engine's target range is 2 to 8 m/s).
    noise : float
        White noise on each accelerometer axis, m/s^2 (standard deviation).
    phone_tilt : scipy Rotation or (3, 3) array, optional
        The phone's orientation in the car's frame (columns: the phone's axes in
        car coordinates, car x forward, y left, z up); uniformly random by default.
        ``np.eye(3)`` is a phone lying flat, screen up, top forward.
    phone_offset_m : float, optional
        Phone's distance ahead of the centre of mass; by default 35 % of the
        wheelbase behind the front axle (a centre console).
    orientation_change_at_s : float, optional
        Seconds after the first sample at which the phone is moved in its holder to
        ``orientation_after`` (random by default): a smooth rotation over 1 s.
    fs_hz, jitter_s : float
        Nominal accelerometer rate and the timing jitter (uniform, +-).
    engine_vibration_mps2 : float
        Amplitude of the engine's vibration (20 to 45 Hz, rising with speed).
    gps_sigma_m, gps_correlation_s, gps_speed_sigma_mps : float
        The GPS error's standard deviation per axis, its correlation time, and the
        speed's noise.
    slow_speed_mps, slow_for_potholes, speed_variation : see :func:`speed_profile`.
    start_m, end_m : float, optional
        Road distances of the front wheel at the start and end (default: the whole
        road, the rear wheel on it from the start).
    start_unix_s : float, optional
        Unix time of the start (random in 2023-2024 by default).
    hints : VehicleHints, optional
        Put in the recording; empty by default (the engine must find everything).
    sim_rate_hz : float
        Rate of the car's simulation (1 kHz: 8 mm of road per step at 8 m/s).

    Returns
    -------
    SimulatedTrip
    """
    if noise < 0:
        raise ValueError("noise must not be negative.")
    if not fs_hz > 0 or not sim_rate_hz >= 4 * fs_hz:
        raise ValueError("Need fs_hz > 0 and sim_rate_hz at least 4 times fs_hz.")
    if not 0 <= jitter_s < 0.4 / fs_hz:
        raise ValueError("jitter_s must lie in [0, 0.4 / fs_hz).")
    rng_drive = np.random.default_rng([seed, 1])
    rng_phone = np.random.default_rng([seed, 2])
    rng_noise = np.random.default_rng([seed, 3])
    rng_time = np.random.default_rng([seed, 4])
    rng_gps = np.random.default_rng([seed, 5])

    wheelbase = float(car.wheelbase_m)
    a_m, b_m = float(car.a_m), float(car.b_m)
    d = (a_m - 0.35 * wheelbase) if phone_offset_m is None else float(phone_offset_m)
    if wheelbase > 0 and not -b_m <= d <= a_m:
        raise ValueError("phone_offset_m must put the phone between the axles.")
    s_start = (wheelbase + 1.0) if start_m is None else float(start_m)
    s_end = (road.length_m - 1.0) if end_m is None else float(end_m)
    if not (wheelbase <= s_start < s_end <= road.length_m):
        raise ValueError("Need wheelbase_m <= start_m < end_m <= the road's length.")

    # 1. the driver
    s_grid, v_grid = speed_profile(
        road, rng_drive, cruise_speed_mps=cruise_speed_mps, slow_speed_mps=slow_speed_mps,
        slow_for_potholes=slow_for_potholes, speed_variation=speed_variation,
    )
    keep = (s_grid >= s_start - _DS) & (s_grid <= s_end + _DS)
    s_grid, v_grid = np.clip(s_grid[keep], s_start, s_end), v_grid[keep]
    s_grid, idx = np.unique(s_grid, return_index=True)
    v_grid = v_grid[idx]
    v_mid = 0.5 * (v_grid[1:] + v_grid[:-1])
    t_grid = np.concatenate(([0.0], np.cumsum(np.diff(s_grid) / v_mid)))
    acc_grid = v_grid * np.gradient(v_grid, s_grid)
    duration = float(t_grid[-1])

    # 2. the car
    dt = 1.0 / sim_rate_hz
    t_fine = np.arange(0.0, duration, dt)
    s_fine = np.interp(t_fine, t_grid, s_grid)
    v_fine = np.interp(s_fine, s_grid, v_grid)
    ax_fine = np.interp(s_fine, s_grid, acc_grid)
    env = tyre_envelope(road.distance_m, road.elevation_m, float(car.tyre_radius_m))
    front = np.interp(s_fine, road.distance_m, env)
    rear = np.interp(s_fine - wheelbase, road.distance_m, env)
    motion = simulate_car(car, dt, front, rear, longitudinal_acc_mps2=ax_fine)
    theta = np.asarray(motion.pitch_rad)
    az_fine = np.asarray(motion.body_acc_mps2) + d * np.asarray(motion.pitch_acc_radps2)
    ay_fine = v_fine**2 * np.asarray(road.route.curvature(s_fine))
    f_car_fine = np.stack((
        ax_fine * np.cos(theta) + (G + az_fine) * np.sin(theta),
        ay_fine,
        -ax_fine * np.sin(theta) + (G + az_fine) * np.cos(theta),
    ))

    # 3. the phone
    period = 1.0 / fs_hz
    k = np.arange(1, int(np.floor((duration - period) * fs_hz)))
    t_rel = k * period + rng_time.uniform(-jitter_s, jitter_s, size=k.size)
    f_car = np.stack([_window_mean(t_fine, f_car_fine[i], t_rel, period) for i in range(3)], 1)
    vert_true = _window_mean(t_fine, az_fine, t_rel, period)
    speed_s = np.interp(t_rel, t_fine, v_fine)
    # engine: frequency rising with speed, phase continuous
    f_engine = np.clip(20.0 + 4.0 * v_fine, 20.0, 45.0)
    phase = 2 * np.pi * np.cumsum(f_engine) * dt + rng_phone.uniform(0, 2 * np.pi)
    direction = rng_phone.normal(size=3) + np.array([0.0, 0.0, 2.0])  # mostly vertical
    direction /= np.linalg.norm(direction)
    f_car += (engine_vibration_mps2 * np.sin(np.interp(t_rel, t_fine, phase)))[:, None] \
        * direction[None, :]
    rot0 = _as_rotation(phone_tilt, rng_phone)
    rot1 = None
    if orientation_change_at_s is None:
        f_phone = rot0.inv().apply(f_car)
    else:
        rot1 = _as_rotation(orientation_after, rng_phone)
        key = Slerp([0.0, 1.0], Rotation.concatenate([rot0, rot1]))
        u = np.clip(t_rel - float(orientation_change_at_s), 0.0, 1.0)
        f_phone = key(0.5 * (1 - np.cos(np.pi * u))).inv().apply(f_car)
    f_phone += rng_noise.normal(0.0, noise, size=f_phone.shape) if noise > 0 else 0.0

    # 4. the GPS
    t0 = rng_time.uniform(1.7e9, 1.73e9) if start_unix_s is None else float(start_unix_s)
    t_gps = np.arange(rng_gps.uniform(0.0, 1.0), duration, 1.0)
    s_phone = np.interp(t_gps, t_fine, s_fine) - (a_m - d)
    lat_true, lon_true = road.route.position(s_phone)
    rho = np.exp(-1.0 / gps_correlation_s)
    err = np.empty((t_gps.size, 2))
    err[0] = rng_gps.normal(0.0, gps_sigma_m, 2)
    shocks = rng_gps.normal(0.0, gps_sigma_m * np.sqrt(1 - rho**2), (t_gps.size, 2))
    for i in range(1, t_gps.size):
        err[i] = rho * err[i - 1] + shocks[i]
    lat = lat_true + np.degrees(err[:, 1] / EARTH_RADIUS_M)
    lon = lon_true + np.degrees(err[:, 0] / (EARTH_RADIUS_M * np.cos(np.radians(lat_true))))
    acc_phase = rng_gps.uniform(0, 2 * np.pi)
    accuracy = np.round(5.5 + 2.5 * np.sin(2 * np.pi * t_gps / 240.0 + acc_phase), 1)
    v_gps = np.interp(t_gps, t_fine, v_fine)
    speed = np.maximum(v_gps + rng_gps.normal(0.0, gps_speed_sigma_mps, t_gps.size), 0.0)

    recording = make_recording(
        t=t0 + t_rel, xyz=f_phone, gps_t=t0 + t_gps, lat=lat, lon=lon, speed=speed,
        accuracy=accuracy, vehicle=hints or VehicleHints(),
    )

    # truth
    front_s = np.interp(t_rel, t_fine, s_fine)
    trip_start, trip_end = float(front_s[0]), float(front_s[-1])
    features = []
    for f in road.features:
        if f.start_m < trip_start or f.end_m + wheelbase > trip_end:
            continue
        lat_f, lon_f = road.route.position(f.centre_m)
        inside = (s_grid >= f.start_m) & (s_grid <= f.end_m)
        v_f = float(np.mean(v_grid[inside])) if inside.any() else float(
            np.interp(f.centre_m, s_grid, v_grid))
        features.append(FeatureTruth(
            f, float(lat_f), float(lon_f), float(f.centre_m - trip_start),
            t0 + float(np.interp(f.start_m, s_grid, t_grid)),
            t0 + float(np.interp(f.centre_m, s_grid, t_grid)),
            t0 + float(np.interp(f.centre_m + wheelbase, s_grid, t_grid)),
            v_f,
        ))
    on_trip = (road.distance_m >= trip_start) & (road.distance_m <= trip_end)
    truth = TripTruth(
        road=road, car=car, modes=list(modes(car)), features=tuple(features),
        start_m=trip_start, end_m=trip_end,
        distance_m=road.distance_m[on_trip] - trip_start,
        elevation_m=road.elevation_m[on_trip], envelope_m=env[on_trip],
        wheelbase_m=wheelbase, a_m=a_m, b_m=b_m, phone_offset_m=d,
        phone_behind_front_axle_m=a_m - d,
        phone_rotation=rot0.as_matrix(),
        phone_rotation_after=None if rot1 is None else rot1.as_matrix(),
        orientation_change_at_s=None if orientation_change_at_s is None
        else float(orientation_change_at_s),
        t_s=t0 + t_rel, front_distance_m=front_s, speed_mps=speed_s,
        vertical_acceleration_mps2=vert_true, gps_error_m=err,
    )
    return SimulatedTrip(recording, truth)
