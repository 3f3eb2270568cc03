"""Real engine results and recordings built by hand for the service's unit tests."""

from __future__ import annotations

import math

import numpy as np
from sqlalchemy import delete, insert

from app.agencies.models import AgencyKey
from app.agencies.service import create_key
from app.anomalies.geo import M_PER_DEG_LAT
from app.engine.recording import Recording, make_recording
from app.engine.results import (
    Anomaly,
    Diagnostics,
    Profile,
    RoughnessSegment,
    TripResult,
    VehicleParameters,
)

ORIGIN = (45.0, 7.0)


def north(distance_m: float, east_m: float = 0.0, origin=ORIGIN) -> tuple[float, float]:
    """The point ``distance_m`` north and ``east_m`` east of ``origin``."""
    lat0, lon0 = origin
    return (lat0 + distance_m / M_PER_DEG_LAT,
            lon0 + east_m / (M_PER_DEG_LAT * math.cos(math.radians(lat0))))


def anomaly(kind: str, at_m: float, *, height_m: float, east_m: float = 0.0,
            accuracy_m: float = 4.0, length_m: float = 0.8, confidence: float = 0.8,
            t: float = 1.7e9, origin=ORIGIN, severity_mps2: float = float("nan"),
            height_resolved: bool = True, detected_by: str = "profile") -> Anomaly:
    lat, lon = north(at_m, east_m, origin)
    return Anomaly(
        type=kind, height_m=height_m, length_m=length_m, start_m=at_m - length_m / 2,
        end_m=at_m + length_m / 2, centre_m=at_m, lat=lat, lon=lon, start_lat=lat,
        start_lon=lon, end_lat=lat, end_lon=lon, speed_mps=5.0, confidence=confidence, t=t,
        position_accuracy_m=accuracy_m, severity_mps2=severity_mps2,
        height_resolved=height_resolved, detected_by=detected_by,
    )


def vehicle(frequency_hz: float = 1.3, damping: float = 0.3, source: str = "recording",
            windows: int = 10) -> VehicleParameters:
    return VehicleParameters(natural_frequency_hz=frequency_hz, damping_ratio=damping,
                             source=source, wheelbase_m=None, wheelbase_source=None,
                             frequency_spread_hz=0.05, damping_spread=0.02, windows=windows,
                             identified_seconds=60.0)


def trip_result(anomalies: list[Anomaly], *, length_m: float = 1000.0, origin=ORIGIN,
                parameters: VehicleParameters | None = None,
                roughness: tuple[RoughnessSegment, ...] = (),
                diagnostics: Diagnostics | None = None) -> TripResult:
    """A result of a trip straight north from ``origin`` over ``length_m``."""
    d = np.arange(0.0, length_m + 0.5, 1.0)
    lat0, lon0 = origin
    lat = lat0 + d / M_PER_DEG_LAT
    lon = np.full(d.size, lon0)
    profile = Profile(distance_m=d, elevation_m=np.zeros(d.size), lat=lat, lon=lon,
                      t=1.7e9 + d / 5.0, speed_mps=np.full(d.size, 5.0),
                      displacement_m=np.zeros(d.size), smnd_m=np.zeros(d.size))
    diagnostics = diagnostics or Diagnostics(stabilization=None, echo_lag_m=2.7,
                                             echo_ratio=0.6, echo_source="recording", parts=1,
                                             sample_rate_hz=100.0)
    return TripResult(vehicle=parameters or vehicle(), profile=profile,
                      anomalies=tuple(anomalies), roughness=roughness, diagnostics=diagnostics,
                      distance_m=float(d[-1]), duration_s=float(d[-1] / 5.0))


def parked_recording(*, seconds: float = 20.0, fs: float = 100.0, seed: int = 0,
                     start_unix_s: float = 1.7e9) -> Recording:
    """A phone lying flat in a parked car: valid, but the engine cannot use it (no motion)."""
    rng = np.random.default_rng(seed)
    t = start_unix_s + np.arange(int(seconds * fs) + 1) / fs
    xyz = np.column_stack([rng.normal(0, 0.02, t.size), rng.normal(0, 0.02, t.size),
                           9.81 + rng.normal(0, 0.02, t.size)])
    gps_t = np.arange(start_unix_s, t[-1], 1.0)
    lat, lon = north(0.0)
    return make_recording(t=t, xyz=xyz, gps_t=gps_t, lat=np.full(gps_t.size, lat),
                          lon=np.full(gps_t.size, lon), speed=np.zeros(gps_t.size),
                          accuracy=np.full(gps_t.size, 5.0))


def replace_rows(client, model, rows) -> None:
    """Every row of ``model``'s table (anomalies, roughness stretches) in the client's app
    replaced by ``rows`` (dicts of the columns, as the merge stores them); each row is given
    its ``id``."""
    with client.app.state.runtime.session_factory() as s:
        s.execute(delete(model))
        for row in rows:
            row["id"] = s.scalar(insert(model).values(**row).returning(model.id))
        s.commit()


def agency_key_header(client, name: str) -> dict[str, str]:
    """The X-API-Key header of a new agency key called ``name`` (made again if it exists)."""
    with client.app.state.runtime.session_factory() as s:
        s.execute(delete(AgencyKey).where(AgencyKey.name == name))
        _key, key = create_key(session=s, name=name)
        s.commit()
    return {"X-API-Key": key}
