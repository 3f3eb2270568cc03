"""``GET /``, the map page, its files, and ``GET /v1/anomalies/{id}/profile.png``."""

from __future__ import annotations

import html
import json
import math
from importlib.resources import files
from pathlib import Path
from typing import Annotated

import xstatic.pkg.leaflet
from fastapi import APIRouter, FastAPI
from fastapi import Path as PathParam
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

from app.agencies.deps import READER_UNAUTHORIZED, CurrentAgency, OptionalDevice
from app.anomalies import service as anomalies_service
from app.anomalies.endpoints import ANONYMOUS_TOO
from app.core.config import Settings
from app.core.deps import SessionDep, SettingsDep
from app.core.errors import error_response
from app.core.responses import PNG_ANSWER, PNGResponse
from app.plotting import IRI_CLASSES
from app.web import service

#: The page's own files (HTML, JS, CSS) and Leaflet's, as the xstatic-leaflet package ships
#: them: nothing comes from a CDN, so the page works on a closed network.
STATIC_DIR = files("app.web") / "static"
STATIC_URL = "/map/static"
LEAFLET_DIR = Path(xstatic.pkg.leaflet.BASE_DIR)
LEAFLET_URL = "/map/leaflet"

router = APIRouter(tags=["map"])


def page_config(settings: Settings) -> dict:
    """What the page's script needs to know: the tiles and where the map opens."""
    return {"tileUrl": settings.map_tile_url, "tileAttribution": settings.map_tile_attribution,
            "center": [settings.map_center_lat, settings.map_center_lon],
            "zoom": settings.map_zoom,
            "iriClasses": [[None if math.isinf(upper) else upper, colour, label]
                           for upper, colour, label in IRI_CLASSES]}


@router.get("/", response_class=HTMLResponse,
            responses={200: {"description": "The map page (HTML)",
                             "content": {"text/html": {"schema": {"type": "string"}}}}})
def map_page(settings: SettingsDep) -> HTMLResponse:
    """The map of the published anomalies and the roughness of the roads: they load for the
    area in view as the reader pans and zooms, and a click shows a feature's properties and,
    for an anomaly, the profile of the road across it."""
    text = (STATIC_DIR / "index.html").read_text(encoding="utf-8")
    config = html.escape(json.dumps(page_config(settings)), quote=True)
    return HTMLResponse(text.replace("{{config}}", config))


@router.get("/v1/anomalies/{anomaly_id}/profile.png", response_class=PNGResponse,
            tags=["anomalies"], openapi_extra=ANONYMOUS_TOO,
            responses={200: {"description": "The profile across the anomaly (PNG)",
                             **PNG_ANSWER},
                       **READER_UNAUTHORIZED,
                       404: error_response("There is no such anomaly (or the reader may not "
                                           "see it, as GET /v1/anomalies/{anomaly_id}), or no "
                                           "profile of a trip that saw it is stored"),
                       422: error_response("anomaly_id is not a whole number from 1 to 2^62")})
def anomaly_profile_png(
    session: SessionDep, settings: SettingsDep, agency: CurrentAgency, device: OptionalDevice,
    anomaly_id: Annotated[int, PathParam(ge=1, le=2**62)],
) -> PNGResponse:
    """A picture of the road profile across the anomaly, as the shortest trip that saw it
    measured it. The same readers as ``GET /v1/anomalies/{anomaly_id}``: anyone for a
    published anomaly, an agency's X-API-Key for any, a device for one its trips fed."""
    anomaly = anomalies_service.get_anomaly(
        session=session, anomaly_id=anomaly_id,
        min_devices=None if agency else anomalies_service.publish_floor(settings),
        device_id=device.id if device is not None else None)
    png = service.profile_picture(session, anomaly)
    return PNGResponse(png, headers={"Cache-Control": "private, max-age=300"})


def install_map(app: FastAPI) -> None:
    """The map page at ``/``, its files at STATIC_URL and Leaflet's at LEAFLET_URL."""
    app.mount(STATIC_URL, StaticFiles(directory=str(STATIC_DIR)), name="map-static")
    app.mount(LEAFLET_URL, StaticFiles(directory=str(LEAFLET_DIR)), name="leaflet")
    app.include_router(router)
