"""The JSON shape of an anomaly, shared by the HTTP API and the command line (RFC 7946)."""

from __future__ import annotations

from collections.abc import Iterable

from app.engine.results import Anomaly


def anomaly_dict(a: Anomaly) -> dict:
    """An anomaly as ``GET /v1/trips/{trip_id}`` shows it."""
    return {
        "type": a.type,
        "height_m": round(a.height_m, 4),
        "length_m": round(a.length_m, 3),
        "lat": round(a.lat, 7),
        "lon": round(a.lon, 7),
        "start": {"lat": round(a.start_lat, 7), "lon": round(a.start_lon, 7)},
        "end": {"lat": round(a.end_lat, 7), "lon": round(a.end_lon, 7)},
        "speed_mps": round(a.speed_mps, 2),
        "confidence": round(a.confidence, 3),
    }


def feature_collection(anomalies: Iterable[Anomaly]) -> dict:
    """Anomalies as an RFC 7946 FeatureCollection of Points at their centres."""
    features = []
    for a in anomalies:
        props = anomaly_dict(a)
        features.append({
            "type": "Feature",
            "geometry": {"type": "Point", "coordinates": [props["lon"], props["lat"]]},
            "properties": props,
        })
    return {"type": "FeatureCollection", "features": features}
