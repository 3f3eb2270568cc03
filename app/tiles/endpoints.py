"""``GET /v1/tiles/{layer}/{z}/{x}/{y}.pbf``: a map layer as Mapbox vector tiles, for web
maps (MapLibre, OpenLayers, Leaflet with a vector tile plugin) and QGIS."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path
from fastapi.responses import Response

from app.agencies.deps import API_KEY_CHALLENGE, CurrentAgency
from app.core.deps import SessionDep, SettingsDep
from app.core.errors import error_response
from app.tiles import service
from app.tiles.service import MAX_ZOOM, MVT_MEDIA_TYPE

router = APIRouter(prefix="/v1/tiles", tags=["tiles"])


class MVTResponse(Response):
    media_type = MVT_MEDIA_TYPE


_TILE = {200: {"description": "The tile: Mapbox vector tile 2.1, one layer named as the path's "
                              "(no bytes at all when the tile holds no feature)",
               "content": {MVT_MEDIA_TYPE: {"schema": {"type": "string", "format": "binary"}}}},
         401: error_response("An X-API-Key that is no agency's key (or a revoked one)",
                             headers={"WWW-Authenticate": {
                                 "description": API_KEY_CHALLENGE, "required": True,
                                 "schema": {"type": "string"}}}),
         404: error_response(f"No such layer, or no such tile (zoom 0 to {MAX_ZOOM}, x and y "
                             "from 0 to 2^zoom - 1)"),
         422: error_response("z, x or y is not a whole number from 0")}


@router.get("/{layer}/{z}/{x}/{y}.pbf", response_class=MVTResponse, responses=_TILE,
            openapi_extra={"security": [{}]})
def read_tile(
    session: SessionDep, settings: SettingsDep, agency: CurrentAgency,
    layer: Annotated[str, Path(max_length=100, description="anomalies or roughness")],
    z: Annotated[int, Path(ge=0, le=2**31)],
    x: Annotated[int, Path(ge=0, le=2**31)],
    y: Annotated[int, Path(ge=0, le=2**31)],
) -> MVTResponse:
    """One tile of a layer (XYZ scheme, Web Mercator: 0/0/0 is the world, y grows southwards),
    for a URL template ``/v1/tiles/anomalies/{z}/{x}/{y}.pbf`` (or ``roughness``). Anyone
    sees the published features, an agency's X-API-Key all; the geometries and properties
    are the GeoJSON features' (a segment shorter than a tile unit: the point where it
    starts)."""
    found = service.layer_or_404(layer)
    data = service.tile(session=session, settings=settings, layer=found, z=z, x=x, y=y,
                        everything=agency is not None)
    return MVTResponse(data)
