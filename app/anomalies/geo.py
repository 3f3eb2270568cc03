"""Small geodesy for merging and bounding boxes (spherical Earth, IUGG mean radius)."""

from __future__ import annotations

import math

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
