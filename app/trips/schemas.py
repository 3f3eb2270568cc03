from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, Field


class TripAccepted(BaseModel):
    trip_id: str
    status: Literal["queued", "processing", "done", "failed"]


class LatLon(BaseModel):
    lat: float | None
    lon: float | None


class TripVehicle(BaseModel):
    id: str | None
    natural_frequency_hz: float | None
    damping_ratio: float | None
    wheelbase_m: float | None
    source: Literal["trip", "vehicle", "default"] = Field(
        description="trip: identified on this trip; vehicle: the vehicle's earlier trips; "
        "default: a typical car")
    identified_frequency_hz: float | None = Field(
        default=None, description="this trip's own SSI-Cov estimate, before it was weighed "
        "against the vehicle's prior (null when the trip did not identify the car)")
    identified_damping_ratio: float | None = None


class TripAnomaly(BaseModel):
    type: Literal["speed_bump", "pothole"]
    height_m: float
    length_m: float
    lat: float
    lon: float
    start: LatLon
    end: LatLon
    speed_mps: float | None
    confidence: float
    public: bool = Field(description="False within the first and last 200 m (never published)")


class TripRoughness(BaseModel):
    start_m: float
    end_m: float
    iri_m_per_km: float | None
    lat: float | None
    lon: float | None


class TripOut(BaseModel):
    trip_id: str
    client_trip_id: str
    status: Literal["queued", "processing", "done", "failed"]
    error: str | None
    source: str
    notes: list[str]
    uploaded_at: datetime
    finished_at: datetime | None
    distance_m: float | None
    duration_s: float | None
    vehicle: TripVehicle | None
    anomalies: list[TripAnomaly]
    roughness: list[TripRoughness]
    warnings: list[str]


class ProfileOut(BaseModel):
    distance_m: list[float]
    elevation_m: list[float | None]
    lat: list[float | None]
    lon: list[float | None]
