"""The picture of the road profile across an anomaly, from a trip that saw it."""

from __future__ import annotations

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.anomalies.geo import local_xy
from app.anomalies.models import Anomaly, Detection
from app.core.errors import NotFound
from app.plotting import plot_profile_across
from app.trips.models import Trip, TripProfile
from app.trips.schemas import read_profile_blob

#: The picture shows this much road on either side of the anomaly's centre (m): a speed
#: table (up to 8 m, app/simulator/road.py) with the road before and after it.
PROFILE_HALF_WINDOW_M = 12.0


def _nearest(lat: np.ndarray, lon: np.ndarray, at_lat: float, at_lon: float) -> int | None:
    """The index of the profile's point nearest to (at_lat, at_lon), None without one."""
    ok = np.isfinite(lat) & np.isfinite(lon)
    if not ok.any():
        return None
    east, north = local_xy(lat, lon, at_lat, at_lon)
    d2 = np.where(ok, north ** 2 + east ** 2, np.inf)
    return int(np.argmin(d2))


def profile_picture(session: Session, anomaly: Anomaly) -> bytes:
    """A PNG of the profile across the anomaly, from the shortest trip that saw it (the
    least profile to read) whose profile is stored: centred on where that trip's profile
    passes closest to that trip's detection. 404 when no such profile is stored."""
    row = session.execute(
        select(Detection.trip_id, Detection.lat, Detection.lon)
        .join(Trip, Trip.id == Detection.trip_id)
        .join(TripProfile, TripProfile.trip_id == Detection.trip_id)
        .where(Detection.anomaly_id == anomaly.id)
        .order_by(Trip.duration_s.asc().nulls_last(), Trip.id).limit(1)).first()
    profile = session.get(TripProfile, row.trip_id) if row is not None else None
    if profile is None:
        raise NotFound(f"No stored profile of a trip shows anomaly {anomaly.id}.",
                       field="anomaly_id")
    p = read_profile_blob(profile.data)
    i = _nearest(p["lat"], p["lon"], row.lat, row.lon)
    if i is None:
        raise NotFound(f"No stored profile of a trip shows anomaly {anomaly.id}.",
                       field="anomaly_id")
    offset = p["distance_m"] - p["distance_m"][i]
    near = np.abs(offset) <= PROFILE_HALF_WINDOW_M
    trips = anomaly.observations
    caption = (f"the road across it, as one trip of {trips} measured it" if trips > 1
               else "the road across it, as the one trip that saw it measured it")
    return plot_profile_across(offset[near], p["elevation_m"][near], kind=anomaly.type,
                               height_m=anomaly.height_m, length_m=anomaly.length_m,
                               caption=caption)
