"""A simulated town: a few streets with known bumps, potholes and roughness, for
``pavetrace fleet`` and the map's tests.

Each street is a :func:`~app.simulator.road.make_road` road of its own ISO 8608 class
(smooth to rough), starting at its own corner of a grid around the town's origin, with its
features beyond the service's privacy margin from either end so that they can be published.

Examples
--------
>>> streets = town(streets=2, length_m=600.0)
>>> [s.road.road_class for s in streets]
['A', 'C']
>>> all(250.0 <= f.centre_m <= 350.0 for s in streets for f in s.road.features)
True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.simulator.halfcar import HalfCar, random_car
from app.simulator.road import Road, local_to_latlon, make_road
from app.simulator.trip import SimulatedTrip, simulate_trip

#: The town's centre: the simulator's default origin (make_road's), where the map page
#: opens by default (PAVETRACE_MAP_CENTER_LAT/LON).
TOWN_ORIGIN = (37.2296, -80.4139)
#: Distance between the streets' starting corners (m): streets of TOWN_STREET_M that start
#: this far apart overlap little.
GRID_SPACING_M = 350.0
#: A street's length (m).
TOWN_STREET_M = 900.0
#: Features stay this far from either end of a street (m): beyond the service's default
#: privacy margin (PAVETRACE_PRIVACY_MARGIN_M, 200 m), with room for the GPS's error. The
#: margin also holds in a straight line from the ends, since the streets curve gently
#: (make_road's "gentle" course; a "city" one turns corners, and brings a feature 250 m
#: along the street within 200 m of its start).
FEATURE_MARGIN_M = 250.0
#: The streets' roughness classes, taken in turn: from a new road (A) to a rough one (D).
STREET_CLASSES = ("A", "C", "B", "D")
#: Speeds the town's drivers cruise at (m/s): 30 to 45 km/h.
CRUISE_SPEED_MPS = (8.0, 12.5)
#: Bumps and potholes a street has: clearly felt ones, that every car's trip detects.
BUMP_HEIGHT_M = (0.05, 0.09)
BUMP_LENGTH_M = (0.6, 3.5)
POTHOLE_DEPTH_M = (0.04, 0.07)
POTHOLE_LENGTH_M = (0.6, 1.2)


@dataclass(frozen=True, eq=False)
class Street:
    name: str
    road: Road


def town(seed: int = 1, streets: int = 6, length_m: float = TOWN_STREET_M,
         origin: tuple[float, float] = TOWN_ORIGIN) -> list[Street]:
    """``streets`` streets of ``length_m`` each, one bump and one pothole at least on each,
    all deterministic from ``seed``."""
    if length_m < 2 * FEATURE_MARGIN_M + 50:
        raise ValueError(f"a street must be at least {2 * FEATURE_MARGIN_M + 50:.0f} m long "
                         "to hold features beyond the privacy margin at both ends")
    side = int(np.ceil(np.sqrt(streets)))
    out = []
    for i in range(streets):
        row, col = divmod(i, side)
        east = (col - (side - 1) / 2) * GRID_SPACING_M
        north = (row - (side - 1) / 2) * GRID_SPACING_M
        lat, lon = local_to_latlon(east, north, *origin)
        features = max(2, int((length_m - 2 * FEATURE_MARGIN_M) // 120))
        road = make_road(
            seed * 1000 + i, length_m, STREET_CLASSES[i % len(STREET_CLASSES)],
            n_bumps=features // 2, n_potholes=features - features // 2,
            bump_height_m=BUMP_HEIGHT_M, bump_length_m=BUMP_LENGTH_M,
            pothole_depth_m=POTHOLE_DEPTH_M, pothole_length_m=POTHOLE_LENGTH_M,
            margin_m=FEATURE_MARGIN_M, origin_lat=float(lat), origin_lon=float(lon),
            route_style="gentle")
        out.append(Street(name=f"street {i + 1} (class {road.road_class})", road=road))
    return out


def phone_car(seed: int, phone: int) -> HalfCar:
    """The car a phone rides in: the same on each of its trips."""
    return random_car(np.random.default_rng([seed, phone, 11]))


def drive(street: Street, car: HalfCar, *, seed: int, start_unix_s: float) -> SimulatedTrip:
    """One trip along the whole street."""
    rng = np.random.default_rng([seed, 13])
    speed = float(rng.uniform(*CRUISE_SPEED_MPS))
    return simulate_trip(street.road, car, seed=seed, cruise_speed_mps=speed,
                         start_unix_s=start_unix_s)
