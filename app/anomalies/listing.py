"""What the public layers' routes share (the anomalies', the roughness's): who may see
what (the publishing rule), the GeoJSON answer and its paging links."""

from __future__ import annotations

from fastapi import Request
from fastapi.responses import JSONResponse
from starlette.datastructures import URL

from app.anomalies.service import publish_floor
from app.core.config import Settings
from app.core.errors import Unauthorized

GEOJSON = "application/geo+json"


class GeoJSONResponse(JSONResponse):
    """JSON as GeoJSON (RFC 7946): the answers and the OpenAPI document say application/geo+json."""

    media_type = GEOJSON


def own_url(request: Request, settings: Settings) -> URL:
    """The request's URL for links in the answer: under PAVETRACE_PUBLIC_BASE_URL when it is
    set, else relative (``/v1/anomalies?...``); never from the request's Host header, which
    the client chooses."""
    path = request.url.path
    query = request.url.query
    if settings.public_base_url is None:
        return URL(path=path, query=query)
    root = request.scope.get("root_path", "")
    if root and path.startswith(root):
        path = path[len(root):]
    return URL(settings.public_base_url + path + (f"?{query}" if query else ""))


def reader_scope(settings: Settings, *, agency: str | None, device, mine: bool,
                 what: str) -> tuple[int | None, str | None]:
    """The publishing rule of a listing: ``(min_devices, fed_by)``. Anyone sees the features
    seen by PAVETRACE_PUBLISH_MIN_DEVICES devices; an agency's key every feature (no floor);
    ``mine=true`` only those the device's trips fed (401 without the device's token).
    ``what`` names the features in the 401's sentence."""
    if mine and device is None:
        raise Unauthorized(f"mine=true shows the {what} your device's trips fed: send the "
                           "device's token as Authorization: Bearer.")
    min_devices = None if (mine or agency) else publish_floor(settings)
    return min_devices, device.id if mine else None


def page_links(request: Request, settings: Settings, *, offset: int, limit: int,
               returned: int, matched: int, media_type: str = GEOJSON) -> list[dict]:
    """The ``self`` link of a page and, when more match, the ``next`` one."""
    here = own_url(request, settings)
    links = [{"href": str(here), "rel": "self", "type": media_type}]
    if offset + returned < matched:
        nxt = here.include_query_params(offset=offset + returned, limit=limit)
        links.append({"href": str(nxt), "rel": "next", "type": media_type})
    return links


def collection(request: Request, settings: Settings, features: list[dict], *, matched: int,
               offset: int, limit: int) -> GeoJSONResponse:
    """A page of features as a GeoJSON FeatureCollection with OGC API Features' paging."""
    links = page_links(request, settings, offset=offset, limit=limit, returned=len(features),
                       matched=matched)
    return GeoJSONResponse({"type": "FeatureCollection", "features": features,
                            "numberMatched": matched, "numberReturned": len(features),
                            "links": links})
