from __future__ import annotations

import json
import math
import zlib
from datetime import datetime
from typing import Literal

import numpy as np
import orjson
from pydantic import AliasChoices, BaseModel, Field

from app.engine.results import TripResult
from app.engine.vehicle import VehicleSettings
from app.geojson import anomaly_dict, diagnostics_dict, roughness_dict
from app.geojson import number as _num

#: The typical car and the two-axle factor, as the engine has them.
_CAR = VehicleSettings()


class TripAccepted(BaseModel):
    trip_id: str
    status: Literal["recording", "queued", "processing", "done", "failed"]


class LatLon(BaseModel):
    lat: float | None
    lon: float | None


class TripVehicle(BaseModel):
    """The car as this trip saw it: what the engine ran with (``*_used``) and what the trip
    identified on its own (``identified_*``). A vehicle (``GET /v1/vehicles/{id}``) keeps the
    median of the identified figures of its trips, which is the prior of its next trips and
    so none of the used ones (docs/method.md, 'The spread, the prior and the weighing')."""

    # The stored results name the used figures natural_frequency_hz and damping_ratio (the
    # engine's names); the API names them for what they are.
    id: str | None = Field(description="The vehicle id the device chose; null when the upload "
                           "named none")
    frequency_used_hz: float | None = Field(
        validation_alias=AliasChoices("frequency_used_hz", "natural_frequency_hz"),
        description="Body-bounce frequency (Hz) the engine ran with on this trip. source trip: "
        "identified_frequency_hz weighed by its spread against the prior (the vehicle's "
        "identified_frequency_median_hz as it was when this trip was processed, else a typical "
        f"car's {_CAR.default_frequency_hz} Hz); source vehicle or default: that prior itself. "
        f"SMND runs at {_CAR.two_axle_frequency_factor} times it when the car has a wheelbase "
        "(given, or found from the rear axle's echo)")
    damping_ratio_used: float | None = Field(
        validation_alias=AliasChoices("damping_ratio_used", "damping_ratio"),
        description="Damping ratio the engine ran with, found as frequency_used_hz (a typical "
        f"car's is {_CAR.default_damping_ratio})")
    wheelbase_m: float | None = Field(
        description="Wheelbase (m) the engine ran with: the one the upload or the vehicle gave, "
        "else the one found from the rear axle's echo; null when none was given or found")
    source: Literal["trip", "vehicle", "default"] = Field(
        description="Where the used figures come from. trip: identified on this trip and weighed "
        "against the prior; vehicle: the vehicle's earlier trips (this one did not identify the "
        "car on its own; its warnings say why); default: a typical car")
    identified_frequency_hz: float | None = Field(
        default=None, description="This trip's own SSI-Cov estimate of the body-bounce "
        "frequency (Hz), before it was weighed against the prior: what the vehicle's median is "
        "taken over. Null when the trip did not identify the car")
    identified_damping_ratio: float | None = Field(
        default=None, description="This trip's own SSI-Cov estimate of the damping ratio, as "
        "identified_frequency_hz")


class TripAnomaly(BaseModel):
    type: Literal["speed_bump", "pothole"]
    height_m: float = Field(description="Height above the road on either side (m): positive "
                            "for a bump, negative for a pothole")
    length_m: float = Field(description="Length along the road (m)")
    lat: float
    lon: float
    start: LatLon
    end: LatLon
    speed_mps: float | None = Field(description="The car's speed over it (m/s)")
    confidence: float | None = Field(description="Confidence (0..1) that it is real")
    public: bool = Field(description="False within the first and last 200 m (never published)")
    severity_mps2: float | None = Field(
        default=None, description="How hard it was felt: the peak vertical acceleration at the "
        "phone around it (m/s^2); null when not measured")
    height_resolved: bool = Field(
        default=True, description="False when the feature is too short for its height to be "
        "resolved from the road profile (shorter than the tyre's contact patch): height_m is "
        "then an estimate of what the car felt, not of the road")
    detected_by: Literal["profile", "impact", "both"] = Field(
        default="profile", description="Which detector found it: the road profile, the impact "
        "the car felt through its wheels, or both")


class TripRoughness(BaseModel):
    start_m: float = Field(description="Where the stretch starts along the trip (m)")
    end_m: float = Field(description="Where it ends (m)")
    iri_m_per_km: float | None = Field(description=(
        "International Roughness Index of the stretch (m/km), estimated from the road's "
        "ISO 8608 level in the wavelengths a phone resolves (11 to 30 m) and the golden "
        "car's response to a road of that level (ASTM E1926's quarter car)"))
    lat: float | None
    lon: float | None
    coverage: float | None = Field(
        default=None, description="Share (0..1) of the stretch whose profile was trusted and "
        "over which the IRI was computed; null for trips processed before it was recorded")
    profile_iri_m_per_km: float | None = Field(
        default=None, description=(
            "ASTM E1926 run over the estimated profile as it is (m/km), for comparison: it "
            "holds the wheelbase's nulls and the wheels' hop of the car that drove; null "
            "for trips processed before it was recorded"))


class TripCut(BaseModel):
    t: float | None = Field(description="When (s from the start of the trip's recording)")
    kind: Literal["moved", "pause"] = Field(
        description="moved: the phone was moved in the car; pause: the recording paused")
    reason: str = Field(description="Why, in a sentence")


class TripDiagnostics(BaseModel):
    parts: int = Field(description="Pieces the recording was processed in (cut where the phone "
                       "was moved or the recording paused)")
    cuts: list[TripCut] = Field(description="Where the recording was cut, and why")
    distance_source: str | None = Field(
        description="What carried the distance along the trip (for example gps-doppler); null "
        "when the engine did not say")
    gps_fixes_used: int = Field(description="GPS fixes the distance and positions rest on")
    gps_fixes_rejected: int = Field(
        description="GPS fixes left out (an impossible speed, a jump beyond their own accuracy)")
    untrusted_distance_m: float | None = Field(
        description="Distance (m) that could not be trusted and was left out of the profile, "
        "the anomalies and the roughness (the warnings say where)")


class TripOut(BaseModel):
    trip_id: str
    client_trip_id: str
    status: Literal["recording", "queued", "processing", "done", "failed"]
    error: str | None
    source: str
    notes: list[str]
    uploaded_at: datetime
    finished_at: datetime | None
    distance_m: float | None
    duration_s: float | None = Field(description="The recording's duration (s); while it is "
                                     "recording (pushed live), the duration so far")
    samples: int | None = Field(default=None, description="Accelerometer samples of the "
                                "recording; while it is recording, those received so far")
    vehicle: TripVehicle | None
    anomalies: list[TripAnomaly]
    roughness: list[TripRoughness]
    diagnostics: TripDiagnostics | None = Field(
        default=None, description="What the engine found on the way; null until the trip is "
        "done (and for trips processed before diagnostics were kept)")
    warnings: list[str] = Field(description="Sentences about what could not be trusted or "
                                "found, and what was left out")
    upload_kept: bool = Field(
        default=True, description="Whether the raw upload is still kept. It is dropped "
        "PAVETRACE_RAW_UPLOAD_RETENTION_DAYS (30) after it was received, the result kept; "
        "a trip whose upload was dropped can never be processed again")
    upload_dropped_at: datetime | None = Field(
        default=None, description="When the raw upload was dropped; null while it is kept")


class ProfileOut(BaseModel):
    distance_m: list[float]
    elevation_m: list[float | None]
    lat: list[float | None]
    lon: list[float | None]


class TripSummary(BaseModel):
    """One trip in ``GET /v1/trips``: what it is, without its result."""

    trip_id: str
    client_trip_id: str
    status: Literal["recording", "queued", "processing", "done", "failed"]
    source: str = Field(description="The upload's format (pavetrace-json, or the phone app's)")
    uploaded_at: datetime = Field(description="When the upload was received")
    finished_at: datetime | None = Field(description="When processing ended (done or failed)")
    duration_s: float | None = Field(description="The recording's duration (s); while it is "
                                     "recording (pushed live), the duration so far")
    samples: int | None = Field(default=None, description="Accelerometer samples of the "
                                "recording; while it is recording, those received so far")
    distance_m: float | None = Field(description="The distance driven (m), once done")
    anomalies: int | None = Field(
        description="Anomalies the engine found on the trip, published or not; null until it "
        "is done")
    anomalies_published: int = Field(
        description="Of those, the detections merged into the anomaly map (the ones further "
        "than PAVETRACE_PRIVACY_MARGIN_M from the trip's start and end)")
    upload_kept: bool = Field(description="Whether the raw upload is still kept (see "
                              "GET /v1/trips/{trip_id})")


class TripLink(BaseModel):
    href: str = Field(description="Under PAVETRACE_PUBLIC_BASE_URL when it is set, else "
                      "relative (/v1/trips?...)")
    rel: Literal["self", "next"]
    type: Literal["application/json"]


class TripPage(BaseModel):
    """A page of the device's trips, newest first (by the time they were received)."""

    trips: list[TripSummary]
    numberMatched: int = Field(description="The device's trips in all")  # noqa: N815
    numberReturned: int = Field(description="The trips on this page")  # noqa: N815
    links: list[TripLink] = Field(description="self, and next while there are more")


# -- the stored result's JSON (what TripOut and ProfileOut show) ---------------------------

#: Where the vehicle's parameters came from, as TripOut's vehicle.source names it.
SOURCE_NAMES = {"recording": "trip", "prior": "vehicle", "default": "default"}


def result_json(result: TripResult, public_seqs: set[int], t0: float) -> dict:
    """The trip's result as ``GET /v1/trips/{id}`` shows it (``TripOut``): the vehicle, the
    anomalies (``public`` for those in ``public_seqs``), the roughness of every stretch, the
    diagnostics (cuts in seconds from ``t0``, the recording's start) and the warnings.
    Anomalies without a finite position or height are left out; no NaN is kept."""
    v = result.vehicle
    anomalies = []
    for i, a in enumerate(result.anomalies):
        if not all(math.isfinite(x) for x in (a.lat, a.lon, a.height_m, a.length_m)):
            continue
        anomalies.append({**anomaly_dict(a), "public": i in public_seqs,
                          "start_m": _num(a.start_m, 2), "end_m": _num(a.end_m, 2),
                          "centre_m": _num(a.centre_m, 2)})
    return {
        "vehicle": {
            "natural_frequency_hz": _num(v.natural_frequency_hz, 4),
            "damping_ratio": _num(v.damping_ratio, 4),
            "wheelbase_m": _num(v.wheelbase_m, 3),
            "source": SOURCE_NAMES.get(v.source, "default"),
            "identified_frequency_hz": _num(v.identified_frequency_hz, 4),
            "identified_damping_ratio": _num(v.identified_damping_ratio, 4),
        },
        "anomalies": anomalies,
        "roughness": [roughness_dict(r) for r in result.roughness],
        "diagnostics": diagnostics_dict(result.diagnostics, t0),
        "warnings": list(result.diagnostics.warnings),
        "figure": figure_json(result),
    }


def figure_json(result: TripResult) -> dict:
    """What the trip's figure (``GET /v1/trips/{trip_id}/profile.png``) needs beyond the
    result shown and the profile: the stabilization diagram and the frequency SMND ran at."""
    d = result.diagnostics.stabilization
    diagram = None
    if d is not None:
        diagram = {"order": [int(x) for x in d.order],
                   "frequency_hz": [_num(x, 4) for x in d.frequency_hz],
                   "damping_ratio": [_num(x, 4) for x in d.damping_ratio],
                   "stable": [bool(x) for x in d.stable],
                   "chosen_frequency_hz": _num(d.chosen_frequency_hz, 4),
                   "chosen_damping_ratio": _num(d.chosen_damping_ratio, 4)}
    return {"stabilization": diagram,
            "smnd_frequency_hz": _num(result.diagnostics.smnd_frequency_hz, 4)}


#: Values written to the profile's JSON at a time: a 3-hour trip's profile (four arrays
#: of 1.9 million points) never exists as Python floats all at once.
PROFILE_CHUNK = 65_536


def profile_blob(result: TripResult) -> bytes:
    """The trip's profile as stored (``ProfileOut``'s arrays, and the double integration and
    SMND before deechoing for the trip's figure): compact JSON, zlib level 6.

    Written in chunks of :data:`PROFILE_CHUNK` values into one compressor: the bytes
    are those of ``zlib.compress(json.dumps(body, separators=(",", ":")).encode(), 6)``
    of the whole body, in a small part of its memory."""
    p = result.profile
    columns = (("distance_m", p.distance_m, lambda x: round(float(x), 3)),
               ("elevation_m", p.elevation_m, lambda x: _num(x, 5)),
               ("lat", p.lat, lambda x: _num(x, 8)),
               ("lon", p.lon, lambda x: _num(x, 8)),
               # for the trip's figure: the double integration and SMND before deechoing
               ("displacement_m", p.displacement_m, lambda x: _num(x, 5)),
               ("smnd_m", p.smnd_m, lambda x: _num(x, 5)))
    z = zlib.compressobj(6)
    out = []

    def write(text: str) -> None:
        out.append(z.compress(text.encode()))

    for k, (name, values, cell) in enumerate(columns):
        write(("{" if k == 0 else ",") + json.dumps(name) + ":[")
        for i in range(0, len(values), PROFILE_CHUNK):
            write(("," if i else "") + json.dumps(
                [cell(x) for x in values[i:i + PROFILE_CHUNK]], separators=(",", ":"))[1:-1])
        write("]")
    write("}")
    out.append(z.flush())
    return b"".join(out)


def read_profile_blob(data: bytes) -> dict[str, np.ndarray]:
    """The stored profile (:func:`profile_blob`) back as float arrays, NaN where it held
    null; the columns a trip processed before one was stored are left out."""
    body = orjson.loads(zlib.decompress(data))  # three times as fast as json's
    return {name: np.array(values, dtype=float) for name, values in body.items()}
