"""The anomalies layer: the bumps and potholes of app/anomalies, as ``GET /v1/anomalies``
shows them (the same features, the same publishing rule)."""

from __future__ import annotations

from sqlalchemy import func

from app.anomalies import repository, service
from app.anomalies.schemas import AnomalyProperties, feature
from app.maplayers.segments import rounded, segment_layer, utc_day


def _get(session, anomaly_id: int, min_devices: int | None):
    return service.get_anomaly(session=session, anomaly_id=anomaly_id, min_devices=min_devices)


def _tile_columns(m) -> dict:
    """The SQL of :func:`app.anomalies.schemas.properties`."""
    return {"id": m.id, "type": m.type, "height_m": rounded(m.height_m, 4),
            "length_m": rounded(m.length_m, 3), "severity_mps2": rounded(m.severity_mps2, 3),
            "height_resolved": m.height_resolved, "heading_deg": rounded(m.heading_deg, 1),
            "observations": m.observations, "devices": m.devices,
            "confidence": rounded(m.confidence, 3), "first_seen": utc_day(m.first_seen),
            "last_seen": utc_day(m.last_seen), "status": func.coalesce(m.status, "active"),
            "misses": func.coalesce(m.misses, 0), "last_missed": utc_day(m.last_missed)}


ANOMALIES = segment_layer(
    id="anomalies",
    title="Road anomalies",
    description="Speed bumps and potholes found by the phones of ordinary drivers, merged "
    "across trips: each the segment of road from its start to its end in the direction of "
    "travel. Anyone sees those seen by trips of at least PAVETRACE_PUBLISH_MIN_DEVICES "
    "distinct devices; an agency's X-API-Key sees all. Those repaired are left out unless "
    "status asks for them.",
    table=repository.ANOMALIES, feature=feature, get=_get, properties=AnomalyProperties,
    tile_columns=_tile_columns, statuses_for=service.statuses_for,
)
