"""Ready-made simulated trips and the scoring of the engine's findings against their truth.

Used by ``pavetrace simulate``, the test suites and ``benchmarks/accuracy.py``:
one place that says how a detection is matched to a true feature, so that every
figure the project reports is computed the same way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from app.engine.results import Anomaly
from app.simulator.driver import DriverStyle
from app.simulator.halfcar import QuarterCar, body_mode, random_car
from app.simulator.phone import MOUNT_KINDS
from app.simulator.road import make_road
from app.simulator.trip import SimulatedTrip, simulate_trip

#: A detection of the same type whose centre the car passed within this
#: distance (m) of the true feature's centre is that feature. Matched by time,
#: so that the GPS's drift along the trip does not count against the engine.
MATCH_RADIUS_M = 2.5


def simulated_trip(
    *,
    seed: int = 1,
    road_seed: int = 1,
    length_m: float = 1500.0,
    road_class: str = "B",
    cruise_speed_mps: float = 6.0,
    noise: float = 0.05,
    n_bumps: int = 5,
    n_potholes: int = 5,
    quarter_car: tuple[float, float] | None = None,
    **trip_options,
) -> SimulatedTrip:
    """A random realistic car (seeded by ``seed``) over a road seeded by ``road_seed``.

    ``quarter_car=(natural_frequency_hz, damping_ratio)`` drives the SDOF car instead.
    """
    road = make_road(road_seed, length_m, road_class, n_bumps, n_potholes)
    if quarter_car is not None:
        car = QuarterCar(*quarter_car)
    else:
        car = random_car(np.random.default_rng([seed, 7]))
    return simulate_trip(road, car, seed=seed, cruise_speed_mps=cruise_speed_mps, noise=noise,
                         **trip_options)


#: Seeds of :func:`realistic_trip` for tuning: anything that tunes the engine (a
#: threshold, a setting's value, a test's tolerance) on realistic simulated trips
#: uses these and only these.
TUNING_SEEDS = range(0, 100_000)
#: Held-out seeds of :func:`realistic_trip`: the benchmark's "realistic simulated
#: trips, held-out seeds" (``benchmarks/accuracy.py``) and nothing else. Never tune
#: on them; a figure computed on them is a held-out figure.
HELD_OUT_SEEDS = range(1_000_000, 1_100_000)
#: The kinds of realistic trips, taken in turn by seed.
REALISTIC_KINDS = ("short_pass", "city", "potholes", "humps")
#: Speeds of the short passes over one metal bump: 20 to 80 km/h (measured on real drives).
SHORT_PASS_SPEED_MPS = (20 / 3.6, 80 / 3.6)
#: Length of a short pass's recording: 5 to 10 s (measured on real drives).
SHORT_PASS_S = (5.5, 9.8)
#: Cruise speeds of the other realistic trips, m/s.
REALISTIC_SPEED_MPS = (8.0, 20.0)
#: Speed of the pothole trips' drivers at the potholes of 3 to 3.5 cm and 0.6 to 0.8 m
#: that the engine must find at 12 m/s (issue: the held-out misses were at 9 to 12 m/s).
POTHOLE_SPEED_MPS = 12.0
#: Speeds over humps, tables and metal bumps in the city: 20 to 40 km/h.
CITY_FEATURE_SPEED_MPS = (20 / 3.6, 40 / 3.6)


def realistic_trip(seed: int, kind: str | None = None) -> SimulatedTrip:
    """A realistic simulated trip: everything real recordings have, from one seed.

    The seed chooses the car (:func:`app.simulator.halfcar.random_car`), the road,
    the phone's mount (each of ``"rigid"``, ``"holder"``, ``"dashboard"``,
    ``"floor"``, ``"pocket"`` in turn), the accelerometer's rate (50 or 100 Hz in
    turn), and, unless ``kind`` is given, the kind (:data:`REALISTIC_KINDS` in turn):

    - ``"short_pass"``: a recording of 5.5 to 10 s over one short metal bump (5 to 8 cm,
      0.3 to 0.6 m) at a constant 20 to 80 km/h;
    - ``"city"``: 1.5 km of city blocks (class B or C), corners at 0.3 g, traffic
      lights, bumps, potholes, a hump or a table, a metal bump, an expansion joint,
      8 to 14 m/s between them;
    - ``"potholes"``: 1.2 km with five potholes of 3 to 3.5 cm and 0.6 to 0.8 m and an
      expansion joint, passed at 12 m/s;
    - ``"humps"``: 1.2 km with two street humps and two speed tables (3.7 to 8 m),
      crossed at 20 to 40 km/h.

    Every trip has the GPS faults, the gyroscope and the engine's harmonics
    (``preset="realistic"`` of :func:`app.simulator.trip.simulate_trip`). Use
    :data:`TUNING_SEEDS` for anything tuned and :data:`HELD_OUT_SEEDS` for the
    benchmark only.

    Examples
    --------
    >>> trip = realistic_trip(1_000_000, "short_pass")
    >>> 5.0 <= trip.recording.duration_s <= 10.0
    True
    """
    kind = REALISTIC_KINDS[seed % len(REALISTIC_KINDS)] if kind is None else kind
    if kind not in REALISTIC_KINDS:
        raise ValueError(f"kind must be one of {REALISTIC_KINDS}, not {kind!r}.")
    rng = np.random.default_rng([seed, 11])
    car = random_car(np.random.default_rng([seed, 7]))
    mount = MOUNT_KINDS[(seed // len(REALISTIC_KINDS)) % len(MOUNT_KINDS)]
    fs_hz = (100.0, 50.0)[(seed // (len(REALISTIC_KINDS) * len(MOUNT_KINDS))) % 2]
    road_class = str(rng.choice(["B", "C"]))
    common = {"seed": seed, "preset": "realistic", "mount": mount, "fs_hz": fs_hz,
              "jitter_s": 0.2 / fs_hz}
    if kind == "short_pass":
        road = make_road(seed, 260.0, "B", 0, 0, n_metal_bumps=1)
        v = float(rng.uniform(*SHORT_PASS_SPEED_MPS))
        seconds = float(rng.uniform(*SHORT_PASS_S))
        bump = road.features[0]
        start = bump.centre_m - v * seconds * float(rng.uniform(0.25, 0.45))
        # the pass must lie on the road: the rear axle on it at the start, the front
        # wheel at the end (a fast pass over a bump near either end would leave it)
        start = min(start, float(road.distance_m[-1]) - v * (seconds + 0.2) - 1.0)
        start = max(start, car.wheelbase_m + 1.0)
        return simulate_trip(
            road, car, cruise_speed_mps=v, slow_speed_mps=(v, v), speed_variation=0.0,
            start_m=start, end_m=start + v * (seconds + 0.2),
            driver=DriverStyle(stop_spacing_m=None), **common)
    if kind == "city":
        road = make_road(seed, 1500.0, road_class, 2, 2, n_humps=int(rng.integers(0, 2)),
                         n_tables=int(rng.integers(0, 2)), n_metal_bumps=1, n_joints=1,
                         route_style="city")
        return simulate_trip(road, car, cruise_speed_mps=float(rng.uniform(8.0, 14.0)),
                             slow_speed_mps=CITY_FEATURE_SPEED_MPS, **common)
    if kind == "potholes":
        road = make_road(seed, 1200.0, road_class, 0, 5, pothole_depth_m=(0.03, 0.035),
                         pothole_length_m=(0.6, 0.8), n_joints=1)
        # a pothole trip's seed is always even (kinds are taken in turn by seed), so
        # every pothole trip is at the speed where the held-out misses were
        v = POTHOLE_SPEED_MPS
        return simulate_trip(road, car, cruise_speed_mps=v, speed_variation=0.02,
                             driver=DriverStyle(stop_spacing_m=None), **common)
    road = make_road(seed, 1200.0, road_class, 0, 0, n_humps=2, n_tables=2)
    return simulate_trip(road, car, cruise_speed_mps=float(rng.uniform(*REALISTIC_SPEED_MPS)),
                         slow_speed_mps=CITY_FEATURE_SPEED_MPS, **common)


def realistic_trips(split: str = "held_out", n: int = 20, kind: str | None = None):
    """The first ``n`` realistic trips of a split (``"tuning"`` or ``"held_out"``), lazily.

    Yields ``(seed, SimulatedTrip)``; the seeds come from :data:`TUNING_SEEDS` or
    :data:`HELD_OUT_SEEDS`.
    """
    seeds = {"tuning": TUNING_SEEDS, "held_out": HELD_OUT_SEEDS}.get(split)
    if seeds is None:
        raise ValueError(f"split must be 'tuning' or 'held_out', not {split!r}.")
    for seed in seeds[:n]:
        yield seed, realistic_trip(seed, kind)


def truth_dict(trip: SimulatedTrip) -> dict:
    """The ground truth of a simulated trip as JSON-ready data."""
    t = trip.truth
    mode = body_mode(t.car)
    return {
        "car": {
            "body_bounce_hz": mode.frequency_hz,
            "body_bounce_damping_ratio": mode.damping_ratio,
            "modes": [{"name": m.name, "frequency_hz": m.frequency_hz,
                       "damping_ratio": m.damping_ratio} for m in t.modes],
            "wheelbase_m": t.wheelbase_m,
        },
        "features": [
            {"type": f.feature.type, "height_m": f.feature.height_m,
             "length_m": f.feature.length_m, "shape": f.feature.shape,
             "lat": f.lat, "lon": f.lon, "trip_distance_m": f.trip_distance_m,
             "speed_mps": f.speed_mps}
            for f in t.features
        ],
    }


@dataclass(frozen=True)
class Match:
    """A true feature and the detection that found it (None when missed)."""

    type: str
    true_height_m: float
    true_length_m: float
    true_distance_m: float
    detected: Anomaly | None

    @property
    def height_error_m(self) -> float:
        return abs(self.detected.height_m - self.true_height_m) if self.detected else float("nan")

    @property
    def length_error_m(self) -> float:
        return abs(self.detected.length_m - self.true_length_m) if self.detected else float("nan")


@dataclass(frozen=True)
class Score:
    """Detections of one or more trips against the truth."""

    matches: tuple[Match, ...]
    false_positives: tuple[Anomaly, ...]
    detections: int

    def recall(self, min_bump_m: float = 0.05, min_pothole_m: float = 0.03) -> float:
        """Share of the features at least this high (bumps) or deep (potholes) found."""
        big = [m for m in self.matches if is_target(m, min_bump_m, min_pothole_m)]
        return sum(m.detected is not None for m in big) / len(big) if big else float("nan")

    def precision(self) -> float:
        """Share of detections that are a true feature (of any size)."""
        if not self.detections:
            return float("nan")
        return 1.0 - len(self.false_positives) / self.detections

    def errors(self, min_bump_m: float = 0.05, min_pothole_m: float = 0.03):
        """(height errors, length errors) in m of the found target features."""
        found = [m for m in self.matches
                 if m.detected is not None and is_target(m, min_bump_m, min_pothole_m)]
        return (np.array([m.height_error_m for m in found]),
                np.array([m.length_error_m for m in found]))

    def __add__(self, other: Score) -> Score:
        return Score(self.matches + other.matches, self.false_positives + other.false_positives,
                     self.detections + other.detections)


def is_target(m: Match, min_bump_m: float = 0.05, min_pothole_m: float = 0.03) -> bool:
    """Whether a true feature counts for the recall: a bump at least ``min_bump_m`` high,
    a pothole at least ``min_pothole_m`` deep."""
    if m.type == "speed_bump":
        return m.true_height_m >= min_bump_m - 1e-9
    return -m.true_height_m >= min_pothole_m - 1e-9


def score(trip: SimulatedTrip, anomalies, radius_m: float = MATCH_RADIUS_M) -> Score:
    """Match each true feature with the nearest detection of its type within ``radius_m``.

    Distance is measured in time (when the front wheel was over the centre)
    times the true speed there.
    """
    anomalies = list(anomalies)
    used: set[int] = set()
    matches = []
    for f in trip.truth.features:
        best, best_d = None, radius_m
        for i, a in enumerate(anomalies):
            d = abs(a.t - f.t_centre_s) * f.speed_mps
            if i not in used and a.type == f.feature.type and d <= best_d:
                best, best_d = i, d
        if best is not None:
            used.add(best)
        matches.append(Match(f.feature.type, f.feature.height_m, f.feature.length_m,
                             f.trip_distance_m, anomalies[best] if best is not None else None))
    false = tuple(a for i, a in enumerate(anomalies) if i not in used)
    return Score(tuple(matches), false, len(anomalies))


@dataclass(frozen=True, eq=False)
class IdentificationCase:
    """A half-car trip's true body acceleration with white noise, for SSI-Cov alone.

    ``ordinary`` marks ordinary driving: faster than 2 m/s and more than 3 s from
    any feature under either axle; ``delay_s`` is the rear axle's delay
    (wheelbase / speed) at every sample.
    """

    acc: np.ndarray
    fs: float
    ordinary: np.ndarray
    delay_s: np.ndarray
    trip: SimulatedTrip


def identification_case(seed: int, noise: float = 0.05) -> IdentificationCase:
    """The half-car trips that the SSI-Cov tests and ``benchmarks/ssi.py`` share."""
    trip = simulated_trip(seed=seed, road_seed=seed, length_m=900.0, road_class="BC"[seed % 2],
                          cruise_speed_mps=(3.0, 5.0, 7.0, 8.0)[seed % 4], n_bumps=3,
                          n_potholes=3)
    truth = trip.truth
    rng = np.random.default_rng(seed)
    acc = truth.vertical_acceleration_mps2 + rng.normal(0.0, noise, truth.t_s.size)
    fs = (truth.t_s.size - 1) / (truth.t_s[-1] - truth.t_s[0])
    ordinary = truth.speed_mps > 2.0
    for f in truth.features:
        ordinary &= (truth.t_s < f.t_front_s - 3.0) | (truth.t_s > f.t_rear_centre_s + 3.0)
    delay = truth.wheelbase_m / np.maximum(truth.speed_mps, 0.5)
    return IdentificationCase(acc, float(fs), ordinary, delay, trip)


def sdof_body_acceleration(
    f_hz: float, zeta: float, seconds: float, rng: np.random.Generator, *, fs: float = 100.0,
    noise: float = 0.05, road_psd: float = 2.5e-4,
) -> np.ndarray:
    """Body acceleration of the SDOF car on a road whose vertical velocity is white.

    x'' + 2 zeta wn (x' - y') + wn^2 (x - y) = 0 (the SMND paper, eq. 1), states
    (x - y, x'), input y' with one-sided PSD ``road_psd`` (m^2/s^2/Hz; 2.5e-4 is
    an ISO 8608 class B road at about 10 m/s), plus the phone's white noise.
    """
    wn = 2 * np.pi * f_hz
    car = signal.StateSpace(
        [[0.0, 1.0], [-(wn**2), -2 * zeta * wn]],
        [[-1.0], [2 * zeta * wn]],
        [[-(wn**2), -2 * zeta * wn]],
        [[2 * zeta * wn]],
    ).to_discrete(1 / fs)
    n = int(seconds * fs)
    u = rng.normal(0.0, np.sqrt(road_psd * fs / 2), n + 1000)
    _, acc, _ = signal.dlsim(car, u)
    return acc[1000:, 0] + rng.normal(0.0, noise, n)
