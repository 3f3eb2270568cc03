"""Small geodesy for merging and bounding boxes (spherical Earth, IUGG mean radius)."""

from __future__ import annotations

import math

import numpy as np

EARTH_RADIUS_M = 6_371_008.8
M_PER_DEG_LAT = math.pi * EARTH_RADIUS_M / 180.0


def distance_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """Great-circle distance by the haversine formula (m)."""
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon1)
    h = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * EARTH_RADIUS_M * math.asin(min(1.0, math.sqrt(h)))


def box_around(lat: float, lon: float, radius_m: float) -> tuple[float, float, float, float]:
    """(min_lon, min_lat, max_lon, max_lat) of a box that holds the circle of ``radius_m``."""
    dlat = radius_m / M_PER_DEG_LAT
    coslat = max(math.cos(math.radians(lat)), 1e-6)
    dlon = min(radius_m / (M_PER_DEG_LAT * coslat), 180.0)
    return (max(lon - dlon, -180.0), max(lat - dlat, -90.0),
            min(lon + dlon, 180.0), min(lat + dlat, 90.0))


def bbox_area_km2(min_lon: float, min_lat: float, max_lon: float, max_lat: float) -> float:
    """Area of a longitude-latitude box on the sphere: R^2 (lon2 - lon1)(sin lat2 - sin lat1)."""
    r_km = EARTH_RADIUS_M / 1000.0
    return (r_km ** 2 * math.radians(max_lon - min_lon)
            * (math.sin(math.radians(max_lat)) - math.sin(math.radians(min_lat))))


def bearing_deg(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """Initial great-circle bearing from the first point to the second (degrees clockwise
    from north, 0..360)."""
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dl = math.radians(lon2 - lon1)
    y = math.sin(dl) * math.cos(p2)
    x = math.cos(p1) * math.sin(p2) - math.sin(p1) * math.cos(p2) * math.cos(dl)
    return math.degrees(math.atan2(y, x)) % 360.0


def heading_difference_deg(a: float, b: float) -> float:
    """The angle between two headings (degrees, 0..180)."""
    d = abs(a - b) % 360.0
    return 360.0 - d if d > 180.0 else d


def mean_heading_deg(headings: list[float], weights: list[float] | None = None) -> float | None:
    """The circular mean of headings (degrees, 0..360); None when there are none or they
    cancel out."""
    if not headings:
        return None
    w = weights or [1.0] * len(headings)
    s = sum(wi * math.sin(math.radians(h)) for h, wi in zip(headings, w, strict=True))
    c = sum(wi * math.cos(math.radians(h)) for h, wi in zip(headings, w, strict=True))
    if math.hypot(s, c) < 1e-9:
        return None
    return math.degrees(math.atan2(s, c)) % 360.0


def local_xy(lat, lon, lat0: float, lon0: float):
    """East and north (m) of a point (or of arrays of them) from (lat0, lon0) on the local
    tangent plane: exact to well under a centimetre over the few hundred metres it is used
    for."""
    return ((lon - lon0) * M_PER_DEG_LAT * math.cos(math.radians(lat0)),
            (lat - lat0) * M_PER_DEG_LAT)


#: Half the chord over which a trip's direction of travel is taken at a place (m): 10 m either
#: side spans one to two GPS fixes at town speeds (1 Hz at 5-20 m/s), long enough that a
#: fix's few metres of noise turn the chord by well under the heading tolerance, short
#: enough to follow a street's bends.
HEADING_BASE_M = 10.0


class Track:
    """A trip's track on its distance grid (``along_m`` increasing; NaN positions in gaps are
    left out once), for its direction of travel at any place along it."""

    def __init__(self, along_m, lat, lon) -> None:
        d = np.asarray(along_m, float)
        la, lo = np.asarray(lat, float), np.asarray(lon, float)
        ok = np.isfinite(la) & np.isfinite(lo) & np.isfinite(d)
        self.along, self.lat, self.lon = d[ok], la[ok], lo[ok]

    def heading_at(self, at_m: float, base_m: float = HEADING_BASE_M) -> float | None:
        """The direction of travel (degrees clockwise from north) at ``at_m``: the bearing of
        the chord from ``at_m - base_m`` to ``at_m + base_m`` (clipped to the track); None
        where the chord is shorter than a metre (no track either side)."""
        d = self.along
        if d.size < 2:
            return None
        a, b = max(at_m - base_m, d[0]), min(at_m + base_m, d[-1])
        if b - a < 1.0:
            return None
        lat_a, lon_a = float(np.interp(a, d, self.lat)), float(np.interp(a, d, self.lon))
        lat_b, lon_b = float(np.interp(b, d, self.lat)), float(np.interp(b, d, self.lon))
        if distance_m(lat_a, lon_a, lat_b, lon_b) < 1.0:
            return None
        return bearing_deg(lat_a, lon_a, lat_b, lon_b)


#: How far apart (degrees) the headings of a pothole's detections may be: potholes lie in
#: one lane, so a detection merges only with one travelling the same way. Opposite lanes
#: differ by 180 degrees; the chord heading (``geo.HEADING_BASE_M``) of two trips in one
#: lane differs by a few degrees on a straight and by less than 45 where a street bends
#: (a 20 m chord on a 25 m radius bend turns 45 degrees), so 45 keeps lanes apart and
#: one lane's trips together.
HEADING_TOLERANCE_DEG = 45.0
#: Types that span the road and merge across both directions of travel.
ACROSS_BOTH_DIRECTIONS = frozenset({"speed_bump"})


def same_way(type_: str, heading_a: float | None, heading_b: float | None) -> bool:
    """Whether two sightings may be of one feature by their directions of travel: always for
    a type that spans the road (a speed bump), else when their headings are within
    HEADING_TOLERANCE_DEG or either is not known."""
    if type_ in ACROSS_BOTH_DIRECTIONS or heading_a is None or heading_b is None:
        return True
    return heading_difference_deg(heading_a, heading_b) <= HEADING_TOLERANCE_DEG
