"""The JSON shape of an engine result's parts, shared by the HTTP API (``GET /v1/trips/{id}``)
and the command line (``--geojson``, RFC 7946). No NaN ever reaches the JSON: a value that
was not measured is ``null``.

These are one recording's own detections, shown to whoever holds the recording (the
``pavetrace process`` command) or the trip (its device), never the merged public map: that
is ``GET /v1/anomalies`` (app/anomalies), which publishes an anomaly only once
PAVETRACE_PUBLISH_MIN_DEVICES devices saw it."""

from __future__ import annotations

import math
from collections.abc import Iterable

from app.engine.results import Anomaly, Diagnostics, RoughnessSegment, TripResult


def number(x: float | None, digits: int) -> float | None:
    """``x`` rounded to ``digits``, or None when it is missing or not finite."""
    if x is None or not math.isfinite(x):
        return None
    return round(float(x), digits)


def anomaly_dict(a: Anomaly) -> dict:
    """An anomaly as ``GET /v1/trips/{trip_id}`` shows it (``app.trips.schemas.TripAnomaly``
    says what each field is)."""
    return {
        "type": a.type,
        "height_m": number(a.height_m, 4),
        "length_m": number(a.length_m, 3),
        "lat": number(a.lat, 8),
        "lon": number(a.lon, 8),
        "start": {"lat": number(a.start_lat, 8), "lon": number(a.start_lon, 8)},
        "end": {"lat": number(a.end_lat, 8), "lon": number(a.end_lon, 8)},
        "speed_mps": number(a.speed_mps, 3),
        "confidence": number(a.confidence, 3),
        "severity_mps2": number(a.severity_mps2, 3),
        "height_resolved": bool(a.height_resolved),
        "detected_by": str(a.detected_by),
    }


def roughness_dict(r: RoughnessSegment) -> dict:
    """A stretch's roughness: where it lies, its IRI and the share of it that was covered."""
    return {
        "start_m": number(r.start_m, 2), "end_m": number(r.end_m, 2),
        "iri_m_per_km": number(r.iri_m_per_km, 3), "lat": number(r.lat, 8),
        "lon": number(r.lon, 8), "coverage": number(r.coverage, 3),
        "profile_iri_m_per_km": number(r.profile_iri_m_per_km, 3),
    }


def diagnostics_dict(d: Diagnostics, t0: float) -> dict:
    """The engine's diagnostics a person reads: the parts, the cuts (their times in seconds
    from ``t0``, the recording's start), the distance's source and the GPS fixes it used
    and left out, and the distance that could not be trusted."""
    return {
        "parts": int(d.parts),
        "cuts": [{"t": number(c.t - t0, 2), "kind": c.kind, "reason": c.reason}
                 for c in d.cuts],
        "distance_source": d.distance_source or None,
        "gps_fixes_used": int(d.gps_fixes_used),
        "gps_fixes_rejected": int(d.gps_fixes_rejected),
        "untrusted_distance_m": number(d.untrusted_distance_m, 1),
    }


def feature_collection(anomalies: Iterable[Anomaly]) -> dict:
    """Anomalies as an RFC 7946 FeatureCollection: each the LineString of road from its
    start to its end, as the service's layers give them (a Point at its centre where an
    end has no position; one with no position at all is left out)."""
    features = []
    for a in anomalies:
        props = anomaly_dict(a)
        if props["lat"] is None or props["lon"] is None:
            continue
        start, end = props["start"], props["end"]
        if None in (start["lat"], start["lon"], end["lat"], end["lon"]):
            geometry = {"type": "Point", "coordinates": [props["lon"], props["lat"]]}
        else:
            geometry = {"type": "LineString", "coordinates": [[start["lon"], start["lat"]],
                                                              [end["lon"], end["lat"]]]}
        features.append({"type": "Feature", "geometry": geometry, "properties": props})
    return {"type": "FeatureCollection", "features": features}


def trip_dict(
    result: TripResult, *, t0: float, source: str = "", notes: Iterable[str] = ()
) -> dict:
    """The whole result of one recording, for scripts (``pavetrace process --json``).

    The vehicle and how it was found, the diagnostics (parts, cuts with their
    reasons, the distance's source, GPS fixes, the echo, the filters, warnings),
    every anomaly with its severity and position along the trip, and the
    roughness of every stretch with how much of it was covered. Times are
    seconds from ``t0``, the recording's first sample.
    """
    v = result.vehicle
    d = result.diagnostics
    diagnostics = diagnostics_dict(d, t0)
    diagnostics.update({
        "sample_rate_hz": number(d.sample_rate_hz, 2),
        "smnd_frequency_hz": number(d.smnd_frequency_hz, 4),
        "drift_highpass_hz": number(d.drift_highpass_hz, 4),
        "echo": {"lag_m": number(d.echo_lag_m, 3), "ratio": number(d.echo_ratio, 3),
                 "source": d.echo_source},
        "warnings": list(d.warnings),
    })
    anomalies = []
    for a in result.anomalies:
        item = anomaly_dict(a)
        item.update({"centre_m": number(a.centre_m, 2), "start_m": number(a.start_m, 2),
                     "end_m": number(a.end_m, 2), "t": number(a.t - t0, 2),
                     "position_accuracy_m": number(a.position_accuracy_m, 1)})
        anomalies.append(item)
    return {
        "recording": {"source": source, "notes": list(notes),
                      "duration_s": number(result.duration_s, 2),
                      "distance_m": number(result.distance_m, 1)},
        "vehicle": {
            "natural_frequency_hz": number(v.natural_frequency_hz, 4),
            "damping_ratio": number(v.damping_ratio, 4),
            "source": v.source,
            "wheelbase_m": None if v.wheelbase_m is None else number(v.wheelbase_m, 3),
            "wheelbase_source": v.wheelbase_source,
            "identified_frequency_hz": number(v.identified_frequency_hz, 4),
            "identified_damping_ratio": number(v.identified_damping_ratio, 4),
            "frequency_spread_hz": number(v.frequency_spread_hz, 4),
            "damping_spread": number(v.damping_spread, 4),
            "windows": int(v.windows),
            "identified_seconds": number(v.identified_seconds, 1),
        },
        "diagnostics": diagnostics,
        "anomalies": anomalies,
        "roughness": [roughness_dict(r) for r in result.roughness],
    }
