"""Roads as functions of distance: ISO 8608 roughness, speed bumps, potholes, a route.

Everything here is deterministic from a seed, so that several simulated cars can
drive the same road: the same features at the same latitude and longitude.

References
----------
ISO 8608:2016, Mechanical vibration -- Road surface profiles -- Reporting of measured
data (displacement PSD ``Gd(n) = Gd(n0) (n / n0)^-w``, ``n0 = 0.1`` cycles/m, ``w = 2``;
class centres ``Gd(n0) = 16, 64, 256, 1024 x 1e-6 m^3`` for A to D).
Institute of Transportation Engineers, Guidelines for the Design and Application of
Speed Humps (2007): speed humps 12 to 14 ft (3.7 to 4.3 m) long and 3 to 4 in
(7.5 to 10 cm) high, parabolic or circular; speed tables 22 ft (6.7 m) long, 3 to
3.5 in (7.5 to 9 cm) high, with 6 ft (1.8 m) ramps and a 10 ft (3 m) flat top.
Speed bumps under 1 m long and 5 to 10 cm high; potholes by depth (25 mm, 50 mm;
ASTM D6433, pothole severity levels).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

RoadClass = Literal["A", "B", "C", "D"]
FeatureType = Literal["speed_bump", "pothole"]

#: ISO 8608 class centres Gd(n0), m^3 (the geometric mean of each class's limits).
ISO8608_GD0 = {"A": 16e-6, "B": 64e-6, "C": 256e-6, "D": 1024e-6}
#: ISO 8608 reference spatial frequency, cycles/m.
ISO8608_N0 = 0.1
#: Mean Earth radius (m), for the local conversion of metres to degrees.
EARTH_RADIUS_M = 6_371_008.8

BUMP_SHAPES = ("round", "sinusoidal", "parabolic", "flat-top")
POTHOLE_SHAPES = ("flat", "bowl")
#: A speed table: flat top between two ramps of :data:`TABLE_RAMP_M` (not among the
#: default bump shapes, so that the default roads stay what they were).
TABLE_SHAPE = "table"
#: A speed table's ramp, m: 6 ft (ITE 2007).
TABLE_RAMP_M = 1.83
#: Shapes of short metal or rubber bumps bolted onto the road (rounded cross-sections).
METAL_BUMP_SHAPES = ("round", "sinusoidal", "parabolic")
#: Street humps: ITE's parabolic hump and the circular (Watts) profile.
HUMP_SHAPES = ("parabolic", "round")


def iso8608_psd(n: np.ndarray, road_class: RoadClass, waviness: float = 2.0) -> np.ndarray:
    """ISO 8608 displacement PSD ``Gd(n) = Gd(n0) (n / n0)^-w`` at the class centre.

    Parameters
    ----------
    n : array
        Spatial frequencies, cycles/m (positive).
    road_class : {"A", "B", "C", "D"}
    waviness : float
        ``w``: 2 in ISO 8608.

    Returns
    -------
    array
        One-sided PSD, m^3 (m^2 per cycle/m).
    """
    gd0 = _gd0(road_class)
    n = np.asarray(n, dtype=float)
    return gd0 * (n / ISO8608_N0) ** -_check_waviness(waviness)


def _check_waviness(waviness: float) -> float:
    w = float(waviness)
    if not 1.0 <= w <= 4.0:
        raise ValueError(f"waviness must be between 1 and 4 (ISO 8608 takes 2), not {waviness}.")
    return w


def _gd0(road_class: str) -> float:
    try:
        return ISO8608_GD0[road_class]
    except KeyError:
        raise ValueError(
            f"road_class must be one of A, B, C, D (ISO 8608), not {road_class!r}."
        ) from None


def iso8608_profile(
    length_m: float,
    dx_m: float,
    road_class: RoadClass,
    rng: np.random.Generator,
    n_min: float = 0.01,
    n_max: float = 10.0,
    waviness: float = 2.0,
) -> np.ndarray:
    """A random road profile of an ISO 8608 class, by a sum of cosines.

    ``z(x) = sum_i sqrt(2 Gd(n_i) dn) cos(2 pi n_i x + phi_i)`` with ``phi_i`` uniform
    in ``[0, 2 pi)`` over the band ``n_min <= n_i <= n_max`` (ISO 8608, Annex; the
    synthesis of Dodds and Robson 1973, J. Sound Vib. 31(2)). The sum is evaluated by
    one inverse real FFT on a grid whose period is at least ``max(length_m, 4 / n_min)``,
    so that the lowest frequencies of the band are resolved even on a short road.

    Parameters
    ----------
    length_m : float
        Length of the road, m.
    dx_m : float
        Sample spacing, m.
    road_class : {"A", "B", "C", "D"}
        ISO 8608 class; the class centre ``Gd(n0)`` is used.
    rng : numpy.random.Generator
        Source of the random phases.
    n_min, n_max : float
        Band of spatial frequencies, cycles/m; ``n_max`` is clipped below the
        Nyquist frequency ``1 / (2 dx_m)``.
    waviness : float
        ISO 8608's ``w`` (2, the standard's, by default): ``Gd(n) = Gd(n0) (n / n0)^-w``,
        the same level at ``n0`` with more (w < 2) or less (w > 2) short-wave roughness.

    Returns
    -------
    ndarray
        Elevation (m) at ``x = 0, dx_m, 2 dx_m, ...`` up to ``length_m``, mean about zero.

    Examples
    --------
    >>> import numpy as np
    >>> z = iso8608_profile(100.0, 0.05, "B", np.random.default_rng(1))
    >>> z.shape
    (2001,)
    """
    if not (length_m > 0 and dx_m > 0):
        raise ValueError("length_m and dx_m must be positive.")
    if not 0 < n_min < n_max:
        raise ValueError("The band must satisfy 0 < n_min < n_max.")
    gd0 = _gd0(road_class)
    w = _check_waviness(waviness)
    n_samples = int(round(length_m / dx_m)) + 1
    n_fft = max(n_samples, int(np.ceil(4.0 / (n_min * dx_m))))
    n_fft += n_fft % 2
    dn = 1.0 / (n_fft * dx_m)
    k = np.arange(n_fft // 2 + 1)
    n = k * dn
    nyquist = 0.5 / dx_m
    band = (n >= n_min) & (n <= min(n_max, nyquist)) & (k > 0) & (k < n_fft // 2)
    amplitude = np.zeros(n.size)
    amplitude[band] = np.sqrt(2.0 * gd0 * (n[band] / ISO8608_N0) ** -w * dn)
    phase = rng.uniform(0.0, 2.0 * np.pi, n.size)
    # irfft(X)[j] = (1/N) (X_0 + 2 Re sum_k X_k e^{2 pi i k j / N}) for 0 < k < N/2.
    spectrum = 0.5 * n_fft * amplitude * np.exp(1j * phase)
    z = np.fft.irfft(spectrum, n_fft)
    return z[:n_samples]


@dataclass(frozen=True)
class Feature:
    """A speed bump or a pothole on the road.

    Attributes
    ----------
    type : {"speed_bump", "pothole"}
    start_m, end_m, centre_m : float
        Distance along the road, m.
    height_m : float
        Signed height, m, positive up (a pothole's is negative).
    length_m : float
        ``end_m - start_m``.
    shape : str
        ``"round"`` (circular segment), ``"sinusoidal"`` (raised cosine),
        ``"parabolic"``, ``"flat-top"`` (trapezoid, quarter-length ramps), ``"table"``
        (flat top between 1.83 m ramps, ITE's speed table) for bumps; ``"flat"`` (steep
        walls, flat bottom) or ``"bowl"`` (steep walls, elliptic bottom) for potholes.
    """

    type: FeatureType
    start_m: float
    end_m: float
    centre_m: float
    height_m: float
    length_m: float
    shape: str

    @classmethod
    def make(cls, type: FeatureType, centre_m: float, length_m: float, height_m: float,
             shape: str) -> Feature:
        """A feature from its centre, length, signed height and shape (checked)."""
        shapes = (*BUMP_SHAPES, TABLE_SHAPE) if type == "speed_bump" else POTHOLE_SHAPES
        if type not in ("speed_bump", "pothole"):
            raise ValueError(f"type must be 'speed_bump' or 'pothole', not {type!r}.")
        if shape not in shapes:
            raise ValueError(f"A {type}'s shape must be one of {shapes}, not {shape!r}.")
        if length_m <= 0:
            raise ValueError("length_m must be positive.")
        if (type == "speed_bump") != (height_m > 0):
            raise ValueError("A speed bump's height must be positive and a pothole's negative.")
        centre_m, length_m, height_m = float(centre_m), float(length_m), float(height_m)
        return cls(type, centre_m - length_m / 2, centre_m + length_m / 2, centre_m,
                   height_m, length_m, shape)


def feature_profile(feature: Feature, x: np.ndarray) -> np.ndarray:
    """The elevation (m) that one feature adds at distances ``x`` (zero outside it).

    Parameters
    ----------
    feature : Feature
    x : array
        Distances along the road, m.

    Returns
    -------
    ndarray
        Same shape as ``x``; positive up.
    """
    x = np.asarray(x, dtype=float)
    half = feature.length_m / 2.0
    u = (x - feature.centre_m) / half  # -1 .. 1 inside the feature
    inside = np.abs(u) <= 1.0
    h = abs(feature.height_m)
    s = np.zeros_like(x)
    ui = u[inside]
    if feature.shape == "round":
        chord = feature.length_m
        radius = (chord**2 / 4.0 + h**2) / (2.0 * h)
        s[inside] = np.sqrt(np.maximum(radius**2 - (ui * half) ** 2, 0.0)) - (radius - h)
    elif feature.shape == "sinusoidal":
        s[inside] = h * 0.5 * (1.0 + np.cos(np.pi * ui))
    elif feature.shape == "parabolic":
        s[inside] = h * (1.0 - ui**2)
    elif feature.shape == "flat-top":
        ramp = 0.25  # each ramp is a quarter of the length
        s[inside] = h * np.clip((1.0 - np.abs(ui)) / (2.0 * ramp), 0.0, 1.0)
    elif feature.shape == TABLE_SHAPE:
        ramp = min(TABLE_RAMP_M, 0.45 * feature.length_m) / half
        s[inside] = h * np.clip((1.0 - np.abs(ui)) / ramp, 0.0, 1.0)
    elif feature.shape == "flat":
        wall = min(0.02, 0.1 * feature.length_m) / half  # 2 cm wide walls
        s[inside] = h * np.clip((1.0 - np.abs(ui)) / wall, 0.0, 1.0)
    elif feature.shape == "bowl":
        s[inside] = h * np.sqrt(np.maximum(1.0 - ui**2, 0.0))
    else:
        raise ValueError(f"Unknown feature shape {feature.shape!r}.")
    return s if feature.height_m > 0 else -s


@dataclass(frozen=True, eq=False)
class Route:
    """The road's course on the Earth, as a function of distance along it.

    ``distance_m``, ``east_m`` and ``north_m`` sample the centre line every metre
    in a local tangent plane at ``(origin_lat, origin_lon)``; ``heading_rad`` is the
    direction of travel (0 north, pi/2 east) and ``curvature_per_m`` its derivative.
    """

    origin_lat: float
    origin_lon: float
    distance_m: np.ndarray
    east_m: np.ndarray
    north_m: np.ndarray
    heading_rad: np.ndarray
    curvature_per_m: np.ndarray

    def position(self, distance_m) -> tuple[np.ndarray, np.ndarray]:
        """Latitude and longitude (degrees) at distances along the road."""
        d = np.asarray(distance_m, dtype=float)
        east = np.interp(d, self.distance_m, self.east_m)
        north = np.interp(d, self.distance_m, self.north_m)
        return local_to_latlon(east, north, self.origin_lat, self.origin_lon)

    def curvature(self, distance_m) -> np.ndarray:
        """Curvature of the route (1/m, positive to the left) at distances along it."""
        return np.interp(np.asarray(distance_m, dtype=float), self.distance_m,
                         self.curvature_per_m)


def local_to_latlon(east_m, north_m, origin_lat: float, origin_lon: float):
    """Local east/north metres to latitude/longitude (spherical Earth, local scale)."""
    lat = origin_lat + np.degrees(np.asarray(north_m) / EARTH_RADIUS_M)
    lon = origin_lon + np.degrees(
        np.asarray(east_m) / (EARTH_RADIUS_M * np.cos(np.radians(lat)))
    )
    return lat, lon


def latlon_to_local(lat, lon, origin_lat: float, origin_lon: float):
    """The inverse of :func:`local_to_latlon`: east and north metres from the origin."""
    lat = np.asarray(lat, dtype=float)
    north = np.radians(lat - origin_lat) * EARTH_RADIUS_M
    east = np.radians(np.asarray(lon) - origin_lon) * EARTH_RADIUS_M * np.cos(np.radians(lat))
    return east, north


#: City corners: the car's path radius at its tightest, m (a turn at an urban
#: intersection; AASHTO, A Policy on Geometric Design of Highways and Streets, 2018,
#: Ch. 9: passenger-car turning paths at corners of 4.5 to 15 m curb radius, the
#: car's path a few metres wider).
CITY_CORNER_RADIUS_M = (12.0, 25.0)
#: City blocks: straights between corners, m (a modelling choice).
CITY_STRAIGHT_M = (60.0, 250.0)
#: Share of city corners that are right-angle turns (the rest 30 to 90 degrees).
CITY_RIGHT_ANGLE_SHARE = 0.7


def make_route(length_m: float, rng: np.random.Generator, origin_lat: float = 37.2296,
               origin_lon: float = -80.4139, style: str = "gentle") -> Route:
    """A route of turns joined by straights.

    ``style="gentle"``: straights of 150 to 600 m joined by 15 to 60 degree turns,
    each a raised-cosine ramp of heading over 80 to 160 m (the tightest radius is
    about 50 m), so that the lateral acceleration stays gentle. ``style="city"``:
    blocks of :data:`CITY_STRAIGHT_M` joined by corners, mostly right angles, whose
    tightest path radius is drawn from :data:`CITY_CORNER_RADIUS_M` (a raised-cosine
    ramp of heading has its largest curvature ``turn pi / (2 arc)`` at its middle).

    The default origin is Blacksburg, Virginia, where the paper's experiments were
    made.
    """
    if style not in ("gentle", "city"):
        raise ValueError(f"style must be 'gentle' or 'city', not {style!r}.")
    n = int(np.ceil(length_m)) + 2
    s = np.arange(n, dtype=float)
    heading = np.full(n, rng.uniform(0.0, 2.0 * np.pi))
    city = style == "city"
    pos = rng.uniform(*(CITY_STRAIGHT_M if city else (150.0, 600.0)))
    while pos < s[-1]:
        if city:
            degrees = 90.0 if rng.uniform() < CITY_RIGHT_ANGLE_SHARE else rng.uniform(30.0, 90.0)
            turn = np.radians(degrees) * rng.choice([-1.0, 1.0])
            arc = abs(turn) * np.pi / 2 * rng.uniform(*CITY_CORNER_RADIUS_M)
        else:
            turn = np.radians(rng.uniform(15.0, 60.0)) * rng.choice([-1.0, 1.0])
            arc = rng.uniform(80.0, 160.0)
        ramp = np.clip((s - pos) / arc, 0.0, 1.0)
        heading -= turn * 0.5 * (1.0 - np.cos(np.pi * ramp))  # + turn = to the left
        pos += arc + rng.uniform(*(CITY_STRAIGHT_M if city else (150.0, 600.0)))
    east = np.concatenate([[0.0], np.cumsum(np.sin(0.5 * (heading[1:] + heading[:-1])))])
    north = np.concatenate([[0.0], np.cumsum(np.cos(0.5 * (heading[1:] + heading[:-1])))])
    curvature = -np.gradient(heading, s)  # heading is clockwise; left turns positive
    return Route(origin_lat, origin_lon, s, east, north, heading, curvature)


@dataclass(frozen=True, eq=False)
class Road:
    """A simulated road: the true profile on a uniform grid, its features, its course.

    Attributes
    ----------
    distance_m : ndarray
        Uniform grid along the road, m (``dx_m`` apart, from 0).
    elevation_m : ndarray
        The true road: ISO 8608 roughness plus the features, m.
    background_m : ndarray
        The roughness alone (the features' local baseline), m.
    features : tuple of Feature
        Sorted by distance.
    road_class : str
        ISO 8608 class of the roughness.
    route : Route
        The course of the road in latitude and longitude.
    seed : int
        The seed that made it.
    """

    distance_m: np.ndarray
    elevation_m: np.ndarray
    background_m: np.ndarray
    features: tuple[Feature, ...]
    road_class: str
    route: Route
    seed: int

    @property
    def dx_m(self) -> float:
        return float(self.distance_m[1] - self.distance_m[0])

    @property
    def length_m(self) -> float:
        return float(self.distance_m[-1])


def make_road(
    seed: int,
    length_m: float = 2000.0,
    road_class: RoadClass = "B",
    n_bumps: int = 4,
    n_potholes: int = 4,
    *,
    dx_m: float = 0.01,
    bump_height_m: tuple[float, float] = (0.03, 0.10),
    bump_length_m: tuple[float, float] = (0.3, 4.0),
    pothole_depth_m: tuple[float, float] = (0.02, 0.08),
    pothole_length_m: tuple[float, float] = (0.3, 1.5),
    bump_shapes: tuple[str, ...] = BUMP_SHAPES,
    pothole_shapes: tuple[str, ...] = POTHOLE_SHAPES,
    min_separation_m: float = 25.0,
    margin_m: float = 60.0,
    origin_lat: float = 37.2296,
    origin_lon: float = -80.4139,
    n_humps: int = 0,
    n_tables: int = 0,
    n_metal_bumps: int = 0,
    n_joints: int = 0,
    hump_height_m: tuple[float, float] = (0.075, 0.10),
    hump_length_m: tuple[float, float] = (3.7, 5.6),
    table_height_m: tuple[float, float] = (0.075, 0.09),
    table_length_m: tuple[float, float] = (6.0, 8.0),
    metal_bump_height_m: tuple[float, float] = (0.05, 0.08),
    metal_bump_length_m: tuple[float, float] = (0.3, 0.6),
    joint_depth_m: tuple[float, float] = (0.015, 0.03),
    joint_length_m: tuple[float, float] = (0.03, 0.08),
    route_style: str = "gentle",
    waviness: float = 2.0,
) -> Road:
    """A road with ISO 8608 roughness and randomly placed bumps and potholes.

    Sizes and shapes are drawn uniformly from the given ranges; features are at
    least ``min_separation_m`` apart (edge to edge) and none lies within
    ``margin_m`` of either end. Everything is deterministic from ``seed``: the
    roughness, the features and the route use separate streams of it.

    Parameters
    ----------
    seed : int
    length_m : float
        Length of the road, m.
    road_class : {"A", "B", "C", "D"}
        ISO 8608 class of the roughness.
    n_bumps, n_potholes : int
    dx_m : float
        Grid spacing, m (1 cm by default, fine enough for the tyre envelope).
    bump_height_m, bump_length_m, pothole_depth_m, pothole_length_m : (float, float)
        Uniform ranges; depths are positive numbers.
    bump_shapes, pothole_shapes : tuple of str
        Shapes to choose from (see :class:`Feature`).
    min_separation_m, margin_m : float
    origin_lat, origin_lon : float
        Where the road starts.
    n_humps, n_tables, n_metal_bumps, n_joints : int
        Street humps (``"parabolic"`` or ``"round"``, 7.5 to 10 cm over 3.7 m, ITE
        2007; up to 5.6 m long as measured on real drives), speed tables
        (``"table"``, about 6.7 m, ITE 2007), short metal or rubber bumps bolted onto
        the road (5 to 8 cm high, 0.3 to 0.6 m long, rounded: measured on real
        drives) and expansion joints (a pothole of shape ``"flat"``: a groove 3 to 8
        cm wide and 1.5 to 3 cm deep with steep edges, which a rigid tyre mostly
        bridges; a modelling choice). All are of type ``"speed_bump"`` but the
        joints (``"pothole"``). Drawn from their own stream of ``seed``: with none
        of them the road is what it was without these parameters.
    hump_height_m, hump_length_m, table_height_m, table_length_m : (float, float)
    metal_bump_height_m, metal_bump_length_m, joint_depth_m, joint_length_m : (float, float)
        Uniform ranges for the kinds above.
    route_style : {"gentle", "city"}
        The course (see :func:`make_route`).
    waviness : float
        ISO 8608's ``w`` of the roughness (see :func:`iso8608_profile`).

    Returns
    -------
    Road

    Examples
    --------
    >>> road = make_road(7, length_m=500.0, n_bumps=2, n_potholes=1)
    >>> [f.type for f in road.features].count("speed_bump")
    2
    """
    if n_bumps < 0 or n_potholes < 0:
        raise ValueError("n_bumps and n_potholes must not be negative.")
    rng_rough = np.random.default_rng([seed, 1])
    rng_feat = np.random.default_rng([seed, 2])
    rng_route = np.random.default_rng([seed, 3])
    background = iso8608_profile(length_m, dx_m, road_class, rng_rough, waviness=waviness)
    distance = np.arange(background.size) * dx_m

    types = np.array(["speed_bump"] * n_bumps + ["pothole"] * n_potholes)
    rng_feat.shuffle(types)
    specs = []
    for kind in types:
        if kind == "speed_bump":
            specs.append((str(kind), rng_feat.uniform(*bump_length_m),
                          rng_feat.uniform(*bump_height_m), str(rng_feat.choice(bump_shapes))))
        else:
            specs.append((str(kind), rng_feat.uniform(*pothole_length_m),
                          -rng_feat.uniform(*pothole_depth_m),
                          str(rng_feat.choice(pothole_shapes))))
    extra_counts = (n_humps, n_tables, n_metal_bumps, n_joints)
    if min(extra_counts) < 0:
        raise ValueError("n_humps, n_tables, n_metal_bumps and n_joints must not be negative.")
    if sum(extra_counts):
        rng_extra = np.random.default_rng([seed, 4])
        for _ in range(n_humps):
            specs.append(("speed_bump", rng_extra.uniform(*hump_length_m),
                          rng_extra.uniform(*hump_height_m), str(rng_extra.choice(HUMP_SHAPES))))
        for _ in range(n_tables):
            specs.append(("speed_bump", rng_extra.uniform(*table_length_m),
                          rng_extra.uniform(*table_height_m), TABLE_SHAPE))
        for _ in range(n_metal_bumps):
            specs.append(("speed_bump", rng_extra.uniform(*metal_bump_length_m),
                          rng_extra.uniform(*metal_bump_height_m),
                          str(rng_extra.choice(METAL_BUMP_SHAPES))))
        for _ in range(n_joints):
            specs.append(("pothole", rng_extra.uniform(*joint_length_m),
                          -rng_extra.uniform(*joint_depth_m), "flat"))
        order = rng_extra.permutation(len(specs))
        specs = [specs[i] for i in order]
    lengths = np.array([sp[1] for sp in specs])
    usable = length_m - 2 * margin_m
    slack = usable - lengths.sum() - max(len(specs) - 1, 0) * min_separation_m
    if slack < 0:
        raise ValueError(
            f"{len(specs)} features {min_separation_m:g} m apart do not fit on a "
            f"{length_m:g} m road with {margin_m:g} m margins; make the road longer."
        )
    gaps = np.sort(rng_feat.uniform(0.0, slack, len(specs)))
    features = []
    start = margin_m
    previous_gap = 0.0
    for (kind, length, height, shape), gap in zip(specs, gaps, strict=True):
        start += gap - previous_gap
        previous_gap = gap
        features.append(Feature.make(kind, start + length / 2, length, height, shape))
        start += length + min_separation_m
    elevation = background.copy()
    for f in features:
        i0 = max(int(np.floor(f.start_m / dx_m)) - 1, 0)
        i1 = min(int(np.ceil(f.end_m / dx_m)) + 2, distance.size)
        elevation[i0:i1] += feature_profile(f, distance[i0:i1])
    route = make_route(length_m, rng_route, origin_lat, origin_lon, style=route_style)
    return Road(distance, elevation, background, tuple(features), road_class, route, int(seed))


def feature_positions(road: Road) -> list[tuple[Feature, float, float]]:
    """Every feature of the road with the latitude and longitude of its centre."""
    out = []
    for f in road.features:
        lat, lon = road.route.position(f.centre_m)
        out.append((f, float(lat), float(lon)))
    return out


def tyre_envelope(distance_m: np.ndarray, elevation_m: np.ndarray,
                  radius_m: float = 0.3) -> np.ndarray:
    """The road as a rigid tyre of radius ``radius_m`` feels it.

    The lowest point of a disc rolling over the road, i.e. the path of its centre
    minus the radius: ``z_env(x) = max_{|u| <= R} (z(x + u) + sqrt(R^2 - u^2)) - R``.
    A tyre bridges a pothole shorter than about ``2 sqrt(2 R h)`` (an expansion
    joint's groove a few centimetres wide barely shows) and rounds every edge,
    but it does not bridge a raised feature: a metal bump or a pothole's far edge
    lifts the envelope over a few centimetres of road, which the half car's tyre
    spring turns into an impact (the rigid-disc envelope; Pacejka, Tire and Vehicle
    Dynamics, 3rd ed., Section 10.2, effective road surface). Vectorised as a maximum
    over the grid offsets within one radius; beyond the ends the road is continued flat.

    Parameters
    ----------
    distance_m : ndarray
        Uniform grid, m.
    elevation_m : ndarray
        Road elevation on that grid, m.
    radius_m : float
        Tyre radius, m (0 returns the road itself).

    Returns
    -------
    ndarray
        The envelope, never below the road.

    Examples
    --------
    >>> import numpy as np
    >>> x = np.arange(0, 2, 0.01)
    >>> z = np.where(np.abs(x - 1) < 0.1, -0.05, 0.0)  # 20 cm long, 5 cm deep
    >>> round(float(tyre_envelope(x, z).min()), 3)  # the tyre dips 1.7 cm only
    -0.017
    """
    x = np.asarray(distance_m, dtype=float)
    z = np.asarray(elevation_m, dtype=float)
    if x.shape != z.shape or x.ndim != 1:
        raise ValueError("distance_m and elevation_m must be 1-D arrays of the same length.")
    if radius_m <= 0 or x.size < 2:
        return z.copy()
    dx = float(x[1] - x[0])
    if dx <= 0 or not np.allclose(np.diff(x), dx, rtol=1e-6, atol=1e-9):
        raise ValueError("distance_m must be a uniform, increasing grid.")
    m = int(np.floor(radius_m / dx))
    padded = np.concatenate([np.full(m, z[0]), z, np.full(m, z[-1])])
    env = z.copy()  # offset 0: z + R - R
    n = z.size
    for j in range(1, m + 1):
        # j dx may round a hair past the radius: the circle's edge, not NaN
        drop = radius_m - np.sqrt(max(radius_m**2 - (j * dx) ** 2, 0.0))
        np.maximum(env, padded[m + j:m + j + n] - drop, out=env)
        np.maximum(env, padded[m - j:m - j + n] - drop, out=env)
    return env
