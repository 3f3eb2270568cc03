"""The roughness layer: the IRI of stretches of road of app/roughness, as
``GET /v1/roughness`` shows them (the same features, the same publishing rule)."""

from __future__ import annotations

from app.maplayers.segments import rounded, segment_layer, utc_day
from app.roughness import repository, service
from app.roughness.schemas import RoughnessProperties, feature


def _get(session, stretch_id: int, min_devices: int | None):
    return service.get_stretch(session=session, stretch_id=stretch_id, min_devices=min_devices)


def _tile_columns(m) -> dict:
    """The SQL of :func:`app.roughness.schemas.properties`."""
    return {"id": m.id, "iri_m_per_km": rounded(m.iri_m_per_km, 3),
            "spread": rounded(m.spread_m_per_km, 3), "observations": m.observations,
            "devices": m.devices, "length_m": rounded(m.length_m, 1),
            "heading_deg": rounded(m.heading_deg, 1), "first_seen": utc_day(m.first_seen),
            "last_seen": utc_day(m.last_seen)}


ROUGHNESS = segment_layer(
    id="roughness",
    title="Road roughness (IRI)",
    description="The International Roughness Index (m/km, ASTM E1926) of 100 m stretches of "
    "road in one direction of travel, the median over the trips that covered each. Anyone "
    "sees those covered by trips of at least PAVETRACE_PUBLISH_MIN_DEVICES distinct devices; "
    "an agency's X-API-Key sees all.",
    table=repository.STRETCHES, feature=feature, get=_get, properties=RoughnessProperties,
    tile_columns=_tile_columns,
)
