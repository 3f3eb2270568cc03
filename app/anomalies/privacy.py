"""The privacy margin: nothing within PAVETRACE_PRIVACY_MARGIN_M of where a trip starts or
ends is published (a trip starts and ends where someone lives or works): no detection, no
roughness stretch, and no pass over an anomaly counted as a miss."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.anomalies import geo
from app.core.config import Settings
from app.engine.results import TripResult


@dataclass(frozen=True)
class TripEnds:
    """Where a trip starts and ends, for the privacy margin: nothing within
    ``margin_m`` of either, along the road or in a straight line from the first or last fix,
    is published (a trip starts and ends where someone lives or works)."""

    d_start: float
    d_end: float
    ends: tuple[tuple[float, float], ...]
    margin_m: float

    def private(self, start_m: float, end_m: float, lat: float, lon: float) -> bool:
        """Whether the part of the trip from ``start_m`` to ``end_m`` (around lat, lon) lies
        within the margin of the trip's start or end."""
        if start_m - self.d_start < self.margin_m or self.d_end - end_m < self.margin_m:
            return True
        return any(geo.distance_m(lat, lon, la, lo) < self.margin_m for la, lo in self.ends)


def trip_ends(result: TripResult, settings: Settings) -> TripEnds:
    lat, lon = result.profile.lat, result.profile.lon
    ok = np.isfinite(lat) & np.isfinite(lon)
    ends = ((float(lat[ok][0]), float(lon[ok][0])), (float(lat[ok][-1]), float(lon[ok][-1]))) \
        if ok.any() else ()
    d = result.profile.distance_m
    return TripEnds(d_start=float(d[0]) if d.size else 0.0,
                    d_end=float(d[-1]) if d.size else result.distance_m,
                    ends=ends, margin_m=settings.privacy_margin_m)
